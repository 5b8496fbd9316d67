"""TD3 and DDPG: a NumPy reference update, the delay, DDPG end to end; separate actor and
critic layer lists; the Lipschitz constant and its schedule."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import TINY, Recorder
from references import ACT, OBS, f64, random_batch, ref_critics, ref_layer

import snac_jax as sj
from snac_jax.agents import common
from snac_jax.config import TrainConfig
from snac_jax.run import train


def ref_deterministic(net, obs, hidden):
  x = obs
  for i in range(hidden + 1):
    x = np.maximum(ref_layer(x, net.params, net.spectral, f"layer{i}"), 0)
  return np.tanh(ref_layer(x, net.params, net.spectral, "mean"))


@pytest.mark.parametrize("name", ["td3", "sn_td3", "ddpg", "sn_ddpg"])
def test_update_matches_numpy_reference(name):
  cfg = sj.preset(name, width=5)
  agent = sj.make_agent(cfg, OBS, ACT)
  state = agent.init(jax.random.key(0))
  state = state.replace(  # targets unlike the networks; one update done, so this is the second
    steps=jnp.ones((), jnp.int32),
    target_critic=jax.tree.map(lambda x: x * 0.9, state.target_critic),
    target_actor=jax.tree.map(lambda x: x * 1.1, state.target_actor),
  )
  batch = random_batch(jax.random.key(1), 6)
  new, metrics = jax.jit(agent.update)(state, batch)

  h, n = cfg.hidden_layers, cfg.n_critics
  _, key_noise = jax.random.split(state.key)
  next_obs = f64(batch.next_obs)
  next_action = ref_deterministic(state.target_actor, next_obs, h)
  eps = np.clip(
    cfg.policy_noise * f64(jax.random.normal(key_noise, next_action.shape)),
    -cfg.noise_clip,
    cfg.noise_clip,
  )
  next_action = np.clip(next_action + eps, -1, 1)
  next_q = ref_critics(state.target_critic, next_obs, next_action, h, n)
  target = f64(batch.reward) + 0.99 * (1 - f64(batch.done)) * next_q.min(0)
  q = ref_critics(state.critic, f64(batch.obs), f64(batch.action), h, n)
  np.testing.assert_allclose(metrics["q/target"], target.mean(), rtol=1e-4, atol=1e-5)
  np.testing.assert_allclose(
    metrics["loss/critic"], 0.5 * np.sum(np.mean((q - target) ** 2, -1)), rtol=1e-4
  )
  # The actor's loss is against the first critic just updated.
  action = ref_deterministic(state.actor, f64(batch.obs), h)
  q_pi = ref_critics(new.critic, f64(batch.obs), action, h, n)
  np.testing.assert_allclose(metrics["loss/actor"], -q_pi[0].mean(), rtol=1e-4, atol=1e-6)
  # The second update is an actor step (Fujimoto's TD3: total_it += 1, then the actor and
  # the targets move if total_it % policy_freq == 0): both targets move by Polyak.
  for target_net, net, old in (
    (new.target_actor, new.actor, state.target_actor),
    (new.target_critic, new.critic, state.target_critic),
  ):
    jax.tree.map(
      lambda t, c, t0: np.testing.assert_allclose(
        t, 0.005 * f64(c) + 0.995 * f64(t0), rtol=1e-5, atol=1e-7
      ),
      target_net.params,
      net.params,
      old.params,
    )
  assert int(new.steps) == 2 and "alpha" not in metrics


@pytest.mark.parametrize("name", ["td3", "sn_ddpg"])
def test_exploration_adds_gaussian_noise_of_its_std_and_clips(name):
  cfg = sj.preset(name, width=5, exploration_noise=0.7)
  agent = sj.make_agent(cfg, OBS, ACT)
  state = agent.init(jax.random.key(0))
  obs = np.asarray(jax.random.normal(jax.random.key(1), (64, OBS)))
  key = jax.random.key(2)
  mean = ref_deterministic(state.actor, obs, cfg.hidden_layers)
  noise = 0.7 * np.asarray(jax.random.normal(key, (64, ACT)))
  explored = np.asarray(agent.act(state, obs, key, deterministic=False))
  np.testing.assert_allclose(explored, np.clip(mean + noise, -1, 1), atol=1e-5)
  assert (np.abs(explored) == 1).any() and (np.abs(explored) < 1).any()  # some clipped
  np.testing.assert_allclose(agent.act(state, obs, None, deterministic=True), mean, atol=1e-5)


def test_td3_moves_actor_and_targets_every_second_update_and_critics_every_update():
  agent = sj.make_agent(sj.preset("sn_td3", width=8), OBS, ACT)
  state = agent.init(jax.random.key(0))
  update = jax.jit(agent.update)
  moved = []
  for k in range(1, 5):  # the k-th update
    new, metrics = update(state, random_batch(jax.random.key(k), 8))
    differs = lambda a, b: not all(jax.tree.leaves(jax.tree.map(np.array_equal, a, b)))
    moved.append(
      tuple(
        differs(getattr(new, f).params, getattr(state, f).params)
        for f in ("actor", "target_actor", "critic", "target_critic")
      )
    )
    actor_u = lambda s: s.actor.spectral["layer1"]["u"]
    assert differs(actor_u(new), actor_u(state)) == (k % 2 == 0)  # its power step too
    # The logged actor metrics are those of the step kept: its σ is the state's.
    kept = float(metrics["sigma/actor/layer1"]) == float(new.actor.spectral["layer1"]["sigma"])
    assert kept == (k % 2 == 0), k
    state = new
  assert moved == [(False, False, True, False), (True, True, True, True)] * 2


def test_logged_td3_update_is_an_actor_step():
  # A logging point logs its last update: TINY's first is the 100th, the CLI's defaults
  # (warm-up 10,000, logging every 1000 or 2000 steps, utd 1) give another even one.
  from snac_jax.config import schedule

  config = TrainConfig(**TINY)
  logged = (schedule(config).log_every - config.warmup) * config.utd
  assert logged % 2 == 0
  agent = sj.make_agent(sj.preset("sn_td3", width=8), OBS, ACT)
  state = agent.init(jax.random.key(0))
  state = state.replace(steps=jnp.asarray(logged - 1, jnp.int32))  # as before the logged one
  new, metrics = jax.jit(agent.update)(state, random_batch(jax.random.key(1), 8))
  assert not np.array_equal(
    new.actor.params["mean"]["kernel"], state.actor.params["mean"]["kernel"]
  )
  assert float(metrics["sigma/actor/layer1"]) == float(new.actor.spectral["layer1"]["sigma"])


@pytest.mark.slow
def test_ddpg_and_sn_ddpg_train_end_to_end():
  loggers = [Recorder(), Recorder()]
  summaries = train(
    [sj.preset("ddpg", width=16), sj.preset("sn_ddpg", width=16)], TrainConfig(**TINY), loggers
  )
  for summary, logger in zip(summaries, loggers):
    assert len(summary["final_return"]) == 2 and np.all(np.isfinite(summary["final_return"]))
    step, metrics, _ = logger.lines[-1]
    assert step == 400 and {"loss/critic", "loss/actor", "eval/return"} <= set(metrics)
    assert "grad/critic1/layer0/norm" not in metrics  # one critic
  assert "sigma/actor/layer1" in loggers[1].lines[-1][1]
  assert not any(k.startswith("sigma/") or k == "lipschitz" for k in loggers[0].lines[-1][1])


@pytest.mark.parametrize(
  "name, networks",
  [
    ("snac_critic", ("critic0", "critic1")),
    ("snac_actor", ("actor",)),
    ("snac", ("actor", "critic0", "critic1")),
  ],
)
def test_actor_and_critic_layer_lists_normalise_exactly_what_they_name(name, networks):
  agent = sj.make_agent(sj.preset(name, width=8), OBS, ACT)
  state = agent.init(jax.random.key(0))
  _, metrics = jax.jit(agent.update)(state, random_batch(jax.random.key(1), 4))
  assert {k for k in metrics if k.startswith("sigma/")} == {f"sigma/{n}/layer1" for n in networks}
  assert bool(state.actor.normalised.any()) == ("actor" in networks)
  assert bool(state.critic.normalised.any()) == ("critic0" in networks)


@pytest.mark.slow
def test_lipschitz_two_gives_effective_kernels_of_spectral_norm_two():
  cfg = sj.preset("snac_2[-3,-2]", width=32, lipschitz=2.0, sn_power_steps=50)
  agent = sj.make_agent(cfg, OBS, ACT)
  state, metrics = jax.jit(agent.update)(
    agent.init(jax.random.key(0)), random_batch(jax.random.key(1), 16)
  )
  assert float(metrics["lipschitz"]) == 2.0
  for layer in ("layer1", "layer2"):
    kernel = f64(state.actor.params[layer]["kernel"])
    sigma = float(state.actor.spectral[layer]["sigma"])
    effective = 2.0 * kernel / sigma  # what the layer multiplies by
    assert abs(np.linalg.svd(effective, compute_uv=False)[0] / 2.0 - 1) < 0.01, layer
  # The network computes with that kernel: the policy mean equals the reference at c = 2.
  obs = np.linspace(-1, 1, 2 * OBS).reshape(2, OBS)
  x = obs
  for i in range(3):
    w = f64(state.actor.params[f"layer{i}"]["kernel"])
    if f"layer{i}" in state.actor.spectral:
      u = f64(state.actor.spectral[f"layer{i}"]["u"])
      v = u @ w.T
      v /= np.linalg.norm(v)
      u = v @ w
      u /= np.linalg.norm(u)
      w = 2.0 * w / (v @ w @ u.T)[0, 0]  # one more power step: converged, it is the same
    x = np.maximum(x @ w + f64(state.actor.params[f"layer{i}"]["bias"]), 0)
  mean = x @ f64(state.actor.params["mean"]["kernel"]) + f64(state.actor.params["mean"]["bias"])
  np.testing.assert_allclose(
    agent.act(state, jnp.asarray(obs), jax.random.key(2), True), np.tanh(mean), rtol=1e-4, atol=1e-5
  )


@pytest.mark.parametrize(
  "schedule, middle, quarter",
  [
    ("constant", 4.0, 4.0),
    ("linear", 2.5, 3.25),
    ("cosine", 2.5, 1.0 + 3.0 * 0.5 * (1 + np.cos(np.pi / 4))),
  ],
)
def test_schedule_gives_c_at_the_first_middle_and_last_update(schedule, middle, quarter):
  cfg = sj.preset(
    "snac",
    width=8,
    lipschitz=4.0,
    lipschitz_final=None if schedule == "constant" else 1.0,
    lipschitz_schedule=schedule,
    **({} if schedule == "constant" else {"lipschitz_steps": 8}),  # constant reads none
  )
  agent = sj.make_agent(cfg, OBS, ACT)
  state = agent.init(jax.random.key(0))
  at = lambda k: float(common.lipschitz(state.hyper, jnp.asarray(k)))
  final = 4.0 if schedule == "constant" else 1.0
  assert (at(0), at(2), at(4), at(8), at(100)) == pytest.approx(
    (4.0, quarter, middle, final, final)
  )
  update = jax.jit(agent.update)
  logged = []
  for k in range(9):  # the logged c is the one the update used: c(updates done before it)
    state, metrics = update(state, random_batch(jax.random.key(k), 4))
    logged.append(float(metrics["lipschitz"]))
  assert (logged[0], logged[4], logged[8]) == pytest.approx((4.0, middle, final))
