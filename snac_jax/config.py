"""Configuration: the agent (`AgentConfig`) and the training run (`TrainConfig`), each a
frozen dataclass saved with every run, with their validation and derived sizes."""

import dataclasses
import math
import numbers
from collections.abc import Sequence
from typing import NamedTuple

from flax import struct

# Loss families: SAC's stochastic actor; TD3's and DDPG's deterministic one.
ALGOS = ("sac", "td3", "ddpg")
LIPSCHITZ_SCHEDULES = ("constant", "linear", "cosine")
# Brax tasks on MJX (`snac_jax.envs` builds them).
ENV_NAMES = (
  "hopper",
  "walker2d",
  "halfcheetah",
  "ant",
  "humanoid",
  "inverted_pendulum",
  "inverted_double_pendulum",
)
# The tasks whose MJX solver settings `TrainConfig.fast_solver` changes (`snac_jax.envs`);
# every other task steps with Brax's own in every version.
FAST_SOLVER_ENVS = ("halfcheetah", "walker2d")


@struct.dataclass
class AgentConfig:
  """Everything that defines an agent; saved with each run.

  The fields of `RUN_DATA` are per-run data in the agent state (which layers are
  normalised and their Lipschitz constant, learning rates, γ, τ, α and its tuning, TD3's
  noises and delay): configs that differ only in them are one agent with one compiled
  update, vmapped over all their runs; so are configs that differ in those of `PADDED`
  (held at the largest value, the rest masked; depths only with `TrainConfig.pad_depths`,
  `padded_fields`). The others are shape (sizes and
  switches): configs that differ there are separate agents (`shape_key`). The agent
  reads every field on the host when it is built; the per-run values reach the update in
  its state, not through this config: as a pytree it has no leaves (every field static).
  """

  # Loss family, one of `ALGOS`: "sac" (SAC, SNAC), "td3" or "ddpg".
  algo: str = struct.field(pytree_node=False, default="sac")
  # Number of width->width hidden layers; the networks have hidden_layers + 2 linear layers.
  hidden_layers: int = struct.field(pytree_node=False, default=1)
  # Units of every hidden layer (and of the input layer's output).
  width: int = struct.field(pytree_node=False, default=256)
  # Python indices into the linear layers that get spectral norm (-1 = output layer; for
  # the actor that is both the mean and the log-std head), for actor and critics alike...
  sn_layers: tuple[int, ...] = struct.field(pytree_node=False, default=())
  # ... unless these name the actor's or the critics' own (None: `sn_layers`).
  actor_sn_layers: tuple[int, ...] | None = struct.field(pytree_node=False, default=None)
  critic_sn_layers: tuple[int, ...] | None = struct.field(pytree_node=False, default=None)
  # Normalised layers use c·W/σ(W): c starts at `lipschitz` and moves to `lipschitz_final`
  # (None: stays) over the first `lipschitz_steps` gradient updates, as `lipschitz_schedule`
  # (one of `LIPSCHITZ_SCHEDULES`) says; the paper's SNAC is c = 1 throughout.
  lipschitz: float = struct.field(pytree_node=False, default=1.0)
  lipschitz_final: float | None = struct.field(pytree_node=False, default=None)
  lipschitz_schedule: str = struct.field(pytree_node=False, default="constant")
  lipschitz_steps: int = struct.field(pytree_node=False, default=1_000_000)
  # Power-iteration steps per normalised-layer pass (the paper: one per gradient update).
  sn_power_steps: int = struct.field(pytree_node=False, default=1)
  # 2: clipped double-Q (min of two target critics); 1: the critic's own value (SNAC_One,
  # DDPG).
  n_critics: int = struct.field(pytree_node=False, default=2)
  # SAC: learn α by dual descent towards `target_entropy`; the paper keeps α fixed at 0.2.
  autotune_alpha: bool = struct.field(pytree_node=False, default=False)
  # Adam learning rates.
  actor_lr: float = struct.field(pytree_node=False, default=3e-4)
  critic_lr: float = struct.field(pytree_node=False, default=3e-4)
  alpha_lr: float = struct.field(pytree_node=False, default=3e-4)
  # Discount γ and Polyak rate τ of the target networks (updated every step).
  gamma: float = struct.field(pytree_node=False, default=0.99)
  tau: float = struct.field(pytree_node=False, default=0.005)
  # SAC: entropy temperature α (fixed, or the starting value when auto-tuned).
  init_alpha: float = struct.field(pytree_node=False, default=0.2)
  # SAC: entropy target when auto-tuning; None means -|A| (the original SAC choice).
  target_entropy: float | None = struct.field(pytree_node=False, default=None)
  # SAC: clip range of the actor's log standard deviation (as in the original SAC code).
  log_std_min: float = struct.field(pytree_node=False, default=-20.0)
  log_std_max: float = struct.field(pytree_node=False, default=2.0)
  # TD3/DDPG: std of the target policy's smoothing noise and its clip (TD3: 0.2 and 0.5;
  # DDPG: none), actor and target updates every `policy_delay` critic updates (TD3: 2),
  # std of the Gaussian exploration noise on the deterministic action.
  policy_noise: float = struct.field(pytree_node=False, default=0.2)
  noise_clip: float = struct.field(pytree_node=False, default=0.5)
  policy_delay: int = struct.field(pytree_node=False, default=2)
  exploration_noise: float = struct.field(pytree_node=False, default=0.1)

  def to_dict(self) -> dict:
    """Plain JSON-ready dict of every field."""
    d = dataclasses.asdict(self)
    for name in _LAYER_LISTS:
      d[name] = None if d[name] is None else list(d[name])
    return d

  @classmethod
  def from_dict(cls, d: dict) -> "AgentConfig":
    """Inverse of `to_dict` (a dict from before a field existed gets its default)."""
    d = dict(d)
    for name in _LAYER_LISTS:
      if d.get(name) is not None:
        d[name] = tuple(d[name])
    return validate(cls(**d))


