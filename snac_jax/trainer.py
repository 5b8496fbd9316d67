"""The device program: every seed of every agent config in one compiled program.

`make_train` builds pure functions over a `TrainState` whose leaves carry a leading run
axis (one `lax.scan` over iterations, each stage vmapped over runs); `snac_jax.run` is
the host loop around them, which sees only chunk boundaries.
"""

import concurrent.futures
import os
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
from flax import struct
from jax.sharding import NamedSharding, PartitionSpec

from snac_jax import envs, replay
from snac_jax.agents import make_agent
from snac_jax.config import (
  AgentConfig,
  TrainConfig,
  as_configs,
  padded_fields,
  schedule,
  shape_key,
)
from snac_jax.config import validate_train as validate
from snac_jax.evaluation import make_evaluate
from snac_jax.networks import NetState
from snac_jax.types import Metrics


class Layout(NamedTuple):
  """Where each agent config's runs are among all runs of a program.

  Configs that differ only in per-run data and critic count (`shape_key`: sac, snac and
  snac_one), and with `TrainConfig.pad_depths` in depth too (the snac_2 variants and
  snac_4 with them), are one agent, a group, whose update is vmapped over all their runs;
  configs of other shapes (algorithm, width, static settings) form groups of their own.
  Runs are ordered seed by seed: for each seed, one run of every config, group by group
  (and within a group in given order); a group's states order its runs the same way. So
  the runs of any block of seeds are contiguous in every array: the block a device holds
  (`snac_jax.sharding`), whatever the number of devices.
  """

  groups: tuple[tuple[int, ...], ...]  # config indices of each group
  runs: tuple[range, ...]  # per config: its run indices (seed s is runs[c][s])
  group_runs: tuple[tuple[int, ...], ...]  # per group: its runs' indices, in its states' order
  slots: tuple[range, ...]  # per group: the positions of its configs within each seed's runs


def layout(configs: Sequence[AgentConfig], seeds: int, padded: tuple[str, ...]) -> Layout:
  """Groups `configs` by shape (in order of first appearance; `padded`: the shape fields
  in which one agent's configs may differ, a program's `padded_fields`) and places their
  runs."""
  key_of = lambda c: shape_key(c, padded)
  keys = list(dict.fromkeys(key_of(c) for c in configs))
  groups = tuple(tuple(i for i, c in enumerate(configs) if key_of(c) == key) for key in keys)
  order, n = [i for group in groups for i in group], len(configs)
  runs = tuple(range(order.index(i), seeds * n, n) for i in range(len(configs)))
  slots, start = [], 0
  for g in groups:
    slots.append(range(start, start + len(g)))
    start += len(g)
  group_runs = tuple(tuple(s * n + p for s in range(seeds) for p in slot) for slot in slots)
  return Layout(groups, runs, group_runs, tuple(slots))


@struct.dataclass
class TrainState:
  """Every run of a program: `runs = len(agent configs) * seeds`, placed by `Layout`.

  `agents[k]` holds the runs of group k (leading axis: its runs); every other field has a
  leading axis of all runs.
  """

  agents: tuple  # one agent state per group (SAC's, TD3's, ...)
  replay: replay.ReplayState
  env: envs.EnvState  # (runs, num_envs) environments
  key: jax.Array
  eval_key: jax.Array  # folded with the step at each evaluation; never used for training


class Train(NamedTuple):
  """Pure functions over the state of all runs; `jax.jit` them (the host loop does)."""

  init: Callable[[jax.Array], TrainState]  # seeds' keys -> state
  # (state, metrics, first_step, log) -> (state, metrics, out): with `log` (a traced bool)
  # the last update of the chunk's last iteration computes the update metrics of each
  # group, else `metrics` passes through; out = {"learned": whether that last iteration
  # learned, per run: completed episodes' "return_sum" and "count", "finite" flags}
  chunk: Callable
  evaluate: Callable[[TrainState, jax.Array], Metrics]  # (state, step) -> per-run metrics
  metrics_like: Callable[[], tuple[Metrics, ...]]  # zeros shaped as `chunk`'s metrics
  layout: Layout


