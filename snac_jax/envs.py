"""Brax MJX tasks with a time limit, auto-reset and episode statistics.

`make_env` returns an `EpisodeEnv` for one environment. The caller batches it:
`jax.vmap(env.reset)(keys)` for `num_envs` environments (and one more `jax.vmap` over
runs), then `env.step_batch(states, actions)` to step every environment at once (or
`jax.vmap(env.step)`, which computes the auto-reset for every environment on every step).
"""

import contextlib
import functools
import io
import re
import warnings

import jax
import jax.numpy as jnp
import mujoco
from flax import struct


def _import_mjx_quietly() -> None:
  """Imports MJX without the two lines it prints when the optional Warp backend is not
  installed ("Failed to import warp: ..."): we use MJX's JAX backend, so they are not
  errors. Anything else MJX prints still shows."""
  printed = io.StringIO()
  with contextlib.redirect_stdout(printed):
    import mujoco.mjx  # noqa: F401
  for line in printed.getvalue().splitlines():
    if not re.fullmatch(r"Failed to import (mujoco_)?warp: No module named '(mujoco_)?warp'", line):
      print(line)


_import_mjx_quietly()
# Brax warns on every task built that its own physics pipelines are unmaintained; we use
# only its MJX tasks. Other warnings stay visible.
warnings.filterwarnings(
  "ignore",
  message="Brax System, piplines and environments are not",
  category=UserWarning,
  module="brax.io.mjcf",
)

from brax import envs as brax_envs  # noqa: E402

from snac_jax.config import ENV_NAMES, FAST_SOLVER_ENVS  # noqa: E402
from snac_jax.types import Transition  # noqa: E402


@struct.dataclass
class EnvState:
  """State of one `EpisodeEnv`, with what its last step reported.

  Attributes:
    inner: brax state of the running episode; with auto-reset, already reset when the
      last step ended an episode (without, the ended episode's last state).
    key: rng that auto-resets draw from.
    episode_return: undiscounted return so far of the running episode.
    episode_length: int32 steps taken so far in the running episode.
    terminated: 1.0 where the last step ended the episode by termination.
    truncated: 1.0 where the last step hit the time limit and did not
      terminate.
    completed_return: return of the episode the last step ended, else 0.0.
    completed_length: int32 length of the episode the last step ended, else 0.
  """

  inner: brax_envs.State
  key: jax.Array
  episode_return: jax.Array
  episode_length: jax.Array
  terminated: jax.Array
  truncated: jax.Array
  completed_return: jax.Array
  completed_length: jax.Array

  @property
  def obs(self) -> jax.Array:
    """Observation to act on next (a reset observation after an episode end)."""
    return self.inner.obs

  @property
  def episode_done(self) -> jax.Array:
    """1.0 where the last step ended an episode, by termination or time limit."""
    return jnp.maximum(self.terminated, self.truncated)


