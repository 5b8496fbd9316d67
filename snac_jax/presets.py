"""The paper's named agents, parsed from their names (never `eval`-ed)."""

import dataclasses
import re

from snac_jax.config import AgentConfig, validate

# The paper's table (DESIGN.md), spectral norm on the actor or the critics alone, and TD3
# and DDPG with and without it; the grammar below also accepts other depths and lists.
PRESETS = (
  "sac",
  "snac",
  "snac_one",
  "snac_2[-1]",
  "snac_2[-2]",
  "snac_2[-3]",
  "snac_2[-3,-2]",
  "snac_4",
  "snac_critic",
  "snac_actor",
  "td3",
  "sn_td3",
  "ddpg",
  "sn_ddpg",
)

_INDICES = r"(?:\[(-?\d+(?:,-?\d+)*)\])?"
_SAC = re.compile(r"(sac|snac)(?:_(one|critic|actor|[1-9]\d*))?" + _INDICES)
_DETERMINISTIC = re.compile(r"(sn_)?(td3|ddpg)(?:_([1-9]\d*))?" + _INDICES)
_GRAMMAR = (
  "sac[_N], snac[_N][[i,j,...]], snac_one, snac_critic, snac_actor, "
  "td3[_N], sn_td3[_N][[i,j,...]], ddpg[_N], sn_ddpg[_N][[i,j,...]]"
)
# TD3 as Fujimoto et al. set it, and DDPG as their re-tuned one ("OurDDPG" in their code),
# not Lillicrap et al.'s (400-300 layers, Ornstein-Uhlenbeck noise, weight decay): the
# networks, Adam and τ of every preset, Gaussian exploration noise 0.1 for both.
_TD3 = dict(algo="td3", n_critics=2, policy_noise=0.2, noise_clip=0.5, policy_delay=2)
_DDPG = dict(algo="ddpg", n_critics=1, policy_noise=0.0, noise_clip=0.0, policy_delay=1)


def _all_hidden(hidden_layers: int) -> tuple[int, ...]:
  """Indices of every hidden layer, counted from the output (-2 is the last hidden)."""
  return tuple(range(-hidden_layers - 1, -1))


def _parse(name: str) -> dict | None:
  """The AgentConfig fields a preset name sets, or None if it is not one."""
  if match := _SAC.fullmatch(name):
    algo, variant, indices = match.groups()
    if algo == "sac" and (variant in ("one", "critic", "actor") or indices):
      return None
    if variant in ("critic", "actor") and indices:
      return None
    hidden = int(variant) if variant and variant.isdigit() else 1
    sn = () if algo == "sac" else _layers(indices, hidden)
    fields = dict(hidden_layers=hidden, sn_layers=sn, n_critics=1 if variant == "one" else 2)
    if variant == "critic":
      fields |= dict(sn_layers=(), critic_sn_layers=sn)
    if variant == "actor":
      fields |= dict(sn_layers=(), actor_sn_layers=sn)
    return fields
  if match := _DETERMINISTIC.fullmatch(name):
    sn, algo, depth, indices = match.groups()
    if indices and not sn:
      return None
    hidden = int(depth) if depth else 1
    return (_TD3 if algo == "td3" else _DDPG) | dict(
      hidden_layers=hidden, sn_layers=_layers(indices, hidden) if sn else ()
    )
  return None


def _layers(indices: str | None, hidden_layers: int) -> tuple[int, ...]:
  """The layers named in [...], or every hidden layer."""
  return tuple(int(i) for i in indices.split(",")) if indices else _all_hidden(hidden_layers)


def preset(name: str, **overrides) -> AgentConfig:
  """Returns the AgentConfig of a named agent.

  Args:
    name: one of `PRESETS`, or `sac_N` (N hidden layers), `snac_N` (N hidden layers,
      spectral norm on all of them), `snac_N[i,j]` (spectral norm on linear layers i, j,
      Python-indexed), `snac_one` (SNAC with a single critic), `snac_critic` /
      `snac_actor` (SNAC's layer normalised in the critics / the actor only), `td3`,
      `ddpg` (`_N` for depth) and `sn_td3`, `sn_ddpg` (spectral norm on the layers SNAC
      normalises, or on `[i,j]`).
    **overrides: AgentConfig fields to change, e.g. `width=64`.

  Returns:
    A validated AgentConfig.

  Example:
    >>> import snac_jax as sj
    >>> sj.preset("snac_2[-3,-2]").sn_layers
    (-3, -2)
    >>> sj.preset("snac_critic").critic_sn_layers, sj.preset("sn_td3").algo
    ((-2,), 'td3')
  """
  fields = _parse(name.replace(" ", "")) if isinstance(name, str) else None
  if fields is None:
    raise ValueError(f"unknown preset {name!r}; valid: {', '.join(PRESETS)} (grammar: {_GRAMMAR})")
  unknown = set(overrides) - {f.name for f in dataclasses.fields(AgentConfig)}
  if unknown:
    raise ValueError(f"unknown AgentConfig fields {sorted(unknown)}")
  return validate(AgentConfig(**fields | overrides))