def make_train(agent_config: AgentConfig | Sequence[AgentConfig], config: TrainConfig) -> Train:
  """Builds the training functions of a run (validating both configs).

  With several agent configs (e.g. sac and snac) every one trains `config.seeds` seeds in
  the same program, from the same seed keys as when trained alone; the environments of all
  runs step as one batch, and the updates of each group of configs (`Layout`) are one
  vmapped update over all its runs.
  """
  validate(config)
  configs = as_configs(agent_config)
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
  places = layout(configs, seeds, padded_fields(config))
  agents = [make_agent([configs[i] for i in g], obs_size, action_size) for g in places.groups]
  per_seed = lambda x: x.reshape((seeds, len(configs)) + x.shape[1:])

  def runs(tree, g):
    """Group g's runs of arrays over all runs (seed by seed: a slice of each seed's)."""
    slot = places.slots[g]
    return jax.tree.map(
      lambda x: per_seed(x)[:, slot.start : slot.stop].reshape((-1,) + x.shape[1:]), tree
    )

  def merge(arrays):
    """One array over all runs from one per group (the inverse of `runs`)."""
    pieces = [x.reshape((seeds, -1) + x.shape[1:]) for x in arrays]
    return jnp.concatenate(pieces, 1).reshape((-1,) + arrays[0].shape[1:])

  def init(keys):
    key_agent, key_env, key_train, key_eval = jax.vmap(seed_streams)(keys)
    env_state = jax.vmap(lambda k: jax.vmap(env.reset)(jax.random.split(k, n)))(key_env)
    repeat = lambda tree, m: jax.tree.map(lambda x: jnp.repeat(x, m, axis=0), tree)
    return TrainState(
      agents=tuple(
        jax.vmap(agent.init)(repeat(key_agent, len(g)), jnp.tile(jnp.arange(len(g)), seeds))
        for agent, g in zip(agents, places.groups)
      ),
      replay=jax.vmap(
        lambda _: replay.init(config.buffer_size, obs_size, action_size, n, config.episode_length)
      )(jnp.arange(seeds * len(configs))),
      env=repeat(env_state, len(configs)),
      key=repeat(key_train, len(configs)),
      eval_key=repeat(key_eval, len(configs)),
    )

  def act(agent_states, obs, keys, deterministic=False):
    """Actions of every run, each from its own group's actor."""
    return merge(
      [
        jax.vmap(lambda s, o, k: agent.act(s, o, k, deterministic=deterministic))(
          state, runs(obs, g), None if keys is None else runs(keys, g)
        )
        for g, (agent, state) in enumerate(zip(agents, agent_states))
      ]
    )

  evaluate_runs = make_evaluate(
    eval_env, lambda agent_states, obs: act(agent_states, obs, None, True), config.eval_episodes
  )

  def updates(agent, agent_state, batches, with_metrics):
    """The updates of one iteration. Only with `with_metrics` does the last one keep its
    metrics; every other update's metrics (diagnostics included) XLA drops unused."""
    if not with_metrics:
      return jax.lax.scan(lambda s, b: (agent.update(s, b)[0], None), agent_state, batches)[0]
    if n_updates > 1:
      agent_state, _ = jax.lax.scan(
        lambda s, b: (agent.update(s, b)[0], None),
        agent_state,
        jax.tree.map(lambda x: x[:-1], batches),
      )
    return agent.update(agent_state, jax.tree.map(lambda x: x[-1], batches))

  def iteration(carry, inputs):
    state, last = carry
    step, log = inputs
    split = jax.vmap(lambda k: jax.random.split(k, 4))(state.key)
    key, key_act, key_random, key_sample = (split[:, i] for i in range(4))
    policy = act(state.agents, state.env.obs, key_act)
    uniform = jax.vmap(lambda k: jax.random.uniform(k, policy.shape[1:], minval=-1.0, maxval=1.0))(
      key_random
    )
    action = jnp.where(step < config.warmup, uniform, policy)
    env_state, transition = env.step_batch(state.env, action)
    buffer = jax.vmap(replay.add)(state.replay, transition, env_state.truncated)

    def learn(agent_states, with_metrics):
      batches = jax.vmap(lambda b, k: replay.sample_many(b, k, n_updates, config.batch_size))(
        buffer, key_sample
      )
      learned = [
        jax.vmap(lambda s, b: updates(agent, s, b, with_metrics))(agent_state, runs(batches, g))
        for g, (agent, agent_state) in enumerate(zip(agents, agent_states))
      ]
      return tuple(zip(*learned)) if with_metrics else (tuple(learned), last)

    # `step` and `log` are shared by all runs (not vmapped), so this stays a real branch:
    # no updates in the warm-up, updates with metrics where logged, else without.
    branch = jnp.where(step < config.warmup, 0, jnp.where(log, 2, 1))
    agent_states, last = jax.lax.switch(
      branch,
      (lambda a: (a, last), lambda a: learn(a, False), lambda a: learn(a, True)),
      state.agents,
    )
    episodes = (jnp.sum(env_state.completed_return, -1), jnp.sum(env_state.episode_done, -1))
    state = state.replace(agents=agent_states, replay=buffer, env=env_state, key=key)
    return (state, last), episodes

  def finite(tree):
    """Per run: every entry of every leaf is finite."""
    flags = [jnp.all(jnp.isfinite(x).reshape(x.shape[0], -1), -1) for x in jax.tree.leaves(tree)]
    return jnp.all(jnp.stack(flags), 0)

  def healthy(agent_state):
    """Per run, for each network of an agent state (by field name) and each float array
    beside them (e.g. SAC's log α): whether it is finite."""
    out = {}
    for name in agent_state.__dataclass_fields__:
      value = getattr(agent_state, name)
      if isinstance(value, NetState):
        out[f"params/{name}"] = finite(value.params)
      elif isinstance(value, jax.Array) and jnp.issubdtype(value.dtype, jnp.floating):
        out[name] = finite(value)
    return out

  def per_run(trees, names):
    """Flags of every group's runs in one array per name (true where a group lacks it)."""
    return {
      name: merge(
        [
          tree[name] if name in tree else jnp.ones((len(r),), bool)
          for tree, r in zip(trees, places.group_runs)
        ]
      )
      for name in names
    }

  def chunk(state, last, first_step, log):
    steps = first_step + n * jnp.arange(sched.chunk_iterations, dtype=jnp.int32)
    logs = log & (jnp.arange(sched.chunk_iterations) == sched.chunk_iterations - 1)
    (state, last), (returns, counts) = jax.lax.scan(iteration, (state, last), (steps, logs))
    states = [healthy(agent_state) for agent_state in state.agents]
    health = per_run(states, sorted(set().union(*states)))
    health |= {"env/obs": finite(state.env.obs), "train/episode_return": finite(returns.T)}
    metrics = [{k: jnp.isfinite(v) for k, v in m.items()} for m in last]
    health |= per_run(metrics, sorted(set().union(*metrics)))
    out = {"learned": steps[-1] >= config.warmup, "return_sum": jnp.sum(returns, 0)}
    return state, last, out | {"count": jnp.sum(counts, 0), "finite": health}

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


