"""The agent: a NumPy reference update, spectral norm, purity under jit/vmap, learning."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from references import ACT, OBS, f64, random_batch, ref_actor, ref_critics, ref_sample  # noqa: E402

import snac_jax as sj


@pytest.mark.parametrize("name", ["sac", "snac", "snac_one", "snac_2[-3,-1]"])
def test_update_matches_numpy_reference(name):
  cfg = sj.preset(name, width=5)
  agent = sj.make_agent(cfg, OBS, ACT)
  state = agent.init(jax.random.key(0))
  state = state.replace(
    target_critic=jax.tree.map(  # targets unlike the critics
      lambda x: x * 0.9, state.target_critic
    )
  )
  batch = random_batch(jax.random.key(1), 6)
  new, metrics = jax.jit(agent.update)(state, batch)

  h, n = cfg.hidden_layers, cfg.n_critics
  _, key_next, key_actor = jax.random.split(state.key, 3)
  obs, next_obs = f64(batch.obs), f64(batch.next_obs)
  next_action, next_log_prob = ref_sample(*ref_actor(state.actor, next_obs, h), key_next)
  next_q = ref_critics(state.target_critic, next_obs, next_action, h, n)
  target = f64(batch.reward) + 0.99 * (1 - f64(batch.done)) * (next_q.min(0) - 0.2 * next_log_prob)
  q = ref_critics(state.critic, obs, f64(batch.action), h, n)
  critic_loss = 0.5 * np.sum(np.mean((q - target) ** 2, -1))
  np.testing.assert_allclose(metrics["q/target"], target.mean(), rtol=1e-4, atol=1e-5)
  np.testing.assert_allclose(metrics["loss/critic"], critic_loss, rtol=1e-4)
  np.testing.assert_allclose(metrics["q/mean"], q.mean(), rtol=1e-4, atol=1e-5)

  # The actor step is taken against the critics after their own step.
  mean, log_std = ref_actor(state.actor, obs, h)
  action, log_prob = ref_sample(mean, log_std, key_actor)
  q_pi = ref_critics(new.critic, obs, action, h, n)
  np.testing.assert_allclose(
    metrics["loss/actor"], np.mean(0.2 * log_prob - q_pi.min(0)), rtol=1e-4
  )
  np.testing.assert_allclose(metrics["entropy"], -log_prob.mean(), rtol=1e-4)
  np.testing.assert_allclose(metrics["policy/log_std"], log_std.mean(), rtol=1e-4, atol=1e-6)

  # Polyak: θ̄' = τθ' + (1 − τ)θ̄, with θ' the critics after this step.
  jax.tree.map(
    lambda t, c, t0: np.testing.assert_allclose(
      t, 0.005 * f64(c) + 0.995 * f64(t0), rtol=1e-5, atol=1e-7
    ),
    new.target_critic.params,
    new.critic.params,
    state.target_critic.params,
  )
  assert int(new.steps) == 1
  assert metrics["alpha"] == pytest.approx(0.2)


@pytest.mark.slow
def test_each_network_takes_one_power_step_per_update():
  cfg = sj.preset("snac", width=6)
  agent = sj.make_agent(cfg, OBS, ACT)
  state = agent.init(jax.random.key(0))
  state = state.replace(
    target_critic=state.target_critic.replace(
      spectral=jax.tree.map(lambda u: -u, state.target_critic.spectral)
    )
  )
  new, _ = jax.jit(agent.update)(state, random_batch(jax.random.key(1), 4))

  def stepped(u, w):  # one power step from u on raw kernel w
    v = u @ w.T
    v /= np.linalg.norm(v)
    u = v @ w
    return u / np.linalg.norm(u)

  u_actor = state.actor.spectral["layer1"]["u"]
  np.testing.assert_allclose(
    new.actor.spectral["layer1"]["u"],
    stepped(f64(u_actor), f64(state.actor.params["layer1"]["kernel"])),
    rtol=1e-4,
    atol=1e-6,
  )
  for c in range(2):
    for net_old, net_new in ((state.critic, new.critic), (state.target_critic, new.target_critic)):
      u_old = f64(net_old.spectral["layer1"]["u"][c])
      w_old = f64(net_old.params["layer1"]["kernel"][c])
      np.testing.assert_allclose(
        net_new.spectral["layer1"]["u"][c], stepped(u_old, w_old), rtol=1e-4, atol=1e-6
      )
  # act (and so evaluation) normalises with the stored u and keeps no step: its action is
  # the reference computed from `new`'s own vectors, and twice the same.
  obs = np.linspace(-1.0, 1.0, 2 * OBS).reshape(2, OBS)
  mean, _ = ref_actor(new.actor, obs, cfg.hidden_layers)
  act = jax.jit(lambda s: agent.act(s, jnp.asarray(obs), jax.random.key(2), deterministic=True))
  np.testing.assert_allclose(act(new), np.tanh(mean), rtol=1e-5, atol=1e-6)
  np.testing.assert_array_equal(act(new), act(new))


@pytest.mark.slow
def test_init_keeps_raw_draws_and_first_sigma_is_their_estimate():
  """flax's SpectralNorm would store W/σ̂ at init; the state keeps the raw draw W."""
  snac, sac = (sj.make_agent(sj.preset(name, width=16), OBS, ACT) for name in ("snac", "sac"))
  state = snac.init(jax.random.key(0))
  # Same key, same draws: sac's parameters are snac's, layer for layer.
  jax.tree.map(
    np.testing.assert_array_equal, state.actor.params, sac.init(jax.random.key(0)).actor.params
  )
  jax.tree.map(
    np.testing.assert_array_equal, state.critic.params, sac.init(jax.random.key(0)).critic.params
  )
  kernel = f64(state.actor.params["layer1"]["kernel"])
  assert np.abs(kernel).max() <= math.sqrt(6 / 32)  # Xavier-uniform bound for 16 x 16
  assert np.linalg.svd(kernel, compute_uv=False)[0] > 1.2  # not normalised
  # The policy at step 0 is W/σ̂ with σ̂ from the stored u (the same function as before).
  obs = np.linspace(-1, 1, 2 * OBS).reshape(2, OBS)
  mean, _ = ref_actor(state.actor, obs, 1)
  np.testing.assert_allclose(
    snac.act(state, jnp.asarray(obs), jax.random.key(1), deterministic=True),
    np.tanh(mean),
    rtol=1e-5,
    atol=1e-6,
  )
  # The first logged σ is one power step from the stored u on the raw kernel.
  _, metrics = jax.jit(snac.update)(state, random_batch(jax.random.key(1), 8))
  u = f64(state.actor.spectral["layer1"]["u"])
  v = u @ kernel.T
  v /= np.linalg.norm(v)
  u_new = v @ kernel
  u_new /= np.linalg.norm(u_new)
  sigma = float((v @ kernel @ u_new.T)[0, 0])
  assert sigma > 1.2
  np.testing.assert_allclose(metrics["sigma/actor/layer1"], sigma, rtol=1e-5)


