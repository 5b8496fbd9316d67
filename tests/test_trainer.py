"""The trainer: truncation in the buffer, seeds vmapped = seeds alone (learning: test_learning)."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import TINY, TINY_AGENT, Recorder

import snac_jax as sj
from snac_jax import replay
from snac_jax.config import TrainConfig, schedule
from snac_jax.run import Run, train
from snac_jax.trainer import make_train, seed_keys


@pytest.mark.slow
def test_time_limit_is_stored_with_final_obs_and_termination_with_done():
  config = TrainConfig(**TINY | dict(seeds=1, warmup=10_000, episode_length=5, num_envs=1))
  fns = make_train(sj.preset("sac", width=8), config)
  state = jax.jit(fns.init)(seed_keys(config))
  chunk = jax.jit(fns.chunk)
  # Only random actions (warm-up) for 4 chunks: episodes of at most 5 steps.
  for _ in range(4):
    state, _, _ = chunk(state, fns.metrics_like(), jnp.asarray(0, jnp.int32), jnp.asarray(False))
  stored = jax.tree.map(np.asarray, replay.transitions(jax.tree.map(lambda x: x[0], state.replay)))
  assert len(stored.reward) == 4 * schedule(config).chunk_steps
  obs, next_obs, done = stored.obs, stored.next_obs, stored.done
  starts = np.abs(obs).max(-1) <= 0.01  # reset states lie within 0.01 of zero
  follows = np.all(np.isclose(next_obs[:-1], obs[1:]), axis=-1)
  truncated = (done[:-1] == 0) & ~follows  # the true final state is kept
  terminated = done[:-1] == 1
  assert truncated.any() and terminated.any()
  # A time-limit end keeps its final state (not a reset state), the pole still up, and
  # the next row starts a new episode; so does the row after a termination (the pole past
  # 0.2 rad), whose next_obs is that next row's (the value no loss reads: done = 1).
  assert np.all(np.abs(next_obs[:-1][truncated]).max(-1) > 0.01)
  assert np.all(np.abs(next_obs[:-1][truncated][:, 1]) <= 0.2)
  assert np.all(starts[1:][truncated]) and np.all(starts[1:][terminated])
  assert np.all(follows[terminated])
  # Episodes last at most 5 steps, and those cut by the time limit exactly 5.
  ends = np.flatnonzero(truncated | terminated)
  lengths = np.diff(np.concatenate([[-1], ends]))
  assert lengths.max() == 5 and set(lengths[truncated[ends]]) == {5}


@pytest.mark.slow
def test_seeds_and_agent_configs_in_one_program_equal_each_alone():
  """sac and snac, two seeds each, in one program: each seed of each equals it trained alone."""
  agents = (sj.preset("sac", width=16), TINY_AGENT)
  together = [Recorder(), Recorder()]
  summaries = train(list(agents), TrainConfig(**TINY), together)
  # Alone: sac's second seed and snac's first (the other pairs differ only in keys).
  for (i, seed), agent, both, summary in zip(((1, 4), (0, 3)), agents, together, summaries):
    alone = Recorder()
    train(agent, TrainConfig(**TINY | dict(seeds=1, seed=seed)), alone)
    assert [s for s, _, _ in alone.lines] == [s for s, _, _ in both.lines]
    for (_, m_alone, _), (_, m_both, _) in zip(alone.lines, both.lines):
      assert set(m_alone) == set(m_both)
      for k in m_alone:
        np.testing.assert_allclose(
          np.asarray(m_alone[k])[0], np.asarray(m_both[k])[i], rtol=2e-4, atol=1e-5, err_msg=k
        )
    assert alone.summary["final_return"][0] == pytest.approx(summary["final_return"][i], rel=1e-4)
  last = [r.lines[-1][1] for r in together]
  assert not np.allclose(last[0]["loss/critic"], last[1]["loss/critic"])  # sac is not snac
  assert not np.allclose(*last[1]["loss/critic"])  # nor one seed the other
  assert any(k.startswith("sigma/") for k in last[1])
  assert not any(k.startswith("sigma/") for k in last[0])


@pytest.mark.slow
def test_depths_padded_into_one_agent_train_as_in_an_agent_each():
  """sac and snac_2[-1] with --pad-depths (one agent of two hidden layers) log what they
  log as two agents, the default, to float rounding."""
  agents = [sj.preset("sac", width=16), sj.preset("snac_2[-1]", width=16)]
  logged = {}
  for pad in (False, True):
    loggers = [Recorder(), Recorder()]
    run = Run(agents, TrainConfig(**TINY | dict(seeds=1, pad_depths=pad)), loggers)
    assert run.places.groups == (((0, 1),) if pad else ((0,), (1,)))  # one agent, or two
    run.advance()
    run.finish()
    logged[pad] = [r.lines for r in loggers]
  for apart, padded in zip(logged[False], logged[True]):
    assert [s for s, _, _ in apart] == [s for s, _, _ in padded]
    for (_, a, _), (_, b, _) in zip(apart, padded):
      assert set(a) == set(b)
      for k in a:
        np.testing.assert_allclose(
          np.asarray(a[k]), np.asarray(b[k]), rtol=2e-4, atol=1e-5, err_msg=k
        )
  assert any(k.startswith("grad/actor/layer2/") for _, m, _ in logged[True][1] for k in m)
  assert not any(k.startswith("grad/actor/layer2/") for _, m, _ in logged[True][0] for k in m)


def test_layout_groups_configs_that_differ_only_in_run_data_critics_and_depth():
  from snac_jax.config import padded_fields
  from snac_jax.diagnostics import own_metrics
  from snac_jax.trainer import layout

  names = ("snac", "td3", "sac", "snac_one", "snac_2[-1]")
  configs = [sj.preset(n) for n in names]
  # A program pads critic counts, and depths only with pad_depths.
  assert layout(configs, 1, padded_fields(TrainConfig())).groups == ((0, 2, 3), (1,), (4,))
  assert padded_fields(TrainConfig(pad_depths=True)) == sj.config.PADDED
  places = layout(configs, seeds=3, padded=padded_fields(TrainConfig(pad_depths=True)))
  assert places.groups == ((0, 2, 3, 4), (1,))
  # Seed by seed: each seed's five runs are snac, sac, snac_one, snac_2[-1] | td3.
  assert places.runs == tuple(range(p, 15, 5) for p in (0, 4, 1, 2, 3))
  assert places.group_runs == ((0, 1, 2, 3, 5, 6, 7, 8, 10, 11, 12, 13), (4, 9, 14))
  assert places.slots == (range(0, 4), range(4, 5))
  metrics = {  # as an agent of two hidden layers names them
    "sigma/actor/layer1": 1,
    "sigma/actor/mean": 2,
    "sigma/critic0/layer3": 3,
    "loss/critic": 4,
    "loss/alpha": 5,
    "grad/critic0/layer0/norm": 6,
    "grad/critic1/layer0/norm": 7,
    "sigma/critic1/layer1": 8,
    "grad/actor/layer2/norm": 9,
    "grad/critic0/layer3/norm": 10,
  }
  common = {"loss/critic": 4, "grad/critic0/layer0/norm": 6}
  # sac has one hidden layer: the agent's layer2 it passes by, its layer3 is its layer2.
  sac = common | {"grad/critic1/layer0/norm": 7, "grad/critic0/layer2/norm": 10}
  assert own_metrics(metrics, configs[2], 2) == sac
  # snac_one: nor is the second critic its own.
  assert own_metrics(metrics, configs[3], 2) == common | {
    "sigma/actor/layer1": 1,
    "grad/critic0/layer2/norm": 10,
  }
  tuned = sj.preset("sac", autotune_alpha=True)
  assert own_metrics(metrics, tuned, 2) == sac | {"loss/alpha": 5}
  assert layout([configs[0], tuned, sj.preset("sac", actor_lr=1e-3)], 1, ()).groups == ((0, 1, 2),)
  assert own_metrics(metrics, configs[4], 2) == common | {
    "sigma/actor/mean": 2,
    "sigma/critic0/layer3": 3,
    "grad/critic1/layer0/norm": 7,
    "grad/actor/layer2/norm": 9,
    "grad/critic0/layer3/norm": 10,
  }


@pytest.mark.slow
def test_a_run_traces_its_chunk_once(monkeypatch):
  """Compiled ahead of time from the state's shapes: every chunk reuses one trace."""
  import snac_jax.run as run_module
  import snac_jax.sharding as sharding_module

  traces = []
  make = sharding_module.make_train

  def counting(*args, **kwargs):
    fns = make(*args, **kwargs)
    return fns._replace(chunk=lambda *a: traces.append(1) or fns.chunk(*a))

  monkeypatch.setattr(sharding_module, "make_train", counting)
  config = TrainConfig(**TINY | dict(seeds=1, steps=800))
  run = run_module.Run(TINY_AGENT, config, Recorder())
  run.advance()
  assert run.host.step == 800 and schedule(config).chunk_steps == 200  # four chunks
  assert len(traces) == 1


