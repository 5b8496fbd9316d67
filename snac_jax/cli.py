"""The training command: agents side by side in one program, and the directory it writes.

A program directory `<out>/<env>_<date-time>/` holds `config.json` (every algorithm's
agent and the shared training settings), `checkpoints/` (the whole program's state) and
one run directory per algorithm, named after its preset (`sac/`, `snac/`, ...), with its
own `config.json`, `metrics.jsonl`, `summary.json`, `policy/` and `tb/`, and `.lock`,
held while a process trains it.
`experiments/run.py` is `main`; `experiments/paper.py` builds its studies from the same
pieces.
"""

import argparse
import dataclasses
import datetime
import itertools
import json
import math
import os
import pathlib
import re
import signal
import sys
import tempfile
import threading
from collections.abc import Callable

import numpy as np

from snac_jax.config import (
  ENV_NAMES,
  LIPSCHITZ_SCHEDULES,
  RESUMABLE,
  AgentConfig,
  AsWritten,
  TrainConfig,
  actor_positions,
  check_updates,
  critic_positions,
  schedule,
  validate,
  validate_train,
)

# TrainConfig fields that the flags set (the rest keep TrainConfig's defaults).
TRAIN_FLAGS = (
  "env",
  "steps",
  "seeds",
  "seed",
  "num_envs",
  "utd",
  "batch_size",
  "buffer_size",
  "warmup",
  "eval_every",
  "eval_episodes",
  "log_every",
  "episode_length",
  "checkpoint_every",
  "keep",
  "nan_policy",
  "devices",
  "pad_depths",
)
# Flags of the training command: TrainConfig's defaults, but 16 environments per seed
# (the paper's protocol is --num-envs 1) and a checkpoint every 50,000 steps; None means
# "derived from --num-envs" (see `derived`).
DEFAULTS = {
  f.name: f.default for f in dataclasses.fields(TrainConfig) if f.name in TRAIN_FLAGS
} | dict(
  algo="snac,sac",
  out="runs",
  num_envs=16,
  eval_every=None,
  log_every=None,
  checkpoint_every=50_000,
)
# The paper logs and evaluates every 1000 steps; with several environments per seed the
# intervals are the least multiples of 1000 (logging) and 10,000 (evaluation: 10
# episodes of 1000 steps cost 1000 sequential environment steps) in whole iterations.
PAPER_INTERVAL, FAST_EVAL_EVERY = 1000, 10_000
# AgentConfig fields the flags set for every preset of --algo.
AGENT_FLAGS = (
  "width",
  "actor_sn_layers",
  "critic_sn_layers",
  "lipschitz",
  "lipschitz_final",
  "lipschitz_schedule",
  "lipschitz_steps",
)
EXIT_ERROR, EXIT_NONFINITE = 2, 3
_SIGNALS = (signal.SIGINT, signal.SIGTERM)

USAGE = """Train one or more agents (presets) side by side, all their seeds in one program.

  python experiments/run.py --env humanoid                       # snac and sac, 5 seeds
  python experiments/run.py --env inverted_pendulum --steps 20000 --width 64
  python experiments/run.py --resume runs/humanoid_20261213-101500 --steps 3000000

Writes runs/<env>_<date-time>/: config.json, checkpoints/ and one run directory per
algorithm (config.json, metrics.jsonl, summary.json, policy/, tb/)."""


CPU_EXAMPLE = (
  "python experiments/run.py --env inverted_pendulum --algo sac,snac --seeds 2 --steps 20000 "
  "--num-envs 4 --warmup 1000 --eval-every 2000 --width 64 --checkpoint-every 5000"
)


class Parser(argparse.ArgumentParser):
  """An ArgumentParser whose errors (a bad value, an unknown flag) are the one line
  `error: ...` with exit status 2, without the usage block that --help shows."""

  def error(self, message):
    self.exit(EXIT_ERROR, f"error: {message}\n")


def positive_int(text: str) -> int:
  """An argparse type: a positive integer (argparse's one-line error names the flag)."""
  try:
    value = int(text)
  except ValueError:
    value = 0
  if value <= 0:
    raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
  return value


def positive_ints(text: str) -> tuple[int, ...]:
  """An argparse type: comma-separated positive integers, e.g. '10,32'."""
  try:
    return tuple(positive_int(x) for x in text.split(","))
  except argparse.ArgumentTypeError:
    raise argparse.ArgumentTypeError(
      f"must be comma-separated positive integers, got {text!r}"
    ) from None