@pytest.mark.slow
def test_sigma_converges_to_largest_singular_value_and_grads_reach_raw_weights():
  cfg = sj.preset("snac_2[-3,-2]", width=32)
  agent = sj.make_agent(cfg, OBS, ACT)
  state = agent.init(jax.random.key(0))

  @jax.jit
  def run(state, key):
    def body(state, key):
      return agent.update(state, random_batch(key, 32))

    return jax.lax.scan(body, state, jax.random.split(key, 200))

  new, metrics = run(state, jax.random.key(1))
  for net_name, net in (("actor", new.actor), ("critic0", new.critic)):
    for layer in ("layer1", "layer2"):
      kernel = f64(net.params[layer]["kernel"])
      sigma = float(metrics[f"sigma/{net_name}/{layer}"][-1])
      if net_name == "critic0":
        kernel = kernel[0]
      largest = np.linalg.svd(kernel, compute_uv=False)[0]
      assert abs(sigma / largest - 1) < 0.01, (net_name, layer, sigma, largest)
      assert abs(np.linalg.svd(kernel / sigma, compute_uv=False)[0] - 1) < 0.01
      assert float(metrics[f"grad/{net_name}/{layer}/norm"][-1]) > 0
  raw = lambda s: s.actor.params["layer1"]["kernel"]
  assert not np.allclose(raw(state), raw(new))
  assert "sigma/actor/layer0" not in metrics and "sigma/critic1/layer3" not in metrics


@pytest.mark.slow
def test_metric_names():
  agent = sj.make_agent(sj.preset("snac_2[-1]", width=4), OBS, ACT)
  _, metrics = jax.jit(agent.update)(
    agent.init(jax.random.key(0)), random_batch(jax.random.key(1), 3)
  )
  expected = {"loss/critic", "loss/actor", "alpha", "q/mean", "q/target", "entropy", "lipschitz"}
  expected |= {"policy/log_std"}
  for net, layers in (
    ("actor", ["layer0", "layer1", "layer2", "mean", "log_std"]),
    ("critic0", ["layer0", "layer1", "layer2", "layer3"]),
    ("critic1", ["layer0", "layer1", "layer2", "layer3"]),
  ):
    expected |= {f"grad/{net}/{l}/{s}" for l in layers for s in ("mean", "norm")}
  expected |= {
    "sigma/actor/mean",
    "sigma/actor/log_std",
    "sigma/critic0/layer3",
    "sigma/critic1/layer3",
  }
  assert set(metrics) == expected
  assert all(v.shape == () for v in metrics.values())


