"""Our power step equals flax.linen.SpectralNorm; sac and snac as one agent equal each alone."""

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from references import ACT, OBS, random_batch

import snac_jax as sj
from snac_jax import policy
from snac_jax.diagnostics import own_metrics
from snac_jax.networks import unpad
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


@pytest.mark.slow
def test_configs_that_differ_in_run_data_as_one_agent_equal_each_alone():
  """sac, snac and a sac with other learning rates, γ, τ and a tuned α: one agent."""
  configs = [
    sj.preset("sac", width=16),
    sj.preset("snac", width=16),
    sj.preset(
      "sac",
      width=16,
      actor_lr=1e-3,
      critic_lr=2e-3,
      alpha_lr=1e-2,
      gamma=0.9,
      tau=0.05,
      init_alpha=0.5,
      autotune_alpha=True,
      target_entropy=-0.5,
    ),
  ]
  together = sj.make_agent(configs, OBS, ACT)
  keys = jax.random.split(jax.random.key(0), 3)
  states = jax.vmap(together.init)(keys, jnp.arange(3))
  batches = jax.vmap(lambda k: random_batch(k, 8))(jax.random.split(jax.random.key(1), 3))
  update = jax.jit(jax.vmap(together.update))
  new, metrics = update(*update(states, batches)[:1], batches)  # two updates
  for member, cfg in enumerate(configs):
    alone = sj.make_agent(cfg, OBS, ACT)
    state = alone.init(keys[member])
    jax.tree.map(
      np.testing.assert_array_equal,
      state.actor.params,
      jax.tree.map(lambda x: x[member], states.actor.params),
    )
    batch = jax.tree.map(lambda x: x[member], batches)
    step = jax.jit(alone.update)
    new_alone, metrics_alone = step(step(state, batch)[0], batch)
    assert set(metrics_alone) <= set(metrics)
    for k, v in metrics_alone.items():
      np.testing.assert_allclose(metrics[k][member], v, rtol=1e-5, atol=1e-6, err_msg=k)
    for tree, tree_alone in (
      (new.critic.params, new_alone.critic.params),
      (new.log_alpha, new_alone.log_alpha),
    ):
      jax.tree.map(
        lambda a, b: np.testing.assert_allclose(a[member], b, rtol=1e-5, atol=1e-6),
        tree,
        tree_alone,
      )
  assert "loss/alpha" in metrics_alone and "loss/alpha" in metrics  # the tuned one, last
  np.testing.assert_allclose(np.exp(new.log_alpha[:2]), 0.2)  # untuned α stays
  assert float(np.exp(new.log_alpha[2])) != pytest.approx(0.5)  # the tuned one moved
  assert not bool(states.actor.normalised[0].any()) and bool(states.actor.normalised[1, 1])


