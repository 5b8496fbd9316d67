"""Tests for snac_jax.envs."""

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax import envs as brax_envs

from snac_jax import envs

NUM_ENVS = 4
LIMIT = 5  # inverted_pendulum holds zero actions ~20 steps, falls in ~2 at +1.


class _CounterEnv(brax_envs.Env):
  """Analytic env: obs = (x, t), x += action, reward = x + t, ends at x > 10."""

  def reset(self, rng):
    x = jax.random.uniform(rng, (), minval=-1.0, maxval=1.0)
    zero = jnp.zeros(())
    metrics = {"x": x, "bonus": zero}
    return brax_envs.State(None, jnp.stack([x, zero]), zero, zero, metrics)

  def step(self, state, action):
    x, t = state.obs[0] + action[0], state.obs[1] + 1
    # Like brax's hopper: a weak-typed done, and metrics updated in place
    # with a Python float.
    done = jnp.where(x > 10, 1.0, 0.0)
    state.metrics.update(x=x, bonus=1.0)
    return state.replace(obs=jnp.stack([x, t]), reward=x + t, done=done)

  @property
  def observation_size(self):
    return 2

  @property
  def action_size(self):
    return 1

  @property
  def backend(self):
    return "none"


def _batched(env):
  """Jitted vmapped reset and step of an `EpisodeEnv`, and a list of traces."""
  traces = []

  def step(state, action):
    traces.append(None)
    return jax.vmap(env.step)(state, action)

  return jax.jit(jax.vmap(env.reset)), jax.jit(step), traces


@pytest.fixture(scope="module")
def pendulum():
  """inverted_pendulum with a 5-step limit, batched over NUM_ENVS, jitted once."""
  env = envs.make_env("inverted_pendulum", episode_length=LIMIT)
  reset, step, traces = _batched(env)
  keys = jax.random.split(jax.random.key(0), NUM_ENVS)
  return types.SimpleNamespace(env=env, reset=reset, step=step, traces=traces, keys=keys)


def _is_reset_obs(obs):
  """inverted_pendulum resets q and qd uniformly in [-0.01, 0.01]."""
  return np.all(np.abs(np.asarray(obs)) <= 0.01, axis=-1)


def test_unknown_name_raises_before_building(monkeypatch):
  def fail(*args, **kwargs):
    raise AssertionError("built an env before validating")

  monkeypatch.setattr(envs.brax_envs, "get_environment", fail)
  with pytest.raises(ValueError) as info:
    envs.make_env("cartpole")
  message = str(info.value)
  assert "\n" not in message and "cartpole" in message
  assert all(name in message for name in envs.ENV_NAMES)
  for length in (0, -3):
    with pytest.raises(ValueError, match="episode_length"):
      envs.make_env("hopper", episode_length=length)


def test_sizes(pendulum):
  assert pendulum.env.observation_size == 4
  assert pendulum.env.action_size == 1


@pytest.mark.slow
def test_vmap_keys_give_different_reset_obs(pendulum):
  state = pendulum.reset(pendulum.keys)
  assert state.obs.shape == (NUM_ENVS, 4)
  assert _is_reset_obs(state.obs).all()
  assert len({tuple(o) for o in np.asarray(state.obs).tolist()}) == NUM_ENVS
  np.testing.assert_array_equal(state.episode_length, np.zeros(NUM_ENVS))