def test_the_default_entropy_target_is_minus_the_action_size():
  # The original SAC's heuristic -dim(A); a given target replaces it.
  for given, expected in ((None, -float(ACT)), (10.0, 10.0)):
    cfg = sj.preset("sac", width=8, autotune_alpha=True, target_entropy=given)
    state = sj.make_agent(cfg, OBS, ACT).init(jax.random.key(0))
    assert float(state.hyper.target_entropy) == expected


@pytest.mark.slow
def test_autotuned_alpha_moves_towards_target_entropy():
  cfg = sj.preset("sac", width=8, autotune_alpha=True, target_entropy=10.0)
  agent = sj.make_agent(cfg, OBS, ACT)
  state = agent.init(jax.random.key(0))
  new, metrics = jax.jit(agent.update)(state, random_batch(jax.random.key(1), 8))
  assert "loss/alpha" in metrics
  assert float(new.log_alpha) > float(state.log_alpha)  # entropy below 10: α grows
  fixed = sj.make_agent(sj.preset("sac", width=8), OBS, ACT)
  new_fixed, metrics_fixed = jax.jit(fixed.update)(state, random_batch(jax.random.key(1), 8))
  assert float(new_fixed.log_alpha) == float(state.log_alpha)
  assert "loss/alpha" not in metrics_fixed


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sac", "snac"])
def test_vmapped_seeds_equal_separate_calls_and_differ(name):
  agent = sj.make_agent(sj.preset(name, width=16), OBS, ACT)
  keys = jax.random.split(jax.random.key(0), 3)
  batches = jax.vmap(lambda k: random_batch(k, 8))(jax.random.split(jax.random.key(1), 3))
  states = jax.vmap(agent.init)(keys)
  kernels = states.actor.params["layer0"]["kernel"]
  assert not np.allclose(kernels[0], kernels[1]) and not np.allclose(kernels[1], kernels[2])

  new, metrics = jax.jit(jax.vmap(agent.update))(states, batches)
  update = jax.jit(agent.update)
  for i in range(3):
    one = jax.tree.map(lambda x: x[i], states)
    new_one, metrics_one = update(one, jax.tree.map(lambda x: x[i], batches))
    for k in metrics:
      np.testing.assert_allclose(metrics[k][i], metrics_one[k], rtol=1e-5, atol=1e-7)
    jax.tree.map(
      lambda a, b: np.testing.assert_allclose(a[i], b, rtol=1e-5, atol=1e-7),
      new.critic.params,
      new_one.critic.params,
    )


@pytest.mark.slow
def test_update_is_deterministic_and_compiles_once():
  agent = sj.make_agent(sj.preset("snac", width=8), OBS, ACT)
  traces = []

  def update(state, batch):
    traces.append(1)
    return agent.update(state, batch)

  jitted = jax.jit(update)
  state = agent.init(jax.random.key(0))
  batch = random_batch(jax.random.key(1), 4)
  a, ma = jitted(state, batch)
  b, mb = jitted(state, batch)
  c, _ = jitted(a, random_batch(jax.random.key(2), 4))
  assert len(traces) == 1
  jax.tree.map(np.testing.assert_array_equal, ma, mb)
  np.testing.assert_array_equal(a.actor.params["mean"]["kernel"], b.actor.params["mean"]["kernel"])
  assert int(c.steps) == 2


@pytest.mark.slow
@pytest.mark.parametrize("name", ["sac", "snac"])
def test_learns_one_step_task(name):
  """Reward −‖a − a*‖², done every step: the deterministic action approaches a*."""
  target = jnp.array([0.5, -0.3])
  agent = sj.make_agent(sj.preset(name, width=64), OBS, ACT)

  def batch(key):
    key_obs, key_action = jax.random.split(key)
    action = jax.random.uniform(key_action, (128, ACT), minval=-1, maxval=1)
    obs = jax.random.normal(key_obs, (128, OBS))
    reward = -jnp.sum(jnp.square(action - target), -1)
    return sj.Transition(obs, action, reward, obs, jnp.ones(128))

  @jax.jit
  def train(key):
    key_init, key_run = jax.random.split(key)

    def body(state, key):
      state, metrics = agent.update(state, batch(key))
      return state, metrics["loss/critic"]

    return jax.lax.scan(body, agent.init(key_init), jax.random.split(key_run, 5000))

  obs = jax.random.normal(jax.random.key(9), (16, OBS))
  error = lambda state: float(
    jnp.max(
      jnp.linalg.norm(
        agent.act(state, obs, jax.random.key(1), deterministic=True) - target, axis=-1
      )
    )
  )
  assert error(agent.init(jax.random.key(0))) > 0.3
  state, critic_loss = train(jax.random.key(0))
  assert error(state) < 0.08, error(state)
  assert float(critic_loss[-100:].mean()) < float(critic_loss[:100].mean())