@pytest.mark.slow
@pytest.mark.parametrize("two, one", [("snac", "snac_one"), ("sn_td3", "sn_td3")])
def test_configs_with_fewer_critics_in_one_agent_equal_each_alone(two, one):
  """snac_one beside snac (and TD3 with one critic beside two): the one-critic config's
  second critic is masked; it never moves, and the rest equals the config alone."""
  configs = [sj.preset(two, width=16), sj.preset(one, width=16, n_critics=1)]
  together = sj.make_agent(configs, OBS, ACT)
  keys = jax.random.split(jax.random.key(0), 2)
  states = jax.vmap(together.init)(keys, jnp.arange(2))
  batches = jax.vmap(lambda k: random_batch(k, 8))(jax.random.split(jax.random.key(1), 2))
  update = jax.jit(jax.vmap(together.update))
  new, metrics = states, None
  for _ in range(4):  # TD3's actor moves on the 2nd and 4th
    new, metrics = update(new, batches)
  pick = lambda tree, member, n=2: jax.tree.map(lambda x: x[member, :n], tree)
  # The absent critic is the initial one, exactly (its gradient and Adam step are 0).
  absent = lambda tree: jax.tree.map(lambda x: x[1, 1], tree)
  jax.tree.map(
    np.testing.assert_array_equal, absent(new.critic.params), absent(states.critic.params)
  )
  for member, cfg in enumerate(configs):
    alone = sj.make_agent(cfg, OBS, ACT)
    state = alone.init(keys[member])
    n = cfg.n_critics
    jax.tree.map(
      np.testing.assert_array_equal, state.critic.params, pick(states.critic.params, member, n)
    )
    batch = jax.tree.map(lambda x: x[member], batches)
    step = jax.jit(alone.update)
    for _ in range(4):
      state, metrics_alone = step(state, batch)
    own = own_metrics({k: v[member] for k, v in metrics.items()}, cfg, cfg.hidden_layers)
    assert set(own) == set(metrics_alone), member
    for k, v in metrics_alone.items():
      np.testing.assert_allclose(own[k], v, rtol=1e-5, atol=1e-6, err_msg=k)
    for tree, tree_alone in (
      (pick(new.critic.params, member, n), state.critic.params),
      (pick(new.target_critic.params, member, n), state.target_critic.params),
      (jax.tree.map(lambda x: x[member], new.actor.params), state.actor.params),
    ):
      jax.tree.map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6), tree, tree_alone
      )


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_configs_of_other_depths_in_one_agent_equal_each_alone(algo):
  """sac, snac_one, snac_2[-3,-2] and snac_4 as one agent of four hidden layers (and TD3 of
  one and three): a shallower config passes its input by the layers it lacks, which never
  move; its metrics, parameters and policy equal the config's alone."""
  names = ("sac", "snac_one", "snac_2[-3,-2]", "snac_4") if algo == "sac" else ("td3", "sn_td3_3")
  configs = [sj.preset(n, width=16) for n in names]
  deepest = max(c.hidden_layers for c in configs)
  together = sj.make_agent(configs, OBS, ACT)
  keys = jax.random.split(jax.random.key(0), len(configs))
  states = jax.vmap(together.init)(keys, jnp.arange(len(configs)))
  batch_keys = jax.random.split(jax.random.key(1), len(configs))
  batches = jax.vmap(lambda k: random_batch(k, 8))(batch_keys)
  update = jax.jit(jax.vmap(together.update))
  new = states
  for _ in range(4):  # TD3's actor moves on the 2nd and 4th
    new, metrics = update(new, batches)
  # The first config's layers past its one hidden layer are the initial ones, exactly.
  for net in ("actor", "critic"):
    for layer in [f"layer{i}" for i in range(2, deepest + 1)]:
      before, after = (getattr(s, net).params[layer] for s in (states, new))
      jax.tree.map(lambda a, b: np.testing.assert_array_equal(a[0], b[0]), after, before)
  obs = jax.random.normal(jax.random.key(2), (5, OBS))
  for member, cfg in enumerate(configs):
    alone = sj.make_agent(cfg, OBS, ACT)
    state = alone.init(keys[member])
    mine = jax.tree.map(lambda x, member=member: x[member], new)
    batch = jax.tree.map(lambda x, member=member: x[member], batches)
    step = jax.jit(alone.update)
    for _ in range(4):
      state, metrics_alone = step(state, batch)
    own = own_metrics({k: v[member] for k, v in metrics.items()}, cfg, deepest)
    assert set(own) == set(metrics_alone), cfg
    for k, v in metrics_alone.items():
      np.testing.assert_allclose(own[k], v, rtol=1e-5, atol=1e-6, err_msg=k)
    critic = jax.vmap(lambda net, cfg=cfg: unpad(net, cfg.hidden_layers))(mine.critic)
    jax.tree.map(
      lambda a, b, n=cfg.n_critics: np.testing.assert_allclose(a[:n], b, rtol=1e-5, atol=1e-6),
      critic.params,
      state.critic.params,
    )
    policies = [policy.from_agent_state(s, cfg, OBS, ACT) for s in (mine, state)]
    shapes = [jax.tree.map(jnp.shape, p.actor.params) for p in policies]
    assert shapes[0] == shapes[1], cfg
    np.testing.assert_allclose(policies[0].act(obs), policies[1].act(obs), rtol=1e-5, atol=1e-6)


def test_configs_of_different_shapes_are_not_one_agent():
  with pytest.raises(ValueError, match="differ only in sn_layers, .*; these differ in width"):
    sj.make_agent([sj.preset("snac"), sj.preset("snac", width=64)], OBS, ACT)