@pytest.mark.slow
def test_utd_gives_that_many_updates_per_environment_step_after_the_warm_up():
  run = Run(TINY_AGENT, TrainConfig(**TINY | dict(seeds=1, utd=3)), Recorder())
  run.advance()
  # (400 - 100 warm-up steps) x 3 updates each, for every run of the program
  assert run.state.agents[0].steps.tolist() == [(400 - 100) * 3]


@pytest.mark.slow
def test_metrics_computed_only_at_logging_points_equal_metrics_computed_every_iteration():
  """Logging every iteration (every chunk is one iteration) or every 100 iterations: the
  metrics logged at the common points are the same numbers, up to float rounding."""
  every, sparse = Recorder(), Recorder()
  train(TINY_AGENT, TrainConfig(**TINY | dict(seeds=1, log_every=2)), every)
  train(TINY_AGENT, TrainConfig(**TINY | dict(seeds=1)), sparse)
  assert [s for s, _, _ in sparse.lines] == [200, 400]
  # Every iteration from the end of the warm-up (100 steps) on logged its update metrics.
  assert [s for s, m, _ in every.lines if "loss/critic" in m] == list(range(102, 401, 2))
  for step, metrics, _ in sparse.lines:
    (dense,) = [m for s, m, _ in every.lines if s == step]
    # (train/episode_return is the mean since the last logging point, so it differs)
    metrics.pop("train/episode_return"), dense.pop("train/episode_return", None)
    assert set(dense) == set(metrics) and any(k.startswith("grad/") for k in metrics)
    for k in metrics:  # two programs (chunks of 1 and 100 iterations): float rounding apart
      np.testing.assert_allclose(dense[k], metrics[k], rtol=1e-4, atol=1e-6, err_msg=k)


