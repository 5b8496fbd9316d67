"""Training on the accelerator: every seed of every agent config in one compiled program.

`make_train` builds pure functions over a `TrainState` whose leaves carry a leading run
axis (one `lax.scan` over iterations, each stage vmapped over runs); `train` is the host
loop around them, which sees only chunk boundaries.
"""

import concurrent.futures
import dataclasses
import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from snac_jax import envs, replay
from snac_jax.agents.sac import AgentState, make_agent
from snac_jax.config import AgentConfig, shape_key, sn_positions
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
  # Environment steps per seed between checkpoints (0: only at the end and on SIGINT/TERM),
  # and how many checkpoints to keep.
  checkpoint_every: int = 0
  keep: int = 2
  # Give halfcheetah the MJX solver settings Brax uses for ant and humanoid
  # (`envs.FAST_SOLVER`); False keeps Brax's own settings.
  fast_solver: bool = True
  # What a non-finite loss or parameter of one seed does: "stop" the run, or "drop" the
  # seed (it trains on, unlogged and left out of the summary).
  nan_policy: str = "stop"

  def to_dict(self) -> dict:
    return dataclasses.asdict(self)


class Schedule(NamedTuple):
  """Derived sizes of a run (never written back into the config)."""

  chunk_steps: int  # environment steps per seed in one compiled chunk
  chunk_iterations: int
  log_every: int
  eval_every: int
  checkpoint_every: int  # 0: only at the end and when interrupted
  steps: int
  notes: tuple[str, ...]  # what was rounded, to be said once