class EpisodeEnv:
  """Time limit, auto-reset and episode statistics around one brax env.

  The wrapper acts on a single environment: batch its `reset` and `step` with
  `jax.vmap`, or step a batch with `step_batch`. On the step that ends an
  episode, `step` returns a state whose `obs` is a fresh reset observation
  (new rng each time), while the returned `Transition` keeps the true final
  observation in `next_obs`. `Transition.done` is
  termination only; a time-limit end shows as `state.truncated`.

  With `auto_reset=False` the physics is never reset: episode counters still
  restart when an episode ends, but the next step continues from the final
  physics state. Use it for fixed-length rollouts (e.g. evaluation) that
  read the first `completed_return`, or mask rewards after the first end; it
  also skips the reset computed on every step.
  """

  def __init__(self, env: brax_envs.Env, episode_length: int, auto_reset: bool = True):
    self.env = env
    self.episode_length = episode_length
    self.auto_reset = auto_reset
    # Jitted once per brax env: JAX traces the physics once per (function,
    # single-env shapes) and reuses it under any vmap, so the programs that
    # hold it (training chunk, evaluation, init) share one trace of MJX.
    self._physics_reset, self._physics_step = _jitted_physics(env)

  @functools.cached_property
  def observation_size(self) -> int:
    """Length of the observation vector (from a trace, nothing is run)."""
    state = jax.eval_shape(self._physics_reset, jax.random.PRNGKey(0))
    return state.obs.shape[-1]

  @property
  def action_size(self) -> int:
    """Length of the action vector, each entry in [-1, 1]."""
    return self.env.action_size

  def reset(self, key: jax.Array) -> EnvState:
    """Starts an episode; `key` seeds it and every later auto-reset."""
    key_reset, key_next = jax.random.split(key)
    # Distinct arrays per field: an eager state may be donated to a jit.
    return EnvState(
      inner=self._physics_reset(key_reset),
      key=key_next,
      episode_return=jnp.zeros((), jnp.float32),
      episode_length=jnp.zeros((), jnp.int32),
      terminated=jnp.zeros((), jnp.float32),
      truncated=jnp.zeros((), jnp.float32),
      completed_return=jnp.zeros((), jnp.float32),
      completed_length=jnp.zeros((), jnp.int32),
    )

  def step(self, state: EnvState, action: jax.Array) -> tuple[EnvState, Transition]:
    """Steps one environment, resetting it where the episode ended (with auto-reset).

    Args:
      state: current state, from `reset` or `step`.
      action: action of shape `(action_size,)`, entries in [-1, 1].

    Returns:
      `(next_state, transition)`. `transition.next_obs` is the observation the
      action led to (the true final one at an episode end) and
      `transition.done` is 1.0 only for termination, so a time-limit end is
      bootstrapped. `next_state.obs` is what to act on next.
    """
    next_state, transition, key_reset = self._advance(state, action)
    if self.auto_reset:
      # Under vmap this reset runs for every environment on every step and
      # `where` keeps it only where an episode ended; `step_batch` skips it
      # on steps where no episode ended.
      next_state = _keep_reset_where_ended(next_state, self._physics_reset(key_reset))
    return next_state, transition

  def step_batch(self, state: EnvState, action: jax.Array) -> tuple[EnvState, Transition]:
    """`step` over all leading axes of `action` (e.g. runs x environments).

    Gives what the same number of nested `jax.vmap(step)` give, but the
    auto-reset is a real branch taken only on steps where some episode of the
    batch ended, instead of a reset computed for every environment on every
    step. Call it outside any `vmap` (under one it becomes a select again).
    """
    batched = lambda f: functools.reduce(lambda g, _: jax.vmap(g), range(action.ndim - 1), f)
    next_state, transition, key_reset = batched(self._advance)(state, action)
    if self.auto_reset:

      def reset(next_state):
        fresh = batched(self._physics_reset)(key_reset)
        return batched(_keep_reset_where_ended)(next_state, fresh)

      next_state = jax.lax.cond(
        jnp.any(next_state.episode_done > 0), reset, lambda s: s, next_state
      )
    return next_state, transition

  def _advance(self, state, action):
    """One physics step and the episode bookkeeping, without the reset.

    Returns the next state (physics of the step, counters already restarted
    where the episode ended), the transition and the key of this step's
    auto-reset.
    """
    # Some brax envs (hopper, walker2d, ant, humanoid) update the input's
    # `metrics` dict in place: step a structural copy to keep `state` intact.
    inner = self._physics_step(jax.tree.map(lambda x: x, state.inner), action)
    # Brax steps return weak-typed or Python scalars (inverted_pendulum's
    # reward is 1.0) where reset gave float32 arrays: match the input dtypes
    # so that Python loops and scans see one signature.
    inner = jax.tree.map(lambda x, ref: jnp.asarray(x, ref.dtype), inner, state.inner)
    terminated = inner.done
    episode_return = state.episode_return + inner.reward
    episode_length = state.episode_length + 1
    time_up = episode_length >= self.episode_length
    truncated = jnp.where(time_up, 1.0 - terminated, 0.0)
    ended = time_up | (terminated > 0)
    transition = Transition(
      obs=state.obs,
      action=action,
      reward=inner.reward,
      next_obs=inner.obs,
      done=terminated,
    )
    key, key_reset = state.key, None
    if self.auto_reset:
      key, key_reset = jax.random.split(key)
    next_state = EnvState(
      inner=inner,
      key=key,
      episode_return=jnp.where(ended, 0.0, episode_return),
      episode_length=jnp.where(ended, 0, episode_length),
      terminated=terminated,
      truncated=truncated,
      completed_return=jnp.where(ended, episode_return, 0.0),
      completed_length=jnp.where(ended, episode_length, 0),
    )
    return next_state, transition, key_reset