def as_configs(agent_config) -> tuple[AgentConfig, ...]:
  """An AgentConfig, or a sequence of them, as a tuple; a one-line TypeError otherwise."""
  if isinstance(agent_config, AgentConfig):
    return (agent_config,)
  sequence = isinstance(agent_config, Sequence) and not isinstance(agent_config, str)
  configs = tuple(agent_config) if sequence else None
  if configs is None or not all(isinstance(c, AgentConfig) for c in configs):
    raise TypeError(
      "the agent config must be an AgentConfig or a sequence of them (preset(name) makes one), "
      f"got {agent_config!r:.80}"
    )
  return configs


_LAYER_LISTS = ("sn_layers", "actor_sn_layers", "critic_sn_layers")
# Fields the agent holds as per-run data in its state (the rest are static shape).
RUN_DATA = (
  *_LAYER_LISTS,
  "lipschitz",
  "lipschitz_final",
  "lipschitz_schedule",
  "lipschitz_steps",
  "actor_lr",
  "critic_lr",
  "alpha_lr",
  "gamma",
  "tau",
  "init_alpha",
  "autotune_alpha",
  "target_entropy",
  "policy_noise",
  "noise_clip",
  "policy_delay",
  "exploration_noise",
)


# Shape fields in which the configs of one agent may differ all the same: the agent is
# built at their largest value and each config's state masks what it lacks (snac_one's
# absent second critic, the hidden layers sac has and snac_4 has more of: they pass their
# input by), so its numbers are those of the config trained alone. A program pads depths
# only with `TrainConfig.pad_depths` (`padded_fields`).
PADDED = ("n_critics", "hidden_layers")


def shape_key(cfg: AgentConfig, padded: tuple[str, ...] = PADDED) -> tuple:
  """What configs trained as one agent must share: every field but those of `RUN_DATA`
  and `padded`."""
  return tuple(
    (f.name, getattr(cfg, f.name))
    for f in dataclasses.fields(cfg)
    if f.name not in RUN_DATA + padded
  )


def num_linear_layers(cfg: AgentConfig) -> int:
  """Linear layers of each network: input, hidden_layers hidden ones, output."""
  return cfg.hidden_layers + 2


def _positions(cfg: AgentConfig, layers: tuple[int, ...]) -> frozenset[int]:
  n = num_linear_layers(cfg)
  return frozenset(i % n for i in layers)


