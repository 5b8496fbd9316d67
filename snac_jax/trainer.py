"""Training on the accelerator: every seed of a run in one `jit(vmap(scan))` program.

`make_train` builds pure functions over a `TrainState` whose leaves all carry a leading
seed axis; `train` is the host loop around them, which sees only chunk boundaries.
"""

import dataclasses
import time
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from snac_jax import envs, replay
from snac_jax.agents.sac import AgentState, make_agent
from snac_jax.config import AgentConfig
from snac_jax.evaluation import make_evaluate
from snac_jax.types import Metrics


@dataclasses.dataclass(frozen=True)
class TrainConfig:
  """A training run; every field is saved in the run's `config.json`."""

  # Brax task on the MJX backend, one of `envs.ENV_NAMES`.
  env: str = "humanoid"
  # Environment steps per seed.
  steps: int = 1_000_000
  # Number of seeds, trained side by side in one program; seed i uses `seed + i`.
  seeds: int = 5
  seed: int = 0
  # Environments stepped per seed per iteration; 1 is the paper's protocol.
  num_envs: int = 1
  # Gradient updates per environment step; an iteration runs num_envs * utd updates.
  utd: int = 1
  batch_size: int = 256
  # Replay capacity per seed (transitions).
  buffer_size: int = 1_000_000
  # Environment steps per seed of uniform random actions, before any update.
  warmup: int = 10_000
  # Environment steps per seed between evaluations, and episodes per evaluation.
  eval_every: int = 1000
  eval_episodes: int = 10
  # Environment steps per seed between logged update metrics (gradient diagnostics).
  log_every: int = 1000
  # Time limit of an episode (truncation, bootstrapped through).
  episode_length: int = 1000

  def to_dict(self) -> dict:
    return dataclasses.asdict(self)


class Schedule(NamedTuple):
  """Derived sizes of a run (never written back into the config)."""

  chunk_steps: int  # environment steps per seed in one compiled chunk
  chunk_iterations: int
  log_every: int
  eval_every: int
  steps: int
  notes: tuple[str, ...]  # what was rounded, to be said once


