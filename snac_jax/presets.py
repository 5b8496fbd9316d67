"""The paper's named agents, parsed from their names (never `eval`-ed)."""

import dataclasses
import re

from snac_jax.config import AgentConfig, validate

# The paper's table (DESIGN.md); the grammar below also accepts other depths and lists.
PRESETS = (
  "sac",
  "snac",
  "snac_one",
  "snac_2[-1]",
  "snac_2[-2]",
  "snac_2[-3]",
  "snac_2[-3,-2]",
  "snac_4",
)

_NAME = re.compile(r"(sac|snac)(?:_(one|[1-9]\d*))?(?:\[(-?\d+(?:,-?\d+)*)\])?")
_GRAMMAR = "sac[_N], snac[_N][[i,j,...]], snac_one"


def _all_hidden(hidden_layers: int) -> tuple[int, ...]:
  """Indices of every hidden layer, counted from the output (-2 is the last hidden)."""
  return tuple(range(-hidden_layers - 1, -1))


def preset(name: str, **overrides) -> AgentConfig:
  """Returns the AgentConfig of a named agent.

  Args:
    name: one of `PRESETS`, or `sac_N` (N hidden layers), `snac_N` (N hidden layers,
      spectral norm on all of them), `snac_N[i,j]` (spectral norm on linear layers i, j,
      Python-indexed), `snac_one` (SNAC with a single critic).
    **overrides: AgentConfig fields to change, e.g. `width=64`.

  Returns:
    A validated AgentConfig.

  Example:
    >>> import snac_jax as sj
    >>> sj.preset("snac_2[-3,-2]").sn_layers
    (-3, -2)
  """
  match = _NAME.fullmatch(name.replace(" ", "")) if isinstance(name, str) else None
  if match is None or (match[1] == "sac" and (match[2] == "one" or match[3])):
    raise ValueError(f"unknown preset {name!r}; valid: {', '.join(PRESETS)} (grammar: {_GRAMMAR})")
  algo, depth, indices = match.groups()
  n_critics = 1 if depth == "one" else 2
  hidden_layers = 1 if depth in (None, "one") else int(depth)
  if algo == "sac":
    sn_layers = ()
  elif indices:
    sn_layers = tuple(int(i) for i in indices.split(","))
  else:
    sn_layers = _all_hidden(hidden_layers)
  cfg = AgentConfig(hidden_layers=hidden_layers, sn_layers=sn_layers, n_critics=n_critics)
  unknown = set(overrides) - {f.name for f in dataclasses.fields(AgentConfig)}
  if unknown:
    raise ValueError(f"unknown AgentConfig fields {sorted(unknown)}")
  return validate(dataclasses.replace(cfg, **overrides))