@pytest.mark.slow
def test_truncation_keeps_true_final_obs(pendulum):
  no_reset = envs.make_env("inverted_pendulum", episode_length=LIMIT, auto_reset=False)
  reset_ref, step_ref, ref_traces = _batched(no_reset)
  state, ref = pendulum.reset(pendulum.keys), reset_ref(pendulum.keys)
  first_obs = state.obs
  action = jnp.zeros((NUM_ENVS, 1))
  for t in range(1, LIMIT + 1):
    prev_obs = state.obs
    state, tr = pendulum.step(state, action)
    ref, _ = step_ref(ref, action)
    np.testing.assert_array_equal(tr.obs, prev_obs)
    np.testing.assert_array_equal(tr.reward, np.ones(NUM_ENVS))
    np.testing.assert_array_equal(tr.done, np.zeros(NUM_ENVS))
    np.testing.assert_array_equal(state.terminated, np.zeros(NUM_ENVS))
    np.testing.assert_array_equal(state.truncated, np.full(NUM_ENVS, t == LIMIT))
    # Without auto-reset the physics runs on: its obs is the true next obs.
    np.testing.assert_allclose(tr.next_obs, ref.obs, atol=1e-6)
  # The last transition holds the final obs; the state holds a fresh reset.
  assert not _is_reset_obs(tr.next_obs).any()
  assert _is_reset_obs(state.obs).all()
  assert not np.isclose(state.obs, first_obs).all(axis=-1).any()
  np.testing.assert_array_equal(ref.truncated, np.ones(NUM_ENVS))
  assert len(ref_traces) == 1  # brax's weak-typed step outputs were recast
  np.testing.assert_array_equal(state.completed_length, np.full(NUM_ENVS, LIMIT))
  np.testing.assert_array_equal(state.completed_return, np.full(NUM_ENVS, LIMIT))
  np.testing.assert_array_equal(state.episode_length, np.zeros(NUM_ENVS))
  np.testing.assert_array_equal(state.episode_return, np.zeros(NUM_ENVS))


@pytest.mark.slow
def test_termination_sets_done(pendulum):
  state = pendulum.reset(pendulum.keys)
  action = jnp.ones((NUM_ENVS, 1))  # full force: the pole falls in a few steps
  ended_at = np.zeros(NUM_ENVS, int)
  for t in range(1, LIMIT):
    state, tr = pendulum.step(state, action)
    ends = np.asarray(state.terminated) > 0
    new = ends & (ended_at == 0)
    np.testing.assert_array_equal(tr.done, state.terminated)
    assert not np.asarray(state.truncated).any()
    assert (np.abs(np.asarray(tr.next_obs)[ends, 1]) > 0.2).all()  # pole angle
    assert _is_reset_obs(np.asarray(state.obs)[ends]).all()
    np.testing.assert_array_equal(np.asarray(state.completed_length)[new], t)
    np.testing.assert_array_equal(np.asarray(state.completed_return)[new], t)
    ended_at[new] = t
  assert (ended_at > 0).all(), ended_at


def test_step_compiles_once(pendulum):
  state = pendulum.reset(pendulum.keys)
  for _ in range(2 * LIMIT):
    state, _ = pendulum.step(state, jnp.zeros((NUM_ENVS, 1)))
  # Brax's step returns weak-typed scalars; a mismatch would retrace (~5 s).
  assert len(pendulum.traces) == 1


def test_episode_statistics_match_manual_sum():
  limit, num_steps = 4, 11
  reset, step, _ = _batched(envs.EpisodeEnv(_CounterEnv(), limit))
  # Per env: never terminate; terminate at step 2; terminate exactly at the
  # time limit (step 4, so not a truncation); random small and large pushes.
  actions = np.zeros((num_steps, 4, 1), np.float32)
  actions[:, 1] = 6.0
  actions[3::4, 2] = 20.0
  actions[:, 3] = np.random.default_rng(0).choice([0.0, 4.0, 12.0], (num_steps, 1))
  state = reset(jax.random.split(jax.random.key(1), 4))
  ret, length, episodes = np.zeros(4), np.zeros(4, int), []
  for t in range(num_steps):
    prev_obs = state.obs
    state, tr = step(state, jnp.asarray(actions[t]))
    next_obs = np.asarray(tr.next_obs)
    reward = next_obs[:, 0] + next_obs[:, 1]
    terminated = next_obs[:, 0] > 10
    ret, length = ret + reward, length + 1
    truncated = (length == limit) & ~terminated
    ended = terminated | truncated
    np.testing.assert_allclose(tr.reward, reward, rtol=1e-6)
    np.testing.assert_array_equal(tr.obs, prev_obs)
    np.testing.assert_array_equal(tr.action, actions[t])
    np.testing.assert_array_equal(tr.done, terminated)
    np.testing.assert_array_equal(state.terminated, terminated)
    np.testing.assert_array_equal(state.truncated, truncated)
    np.testing.assert_array_equal(state.episode_done, ended)
    np.testing.assert_array_equal(next_obs[:, 1], length)  # true final obs
    np.testing.assert_allclose(state.completed_return, ret * ended, rtol=1e-6)
    np.testing.assert_array_equal(state.completed_length, length * ended)
    ret, length = ret * ~ended, length * ~ended
    np.testing.assert_allclose(state.episode_return, ret, rtol=1e-6)
    np.testing.assert_array_equal(state.episode_length, length)
    np.testing.assert_array_equal(np.asarray(state.obs)[ended, 1], 0.0)
    episodes += [(i, t) for i in np.flatnonzero(ended)]
  ends = {i: [t for j, t in episodes if j == i] for i in range(4)}
  assert ends[0] == [3, 7] and ends[1] == [1, 3, 5, 7, 9] and ends[2] == [3, 7]
  assert len(ends[3]) >= 3