def actor_positions(cfg: AgentConfig) -> frozenset[int]:
  """Non-negative positions of the actor's normalised layers (validated config)."""
  return _positions(cfg, cfg.sn_layers if cfg.actor_sn_layers is None else cfg.actor_sn_layers)


def critic_positions(cfg: AgentConfig) -> frozenset[int]:
  """Non-negative positions of each critic's normalised layers (validated config)."""
  return _positions(cfg, cfg.sn_layers if cfg.critic_sn_layers is None else cfg.critic_sn_layers)


# The number fields, each with whether it may be None instead (its default is None).
_FLOATS = {
  f.name: f.default is None
  for f in dataclasses.fields(AgentConfig)
  if f.type in (float, float | None)
}


def _integer(value) -> bool:
  """An int, not a bool."""
  return isinstance(value, int) and not isinstance(value, bool)


def _finite(value) -> bool:
  """A real number (not a bool) that is neither infinite nor NaN."""
  return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


class AsWritten(ValueError):
  """A one-line ValueError whose field names are as the user wrote them (in a preset's
  [...] or a saved config.json), not flags: the CLI does not rewrite them as flags."""


_DEFAULTS = {f.name: f.default for f in dataclasses.fields(AgentConfig)}
# Fields only some configs read, each with which: one that differs from its default in a
# config that never reads it is a mistake (snac[policy_delay=3]), not a setting.
_READ_BY = {
  **dict.fromkeys(
    ("init_alpha", "autotune_alpha", "log_std_min", "log_std_max"),
    ("by algo 'sac' (α and the log std are SAC's)", lambda cfg: cfg.algo == "sac"),
  ),
  **dict.fromkeys(
    ("alpha_lr", "target_entropy"),
    ("with autotune_alpha=True (α is fixed otherwise)", lambda cfg: cfg.autotune_alpha),
  ),
  **dict.fromkeys(
    ("policy_noise", "noise_clip", "policy_delay", "exploration_noise"),
    ("by algos 'td3' and 'ddpg' (the deterministic actor's)", lambda cfg: cfg.algo != "sac"),
  ),
  "lipschitz_steps": (
    "with lipschitz_schedule linear or cosine (constant never moves c)",
    lambda cfg: cfg.lipschitz_schedule != "constant",
  ),
}