def add_run_flags(p: argparse.ArgumentParser, skip: tuple[str, ...] = ()) -> None:
  """The training flags (all default None: unset flags are told apart from given ones)."""
  from snac_jax.presets import PRESETS

  d = lambda name: (
    f"(default {DEFAULTS[name]:,})"
    if isinstance(DEFAULTS[name], int)
    else f"(default {DEFAULTS[name]})"
  )
  flags = [
    ("--env", dict(help=f"Brax task on MJX: {', '.join(ENV_NAMES)} {d('env')}")),
    (
      "--algo",
      dict(
        help=f"comma-separated presets trained side by side in one program: "
        f"{', '.join(PRESETS)}, or sac_N, snac_N, snac_N[i,j], td3_N, sn_td3_N[i,j], ddpg_N, "
        f"sn_ddpg_N[i,j] {d('algo')}"
      ),
    ),
    ("--seeds", dict(type=int, help=f"seeds per algorithm {d('seeds')}")),
    ("--steps", dict(type=int, help=f"environment steps per seed {d('steps')}")),
    (
      "--num-envs",
      dict(type=int, help=f"environments per seed; 1 is the paper's protocol {d('num_envs')}"),
    ),
    ("--utd", dict(type=int, help=f"updates per environment step {d('utd')}")),
    (
      "--eval-every",
      dict(
        type=int,
        help=f"environment steps between evaluations "
        f"(default {PAPER_INTERVAL} with --num-envs 1, as in the paper; "
        f"else the least multiple of {FAST_EVAL_EVERY:,} and --num-envs)",
      ),
    ),
    ("--eval-episodes", dict(type=int, help=f"episodes per evaluation {d('eval_episodes')}")),
    (
      "--log-every",
      dict(
        type=int,
        help=f"environment steps between logged update metrics "
        f"and gradient diagnostics (default the least multiple of "
        f"{PAPER_INTERVAL} and --num-envs: 1000 with 1, 2000 with 16)",
      ),
    ),
    ("--episode-length", dict(type=int, help=f"time limit of an episode {d('episode_length')}")),
    ("--buffer-size", dict(type=int, help=f"replay capacity per seed {d('buffer_size')}")),
    (
      "--warmup",
      dict(type=int, help=f"uniform-random steps per seed before learning {d('warmup')}"),
    ),
    ("--seed", dict(type=int, help=f"first seed; seed i is --seed + i {d('seed')}")),
    ("--width", dict(type=int, help=f"hidden width of every preset (default {AgentConfig.width})")),
    (
      "--actor-sn-layers",
      dict(
        type=layer_list,
        help="linear layers of the actor with spectral norm, e.g. --actor-sn-layers=-3,-2 "
        "(with '=' since the list starts with '-'), or --actor-sn-layers= for none "
        "(default: the preset's)",
      ),
    ),
    (
      "--critic-sn-layers",
      dict(
        type=layer_list,
        help="linear layers of each critic with spectral norm (default: the preset's)",
      ),
    ),
    (
      "--lipschitz",
      dict(
        type=float,
        help="Lipschitz constant c of the normalised layers, c·W/σ(W) "
        f"(default {AgentConfig.lipschitz:g}, the paper's)",
      ),
    ),
    (
      "--lipschitz-final",
      dict(type=float, help="c after --lipschitz-steps gradient updates (default: constant)"),
    ),
    (
      "--lipschitz-schedule",
      dict(
        choices=LIPSCHITZ_SCHEDULES,
        help=f"how c moves to --lipschitz-final (default {AgentConfig.lipschitz_schedule})",
      ),
    ),
    (
      "--lipschitz-steps",
      dict(
        type=int,
        help=f"gradient updates over which c moves (default {AgentConfig.lipschitz_steps:,})",
      ),
    ),
    ("--batch-size", dict(type=int, help=f"transitions per gradient update {d('batch_size')}")),
    (
      "--checkpoint-every",
      dict(
        type=int,
        help=f"environment steps between checkpoints; "
        f"0 for only the end and interrupts "
        f"{d('checkpoint_every')}",
      ),
    ),
    ("--keep", dict(type=int, help=f"checkpoints kept {d('keep')}")),
    (
      "--nan-policy",
      dict(
        choices=("stop", "drop"),
        help=f"on a NaN/Inf: stop the run, or drop that seed and go on {d('nan_policy')}",
      ),
    ),
    (
      "--devices",
      dict(
        type=int,
        help="devices to split the runs over, each training the same number of seeds "
        "(default: the most devices JAX sees, of every process, that the seeds divide over)",
      ),
    ),
    (
      "--distributed",
      dict(
        action="store_true",
        help="one process of a multi-host program (jax.distributed): every process runs "
        "this command with the same flags; --coordinator, --num-processes and --process-id "
        "(default: JAX's own discovery, e.g. SLURM's)",
      ),
    ),
    ("--coordinator", dict(help="HOST:PORT of process 0, with --distributed")),
    ("--num-processes", dict(type=int, help="processes in all, with --distributed")),
    ("--process-id", dict(type=int, help="this process's index, with --distributed")),
    (
      "--pad-depths",
      dict(
        action="store_true",
        default=None,
        help="train presets of different depths (snac_2, snac_4 beside sac) as one agent "
        "padded to the deepest: fewer kernels and one compile, but every run computes at "
        "the deepest shape, which costs more at the paper study's 40 runs (default: an "
        "agent per depth)",
      ),
    ),
    (
      "--brax-solver",
      dict(
        action="store_true",
        help="keep Brax's own MJX solver "
        "settings for halfcheetah and walker2d (default: the cheaper ones Brax uses "
        "for ant and humanoid)",
      ),
    ),
    (
      "--sweep",
      dict(
        action="append",
        metavar="FIELD=V1,V2,...",
        help="train every preset of --algo at each of these values of a per-run field "
        "(repeatable: the cartesian product), side by side in one program; each "
        "combination is a run directory named like snac[lipschitz=2]",
      ),
    ),
    ("--no-progress", dict(action="store_true", help="no progress bar")),
  ]
  for flag, kwargs in flags:
    if flag[2:].replace("-", "_") not in skip:
      p.add_argument(flag, **kwargs)