def test_schedule_rounds_to_whole_iterations_and_says_so():
  sched = schedule(
    TrainConfig(env="hopper", steps=1009, num_envs=16, eval_every=1000, log_every=1000)
  )
  assert (sched.log_every, sched.eval_every) == (1008, 1008)
  assert sched.steps == 2016 and sched.chunk_iterations == 63
  assert len(sched.notes) == 3
  assert not schedule(TrainConfig()).notes


@pytest.mark.parametrize(
  "field, value, message",
  [
    ("env", "pong", "unknown env 'pong'; valid: hopper, walker2d"),
    ("seeds", 0, "seeds must be a positive integer"),
    ("steps", -1, "steps must be a positive integer"),
    ("num_envs", 0, "num_envs must be a positive integer"),
    ("buffer_size", 0, "buffer_size must be a positive integer"),
    ("warmup", -5, "warmup must be a non-negative integer"),
  ],
)
def test_bad_train_config(field, value, message):
  with pytest.raises(ValueError, match=message):
    make_train(sj.preset("sac"), TrainConfig(**{field: value}))


@pytest.mark.parametrize(
  "loggers, message",
  [
    (Recorder(), "2 agent configs need a list of 2 loggers (or None), got one logger"),
    ([Recorder()], "1 loggers for 2 agent configs"),
  ],
)
def test_loggers_that_are_not_one_per_agent_config_are_refused_before_building(
  monkeypatch, loggers, message
):
  import snac_jax.run as run_module

  monkeypatch.setattr(run_module, "make_sharded_train", lambda *a: pytest.fail("built"))
  with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
    train([sj.preset("sac", width=16), TINY_AGENT], TrainConfig(**TINY), loggers)