def validate(cfg: AgentConfig) -> AgentConfig:
  """Raises a one-line ValueError for a configuration that cannot be built."""
  if cfg.algo not in ALGOS:
    raise ValueError(f"unknown algo {cfg.algo!r}; valid: {', '.join(ALGOS)}")
  for name, optional in _FLOATS.items():
    value = getattr(cfg, name)
    if not (_finite(value) or (optional and value is None)):
      kind = "a finite number or None" if optional else "a finite number"
      raise ValueError(f"{name} must be {kind}, got {value!r}")
  if not isinstance(cfg.autotune_alpha, bool):
    raise ValueError(f"autotune_alpha must be True or False, got {cfg.autotune_alpha!r}")
  for name in ("hidden_layers", "width", "sn_power_steps", "lipschitz_steps", "policy_delay"):
    value = getattr(cfg, name)
    if not _integer(value) or value <= 0:
      raise ValueError(f"{name} must be a positive integer, got {value!r}")
  if cfg.n_critics not in (1, 2):
    raise ValueError(f"n_critics must be 1 or 2, got {cfg.n_critics!r}")
  n = num_linear_layers(cfg)
  for name in _LAYER_LISTS:
    layers = getattr(cfg, name)
    if not (isinstance(layers, tuple) or (layers is None and name != "sn_layers")):
      raise ValueError(f"{name} must be a tuple of layer indices, got {layers!r}")
    for i in layers or ():
      if not _integer(i):
        raise ValueError(f"{name} index {i!r} must be a Python int")
      if not -n <= i < n:
        raise ValueError(
          f"{name} index {i!r} is outside the network: with hidden_layers="
          f"{cfg.hidden_layers} there are {n} linear layers, valid indices {-n}..{n - 1}"
        )
    if layers is not None and len(_positions(cfg, layers)) != len(layers):
      raise ValueError(f"{name} {layers} names the same layer twice")
  for name in ("actor_lr", "critic_lr", "alpha_lr", "init_alpha", "lipschitz"):
    if not getattr(cfg, name) > 0:
      raise ValueError(f"{name} must be positive, got {getattr(cfg, name)!r}")
  if cfg.lipschitz_final is not None and not cfg.lipschitz_final > 0:
    raise ValueError(f"lipschitz_final must be positive, got {cfg.lipschitz_final!r}")
  if cfg.lipschitz_schedule not in LIPSCHITZ_SCHEDULES:
    raise ValueError(
      f"unknown lipschitz_schedule {cfg.lipschitz_schedule!r}; valid: "
      f"{', '.join(LIPSCHITZ_SCHEDULES)}"
    )
  if cfg.lipschitz_schedule == "constant" and cfg.lipschitz_final is not None:
    raise ValueError(
      f"lipschitz_final {cfg.lipschitz_final} needs lipschitz_schedule linear or cosine "
      "(constant never moves c)"
    )
  if cfg.lipschitz_schedule != "constant" and cfg.lipschitz_final is None:
    raise ValueError(
      f"lipschitz_schedule {cfg.lipschitz_schedule} needs lipschitz_final (the c it moves to)"
    )
  for name in ("policy_noise", "noise_clip", "exploration_noise"):
    if not getattr(cfg, name) >= 0:
      raise ValueError(f"{name} must be non-negative, got {getattr(cfg, name)!r}")
  if not 0 <= cfg.gamma <= 1:
    raise ValueError(f"gamma must be in [0, 1], got {cfg.gamma!r}")
  if not 0 < cfg.tau <= 1:
    raise ValueError(f"tau must be in (0, 1], got {cfg.tau!r}")
  if not cfg.log_std_min < cfg.log_std_max:
    raise ValueError("log_std_min must be below log_std_max")
  for name, (readers, reads) in _READ_BY.items():
    if getattr(cfg, name) != _DEFAULTS[name] and not reads(cfg):
      raise ValueError(
        f"{name}={getattr(cfg, name)!r} is never read here: it is read only {readers}"
      )
  ddpg = (cfg.n_critics, cfg.policy_noise, cfg.noise_clip, cfg.policy_delay) == (1, 0, 0, 1)
  if cfg.algo == "ddpg" and not ddpg:
    raise ValueError(
      "algo 'ddpg' has one critic, no target smoothing and no delay: n_critics=1, "
      "policy_noise=0, noise_clip=0, policy_delay=1 (preset('ddpg') sets them; with two "
      "critics or smoothing it is algo 'td3')"
    )
  return cfg


# The `TrainConfig` fields a resumed run may change; every other field and the agent
# configs are the run's identity, fixed once it has a checkpoint.
RESUMABLE = ("steps", "checkpoint_every", "keep", "nan_policy", "devices")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
  """A training run; every field is saved in the run's `config.json`."""

  # Brax task on the MJX backend, one of `ENV_NAMES`.
  env: str = "humanoid"
  # Environment steps per seed.
  steps: int = 1_000_000
  # Number of seeds, trained side by side in one program; seed i uses `seed + i`
  # (below `SEED_LIMIT`).
  seeds: int = 5
  seed: int = 0
  # Environments stepped per seed per iteration; 1 is the paper's protocol.
  num_envs: int = 1
  # Gradient updates per environment step; an iteration runs num_envs * utd updates.
  utd: int = 1
  batch_size: int = 256
  # Replay capacity per seed (transitions).
  buffer_size: int = 1_000_000
  # Environment steps per seed of uniform random actions, before any update (for every
  # algorithm; Fujimoto et al.'s TD3 code takes 25,000).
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
  # Give the tasks of `FAST_SOLVER_ENVS` (halfcheetah, walker2d) the MJX solver
  # settings Brax uses for ant and humanoid (`envs.FAST_SOLVER`); False keeps Brax's own.
  fast_solver: bool = True
  # What a non-finite loss or parameter of one seed does: "stop" the run, or "drop" the
  # seed (it trains on, unlogged and left out of the summary).
  nan_policy: str = "stop"
  # Devices the runs are split over (`snac_jax.sharding`), each training `seeds / devices`
  # seeds of every agent config; None: the most devices the seeds divide over. Not part of
  # a run's identity: a resumed run may use another count.
  devices: int | None = None
  # Train agent configs of different depths as one agent, padded to the deepest
  # (`PADDED`): one update of fewer kernels, but every run computes at the deepest shape.
  # Off, each depth is an agent of its own: the paper study's 40 humanoid runs update in
  # 2,231 µs against 3,355 padded (H100, 2026-12-21, benchmarks/RESULTS.md). Critic counts
  # are padded either way (snac_one in sac's agent: 502 µs against 671 apart).
  pad_depths: bool = False

  def to_dict(self) -> dict:
    return dataclasses.asdict(self)