def parse(argv):
  p = Parser(description=USAGE, formatter_class=argparse.RawDescriptionHelpFormatter)
  add_run_flags(p)
  p.add_argument(
    "--out", help=f"parent directory of the program directories (default {DEFAULTS['out']})"
  )
  p.add_argument(
    "--resume",
    metavar="DIR",
    help="continue this program directory to --steps (its own, or a larger one given here)",
  )
  return p.parse_args(argv)


def layer_list(text: str) -> tuple[int, ...]:
  """--actor-sn-layers / --critic-sn-layers: comma-separated layer indices, '' for none."""
  try:
    return tuple(int(i) for i in text.split(",") if i.strip())
  except ValueError:
    raise argparse.ArgumentTypeError(
      f"layer indices such as -3,-2 expected, got {text!r}"
    ) from None


def split_algos(text: str) -> list[str]:
  """Comma-separated preset names; commas inside [...] belong to the name. A one-line
  ValueError naming --algo if there are none."""
  names = [n.strip() for n in re.split(r",(?![^\[]*\])", text) if n.strip()]
  if not names:
    raise ValueError(f"--algo {text!r} names no preset")
  return names


def parse_sweep(items: list[str] | None) -> dict[str, list[str]]:
  """--sweep FIELD=V1,V2 (repeated): the grid, field by field in the order given, every
  value checked (a one-line ValueError naming the flag)."""
  from snac_jax.presets import setting

  grid = {}
  for item in items or ():
    field, _, text = item.partition("=")
    values = [v.strip() for v in text.split(",") if v.strip()]
    if not field or not values:
      raise ValueError(f"--sweep {item!r}: write FIELD=V1,V2,...")
    if field in grid:
      raise ValueError(f"--sweep {field} is given twice")
    try:
      parsed = {setting(field, v) for v in values}
    except ValueError as e:  # the fields as the grid names them
      raise AsWritten(f"--sweep {e}") from None
    if len(parsed) != len(values):
      raise ValueError(f"--sweep {item}: the values must differ")
    grid[field] = values
  return grid


def swept(algos: list[str], grid: dict[str, list[str]], agent: dict | None = None) -> list[str]:
  """Every preset of `algos` at every combination of `grid`, preset by preset:
  ["snac[lipschitz=1]", "snac[lipschitz=2]", ...]."""
  from snac_jax.presets import split_settings, with_settings

  for field in grid:
    flag = "--" + field.replace("_", "-")
    if (agent or {}).get(field) is not None:
      raise ValueError(f"--sweep {field} conflicts with {flag}, which sets it for every preset")
    if named := [a for a in algos if field in split_settings(a)[1]]:
      raise ValueError(f"--sweep {field} conflicts with {named[0]}, which sets it")
  combos = [dict(zip(grid, values)) for values in itertools.product(*grid.values())]
  return [with_settings(a, combo) for a in algos for combo in combos]


def creatable(given: pathlib.Path, flag: str = "--out") -> None:
  """Raises a one-line ValueError naming `flag` and `given` unless `given` is a directory
  or can become one, with directories below it: one may be made in its nearest existing
  ancestor (tried and removed at once)."""
  existing = next(p for p in (given, *given.parents) if p.exists())
  if not existing.is_dir():
    raise ValueError(f"{flag}: {existing} is a file, not a directory")
  try:
    os.rmdir(tempfile.mkdtemp(dir=existing))
  except OSError as e:
    raise ValueError(
      f"{flag} {given}: cannot create directories in {existing} ({e.strerror})"
    ) from None


def not_results(given: pathlib.Path, flag: str = "--out") -> None:
  """Raises a one-line ValueError naming `flag` and `given` if `given` is a study's,
  program's or run's directory: what a command writes there would mix with what it holds."""
  from snac_jax.results import read_json

  try:
    config = read_json(given / "config.json") if (given / "config.json").is_file() else {}
  except ValueError:  # not JSON: not ours to judge
    config = {}
  keys = config if isinstance(config, dict) else {}
  for what, marker, key in (
    ("a study", "study.json", None),
    ("a program", "checkpoints", "algos"),  # or its config.json, before its checkpoints/
    ("a run", "metrics.jsonl", "algo"),
  ):
    held = marker if (given / marker).exists() else "config.json" if key in keys else None
    if held:
      raise ValueError(
        f"{flag} {given} is {what}'s directory (it holds {held}): what is written there "
        f"would mix with it; give another"
      )