def _round_up(value: int, multiple: int) -> int:
  return -(-value // multiple) * multiple


def validate(cfg: TrainConfig) -> TrainConfig:
  """Raises a one-line ValueError for a run that cannot start; nothing is built."""
  if cfg.env not in envs.ENV_NAMES:
    raise ValueError(f"unknown env {cfg.env!r}; valid: {', '.join(envs.ENV_NAMES)}")
  for name in ("steps", "seeds", "num_envs", "utd", "batch_size", "buffer_size",
               "eval_every", "eval_episodes", "log_every", "episode_length"):
    value = getattr(cfg, name)
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
      raise ValueError(f"{name} must be a positive integer, got {value!r}")
  if not isinstance(cfg.warmup, int) or cfg.warmup < 0:
    raise ValueError(f"warmup must be a non-negative integer, got {cfg.warmup!r}")
  if cfg.num_envs > cfg.buffer_size:
    raise ValueError(f"num_envs ({cfg.num_envs}) exceeds buffer_size ({cfg.buffer_size})")
  return cfg


def schedule(cfg: TrainConfig) -> Schedule:
  """Chunk size and logging/evaluation points, rounded to whole iterations."""
  notes = []
  log_every = _round_up(cfg.log_every, cfg.num_envs)
  if log_every != cfg.log_every:
    notes.append(f"log_every rounded up to {log_every} (a multiple of num_envs)")
  eval_every = _round_up(cfg.eval_every, cfg.num_envs)
  chunk_steps = int(np.gcd(log_every, eval_every))
  if eval_every != cfg.eval_every:
    notes.append(f"eval_every rounded up to {eval_every} (a multiple of num_envs)")
  steps = _round_up(cfg.steps, chunk_steps)
  if steps != cfg.steps:
    notes.append(f"steps rounded up to {steps} (a multiple of {chunk_steps})")
  return Schedule(chunk_steps, chunk_steps // cfg.num_envs, log_every, eval_every, steps,
                  tuple(notes))


@struct.dataclass
class TrainState:
  """One seed's whole run; `make_train`'s functions see a leading seed axis on all of it."""

  agent: AgentState
  replay: replay.ReplayState
  env: envs.EnvState  # num_envs environments
  key: jax.Array
  eval_key: jax.Array  # folded with the step at each evaluation; never used for training


class Train(NamedTuple):
  """Pure functions over seed-batched state; `jax.jit` them (the host loop does)."""

  init: Callable[[jax.Array], TrainState]  # seeds' keys -> state
  # (state, metrics, first_step) -> (state, last update's metrics, completed episodes)
  chunk: Callable
  evaluate: Callable[[TrainState, jax.Array], Metrics]  # (state, step) -> eval metrics
  metrics_like: Callable[[], Metrics]  # zeros shaped as one chunk's update metrics


def make_train(agent_config: AgentConfig, config: TrainConfig) -> Train:
  """Builds the seed-vmapped training functions of a run (validating both configs)."""
  validate(config)
  sched = schedule(config)
  env = envs.make_env(config.env, config.episode_length)
  eval_env = envs.make_env(config.env, config.episode_length, auto_reset=False)
  obs_size, action_size = env.observation_size, env.action_size
  agent = make_agent(agent_config, obs_size, action_size)
  evaluate_one = make_evaluate(eval_env, agent.act, config.eval_episodes)
  n, n_updates = config.num_envs, config.num_envs * config.utd

  def init_one(key):
    key_agent, key_env, key_train, key_eval = jax.random.split(key, 4)
    return TrainState(
        agent=agent.init(key_agent),
        replay=replay.init(config.buffer_size, obs_size, action_size),
        env=jax.vmap(env.reset)(jax.random.split(key_env, n)),
        key=key_train, eval_key=key_eval)

  def iteration(carry, step):
    state, last = carry
    key, key_act, key_random, key_sample = jax.random.split(state.key, 4)
    policy = agent.act(state.agent, state.env.obs, key_act)
    uniform = jax.random.uniform(key_random, policy.shape, minval=-1.0, maxval=1.0)
    action = jnp.where(step < config.warmup, uniform, policy)
    env_state, transition = jax.vmap(env.step)(state.env, action)
    buffer = replay.add(state.replay, transition)

    def learn(agent_state):
      batches = replay.sample_many(buffer, key_sample, n_updates, config.batch_size)
      agent_state, metrics = jax.lax.scan(agent.update, agent_state, batches)
      return agent_state, jax.tree.map(lambda m: m[-1], metrics)

    # `step` is shared by all seeds (not vmapped), so this stays a real branch.
    agent_state, last = jax.lax.cond(step >= config.warmup, learn,
                                     lambda a: (a, last), state.agent)
    ended = env_state.episode_done
    episodes = (jnp.sum(env_state.completed_return), jnp.sum(ended))
    state = state.replace(agent=agent_state, replay=buffer, env=env_state, key=key)
    return (state, last), episodes

  def chunk_one(state, last, first_step):
    steps = first_step + n * jnp.arange(sched.chunk_iterations, dtype=jnp.int32)
    (state, last), (returns, counts) = jax.lax.scan(iteration, (state, last), steps)
    return state, last, {"return_sum": jnp.sum(returns), "count": jnp.sum(counts)}

  def evaluate(state, step):
    return jax.vmap(lambda s: evaluate_one(s.agent, jax.random.fold_in(s.eval_key, step)))(
        state)

  def metrics_like():
    def first_update(key):
      state = init_one(key)
      return agent.update(state.agent, replay.sample(state.replay, key, config.batch_size))[1]
    shapes = jax.eval_shape(first_update, jax.random.key(0))
    return jax.tree.map(lambda s: jnp.zeros((config.seeds,) + s.shape, s.dtype), shapes)

  return Train(init=jax.vmap(init_one),
               chunk=jax.vmap(chunk_one, in_axes=(0, 0, None)),
               evaluate=evaluate, metrics_like=metrics_like)


def seed_keys(config: TrainConfig) -> jax.Array:
  """Key of each seed: seed i of a run is seed `config.seed + i` of any other run."""
  return jnp.stack([jax.random.key(config.seed + i) for i in range(config.seeds)])


def train(agent_config: AgentConfig, config: TrainConfig, logger=None) -> dict:
  """Runs `config.seeds` seeds of one agent to `config.steps`; returns the summary.

  Args:
    agent_config: the agent, e.g. `preset("snac")`.
    config: the run.
    logger: receives `start(schedule)`, `log(step, metrics_per_seed)` at every logging
      point and `finish(summary)`; e.g. `snac_jax.logging.RunLogger`.

  Returns:
    Summary dict: final evaluation return per seed, mean, std, timings, throughput.
  """
  start = time.perf_counter()
  sched = schedule(validate(config))
  fns = make_train(agent_config, config)
  if logger is not None:
    logger.start(sched)

  state = jax.jit(fns.init)(seed_keys(config))
  last = fns.metrics_like()
  step0 = jnp.asarray(0, jnp.int32)
  t = time.perf_counter()
  chunk = jax.jit(fns.chunk, donate_argnums=(0, 1)).lower(state, last, step0).compile()
  evaluate = jax.jit(fns.evaluate).lower(state, step0).compile()
  compile_s = time.perf_counter() - t

  train_s = eval_s = 0.0
  final = None
  episode_sum = episode_count = np.zeros(config.seeds)
  for first in range(0, sched.steps, sched.chunk_steps):
    t = time.perf_counter()
    state, last, episodes = chunk(state, last, jnp.asarray(first, jnp.int32))
    episodes = jax.device_get(episodes)
    train_s += time.perf_counter() - t
    episode_sum = episode_sum + episodes["return_sum"]
    episode_count = episode_count + episodes["count"]
    step = first + sched.chunk_steps
    metrics = {}
    if step % sched.log_every == 0 or step == sched.steps:
      if step > config.warmup:
        metrics |= last
      if episode_count.min() > 0:
        metrics["train/episode_return"] = episode_sum / episode_count
        episode_sum = episode_count = np.zeros(config.seeds)
    if step % sched.eval_every == 0 or step == sched.steps:
      t = time.perf_counter()
      final = evaluate(state, jnp.asarray(step, jnp.int32))
      metrics |= final
      jax.block_until_ready(final)
      eval_s += time.perf_counter() - t
    if logger is not None and metrics:
      logger.log(step, jax.device_get(metrics))

  returns = np.asarray(final["eval/return"], np.float64)
  run_s = train_s + eval_s
  summary = {
      "final_return": returns.tolist(),
      "seeds": [config.seed + i for i in range(config.seeds)],
      "return_mean": float(returns.mean()),
      "return_std": float(returns.std()),
      "steps": sched.steps,
      "wall_clock_s": time.perf_counter() - start,
      "compile_s": compile_s,
      "train_s": train_s,
      "eval_s": eval_s,
      "env_steps_per_s_per_seed": sched.steps / run_s,
      "env_steps_per_s_total": sched.steps * config.seeds / run_s,
      "train_env_steps_per_s_per_seed": sched.steps / train_s,
      "device": jax.devices()[0].device_kind,
  }
  if logger is not None:
    logger.finish(summary, state)
  return summary