class SeedStreams(NamedTuple):
  """The keys a run draws from its seed key, one per use."""

  agent: jax.Array
  env: jax.Array
  train: jax.Array
  eval: jax.Array


def seed_streams(seed_key: jax.Array) -> SeedStreams:
  """The agent, environment, training and evaluation keys of seed key `seed_key`."""
  return SeedStreams(*jax.random.split(seed_key, len(SeedStreams._fields)))


def evaluation_key(seed_key: jax.Array, step) -> jax.Array:
  """The key a run of seed key `seed_key` evaluates with at `step` (its resets): what
  `init` keeps as `eval_key`, folded with the step."""
  return jax.random.fold_in(seed_streams(seed_key).eval, step)


def seed_keys(config: TrainConfig) -> jax.Array:
  """Key of each seed: seed i of a run is seed `config.seed + i` of any other run."""
  return jnp.stack([jax.random.PRNGKey(config.seed + i) for i in range(config.seeds)])


def device_count(config: TrainConfig, available: int | None = None) -> int:
  """The devices a run uses: `config.devices`, or by default the most of the available
  ones that its seeds divide over (all of them in a multi-host program). A one-line
  ValueError when the count cannot work."""
  available = jax.device_count() if available is None else available
  fits = [n for n in range(1, available + 1) if config.seeds % n == 0]
  if config.devices is None:
    if jax.process_count() > 1 and config.seeds % available:  # each process needs seeds
      raise ValueError(multi_host_message(available))
    return fits[-1]
  if config.devices > available:
    raise ValueError(
      f"devices is {config.devices}, but JAX sees {available} here; --devices "
      f"{', '.join(map(str, fits))} work here"
    )
  if config.seeds % config.devices:
    raise ValueError(
      f"{config.seeds} seeds do not divide over {config.devices} devices (each device "
      f"trains the same number of seeds of every config); --devices "
      f"{', '.join(map(str, fits))} work here"
    )
  return config.devices