# Single-word fields are flags only where a message starts with them ("seeds must be ...").
_FIELD = re.compile(
  r"\b("
  + "|".join(f for f in sorted((*TRAIN_FLAGS, *AGENT_FLAGS), key=len, reverse=True) if "_" in f)
  + r")\b"
  r"|^(" + "|".join(f for f in (*TRAIN_FLAGS, *AGENT_FLAGS) if "_" not in f) + r")\b"
)


def acting(agent, name: str):
  """The value of `agent`'s field `name` (one of `AGENT_FLAGS`), with an actor or critic
  layer list left None read as the `sn_layers` it stands for."""
  value = getattr(agent, name)
  return agent.sn_layers if value is None and name.endswith("_sn_layers") else value


def sets(agent, name: str, value) -> bool:
  """Whether flag `name` (one of `AGENT_FLAGS`) at `value` gives `agent` what it has; layer
  lists by the layers they name (of 3 linear layers, -2 and 1 are one layer)."""
  if name.endswith("_sn_layers"):
    try:
      given = validate(dataclasses.replace(agent, **{name: value}))
    except ValueError:
      return False  # a list a new run refuses (no such layer, a layer twice)
    layers = actor_positions if name.startswith("actor") else critic_positions
    return layers(given) == layers(agent)
  return acting(agent, name) == value


def flag_names(error: ValueError) -> str:
  """The message of `error` with the fields that flags set written as those flags
  (`num_envs` -> `--num-envs`), for errors from `validate` and `validate_train`; a
  `config.AsWritten`'s (a saved config.json's, a preset setting's) as it is."""
  if isinstance(error, AsWritten):
    return str(error)
  return _FIELD.sub(lambda m: "--" + m.group().replace("_", "-"), str(error))


def derived(flags: dict) -> dict:
  """`flags` with the intervals left None set from --num-envs (no rounding needed)."""
  flags = dict(flags)
  n = flags["num_envs"]
  if flags["log_every"] is None:
    flags["log_every"] = (
      math.lcm(PAPER_INTERVAL, n) if isinstance(n, int) and n > 0 else PAPER_INTERVAL
    )
  if flags["eval_every"] is None:
    flags["eval_every"] = (
      PAPER_INTERVAL
      if n == 1
      else (math.lcm(FAST_EVAL_EVERY, n) if isinstance(n, int) and n > 0 else FAST_EVAL_EVERY)
    )
  return flags


@dataclasses.dataclass(frozen=True)
class Program:
  """Agents trained side by side in one compiled program, and the directory it writes."""

  dir: pathlib.Path
  algos: tuple[str, ...]
  agents: tuple[AgentConfig, ...]
  train: TrainConfig
  solver: dict | None = None  # the MJX solver options its config.json records, if any
  sweep: dict = dataclasses.field(default_factory=dict)  # --sweep's grid: field -> values

  def run_dir(self, i: int) -> pathlib.Path:
    """Run directory of the i-th algorithm."""
    return self.dir / self.algos[i]

  def solver_now(self) -> dict:
    """The MJX solver options this version steps the program's task with."""
    from snac_jax.envs import solver_settings

    return solver_settings(self.train.env, self.train.fast_solver)

  def config(self) -> dict:
    return {
      "algos": list(self.algos),
      "agents": [a.to_dict() for a in self.agents],
      "train": self.train.to_dict(),
      "solver": self.solver_now(),
      "sweep": self.sweep,
    }

  def run_config(self, i: int) -> dict:
    return {
      "algo": self.algos[i],
      "agent": self.agents[i].to_dict(),
      "train": self.train.to_dict(),
      "solver": self.solver_now(),
    }