def padded_fields(cfg: TrainConfig) -> tuple[str, ...]:
  """The fields of `PADDED` in which the agent configs of one agent of `cfg`'s program may
  differ: critic counts, and depths with `pad_depths`."""
  return tuple(f for f in PADDED if cfg.pad_depths or f != "hidden_layers")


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


# Seeds below it have distinct PRNG keys (`trainer.seed_keys`: `jax.random.PRNGKey(seed)`
# keeps the seed's low 32 bits, so 2**32 is seed 0 again).
SEED_LIMIT = 2**32


def validate_train(cfg: TrainConfig) -> TrainConfig:
  """Raises a one-line ValueError for a run that cannot start; nothing is built."""
  if cfg.env not in ENV_NAMES:
    raise ValueError(f"unknown env {cfg.env!r}; valid: {', '.join(ENV_NAMES)}")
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
    if not _integer(value) or value <= 0:
      raise ValueError(f"{name} must be a positive integer, got {value!r}")
  if not _integer(cfg.seed) or not 0 <= cfg.seed <= SEED_LIMIT - cfg.seeds:
    raise ValueError(
      f"seed must be an integer from 0 to {SEED_LIMIT - cfg.seeds}, got {cfg.seed!r} (the "
      f"{cfg.seeds} seeds are seed + i, and their PRNG keys repeat from 2**32)"
    )
  for name in ("warmup", "checkpoint_every"):
    if not _integer(getattr(cfg, name)) or getattr(cfg, name) < 0:
      raise ValueError(f"{name} must be a non-negative integer, got {getattr(cfg, name)!r}")
  if not _integer(cfg.keep) or cfg.keep <= 0:
    raise ValueError(f"keep must be a positive integer, got {cfg.keep!r}")
  for name in ("fast_solver", "pad_depths"):
    if not isinstance(getattr(cfg, name), bool):
      raise ValueError(f"{name} must be True or False, got {getattr(cfg, name)!r}")
  if cfg.nan_policy not in ("stop", "drop"):
    raise ValueError(f"nan_policy must be 'stop' or 'drop', got {cfg.nan_policy!r}")
  if cfg.devices is not None and (not _integer(cfg.devices) or cfg.devices <= 0):
    raise ValueError(f"devices must be a positive integer, got {cfg.devices!r}")
  if cfg.num_envs > cfg.buffer_size:
    raise ValueError(f"num_envs ({cfg.num_envs}) exceeds buffer_size ({cfg.buffer_size})")
  if cfg.buffer_size < cfg.batch_size:
    raise ValueError(
      f"buffer_size ({cfg.buffer_size}) is smaller than batch_size ({cfg.batch_size})"
    )
  return cfg


def check_updates(cfg: TrainConfig) -> TrainConfig:
  """Raises a one-line ValueError where the warm-up leaves no update, so that a training run
  would only act at random (`trainer.make_train` still builds such a program)."""
  steps = schedule(cfg).steps
  if cfg.warmup > steps - cfg.num_envs:  # the step the last iteration starts from
    rounded = "" if steps == cfg.steps else f", {cfg.steps:,} rounded to whole chunks"
    raise ValueError(
      f"warmup ({cfg.warmup:,}) leaves no update: the last iteration starts at step "
      f"{steps - cfg.num_envs:,} (of {steps:,} steps{rounded})"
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
