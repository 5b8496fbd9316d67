"""Our power step equals flax.linen.SpectralNorm; sac and snac as one agent equal each alone."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_agent import ACT, OBS, random_batch

import snac_jax as sj
from snac_jax.spectral import Linear


@pytest.mark.parametrize("steps", [1, 3])
def test_linear_equals_flax_spectral_norm(steps):
  k_kernel, k_bias, k_u, k_x = jax.random.split(jax.random.key(0), 4)
  kernel = jax.random.normal(k_kernel, (7, 5))
  bias = jax.random.normal(k_bias, (5,))
  u = jax.random.normal(k_u, (1, 5))
  x = jax.random.normal(k_x, (4, 7))

  class Flax(nn.Module):
    @nn.compact
    def __call__(self, x):
      return nn.SpectralNorm(nn.Dense(5, name="dense"), n_steps=steps, name="sn")(
        x, update_stats=True
      )

  def flax_apply(kernel):
    out, new = Flax().apply(
      {
        "params": {"dense": {"kernel": kernel, "bias": bias}},
        "batch_stats": {"sn": {"dense/kernel/u": u, "dense/kernel/sigma": jnp.ones(())}},
      },
      x,
      mutable=["batch_stats"],
    )
    return jnp.sum(jnp.sin(out)), (out, new["batch_stats"]["sn"])

  def ours_apply(kernel):
    out, new = Linear(5, may_normalise=True, power_steps=steps).apply(
      {"params": {"kernel": kernel, "bias": bias}, "batch_stats": {"u": u, "sigma": jnp.ones(())}},
      x,
      jnp.asarray(True),
      update_stats=True,
      mutable=["batch_stats"],
    )
    return jnp.sum(jnp.sin(out)), (out, new["batch_stats"])

  (_, (out_f, stats_f)), grad_f = jax.value_and_grad(flax_apply, has_aux=True)(kernel)
  (_, (out_o, stats_o)), grad_o = jax.value_and_grad(ours_apply, has_aux=True)(kernel)
  np.testing.assert_allclose(out_o, out_f, rtol=1e-6, atol=1e-6)
  np.testing.assert_allclose(stats_o["u"], stats_f["dense/kernel/u"], rtol=1e-6, atol=1e-7)
  np.testing.assert_allclose(stats_o["sigma"], stats_f["dense/kernel/sigma"], rtol=1e-6)
  np.testing.assert_allclose(grad_o, grad_f, rtol=1e-5, atol=1e-6)
  assert not np.allclose(stats_o["u"], u)  # the step moved u


def test_not_normalised_is_a_plain_dense_layer():
  layer = Linear(3, may_normalise=True)
  variables = layer.init(
    jax.random.key(0), jnp.ones((2, 4)), jnp.asarray(False), update_stats=False
  )
  x = jax.random.normal(jax.random.key(1), (2, 4))
  out = layer.apply(variables, x, jnp.asarray(False), update_stats=False)
  p = variables["params"]
  np.testing.assert_array_equal(out, x @ p["kernel"] + p["bias"])


def test_sac_and_snac_as_one_agent_equal_each_alone():
  sac, snac = sj.preset("sac", width=16), sj.preset("snac", width=16)
  both = sj.make_agent([sac, snac], OBS, ACT)
  keys = jax.random.split(jax.random.key(0), 2)
  states = jax.vmap(both.init)(keys, jnp.arange(2))
  batches = jax.vmap(lambda k: random_batch(k, 8))(jax.random.split(jax.random.key(1), 2))
  new, metrics = jax.jit(jax.vmap(both.update))(states, batches)
  for member, cfg in enumerate((sac, snac)):
    alone = sj.make_agent(cfg, OBS, ACT)
    state = alone.init(keys[member])
    jax.tree.map(
      np.testing.assert_array_equal,
      state.actor.params,
      jax.tree.map(lambda x: x[member], states.actor.params),
    )
    new_alone, metrics_alone = jax.jit(alone.update)(
      state, jax.tree.map(lambda x: x[member], batches)
    )
    for k, v in metrics_alone.items():
      np.testing.assert_allclose(metrics[k][member], v, rtol=1e-5, atol=1e-6, err_msg=k)
    jax.tree.map(
      lambda a, b: np.testing.assert_allclose(a[member], b, rtol=1e-5, atol=1e-6),
      new.critic.params,
      new_alone.critic.params,
    )
  assert set(metrics) - set(metrics_alone) == set()  # sigma of layer1 for both members
  assert not bool(states.actor.normalised[0].any()) and bool(states.actor.normalised[1, 1])


def test_configs_of_different_shapes_are_not_one_agent():
  with pytest.raises(ValueError, match="differ only in sn_layers; these differ in n_critics"):
    sj.make_agent([sj.preset("snac"), sj.preset("snac_one")], OBS, ACT)