def test_auto_reset_draws_a_fresh_state_each_episode():
  reset, step, _ = _batched(envs.EpisodeEnv(_CounterEnv(), episode_length=1))
  state = reset(jax.random.split(jax.random.key(2), 3))
  starts = [np.asarray(state.obs[:, 0])]
  for _ in range(5):
    state, _ = step(state, jnp.zeros((3, 1)))
    starts.append(np.asarray(state.obs[:, 0]))
  starts = np.stack(starts)
  assert len(np.unique(starts)) == starts.size  # no cached first state


def test_no_auto_reset_runs_on_past_episode_end():
  reset, step, _ = _batched(envs.EpisodeEnv(_CounterEnv(), 3, auto_reset=False))
  state = reset(jax.random.split(jax.random.key(3), 2))
  x0 = np.asarray(state.obs[:, 0])
  for t in range(1, 5):
    state, tr = step(state, jnp.ones((2, 1)))
    np.testing.assert_array_equal(state.truncated, [t == 3] * 2)
    np.testing.assert_array_equal(state.completed_length, [3 * (t == 3)] * 2)
  np.testing.assert_array_equal(state.obs, tr.next_obs)
  np.testing.assert_allclose(state.obs, np.stack([x0 + 4, [4, 4]], -1), rtol=1e-6)
  np.testing.assert_array_equal(state.episode_length, [1, 1])


def test_nested_vmap_over_seeds_and_envs():
  env = envs.EpisodeEnv(_CounterEnv(), episode_length=3)
  keys = jax.random.split(jax.random.key(4), 6).reshape(2, 3)
  reset = jax.jit(jax.vmap(jax.vmap(env.reset)))
  step = jax.jit(jax.vmap(jax.vmap(env.step)))
  state = reset(keys)
  assert state.obs.shape == (2, 3, 2)
  assert len(np.unique(np.asarray(state.obs[..., 0]))) == 6
  state, tr = step(state, jnp.zeros((2, 3, 1)))
  assert tr.next_obs.shape == (2, 3, 2) and tr.done.shape == (2, 3)
  np.testing.assert_array_equal(state.episode_length, np.ones((2, 3)))


def test_step_leaves_its_input_intact():
  env = envs.EpisodeEnv(_CounterEnv(), episode_length=3)
  state = env.reset(jax.random.PRNGKey(5))  # raw key: comparable as numpy
  before = jax.tree.map(np.asarray, state)
  next_state, _ = env.step(state, jnp.ones(1))
  jax.tree.map(np.testing.assert_array_equal, state, before)
  assert next_state.inner.metrics["bonus"].dtype == jnp.float32