def multi_host_message(available: int) -> str:
  return (
    f"a multi-host program trains on all its {available} devices, the same number of "
    f"seeds on each: --seeds a multiple of {available}, --devices {available} or unset"
  )


def device_memory_bytes() -> int:
  """Memory of the default device (available host RAM for the CPU backend)."""
  stats = jax.local_devices()[0].memory_stats() or {}
  if "bytes_limit" in stats:
    return int(stats["bytes_limit"])
  return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")


def replay_bytes(config: TrainConfig, env: envs.EpisodeEnv | None = None) -> int:
  """Bytes of one seed's replay buffer."""
  env = env or envs.make_env(config.env, config.episode_length)
  return replay.nbytes(
    config.buffer_size,
    env.observation_size,
    env.action_size,
    config.num_envs,
    config.episode_length,
  )


def preflight(
  config: TrainConfig, env: envs.EpisodeEnv | None = None, agent_configs: int = 1
) -> None:
  """Validates the run and checks that its replay buffers fit each device; compiles nothing.

  Raises a one-line ValueError otherwise. `env` saves building the task again;
  `agent_configs` is how many agent configs train `config.seeds` seeds each.
  """
  validate(config)
  per_seed = replay_bytes(config, env)
  devices = device_count(config)
  runs = config.seeds // devices * agent_configs  # per device
  need, have = per_seed * runs, device_memory_bytes()
  room = 0.9 * have  # for the rest: 10 humanoid runs used 60 MB beyond their buffers (H100)
  if need > room:
    fits = int(room / runs / (per_seed / config.buffer_size))
    gpu = jax.devices()[0].platform == "gpu"
    raise ValueError(
      f"replay buffers need {need / 2**30:.1f} GiB ({runs} runs "
      f"{'' if devices == 1 else 'per device '}x "
      f"{per_seed / 2**30:.2f} GiB) but {jax.devices()[0].device_kind} has "
      f"{have / 2**30:.1f} GiB; use --buffer-size {fits} or less, or fewer --seeds"
      + (" (or give JAX more of the GPU: XLA_PYTHON_CLIENT_MEM_FRACTION=.95)" if gpu else "")
    )


class Programs(NamedTuple):
  """The compiled programs of a run."""

  chunk: Callable  # donates the state and metrics
  evaluate: Callable
  init: Callable | None  # None when compiled for a restored state


def compile_programs(
  fns: Train, state, last, keys: jax.Array | None = None, runs: NamedSharding | None = None
) -> Programs:
  """Compiles the chunk, the evaluation and, given the seeds' keys, the init program.

  `state` may be abstract (`jax.eval_shape(fns.init, keys)`), so that nothing waits for
  the init. XLA compiles the programs at the same time, in threads (compilation releases
  the GIL): all hold the MJX physics, and the smaller compiles hide behind the chunk's.
  `runs`, the sharding of the run axis (`snac_jax.sharding`), pins every state array to it
  (XLA would replicate the zero-size ones) and replicates the small per-run outputs of the
  chunk and the evaluation (so every process can read them).
  """
  step, log = jnp.asarray(0, jnp.int32), jnp.asarray(True)
  out = {} if runs is None else {"out_shardings": runs}
  chunk_out = {} if runs is None else {"out_shardings": (runs, runs, replicated(runs))}
  eval_out = {} if runs is None else {"out_shardings": replicated(runs)}
  pool = concurrent.futures.ThreadPoolExecutor(3)
  try:
    chunk = pool.submit(
      lambda: (
        jax.jit(fns.chunk, donate_argnums=(0, 1), **chunk_out)
        .lower(state, last, step, log)
        .compile()
      )
    )
    evaluate = pool.submit(lambda: jax.jit(fns.evaluate, **eval_out).lower(state, step).compile())
    init = (
      None if keys is None else pool.submit(lambda: jax.jit(fns.init, **out).lower(keys).compile())
    )
    return Programs(chunk.result(), evaluate.result(), None if init is None else init.result())
  finally:  # an interrupt (Ctrl-C) returns at once; the compiles it abandons run out
    pool.shutdown(wait=False, cancel_futures=True)


def replicated(sharding: NamedSharding) -> NamedSharding:
  """Every device of `sharding`'s mesh holds the whole array."""
  return NamedSharding(sharding.mesh, PartitionSpec())