def make_program(
  directory,
  algos: list[str],
  flags: dict,
  fast_solver: bool = True,
  agent: dict | None = None,
  sweep: dict[str, list[str]] | None = None,
) -> Program:
  """A new program of `algos` (preset names) with the training `flags` and the `agent`
  fields (`AGENT_FLAGS`, None where not given) set for every preset, each at every
  combination of the `sweep` grid (`parse_sweep`); checks them all (presets, settings,
  replay memory) and raises a one-line ValueError, creating nothing."""
  from snac_jax.presets import preset
  from snac_jax.trainer import preflight

  if not algos or len(set(algos)) != len(algos):
    raise ValueError(f"--algo must name distinct presets, got {','.join(algos)!r}")
  flags = derived(DEFAULTS | {k: v for k, v in flags.items() if v is not None})
  train = TrainConfig(**{k: flags[k] for k in TRAIN_FLAGS}, fast_solver=fast_solver)
  overrides = {k: v for k, v in (agent or {}).items() if v is not None}
  given, algos = list(algos), swept(list(algos), sweep or {}, agent)
  agents, refused = [], {}  # refused: the given presets the grid does not fit, their errors
  for i, name in enumerate(algos):
    try:
      agents.append(preset(name, **overrides))
    except AsWritten as e:
      refused.setdefault(given[i * len(given) // len(algos)], e)
  if refused:
    first = next(iter(refused.values()))
    if not sweep or len(refused) == len(given):
      raise first
    # --sweep sets its fields for every --algo preset: name the others' runs instead.
    runs = swept([a for a in given if a not in refused], sweep)
    example = ",".join([*refused, *runs[:2]]) + (",..." if len(runs) > 2 else "")
    raise AsWritten(
      f"{first} (--sweep sets its fields for every --algo preset; to sweep only some, "
      f"drop --sweep and name each run in --algo: {example})"
    )
  agents = tuple(agents)
  directory = pathlib.Path(directory)
  if directory.exists() and not directory.is_dir():
    raise ValueError(f"{directory} is a file, not a directory")
  if (directory / "config.json").exists():
    raise ValueError(f"{directory} holds a program already")
  creatable(directory.parent)
  preflight(train, agent_configs=len(agents))
  check_updates(train)
  return Program(directory, tuple(algos), agents, train, sweep=dict(sweep or {}))


def grid_as_given(grid: dict[str, list[str]], algos: list[str]) -> dict[str, list[str]]:
  """A saved sweep grid (config.json's keys come back sorted) in the order it was given,
  which its run names keep: `swept` names each combination field by field in that order."""
  from snac_jax.presets import split_settings

  written = list(split_settings(algos[0])[1]) if grid and algos else []
  return {k: grid[k] for k in sorted(grid, key=lambda k: written.index(k) if k in written else 0)}


def load_program(directory) -> Program:
  """The program saved in `directory`, validated; a one-line `config.AsWritten` error if it
  holds none or a setting of its config.json is invalid (naming the file)."""

  directory = pathlib.Path(directory)
  path = directory / "config.json"
  if not directory.exists():
    raise AsWritten(f"{directory} does not exist")
  if not path.is_file():
    raise AsWritten(f"{directory} is not a program directory (no config.json)")
  try:
    config = json.loads(path.read_text())
  except (json.JSONDecodeError, UnicodeDecodeError):
    raise AsWritten(f"{path} is not a snac_jax program config") from None
  except OSError as e:
    raise AsWritten(f"{path} cannot be read ({e.strerror or e})") from None
  if isinstance(config, dict) and "algo" in config:
    raise AsWritten(
      f"{directory} is the run directory of one algorithm; resume its "
      f"program directory, {directory.parent}"
    )
  try:
    algos, agents = config["algos"], config["agents"]
    if not (isinstance(algos, list) and all(isinstance(a, str) for a in algos)):
      raise TypeError("algos is not a list of names")
    if not (isinstance(agents, list) and len(agents) == len(algos)):
      raise TypeError("agents is not one config per algo")
    return Program(
      directory,
      tuple(algos),
      tuple(AgentConfig.from_dict(a) for a in agents),
      # a program written before pad_depths was recorded reads as padded: from 2026-12-18
      # on they were (one from before padded nothing, and its checkpoint's groups refuse it)
      validate_train(TrainConfig(**{"pad_depths": True} | config["train"])),
      config.get("solver"),  # absent in programs written before it was recorded
      grid_as_given(config.get("sweep", {}), algos),
    )
  except (KeyError, TypeError):
    raise AsWritten(f"{path} is not a snac_jax program config") from None
  except ValueError as e:
    raise AsWritten(f"{path}: {e}") from None


def resumed_program(
  directory,
  flags: dict,
  algos: list[str] | None = None,
  agent: dict | None = None,
  brax_solver: bool = False,
  sweep: dict[str, list[str]] | None = None,
) -> Program:
  """The program of `directory` with the flags a resume may change applied; other flags
  must equal the program's (one-line ValueError otherwise)."""
  from snac_jax.trainer import preflight

  program = load_program(directory)
  if sweep and sweep != program.sweep:
    grid = " ".join(f"--sweep {k}={','.join(v)}" for k, v in program.sweep.items()) or "none"
    raise ValueError(f"--sweep conflicts with the program's grid ({grid})")
  if algos is not None and program.sweep:
    algos = swept(algos, program.sweep)
  saved = program.train.to_dict()
  for name, value in flags.items():
    if value is not None and name not in RESUMABLE and value != saved.get(name):
      raise ValueError(
        f"--{name.replace('_', '-')} {value} conflicts with the run's "
        f"{saved.get(name)!r}; a resumed run may change only "
        f"{', '.join('--' + r.replace('_', '-') for r in RESUMABLE)}"
      )
  if algos is not None and list(algos) != list(program.algos):
    order = (
      " (in another order; leave --algo out)" if sorted(algos) == sorted(program.algos) else ""
    )
    raise ValueError(
      f"--algo {','.join(algos)} conflicts with the program's {','.join(program.algos)}{order}"
    )
  for name, value in (agent or {}).items():
    saved = {acting(a, name) for a in program.agents}
    if value is not None and not all(sets(a, name, value) for a in program.agents):
      raise ValueError(
        f"--{name.replace('_', '-')} {value} conflicts with the program's "
        f"{', '.join(sorted(map(repr, saved)))}"
      )
  if brax_solver and program.train.fast_solver:
    raise ValueError(
      "--brax-solver conflicts with the program's fast_solver true (its config.json): a "
      "program keeps the solver flag it started with"
    )
  if program.solver is not None and program.solver != program.solver_now():
    raise ValueError(
      f"{directory} stepped {program.train.env} with MJX solver settings {program.solver}, "
      f"this version with {program.solver_now()} (snac_jax.config.FAST_SOLVER_ENVS); resume "
      "it with the version that started it"
    )
  changes = {k: v for k, v in flags.items() if k in RESUMABLE and v is not None}
  program = dataclasses.replace(program, train=dataclasses.replace(program.train, **changes))
  preflight(program.train, agent_configs=len(program.agents))
  check_updates(program.train)
  return program


def finished(program: Program) -> int | None:
  """The step a program finished at, if it reached its --steps; None otherwise. Every run
  has its summary.json, and the newest checkpoint is of that step or later (without a
  checkpoint, deleted after the end: every summary.json's steps are)."""
  from snac_jax.checkpoint import latest_step
  from snac_jax.results import read_json

  summaries = [program.run_dir(i) / "summary.json" for i in range(len(program.algos))]
  if not all(s.is_file() for s in summaries):
    return None
  step = latest_step(program.dir)
  if step is None:
    try:
      steps = [read_json(s).get("steps") for s in summaries]
    except (ValueError, AttributeError):  # not JSON, or not an object
      return None
    step = min(steps) if all(isinstance(s, int) for s in steps) else None
  return step if step is not None and step >= schedule(program.train).steps else None


class Lock:
  """`directory/.lock` held by this process, so that two processes never train one
  program (flock: the system lets go when the process ends, even killed). `note` says why
  a file system that cannot lock left it unheld."""

  def __init__(self, directory: pathlib.Path):
    import fcntl

    self.fd, self.note = os.open(directory / ".lock", os.O_RDWR | os.O_CREAT, 0o644), None
    try:
      fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
      os.close(self.fd)
      raise ValueError(
        f"{directory} is being trained by another process (it holds {directory / '.lock'}); "
        f"wait for it to end, or stop it"
      ) from None
    except OSError as e:  # ENOLCK, EOPNOTSUPP: e.g. NFS without a lock daemon
      self.note = (
        f"note: {directory / '.lock'} cannot be locked here ({e.strerror}): nothing stops "
        f"a second process from training this program at the same time"
      )

  def close(self) -> None:
    os.close(self.fd)


def hold(directory: pathlib.Path, primary: bool) -> Lock | None:
  """Process 0's `Lock` of `directory` (None elsewhere); every process of a distributed
  run raises the same one-line ValueError when process 0 could not take it."""
  import jax
  import numpy as np
  from jax.experimental import multihost_utils

  lock, error = None, None
  if primary:
    try:
      lock = Lock(directory)
    except ValueError as e:
      error = str(e)
  if jax.process_count() > 1:
    refused = multihost_utils.broadcast_one_to_all(np.int32(error is not None))
    if refused and error is None:
      error = f"{directory} is being trained by another process (process 0 found it locked)"
  if error:
    raise ValueError(error)
  return lock


def lost_checkpoints(program: Program) -> str | None:
  """Why a started `program` without a checkpoint must not start again, if it must not:
  a run of it finished (its summary.json), or checkpoints/ is gone while a run's
  metrics.jsonl holds lines (a program stopped before its first checkpoint has the
  directory). Starting again would replace what they hold."""
  runs = [program.run_dir(i) for i in range(len(program.algos))]
  for summary in (d / "summary.json" for d in runs):
    if summary.is_file():
      return (
        f"{program.dir} has no checkpoint to continue from, though {summary} says its run "
        f"finished: starting again would replace its results; train under a new --out"
      )
  if not (program.dir / "checkpoints").is_dir():
    for metrics in (d / "metrics.jsonl" for d in runs):
      if metrics.is_file() and metrics.stat().st_size:
        return (
          f"{program.dir / 'checkpoints'} is missing, though {metrics} holds lines: "
          f"starting again would replace them; put the checkpoints back or train under a "
          f"new --out"
        )
  return None


def train_program(
  program: Program,
  progress: bool = True,
  resume_command: str | None = None,
  configured: Callable[[], None] | None = None,
) -> int:
  """Trains (or continues, from its newest intact checkpoint) every algorithm of `program`
  in one program; returns the command's exit status and prints what went wrong in one line.

  `resume_command` is what the messages tell a user to type to continue (default: this
  command's `--resume`). `configured` is called once the program's config.json holds this
  command's settings: before training starts, after the restore on a resume (process 0
  only). Ctrl-C (or SIGTERM) while the programs compile exits at once: there is nothing to
  save yet, and XLA's compile threads cannot be stopped.
  """
  import jax

  from snac_jax.checkpoint import NO_ROOM, Checkpointer, latest_step
  from snac_jax.logging import ProgressDisplay, RunLogger, write_json
  from snac_jax.run import Interrupted, NonFiniteError, Run
  from snac_jax.trainer import device_count

  if (step := finished(program)) is not None:
    print(
      f"{program.dir} finished at step {step:,}; --steps with a larger value continues it",
      file=sys.stderr,
    )
    return 0
  how = resume_command or f"python experiments/run.py --resume {program.dir}"
  # A directory without a checkpoint (stopped before its first one) starts again.
  kept = latest_step(program.dir)
  started = (program.dir / "config.json").exists()
  if kept is None and started and (lost := lost_checkpoints(program)):
    print(f"error: {lost}", file=sys.stderr)
    return EXIT_ERROR

  def abort(signum, frame):
    del frame
    again = "it starts again" if kept is None else f"it continues from step {kept:,}"
    print(f"interrupted before training began; {how}: {again}", file=sys.stderr, flush=True)
    sys.stdout.flush()
    os._exit(128 + signum)

  seeds = [program.train.seed + i for i in range(program.train.seeds)]
  primary = jax.process_index() == 0  # the process that writes (all checkpoint together)
  say = (lambda line: print(line, file=sys.stderr, flush=True)) if primary else (lambda _: None)
  loggers, checkpointer, lock, compiled_before = [], None, None, 0.0
  display = ProgressDisplay(enabled=progress and primary)

  def compiling(run: Run) -> None:
    nonlocal kept, compiled_before
    compiled_before = run.host.compile_s  # the sessions before this one
    if kept is not None:
      kept = run.host.step
      for g, logger in enumerate(loggers):  # nothing is written or set aside yet
        active = [s for s, i in zip(seeds, run.places.runs[g]) if i not in run.host.dropped]
        if logger is not None and active:
          logger.check_logged(run.sched.eval_every, kept, active)
    for damaged in run.damaged:
      say(f"note: {damaged}; set aside as checkpoints/{run.checkpointer.aside(damaged.step).name}")
    if run.damaged:
      say(f"note: resuming from step {run.host.step:,}, the newest intact checkpoint")
    elif kept is not None:
      say(f"resuming from step {run.host.step:,} (checkpoints/{run.host.step})")
    runs, devices = len(program.algos) * program.train.seeds, device_count(program.train)
    hosts = "" if jax.process_count() == 1 else f" of {jax.process_count()} processes"
    programs = "training, evaluation and init" if kept is None else "training and evaluation"
    say(
      f"compiling the {programs} programs of {', '.join(program.algos)} "
      f"({runs} runs, {program.train.env}) on "
      f"{'' if devices == 1 else f'{devices} x '}{jax.devices()[0].device_kind}{hosts} ..."
    )
    display.compiling()

  try:
    if started:  # before anything is written; a new program once it has its directory
      lock = hold(program.dir, primary)
    if primary and kept is None:  # a resume writes once its checkpoint is restored
      program.dir.mkdir(parents=True, exist_ok=True)  # first: a killed start is resumable
      write_json(program.dir / "config.json", program.config())
    if not started:
      lock = hold(program.dir, primary)
    if lock is not None and lock.note:
      say(lock.note)
    if primary and kept is None and configured:
      configured()
    for i in range(len(program.algos)):
      loggers.append(
        RunLogger(
          program.run_dir(i), program.run_config(i), seeds, progress=display, resume=started
        )
        if primary
        else None
      )
    checkpointer = Checkpointer(program.dir, keep=program.train.keep)
    main_thread = threading.current_thread() is threading.main_thread()
    previous = {s: signal.signal(s, abort) for s in _SIGNALS} if main_thread else {}
    try:
      run = Run(
        list(program.agents), program.train, loggers, checkpointer, kept is not None, compiling
      )
    finally:
      display.compiled()
      for s, handler in previous.items():
        signal.signal(s, handler)
    if primary and kept is not None:
      write_json(program.dir / "config.json", program.config())
      if configured:
        configured()
    total = f"{run.host.compile_s:.1f} s over every session: " if compiled_before else ""
    session = run.host.compile_s - compiled_before
    say(f"compiled in {session:.1f} s ({total}summary.json's compile_s); training")
    run.advance()
    run.finish()  # the loggers stop the progress bars before their last lines
  except (ValueError, NotADirectoryError, FileExistsError) as e:
    return stopped(display, f"error: {e}", EXIT_ERROR)
  except NonFiniteError as e:
    return stopped(display, f"error: {e}", EXIT_NONFINITE)
  except Interrupted as e:
    message = f"interrupted: {e}; checkpoint written; continue with {how}"
    return stopped(display, message, 128 + e.signum)
  except OSError as e:
    if e.errno not in NO_ROOM:
      raise
    return stopped(display, no_room(program, e, how), EXIT_ERROR)
  finally:
    for sink in (*loggers, checkpointer, lock):
      if sink is not None:
        sink.close()
    display.stop()
  return 0


def no_room(program: Program, error: OSError, how: str) -> str:
  """The line a run stopped by a full disk or quota (`error`) prints: the file it could
  not write, what is intact (each write is whole or absent) and how to go on once space is
  freed."""
  from snac_jax.checkpoint import latest_step

  step = latest_step(program.dir)
  what = f"error: {os.strerror(error.errno).lower()} writing {error.filename}"
  if not (program.dir / "config.json").is_file():
    return f"{what}; free space and run it again"
  if step is None:
    kept = "no checkpoint yet: the run starts again"
  else:
    kept = f"the checkpoint of step {step:,} and the metrics up to it are intact"
  return f"{what}; {kept}; free space and continue with {how}"


def stopped(display, line: str, code: int) -> int:
  """Stops the progress bars, then prints `line` below their last frame (on the display's
  console, stderr); returns `code`."""
  display.stop()
  display.console.print(line, markup=False, highlight=False, soft_wrap=True)
  return code


def program_stamp() -> str:
  """The time that names a new program directory: process 0's in a multi-host program."""
  import jax

  now = int(datetime.datetime.now().timestamp())
  if jax.process_count() > 1:
    from jax.experimental import multihost_utils

    now = int(multihost_utils.broadcast_one_to_all(np.int32(now)))
  return datetime.datetime.fromtimestamp(now).strftime("%Y%m%d-%H%M%S")


def distributed_error(coordinator, num_processes, process_id) -> str | None:
  """What is wrong with --distributed's settings, in one line naming the flag (those not
  given are JAX's to find); None if nothing."""
  if num_processes is not None and num_processes <= 0:
    return f"--num-processes must be a positive integer, got {num_processes}"
  if process_id is not None and process_id < 0:
    return f"--process-id must be a non-negative integer, got {process_id}"
  if process_id is not None and num_processes is not None and process_id >= num_processes:
    return (
      f"--process-id {process_id} is not below --num-processes {num_processes} (ids count from 0)"
    )
  if coordinator is not None:
    host, _, port = coordinator.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 2**16:
      return f"--coordinator must be HOST:PORT (a port from 1 to 65535), got {coordinator!r}"
  return None


def main(argv=None) -> int:
  """`experiments/run.py`: train the presets of --algo side by side, or --resume DIR."""
  args = parse(argv)
  if not args.distributed and any(
    v is not None for v in (args.coordinator, args.num_processes, args.process_id)
  ):
    print(
      "error: --coordinator, --num-processes and --process-id need --distributed", file=sys.stderr
    )
    return EXIT_ERROR
  if args.distributed:
    from snac_jax.sharding import initialize

    if error := distributed_error(args.coordinator, args.num_processes, args.process_id):
      print(f"error: {error}", file=sys.stderr)
      return EXIT_ERROR
    initialize(args.coordinator, args.num_processes, args.process_id)
  flags = {k: getattr(args, k) for k in TRAIN_FLAGS}
  agent = {k: getattr(args, k) for k in AGENT_FLAGS}
  try:
    algos = None if args.algo is None else split_algos(args.algo)
    sweep = parse_sweep(args.sweep)
    if args.resume:
      program = resumed_program(args.resume, flags, algos, agent, args.brax_solver, sweep)
      if args.out is not None:
        raise ValueError("--out cannot be combined with --resume (the run stays where it is)")
    else:
      stamp = program_stamp()
      env = args.env or DEFAULTS["env"]
      not_results(pathlib.Path(args.out or DEFAULTS["out"]))
      program = make_program(
        pathlib.Path(args.out or DEFAULTS["out"]) / f"{env}_{stamp}",
        split_algos(DEFAULTS["algo"]) if algos is None else algos,
        flags,
        fast_solver=not args.brax_solver,
        agent=agent,
        sweep=sweep,
      )
  except ValueError as e:
    print(f"error: {flag_names(e)}", file=sys.stderr)
    return EXIT_ERROR
  if args.env is None and not args.resume and (note := cpu_note(program)):
    print(note, file=sys.stderr)
  return train_program(program, progress=not args.no_progress)


def cpu_note(program: Program) -> str | None:
  """On a CPU, what `program` (the defaults, sized for a GPU) costs, and the CPU example
  to run instead; None elsewhere."""
  import jax

  from snac_jax.trainer import device_memory_bytes, replay_bytes

  if jax.default_backend() != "cpu":
    return None
  runs = len(program.algos) * program.train.seeds
  need = runs * replay_bytes(program.train) / 1e9
  return (
    f"note: the defaults are sized for a GPU: here they train {program.train.env} on the CPU, "
    f"{runs} runs x {program.train.steps:,} steps with {need:.1f} GB of replay buffers (of "
    f"{device_memory_bytes() / 1e9:.0f} GB free; the time left shows after the first "
    f"chunk); a CPU example (README.md): {CPU_EXAMPLE}"
  )
