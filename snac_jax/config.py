"""Agent configuration: one frozen dataclass for SAC, SNAC and the paper's ablations."""

import dataclasses

from flax import struct

ALGOS = ("sac",)


@struct.dataclass
class AgentConfig:
  """Everything that defines an agent; saved with each run.

  Sizes and switches are static (`pytree_node=False`). Which layers are normalised
  (`sn_layers`) is per-run data in the agent state: configs that differ only there share
  one agent and one compiled update (`shape_key`). Learning rates, γ, τ and α are pytree
  leaves, but the agent still closes over them: configs trained as one agent must agree
  on them.
  """

  # Loss family. "sac" today; TD3 and DDPG will be other losses over the same networks.
  algo: str = struct.field(pytree_node=False, default="sac")
  # Number of width->width hidden layers; the networks have hidden_layers + 2 linear layers.
  hidden_layers: int = struct.field(pytree_node=False, default=1)
  # Units of every hidden layer (and of the input layer's output).
  width: int = struct.field(pytree_node=False, default=256)
  # Python indices into the linear layers that get spectral norm (-1 = output layer; for
  # the actor that is both the mean and the log-std head). Same list for actor and critics.
  sn_layers: tuple[int, ...] = struct.field(pytree_node=False, default=())
  # Power-iteration steps per normalised-layer pass (the paper: one per gradient update).
  sn_power_steps: int = struct.field(pytree_node=False, default=1)
  # 2: clipped double-Q (min of two target critics); 1: the critic's own value (SNAC_One).
  n_critics: int = struct.field(pytree_node=False, default=2)
  # Learn α by dual descent towards `target_entropy`; the paper keeps α fixed at 0.2.
  autotune_alpha: bool = struct.field(pytree_node=False, default=False)
  # Adam learning rates.
  actor_lr: float = 3e-4
  critic_lr: float = 3e-4
  alpha_lr: float = 3e-4
  # Discount γ and Polyak rate τ of the target critics (updated every step).
  gamma: float = 0.99
  tau: float = 0.005
  # Entropy temperature α (fixed, or the starting value when auto-tuned).
  init_alpha: float = 0.2
  # Entropy target when auto-tuning; None means -|A| (the original SAC choice).
  target_entropy: float | None = struct.field(pytree_node=False, default=None)
  # Clip range of the actor's log standard deviation (as in the original SAC code).
  log_std_min: float = struct.field(pytree_node=False, default=-20.0)
  log_std_max: float = struct.field(pytree_node=False, default=2.0)

  def to_dict(self) -> dict:
    """Plain JSON-ready dict of every field."""
    d = dataclasses.asdict(self)
    d["sn_layers"] = list(self.sn_layers)
    return d

  @classmethod
  def from_dict(cls, d: dict) -> "AgentConfig":
    """Inverse of `to_dict`."""
    d = dict(d)
    d["sn_layers"] = tuple(d.get("sn_layers", ()))
    return validate(cls(**d))


def shape_key(cfg: AgentConfig) -> tuple:
  """What configs trained as one agent must share: every field but `sn_layers`."""
  return tuple(
    (f.name, getattr(cfg, f.name)) for f in dataclasses.fields(cfg) if f.name != "sn_layers"
  )


def num_linear_layers(cfg: AgentConfig) -> int:
  """Linear layers of each network: input, hidden_layers hidden ones, output."""
  return cfg.hidden_layers + 2


def sn_positions(cfg: AgentConfig) -> frozenset[int]:
  """Non-negative positions of the normalised layers (validated config)."""
  n = num_linear_layers(cfg)
  return frozenset(i % n for i in cfg.sn_layers)


def validate(cfg: AgentConfig) -> AgentConfig:
  """Raises a one-line ValueError for a configuration that cannot be built."""
  if cfg.algo not in ALGOS:
    raise ValueError(f"unknown algo {cfg.algo!r}; valid: {', '.join(ALGOS)}")
  for name in ("hidden_layers", "width", "sn_power_steps"):
    value = getattr(cfg, name)
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
      raise ValueError(f"{name} must be a positive integer, got {value!r}")
  if cfg.n_critics not in (1, 2):
    raise ValueError(f"n_critics must be 1 or 2, got {cfg.n_critics!r}")
  n = num_linear_layers(cfg)
  for i in cfg.sn_layers:
    if not isinstance(i, int) or isinstance(i, bool) or not -n <= i < n:
      raise ValueError(
        f"sn_layers index {i!r} is outside the network: with hidden_layers="
        f"{cfg.hidden_layers} there are {n} linear layers, valid indices {-n}..{n - 1}"
      )
  if len(sn_positions(cfg)) != len(cfg.sn_layers):
    raise ValueError(f"sn_layers {cfg.sn_layers} names the same layer twice")
  for name in ("actor_lr", "critic_lr", "alpha_lr", "init_alpha"):
    if not getattr(cfg, name) > 0:
      raise ValueError(f"{name} must be positive, got {getattr(cfg, name)!r}")
  if not 0 <= cfg.gamma <= 1:
    raise ValueError(f"gamma must be in [0, 1], got {cfg.gamma!r}")
  if not 0 < cfg.tau <= 1:
    raise ValueError(f"tau must be in (0, 1], got {cfg.tau!r}")
  if not cfg.log_std_min < cfg.log_std_max:
    raise ValueError("log_std_min must be below log_std_max")
  return cfg