def _round_up(value: int, multiple: int) -> int:
  return -(-value // multiple) * multiple


def validate(cfg: TrainConfig) -> TrainConfig:
  """Raises a one-line ValueError for a run that cannot start; nothing is built."""
  if cfg.env not in envs.ENV_NAMES:
    raise ValueError(f"unknown env {cfg.env!r}; valid: {', '.join(envs.ENV_NAMES)}")
  for name in (
    "steps",
    "seeds",
    "num_envs",
    "utd",
    "batch_size",
    "buffer_size",
    "eval_every",
    "eval_episodes",
    "log_every",
    "episode_length",
  ):
    value = getattr(cfg, name)
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
      raise ValueError(f"{name} must be a positive integer, got {value!r}")
  if not isinstance(cfg.warmup, int) or cfg.warmup < 0:
    raise ValueError(f"warmup must be a non-negative integer, got {cfg.warmup!r}")
  if not isinstance(cfg.checkpoint_every, int) or cfg.checkpoint_every < 0:
    raise ValueError(
      f"checkpoint_every must be a non-negative integer, got {cfg.checkpoint_every!r}"
    )
  if not isinstance(cfg.keep, int) or cfg.keep <= 0:
    raise ValueError(f"keep must be a positive integer, got {cfg.keep!r}")
  if not isinstance(cfg.fast_solver, bool):
    raise ValueError(f"fast_solver must be True or False, got {cfg.fast_solver!r}")
  if cfg.nan_policy not in ("stop", "drop"):
    raise ValueError(f"nan_policy must be 'stop' or 'drop', got {cfg.nan_policy!r}")
  if cfg.num_envs > cfg.buffer_size:
    raise ValueError(f"num_envs ({cfg.num_envs}) exceeds buffer_size ({cfg.buffer_size})")
  if cfg.buffer_size < cfg.batch_size:
    raise ValueError(
      f"buffer_size ({cfg.buffer_size}) is smaller than batch_size ({cfg.batch_size})"
    )
  return cfg


def schedule(cfg: TrainConfig) -> Schedule:
  """Chunk size and logging/evaluation/checkpoint points, rounded to whole chunks.

  A chunk is the shorter of the logging and evaluation intervals (rounded up to whole
  iterations of num_envs steps); every other interval is rounded up to whole chunks.
  """
  notes = []

  def rounded(name, value, multiple, why):
    if value % multiple:
      notes.append(f"{name} rounded up to {_round_up(value, multiple)} ({why})")
    return _round_up(value, multiple)

  first = "log_every" if cfg.log_every <= cfg.eval_every else "eval_every"
  chunk_steps = rounded(first, getattr(cfg, first), cfg.num_envs, "a multiple of num_envs")
  whole = f"a multiple of {chunk_steps}"
  log_every, eval_every = (
    chunk_steps if first == name else rounded(name, getattr(cfg, name), chunk_steps, whole)
    for name in ("log_every", "eval_every")
  )
  steps = rounded("steps", cfg.steps, chunk_steps, whole)
  checkpoint_every = rounded("checkpoint_every", cfg.checkpoint_every, chunk_steps, whole)
  return Schedule(
    chunk_steps,
    chunk_steps // cfg.num_envs,
    log_every,
    eval_every,
    checkpoint_every,
    steps,
    tuple(notes),
  )


class Layout(NamedTuple):
  """Where each agent config's runs are among all runs of a program.

  Configs that differ only in which layers they normalise (sac, snac, snac_2[-1], ... of
  one depth) are one agent, a group, whose update is vmapped over all their runs; configs
  of other shapes (depth, width, critic count, hyperparameters) form groups of their own.
  Runs are ordered group by group, and each config's seeds are contiguous in given order.
  """

  groups: tuple[tuple[int, ...], ...]  # config indices of each group
  runs: tuple[range, ...]  # per config: its run indices (seed s is runs[c][s])
  group_runs: tuple[range, ...]  # per group: its run indices


def layout(configs: Sequence[AgentConfig], seeds: int) -> Layout:
  """Groups `configs` by shape (in order of first appearance) and places their runs."""
  keys = list(dict.fromkeys(shape_key(c) for c in configs))
  groups = tuple(tuple(i for i, c in enumerate(configs) if shape_key(c) == key) for key in keys)
  order = [i for group in groups for i in group]
  runs = tuple(
    range(order.index(i) * seeds, (order.index(i) + 1) * seeds) for i in range(len(configs))
  )
  group_runs = tuple(range(runs[g[0]].start, runs[g[-1]].stop) for g in groups)
  return Layout(groups, runs, group_runs)


def own_metrics(metrics: Metrics, config: AgentConfig) -> Metrics:
  """`metrics` without the σ of layers that `config` does not normalise (its group's
  agent keeps σ for every layer some config of the group normalises)."""
  positions, out = sn_positions(config), config.hidden_layers + 1

  def position(layer):
    return out if layer in ("mean", "log_std") else int(layer.removeprefix("layer"))

  return {
    k: v
    for k, v in metrics.items()
    if not k.startswith("sigma/") or position(k.rsplit("/", 1)[1]) in positions
  }


@struct.dataclass
class TrainState:
  """Every run of a program: `runs = len(agent configs) * seeds`, placed by `Layout`.

  `agents[k]` holds the runs of group k (leading axis: its runs); every other field has a
  leading axis of all runs.
  """

  agents: tuple[AgentState, ...]
  replay: replay.ReplayState
  env: envs.EnvState  # (runs, num_envs) environments
  key: jax.Array
  eval_key: jax.Array  # folded with the step at each evaluation; never used for training


class Train(NamedTuple):
  """Pure functions over the state of all runs; `jax.jit` them (the host loop does)."""

  init: Callable[[jax.Array], TrainState]  # seeds' keys -> state
  # (state, metrics, first_step) -> (state, last update's metrics per agent config,
  # {per run: completed episodes' return sum and count, per-quantity finiteness flags})
  chunk: Callable
  evaluate: Callable[[TrainState, jax.Array], Metrics]  # (state, step) -> per-run metrics
  metrics_like: Callable[[], tuple[Metrics, ...]]  # zeros shaped as `chunk`'s metrics
  layout: Layout


def _as_tuple(agent_config: AgentConfig | Sequence[AgentConfig]) -> tuple[AgentConfig, ...]:
  return (agent_config,) if isinstance(agent_config, AgentConfig) else tuple(agent_config)


def make_train(agent_config: AgentConfig | Sequence[AgentConfig], config: TrainConfig) -> Train:
  """Builds the training functions of a run (validating both configs).

  With several agent configs (e.g. sac and snac) every one trains `config.seeds` seeds in
  the same program, from the same seed keys as when trained alone; the environments of all
  runs step as one batch, and the updates of each group of configs (`Layout`) are one
  vmapped update over all its runs.
  """
  validate(config)
  configs = _as_tuple(agent_config)
  if not configs:
    raise ValueError("make_train needs at least one agent config")
  env = envs.make_env(config.env, config.episode_length, fast_solver=config.fast_solver)
  preflight(config, env, len(configs))
  sched = schedule(config)
  eval_env = envs.make_env(
    config.env, config.episode_length, auto_reset=False, fast_solver=config.fast_solver
  )
  obs_size, action_size = env.observation_size, env.action_size
  seeds, n, n_updates = config.seeds, config.num_envs, config.num_envs * config.utd
  places = layout(configs, seeds)
  agents = [make_agent([configs[i] for i in g], obs_size, action_size) for g in places.groups]
  groups = [slice(r.start, r.stop) for r in places.group_runs]
  runs = lambda tree, g: jax.tree.map(lambda x: x[groups[g]], tree)  # group g's runs

  def init(keys):
    split = jax.vmap(lambda k: jax.random.split(k, 4))(keys)
    key_agent, key_env, key_train, key_eval = (split[:, i] for i in range(4))
    env_state = jax.vmap(lambda k: jax.vmap(env.reset)(jax.random.split(k, n)))(key_env)
    tile = lambda tree, m: jax.tree.map(lambda x: jnp.concatenate([x] * m), tree)
    members = [jnp.repeat(jnp.arange(len(g)), seeds) for g in places.groups]
    return TrainState(
      agents=tuple(
        jax.vmap(agent.init)(tile(key_agent, len(g)), member)
        for agent, g, member in zip(agents, places.groups, members)
      ),
      replay=jax.vmap(lambda _: replay.init(config.buffer_size, obs_size, action_size))(
        jnp.arange(seeds * len(configs))
      ),
      env=tile(env_state, len(configs)),
      key=tile(key_train, len(configs)),
      eval_key=tile(key_eval, len(configs)),
    )

  def act(agent_states, obs, keys, deterministic=False):
    """Actions of every run, each from its own group's actor."""
    return jnp.concatenate(
      [
        jax.vmap(lambda s, o, k: agent.act(s, o, k, deterministic=deterministic))(
          state, obs[group], None if keys is None else keys[group]
        )
        for agent, state, group in zip(agents, agent_states, groups)
      ]
    )

  evaluate_runs = make_evaluate(
    eval_env, lambda agent_states, obs: act(agent_states, obs, None, True), config.eval_episodes
  )

  def updates(agent, agent_state, batches):
    """The updates of one iteration; only the last one's metrics are kept, so XLA drops
    the diagnostics of the others."""
    if n_updates > 1:
      agent_state, _ = jax.lax.scan(
        lambda s, b: (agent.update(s, b)[0], None),
        agent_state,
        jax.tree.map(lambda x: x[:-1], batches),
      )
    return agent.update(agent_state, jax.tree.map(lambda x: x[-1], batches))

  def iteration(carry, step):
    state, last = carry
    split = jax.vmap(lambda k: jax.random.split(k, 4))(state.key)
    key, key_act, key_random, key_sample = (split[:, i] for i in range(4))
    policy = act(state.agents, state.env.obs, key_act)
    uniform = jax.vmap(lambda k: jax.random.uniform(k, policy.shape[1:], minval=-1.0, maxval=1.0))(
      key_random
    )
    action = jnp.where(step < config.warmup, uniform, policy)
    env_state, transition = env.step_batch(state.env, action)
    buffer = jax.vmap(replay.add)(state.replay, transition)

    def learn(agent_states):
      batches = jax.vmap(lambda b, k: replay.sample_many(b, k, n_updates, config.batch_size))(
        buffer, key_sample
      )
      learned = []
      for g, (agent, agent_state) in enumerate(zip(agents, agent_states)):
        learned.append(jax.vmap(lambda s, b: updates(agent, s, b))(agent_state, runs(batches, g)))
      return tuple(zip(*learned))

    # `step` is shared by all runs (not vmapped), so this stays a real branch.
    agent_states, last = jax.lax.cond(
      step >= config.warmup, learn, lambda a: (a, last), state.agents
    )
    episodes = (jnp.sum(env_state.completed_return, -1), jnp.sum(env_state.episode_done, -1))
    state = state.replace(agents=agent_states, replay=buffer, env=env_state, key=key)
    return (state, last), episodes

  def finite(tree):
    """Per run: every entry of every leaf is finite."""
    flags = [jnp.all(jnp.isfinite(x).reshape(x.shape[0], -1), -1) for x in jax.tree.leaves(tree)]
    return jnp.all(jnp.stack(flags), 0)

  def chunk(state, last, first_step):
    steps = first_step + n * jnp.arange(sched.chunk_iterations, dtype=jnp.int32)
    (state, last), (returns, counts) = jax.lax.scan(iteration, (state, last), steps)
    per_run = lambda f: jnp.concatenate([f(agent_state) for agent_state in state.agents])
    health = {
      f"params/{name}": per_run(lambda s: finite(getattr(s, name).params))
      for name in ("actor", "critic", "target_critic")
    }
    health["log_alpha"] = per_run(lambda s: jnp.isfinite(s.log_alpha))
    health |= {"env/obs": finite(state.env.obs), "train/episode_return": finite(returns.T)}
    for name in sorted(set().union(*last)):
      health[name] = jnp.concatenate(
        [
          jnp.isfinite(m[name]) if name in m else jnp.ones((len(r),), bool)
          for m, r in zip(last, places.group_runs)
        ]
      )
    return (
      state,
      last,
      {"return_sum": jnp.sum(returns, 0), "count": jnp.sum(counts, 0), "finite": health},
    )

  def evaluate(state, step):
    return evaluate_runs(
      state.agents, jax.vmap(lambda k: jax.random.fold_in(k, step))(state.eval_key)
    )

  def metrics_like():
    def first_update(agent):
      agent_state = agent.init(jax.random.PRNGKey(0))
      batch = replay.sample(
        replay.init(1, obs_size, action_size), jax.random.PRNGKey(0), config.batch_size
      )
      return agent.update(agent_state, batch)[1]

    return tuple(
      jax.tree.map(
        lambda s: jnp.zeros((len(r),) + s.shape, s.dtype),
        jax.eval_shape(lambda: first_update(agent)),
      )
      for agent, r in zip(agents, places.group_runs)
    )

  return Train(init=init, chunk=chunk, evaluate=evaluate, metrics_like=metrics_like, layout=places)


def seed_keys(config: TrainConfig) -> jax.Array:
  """Key of each seed: seed i of a run is seed `config.seed + i` of any other run."""
  return jnp.stack([jax.random.PRNGKey(config.seed + i) for i in range(config.seeds)])


def device_memory_bytes() -> int:
  """Memory of the default device (available host RAM for the CPU backend)."""
  stats = jax.devices()[0].memory_stats() or {}
  if "bytes_limit" in stats:
    return int(stats["bytes_limit"])
  return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")


def preflight(
  config: TrainConfig, env: envs.EpisodeEnv | None = None, agent_configs: int = 1
) -> None:
  """Validates the run and checks that its replay buffers fit the device; compiles nothing.

  Raises a one-line ValueError otherwise. `env` saves building the task again;
  `agent_configs` is how many agent configs train `config.seeds` seeds each.
  """
  validate(config)
  env = env or envs.make_env(config.env, config.episode_length)
  per_seed = replay.nbytes(config.buffer_size, env.observation_size, env.action_size)
  runs = config.seeds * agent_configs
  need, have = per_seed * runs, device_memory_bytes()
  if need > 0.8 * have:  # the rest of the run (networks, MJX, XLA workspace) needs room too
    fits = int(0.8 * have / runs / (per_seed / config.buffer_size))
    raise ValueError(
      f"replay buffers need {need / 2**30:.1f} GiB ({runs} runs x "
      f"{per_seed / 2**30:.2f} GiB) but {jax.devices()[0].device_kind} has "
      f"{have / 2**30:.1f} GiB; use --buffer-size {fits:,} or less, or fewer --seeds"
    )


class Programs(NamedTuple):
  """The compiled programs of a run."""

  chunk: Callable  # donates the state and metrics
  evaluate: Callable
  init: Callable | None  # None when compiled for a restored state


def compile_programs(fns: Train, state, last, keys: jax.Array | None = None) -> Programs:
  """Compiles the chunk, the evaluation and, given the seeds' keys, the init program.

  `state` may be abstract (`jax.eval_shape(fns.init, keys)`), so that nothing waits for
  the init. XLA compiles the programs at the same time, in threads (compilation releases
  the GIL): all hold the MJX physics, and the smaller compiles hide behind the chunk's.
  """
  step = jnp.asarray(0, jnp.int32)
  pool = concurrent.futures.ThreadPoolExecutor(3)
  try:
    chunk = pool.submit(
      lambda: jax.jit(fns.chunk, donate_argnums=(0, 1)).lower(state, last, step).compile()
    )
    evaluate = pool.submit(lambda: jax.jit(fns.evaluate).lower(state, step).compile())
    init = None if keys is None else pool.submit(lambda: jax.jit(fns.init).lower(keys).compile())
    return Programs(chunk.result(), evaluate.result(), None if init is None else init.result())
  finally:  # an interrupt (Ctrl-C) returns at once; the compiles it abandons run out
    pool.shutdown(wait=False, cancel_futures=True)


class NonFiniteError(RuntimeError):
  """A seed's loss or parameters became NaN/Inf; the last good checkpoint is intact."""


class Interrupted(Exception):
  """SIGINT/SIGTERM arrived; a checkpoint was written at `step`."""

  def __init__(self, signum: int, step: int):
    super().__init__(f"{signal.Signals(signum).name} at step {step}")
    self.signum, self.step = signum, step


class Run:
  """A run in progress: compiled programs, the state of all runs and the host's counters.

  Args:
    agent_config: the agent, e.g. `preset("snac")`, or several (e.g. sac and snac), each
      trained on `config.seeds` seeds in the same program.
    config: the run.
    logger: receives `start(schedule, first_step)`, `log(step, metrics, active_seeds)` at
      every logging point, `note(message)` and `finish(summary)`; e.g.
      `snac_jax.logging.RunLogger`. With several agent configs, one logger per config
      (or None).
    checkpointer: a `checkpoint.Checkpointer` of the whole program's state; with `resume`,
      the run continues from its latest checkpoint.
  """

  def __init__(
    self,
    agent_config: AgentConfig | Sequence[AgentConfig],
    config: TrainConfig,
    logger=None,
    checkpointer=None,
    resume: bool = False,
  ):
    self.start_time = time.perf_counter()
    self.agent_configs = _as_tuple(agent_config)
    self.fns = make_train(self.agent_configs, config)  # validates first, then checks memory
    self.config, self.sched = config, schedule(config)
    groups = len(self.agent_configs)
    loggers = logger if isinstance(logger, (list, tuple)) else [logger] * groups
    if len(loggers) != groups:
      raise ValueError(f"{len(loggers)} loggers for {groups} agent configs")
    self.loggers, self.checkpointer = [lg for lg in loggers], checkpointer
    self.runs = groups * config.seeds

    self.last = self.fns.metrics_like()
    self.host = {
      "step": 0,
      "episode_sum": [0.0] * self.runs,
      "episode_count": [0] * self.runs,
      "train_s": 0.0,
      "eval_s": 0.0,
      "dropped": [],
      "final_return": None,
    }
    keys = seed_keys(config)
    like = jax.eval_shape(self.fns.init, keys)
    if resume:
      if checkpointer is None or checkpointer.latest_step() is None:
        raise ValueError("nothing to resume: the run directory has no checkpoint")
      (self.state, self.last), self.host = checkpointer.restore((like, self.last))
      if self.host["step"] > self.sched.steps:
        raise ValueError(f"the run is at step {self.host['step']}, past --steps {self.sched.steps}")

    t = time.perf_counter()
    programs = compile_programs(self.fns, like, self.last, None if resume else keys)
    if not resume:
      self.state = programs.init(keys)
    self.chunk, self.evaluate = programs.chunk, programs.evaluate
    self.compile_s = time.perf_counter() - t
    for lg in self._loggers():
      lg.start(self.sched, self.host["step"])

  def _loggers(self):
    return [lg for lg in dict.fromkeys(self.loggers) if lg is not None]

  def _seeds(self, g: int) -> range:
    """Indices, among all runs, of agent config g's seeds."""
    return self.fns.layout.runs[g]

  def _updates(self, last) -> list[Metrics]:
    """Per agent config: its runs' rows of its group's update metrics, its own names only."""
    places, out = self.fns.layout, []
    for g, config in enumerate(self.agent_configs):
      k = next(k for k, group in enumerate(places.groups) if g in group)
      rows = slice(
        places.runs[g].start - places.group_runs[k].start,
        places.runs[g].stop - places.group_runs[k].start,
      )
      out.append(own_metrics({name: v[rows] for name, v in last[k].items()}, config))
    return out

  @property
  def active(self) -> list[int]:
    """Indices of the runs still reported (all but those dropped for NaN)."""
    return [i for i in range(self.runs) if i not in self.host["dropped"]]

  def save(self) -> None:
    """Checkpoints the current step (once: an interrupt right after a save adds none)."""
    if self.checkpointer is not None and self.checkpointer.latest_step() != self.host["step"]:
      self.checkpointer.save(self.host["step"], (self.state, self.last), self.host)

  def advance(self, until: int | None = None) -> None:
    """Trains to step `until` (default: the configured steps), chunk by chunk.

    Raises:
      NonFiniteError: a seed went NaN/Inf under `nan_policy="stop"`.
      Interrupted: SIGINT or SIGTERM; a checkpoint of the step reached was written.
    """
    until = self.sched.steps if until is None else until
    received, previous = [], {}

    def handler(signum, frame):
      del frame
      received.append(signum)
      signal.signal(signum, previous[signum])  # a second one is not deferred

    if threading.current_thread() is threading.main_thread():  # signals reach only it
      previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
      while self.host["step"] < until:
        self._chunk()
        if received:
          self.save()
          raise Interrupted(received[0], self.host["step"])
    finally:
      for s, h in previous.items():
        signal.signal(s, h)

  def _chunk(self) -> None:
    host, sched, first = self.host, self.sched, self.host["step"]
    t = time.perf_counter()
    state, last, out = self.chunk(self.state, self.last, jnp.asarray(first, jnp.int32))
    out = jax.device_get(out)
    host["train_s"] += time.perf_counter() - t
    step = first + sched.chunk_steps
    self.state, self.last = None, None  # donated; a non-finite stop leaves only checkpoints
    self._check_finite(out["finite"], step)
    self.state, self.last = state, last
    host["step"] = step
    host["episode_sum"] = (np.asarray(host["episode_sum"]) + out["return_sum"]).tolist()
    host["episode_count"] = (np.asarray(host["episode_count"]) + out["count"]).tolist()

    per_run = {}  # metrics with one entry per run
    updates = [{} for _ in self.agent_configs]
    if step % sched.log_every == 0 or step == sched.steps:
      if step - self.config.num_envs >= self.config.warmup:  # the last iteration learned
        updates = self._updates(jax.device_get(last))
      count = np.asarray(host["episode_count"], np.float64)
      if count[self.active].min() > 0:
        per_run["train/episode_return"] = np.asarray(host["episode_sum"]) / np.maximum(count, 1)
        host["episode_sum"] = [0.0] * self.runs
        host["episode_count"] = [0] * self.runs
    if step % sched.eval_every == 0 or step == sched.steps:
      t = time.perf_counter()
      evaluation = jax.device_get(self.evaluate(self.state, jnp.asarray(step, jnp.int32)))
      host["eval_s"] += time.perf_counter() - t
      host["final_return"] = np.asarray(evaluation["eval/return"]).tolist()
      per_run |= evaluation
    for g, logger in enumerate(self.loggers):
      seeds = self._seeds(g)
      metrics = dict(updates[g]) | {
        k: np.asarray(v)[seeds.start : seeds.stop] for k, v in per_run.items()
      }
      if logger is not None and metrics:
        logger.log(step, metrics, [i - seeds.start for i in self.active if i in seeds])
    if (sched.checkpoint_every and step % sched.checkpoint_every == 0) or step == sched.steps:
      self.save()

  def _check_finite(self, finite: dict, step: int) -> None:
    """Stops (or drops the seed) when any quantity of an active run is not finite."""
    for i in self.active:
      rank = lambda name: (not name.startswith("params/"), not name.startswith("loss/"), name)
      bad = sorted((name for name, ok in finite.items() if not np.asarray(ok)[i]), key=rank)
      if not bad:
        continue
      g = next(g for g in range(len(self.agent_configs)) if i in self._seeds(g))
      index = i - self._seeds(g).start
      who = "" if len(self.agent_configs) == 1 else f"agent config {g}, "
      message = (
        f"{who}seed {self.config.seed + index} (index {index}) became non-finite "
        f"by step {step}: {', '.join(bad[:4])}{' ...' if len(bad) > 4 else ''}"
      )
      if self.config.nan_policy == "stop":
        kept = None if self.checkpointer is None else self.checkpointer.latest_step()
        raise NonFiniteError(f"{message}; last good checkpoint: step {kept}")
      self.host["dropped"].append(i)
      if self.loggers[g] is not None:
        self.loggers[g].note(f"{message}; seed dropped")
    if any(not set(self._seeds(g)) & set(self.active) for g in range(len(self.agent_configs))):
      raise NonFiniteError(
        f"every seed of an agent config was dropped for non-finite values by step {step}"
      )

  def summaries(self) -> list[dict]:
    """Per agent config: final evaluation return per seed (None if dropped), timings and
    throughput (`env_steps_per_s_total` counts every run of the program)."""
    steps, run_s = self.host["step"], self.host["train_s"] + self.host["eval_s"]
    out = []
    for g in range(len(self.agent_configs)):
      active = [i for i in self._seeds(g) if i in self.active]
      returns = np.asarray(self.host["final_return"], np.float64)[active]
      out.append(
        {
          "final_return": [
            self.host["final_return"][i] if i in active else None for i in self._seeds(g)
          ],
          "seeds": [self.config.seed + i for i in range(self.config.seeds)],
          "return_mean": float(returns.mean()),
          "return_std": float(returns.std()),
          "steps": steps,
          "wall_clock_s": time.perf_counter() - self.start_time,
          "compile_s": self.compile_s,
          "train_s": self.host["train_s"],
          "eval_s": self.host["eval_s"],
          "env_steps_per_s_per_seed": steps / run_s,
          "env_steps_per_s_total": steps * self.runs / run_s,
          "train_env_steps_per_s_per_seed": steps / self.host["train_s"],
          "device": jax.devices()[0].device_kind,
        }
      )
    return out

  def summary(self) -> dict:
    """The summary of a run of one agent config (see `summaries`)."""
    if len(self.agent_configs) != 1:
      raise ValueError("this run trains several agent configs: use summaries()")
    return self.summaries()[0]

  def finish(self) -> list[dict]:
    """Hands each logger its config's summary; returns `summaries()`."""
    summaries = self.summaries()
    for logger, summary in zip(self.loggers, summaries):
      if logger is not None:
        logger.finish(summary)
    return summaries


def train(
  agent_config: AgentConfig | Sequence[AgentConfig],
  config: TrainConfig,
  logger=None,
  checkpointer=None,
  resume: bool = False,
) -> dict | list[dict]:
  """Runs `config.seeds` seeds of each agent config to `config.steps`, in one program.

  Args:
    agent_config: the agent, e.g. `preset("snac")`, or a sequence of them.
    config: the run.
    logger: optional sink for metrics (see `Run`), e.g. `snac_jax.logging.RunLogger`;
      one per agent config when there are several.
    checkpointer: optional `checkpoint.Checkpointer`.
    resume: continue from the checkpointer's latest checkpoint.

  Returns:
    Summary dict (a list of them, one per agent config, for a sequence): final
    evaluation return per seed, mean, std, timings, throughput.
  """
  run = Run(agent_config, config, logger, checkpointer, resume)
  run.advance()
  summaries = run.finish()
  return summaries[0] if isinstance(agent_config, AgentConfig) else summaries