def test_step_batch_equals_nested_vmap_and_skips_the_reset_when_nothing_ended():
  env = envs.EpisodeEnv(_CounterEnv(), episode_length=3)
  keys = jax.random.split(jax.random.PRNGKey(6), 6).reshape(2, 3, 2)
  state = jax.vmap(jax.vmap(env.reset))(keys)
  vmapped = jax.jit(jax.vmap(jax.vmap(env.step)))
  batched = jax.jit(env.step_batch)
  one, two = state, state
  for t in range(7):  # episodes end at t = 2 and 5 (time limit): both branches are taken
    action = jnp.full((2, 3, 1), 0.5 * t)
    one, tr_one = vmapped(one, action)
    two, tr_two = batched(two, action)
    jax.tree.map(np.testing.assert_array_equal, (one, tr_one), (two, tr_two))
  # The reset is a branch (cond) in step_batch; vmap(step) computes it every step.
  branches = lambda f: str(jax.make_jaxpr(f)(state, action)).count("cond[")
  assert branches(env.step_batch) == 1 and branches(jax.vmap(jax.vmap(env.step))) == 0


def test_every_task_has_brax_s_observation_and_action_sizes():
  # Brax's MJX tasks (brax.envs docs); humanoid's 244 where Gym's v2 had 376 (DESIGN.md).
  sizes = {
    "hopper": (11, 3),
    "walker2d": (17, 6),
    "halfcheetah": (17, 6),
    "ant": (27, 8),
    "humanoid": (244, 17),
    "inverted_pendulum": (4, 1),
    "inverted_double_pendulum": (8, 1),
  }
  assert sorted(sizes) == sorted(envs.ENV_NAMES)
  for name, expected in sizes.items():
    env = envs.make_env(name)
    assert (env.observation_size, env.action_size) == expected, name


def test_fast_solver_for_halfcheetah_and_walker2d_only():
  for name in ("halfcheetah", "walker2d"):
    fast = envs.make_env(name).env.sys.opt
    brax_own = envs.make_env(name, fast_solver=False).env.sys.opt
    assert (fast.iterations, fast.ls_iterations) == (1, 4)
    assert (brax_own.iterations, brax_own.ls_iterations) == (4, 50)
  hopper = envs.make_env("hopper").env.sys.opt
  assert (hopper.iterations, hopper.ls_iterations) == (4, 50)  # Brax's own, untouched


def test_physics_is_traced_once_for_every_wrapper_and_batch_shape():
  traced = []

  class Counting(_CounterEnv):
    def step(self, state, action):
      traced.append(None)
      return super().step(state, action)

  physics = Counting()
  train = envs.EpisodeEnv(physics, episode_length=3)
  evaluate = envs.EpisodeEnv(physics, episode_length=3, auto_reset=False)
  for env, shape in ((train, (2, 3)), (evaluate, (2, 5)), (train, (4,))):
    keys = jax.random.split(jax.random.PRNGKey(0), int(np.prod(shape)))
    state = jax.vmap(env.reset)(keys)
    state = jax.tree.map(lambda x: x.reshape(shape + x.shape[1:]), state)
    jax.jit(env.step_batch).lower(state, jnp.zeros(shape + (1,)))
  assert len(traced) == 1
  # make_env builds one brax env per task, so the trainer's and the evaluation's
  # environments share that trace too.
  assert (
    envs.make_env("inverted_pendulum").env
    is envs.make_env("inverted_pendulum", episode_length=7, auto_reset=False).env
  )


def test_import_and_make_env_print_nothing_but_other_warnings_stay_visible():
  """MJX's 'Failed to import warp' lines and Brax's pipeline warning are silenced, no more."""
  import subprocess
  import sys

  code = (
    "import warnings; import snac_jax.envs as e; e.make_env('inverted_pendulum'); "
    "warnings.warn_explicit('another warning', UserWarning, 'mjcf.py', 1, "
    "module='brax.io.mjcf')"
  )
  proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
  assert proc.returncode == 0, proc.stderr
  assert proc.stdout == ""
  assert "warp" not in proc.stderr and "not actively being maintained" not in proc.stderr
  assert "another warning" in proc.stderr