@pytest.mark.parametrize("name", ["snac", "td3"])
def test_batch_or_obs_that_does_not_fit_is_named_when_traced(name):
  agent = sj.make_agent(sj.preset(name, width=4), OBS, ACT)
  state, batch = agent.init(jax.random.key(0)), random_batch(jax.random.key(1), 2)
  wrong = {
    "obs": batch._replace(obs=jnp.zeros((2, OBS + 1))),
    "action": batch._replace(action=jnp.zeros((2, ACT + 1))),
    "reward": batch._replace(reward=jnp.zeros((2, 1))),  # broadcast silently before
    "done": batch._replace(done=jnp.zeros((2, 2))),
  }
  for field, bad in wrong.items():
    with pytest.raises(ValueError, match=rf"^batch\.{field} has shape .*, expected"):
      jax.jit(agent.update)(state, bad)
  with pytest.raises(TypeError, match="batch must be a Transition, got dict"):
    agent.update(state, batch._asdict())
  with pytest.raises(ValueError, match=r"^obs has shape \(4,\), expected \(\.\.\., 3\)"):
    agent.act(state, jnp.zeros(OBS + 1), jax.random.key(2))
  with pytest.raises(ValueError, match="^act with deterministic=False draws from key: pass one$"):
    agent.act(state, jnp.zeros(OBS), None)
  # the critic loss averages over one batch axis: others summed into it before (x2 for two)
  for lead in [(), (1, 2), (0,)]:
    bad = jax.tree.map(lambda x: jnp.zeros(lead + x.shape[1:], x.dtype), batch)
    with pytest.raises(ValueError, match=r"^batch\.obs has shape .*: an update takes one batch"):
      agent.update(state, bad)
  seeds = jax.vmap(agent.init)(jax.random.split(jax.random.key(0), 2))
  with pytest.raises(ValueError, match=r"^state\.actor\.params\['layer0'\]\['bias'\] has sha"):
    agent.update(seeds, batch)  # several runs' states: the update is to be vmapped
  other = "sac" if name == "snac" else "sn_td3"  # without, or with, spectral-norm state
  with pytest.raises(ValueError, match=r"^state is not one of this agent's \(another config"):
    agent.update(sj.make_agent(sj.preset(other, width=4), OBS, ACT).init(jax.random.key(0)), batch)
  bigger = sj.make_agent(sj.preset(name, width=4), OBS + 1, ACT).init(jax.random.key(0))
  with pytest.raises(ValueError, match=r"has shape \(4, 4\), this agent's \(3, 4\)"):
    agent.update(bigger, batch)
  with pytest.raises(TypeError, match="^deterministic must be a Python bool, got .*static_arg"):
    jax.jit(agent.act)(state, jnp.zeros(OBS), jax.random.key(2), deterministic=True)


@pytest.mark.parametrize("name", ["snac", "td3"])
def test_a_state_fresh_from_init_can_be_donated(name):
  """Its targets start as copies of the online networks, in buffers of their own."""
  agent = sj.make_agent(sj.preset(name, width=4), OBS, ACT)
  batch = random_batch(jax.random.key(1), 2)
  kept = jax.jit(agent.update)(agent.init(jax.random.key(0)), batch)
  donated = jax.jit(agent.update, donate_argnums=0)(agent.init(jax.random.key(0)), batch)
  plain = lambda x: (
    jax.random.key_data(x) if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key) else x
  )
  jax.tree.map(lambda x, y: np.testing.assert_array_equal(plain(x), plain(y)), donated, kept)


def test_init_member_outside_the_configs_is_a_value_error():
  agent = sj.make_agent([sj.preset("sac", width=4), sj.preset("snac", width=4)], OBS, ACT)
  agent.init(jax.random.key(0), np.int32(1))  # a NumPy integer is an index too
  for member in (2, -3, 1.0, True):  # 2 was clamped to the last config's state
    with pytest.raises(
      ValueError, match=f"^member must be an index of the agent's 2 configs, got {member!r}$"
    ):
      agent.init(jax.random.key(0), member)