@functools.cache
def _jitted_physics(env: brax_envs.Env):
  """`(jit(env.reset), jit(env.step))`, the same pair for every wrapper of `env`."""
  return jax.jit(env.reset), jax.jit(env.step)


def _keep_reset_where_ended(state: EnvState, fresh: brax_envs.State) -> EnvState:
  """`state` with its physics replaced by `fresh` where its episode ended."""
  ended = state.episode_done > 0
  inner = jax.tree.map(lambda r, x: jnp.where(ended, r, x), fresh, state.inner)
  return state.replace(inner=inner)


# Brax's own MJX settings for ant and humanoid (Newton, one solver iteration,
# four line-search steps, no implicit Euler damping), which Brax leaves out for
# halfcheetah: there the XML's 4 iterations and MuJoCo's 50 line-search steps
# apply: issue 5 measured ~10 ms per step at batch 1 on an H100 against
# humanoid's ~1.7 ms; on a CPU with 4 envs they cost twice the fast settings.
# Walker2d's and hopper's XMLs are alike; SAC's returns after 100k steps (H100,
# 3 seeds, benchmarks/RESULTS.md) agreed for walker2d and not for hopper, whose
# steps keep the XML's settings.
FAST_SOLVER = {
  "opt.solver": mujoco.mjtSolver.mjSOL_NEWTON,
  "opt.disableflags": mujoco.mjtDisableBit.mjDSBL_EULERDAMP,
  "opt.iterations": 1,
  "opt.ls_iterations": 4,
}


def make_env(
  name: str,
  episode_length: int = 1000,
  auto_reset: bool = True,
  fast_solver: bool = True,
) -> EpisodeEnv:
  """Builds a Brax task on the MJX backend, wrapped by `EpisodeEnv`.

  Args:
    name: one of `ENV_NAMES`.
    episode_length: time limit in environment steps; positive.
    auto_reset: reset each ended episode (training); `False` for fixed-length
      rollouts from one reset (evaluation).
    fast_solver: give the tasks of `FAST_SOLVER_ENVS` the solver settings
      that Brax uses for ant and humanoid (`FAST_SOLVER`); `False` keeps
      Brax's own settings for every task.

  Returns:
    An `EpisodeEnv` for a single environment; `jax.vmap` it to batch.

  Example:
    >>> env = make_env("inverted_pendulum", episode_length=5)
    >>> state = env.reset(jax.random.PRNGKey(0))
    >>> state, transition = env.step(state, jnp.zeros(env.action_size))
  """
  if name not in ENV_NAMES:
    raise ValueError(f"Unknown env {name!r}; valid names: {', '.join(ENV_NAMES)}.")
  if episode_length < 1:
    raise ValueError(f"episode_length must be positive, got {episode_length}.")
  return EpisodeEnv(
    _brax_env(name, fast_solver and name in FAST_SOLVER_ENVS), episode_length, auto_reset
  )


def solver_settings(name: str, fast_solver: bool = True) -> dict:
  """The MJX solver options `make_env(name, fast_solver=fast_solver)` steps with: what a
  program records, so that a resume can tell when this version's settings differ."""
  opt = make_env(name, fast_solver=fast_solver).env.sys.opt
  return {
    "solver": int(opt.solver),
    "iterations": int(opt.iterations),
    "ls_iterations": int(opt.ls_iterations),
    "disableflags": int(opt.disableflags),
  }


@functools.cache
def _brax_env(name: str, fast_solver: bool) -> brax_envs.Env:
  """One brax env per task and solver setting, shared by every `make_env` (so
  are its jitted physics); nothing may change it after this."""
  with _local_devices_first():
    env = brax_envs.get_environment(name, backend="mjx")
  if fast_solver:
    env.sys = env.sys.tree_replace(FAST_SOLVER)
  return env


@contextlib.contextmanager
def _local_devices_first():
  """MJX puts a model on `jax.devices()[0]`, which in a multi-host program may be another
  process's device: while it builds one, `jax.devices` lists this process's devices."""
  if jax.process_count() == 1:
    yield
    return
  devices = jax.devices
  jax.devices = jax.local_devices
  try:
    yield
  finally:
    jax.devices = devices
