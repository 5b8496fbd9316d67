"""The paper's studies as data, and the directory a study writes.

A study trains its algorithms side by side in one program per task (`snac_jax.cli`),
one task after another, then compares them. Its directory `<out>/<study>_<date-time>/`
holds `study.json` (the study, its algorithms and tasks, and the flags given), one
program directory per task (`<task>/`, see `snac_jax.cli`) and `comparison/`.
"""

import argparse
import dataclasses
import datetime
import json
import pathlib
import sys
from collections.abc import Callable
from typing import NamedTuple

from snac_jax import cli, results


class Gradient(NamedTuple):
  """What the paper says of two algorithms' gradient sizes over training, as compare.py
  tests it (`stats.welch_gradients`): the sign of first minus second; for a decline, of
  first's alone, the sign of their change over training (`stats.gradient_decline`)."""

  metric: str  # "norm" (the gradient norm) or "mean" (the magnitude of the mean gradient)
  network: str  # "actor", or "critic" (every critic)
  sign: int  # -1: first's gradients are smaller (a decline: they fall); +1: larger
  source: str  # where the paper says it, in its words
  layers: tuple[str, ...] = ()  # none: every layer of the network that both runs log
  # "average"; "fluctuation" (how much they jump between logged steps); "decline"
  measure: str = "average"


class Claim(NamedTuple):
  """What the paper says of two algorithms' final returns, spreads, early learning (its
  spread, and the policy's concentration) and gradients, as compare.py tests it: the sign it
  gives first minus second (+1, -1, or 0 where it says nothing)."""

  first: str
  second: str
  returns: int  # +1: first's final return is higher; -1: lower
  spread: int  # -1: first spreads less across seeds; +1: more
  source: str  # where the paper says it, in its words
  tasks: tuple[str, ...] = ()  # the tasks it is said of; none: every task of its study
  early: int = 0  # +1: first learns faster (a higher mean return early in training); -1: slower
  gradients: tuple[Gradient, ...] = ()
  # -1: first is steadier early (its seeds' early returns spread less); +1: less steady
  early_spread: int = 0
  # -1: first's policy is more concentrated early (a smaller Gaussian std); +1: less
  policy_std: int = 0


def claims_on(task: str, claims: tuple[Claim, ...]) -> tuple[Claim, ...]:
  """The claims of `task`: for each pair, the claim said of `task`, else the one said of
  every task."""
  chosen = {}
  for c in claims:
    if not c.tasks or task in c.tasks:
      pair = (c.first, c.second)
      if c.tasks or pair not in chosen:
        chosen[pair] = c
  return tuple(chosen.values())


# Figures 1 and 2, of Humanoid: SNAC's gradients smaller than SAC's in every layer, and
# its norms less variable (for their size, step to step: smaller norms vary less by scale
# alone); Section 4: SNAC's norms fall over training, in every layer. Untested: "bounded";
# Figure 1's "less variability" of the mean gradients is their magnitude's claim (they swing
# about 0).
_FIGURE_1 = (
  "Figure 1: SAC has large gradient estimates with excessive noise. When spectral "
  "normalization is applied (SNAC), the magnitudes of averaged gradient estimation is "
  "largely reduced"
)
_FIGURE_2 = (
  "Figure 2: SAC has large gradient norms. When spectral normalization is applied (SNAC), "
  "the norms are bounded and less variable"
)
_SECTION_4 = (
  "Section 4: Unlike SAC, SNAC achieves well-behaved gradients. The gradient norms of all "
  "layers of actor and critics are bounded and decrease as training progresses"
)
_SMALLER = tuple(
  Gradient(metric, network, -1, source, measure=measure)
  for metric, source, measure in (
    ("norm", _FIGURE_2, "average"),
    ("mean", _FIGURE_1, "average"),
    ("norm", _FIGURE_2, "fluctuation"),
  )
  for network in ("actor", "critic")
) + tuple(
  Gradient("norm", network, -1, _SECTION_4, measure="decline") for network in ("actor", "critic")
)
# Figure 6 shows the first and last layers; of the actor, those every depth has.
_FIGURE_6 = (
  "Section 5.2.2 and Figure 6: the average gradients of the policy network for SNAC_4 are "
  "smaller than those of SNAC and SNAC_2"
)
_ACTOR_ENDS = ("layer0", "mean", "log_std")

# Table 1's claims, which Tables 2 and 3 and the depth study (with sac and snac) also test:
# Section 5.1 makes two exceptions to the table's caption.
_SNAC = (
  Claim("snac", "sac", +1, -1, "Table 1: SNAC outperforms SAC, with less variance"),
  Claim(
    "snac",
    "sac",
    +1,
    -1,
    "Table 1: SNAC outperforms SAC, with less variance; Section 5.1: SNAC outperforms SAC "
    "on high dimensional tasks like Ant-v2 ... and Humanoid-v2 ..., achieving "
    "state-of-the-art final performance and sample efficiency on Humanoid-v2",
    ("humanoid",),
    early=+1,
    gradients=_SMALLER,
  ),
  Claim(
    "snac",
    "sac",
    0,
    -1,
    "Section 5.1: SNAC traded off marginal performance gains for stability, but the "
    "difference in performance is statistically insignificant as shown by Welch's t-test "
    "for Walker-2d",
    ("walker2d",),
  ),
  Claim(
    "snac",
    "sac",
    +1,
    0,
    "Section 5.1: On low-dimensional tasks like HalfCheetah-v2 ... SNAC also performs "
    "better than SAC. ... SNAC achieves a statistically significant decrease in variance "
    "across most tasks ... except for the highly stable HalfCheetah environment",
    ("halfcheetah",),
  ),
)


class Study(NamedTuple):
  """One of the paper's experiments: which algorithms, on which tasks, and its claims."""

  algos: tuple[str, ...]  # presets, trained side by side on each task
  tasks: tuple[str, ...]  # the paper's tasks (Brax's, on MJX)
  about: str  # what the study reproduces, in one line
  # Studies whose algorithms this one trains together: it compares each of them apart
  # (`comparison/<study>/`, on every task) instead of all its algorithms at once.
  parts: tuple[str, ...] = ()
  # The pairs compare.py tests, each in the paper's direction, on each task those
  # `claims_on` it; none: each algorithm against sac, claiming a higher return and less
  # spread.
  claims: tuple[Claim, ...] = ()


_FASTER = (
  "Section 5.2.1: All versions of SNAC_2 learn a reasonably performant policy faster than "
  "SAC and SNAC"
)
_EARLY_4 = (
  "Section 5.2.2: SNAC_4 quickly learns meaningful behaviour and is more sample efficient "
  "and stable than the other two implementations during the early part of the training "
  "(500k steps)"
)
_CONCENTRATED = (
  "Section 5.2.2: Constraining all the hidden layers of the deeper actor network of SNAC_4 "
  "makes the network extremely smooth and significantly reduces the magnitudes of the "
  "gradients. As a result, the Gaussian policy becomes too concentrated too early in the "
  "training causing under-exploration"
)

# Algorithms in the order of the paper's tables (Table 1 has SNAC first).
STUDIES = {
  "table1": Study(
    ("snac", "sac"),
    ("hopper", "walker2d", "halfcheetah", "ant", "humanoid"),
    "Table 1: SNAC and SAC on five MuJoCo tasks",
    claims=_SNAC,
  ),
  "table2": Study(
    ("sac", "snac", "snac_2[-1]", "snac_2[-2]", "snac_2[-3]", "snac_2[-3,-2]"),
    ("humanoid", "walker2d"),
    "Table 2: spectral norm on different layers of two hidden layers",
    claims=(
      *_SNAC,
      *(
        Claim(
          "snac_2[-3,-2]",
          other,
          +1,
          0,
          "Table 2: SNAC_2[-3,-2] outperforms all algorithms"
          + ("; " + _FASTER if other in ("sac", "snac") else ""),
          early=+1 if other in ("sac", "snac") else 0,
        )
        for other in ("sac", "snac", "snac_2[-1]", "snac_2[-2]", "snac_2[-3]")
      ),
      *(
        Claim(
          variant,
          "snac",
          -1,
          0,
          "Section 5.2.1: except for SNAC_2[-3,-2], all implementations of SNAC_2 have "
          "poorer asymptotic performance compared to SNAC; " + _FASTER,
          early=+1,
        )
        for variant in ("snac_2[-1]", "snac_2[-2]", "snac_2[-3]")
      ),
      *(
        Claim(variant, "sac", 0, 0, _FASTER, early=+1)
        for variant in ("snac_2[-1]", "snac_2[-2]", "snac_2[-3]")
      ),
    ),
  ),
  "table3": Study(
    ("sac", "snac", "snac_one"),
    ("walker2d", "humanoid"),
    "Table 3: SNAC with one critic (over-estimation bias)",
    claims=(
      *_SNAC,
      *(
        Claim(
          "snac_one",
          other,
          -1,
          +1,
          "Table 3: SNAC_One performs worse than SNAC and SAC on all tasks and is highly "
          "unstable compared to them",
        )
        for other in ("sac", "snac")
      ),
      # The text's 'highly unstable' against the table's Walker2d row, where SNAC_One
      # spreads less than SAC: no spread is claimed there.
      Claim(
        "snac_one",
        "sac",
        -1,
        0,
        "Table 3: SNAC_One performs worse than SAC and SNAC on both tasks (Walker2d: SAC "
        "5524.9 ± 726.9, SNAC_One 4391.5 ± 618.4)",
        ("walker2d",),
      ),
    ),
  ),
  "depth": Study(
    ("sac", "snac", "snac_2[-3,-2]", "snac_4"),
    ("humanoid",),
    "Figures 5-6: spectral norm on every hidden layer of deeper networks",
    claims=(
      *_SNAC,
      Claim(
        "snac_2[-3,-2]",
        "snac",
        +1,
        0,
        "Section 5.2.2: SNAC_2 has the best asymptotic performance among different "
        "implementations of SNAC",
      ),
      Claim(
        "snac_2[-3,-2]",
        "snac_4",
        +1,
        0,
        "Section 5.2.2: SNAC_2 has the best asymptotic performance among different "
        "implementations of SNAC (SNAC_4 plateaus below it); " + _EARLY_4 + "; " + _CONCENTRATED,
        early=-1,
        gradients=(Gradient("mean", "actor", +1, _FIGURE_6, _ACTOR_ENDS),),
        early_spread=+1,
        policy_std=+1,
      ),
      Claim(
        "snac_4",
        "snac",
        0,
        0,
        _EARLY_4 + "; " + _CONCENTRATED,
        early=+1,
        gradients=(Gradient("mean", "actor", -1, _FIGURE_6, _ACTOR_ENDS),),
        early_spread=-1,
        policy_std=-1,
      ),
    ),
  ),
  # Tables 2 and 3 and the depth study in one program per task: one agent per depth
  # (`TrainConfig.pad_depths` joins them), so a task's whole study is one program.
  "paper": Study(
    (
      "sac",
      "snac",
      "snac_2[-1]",
      "snac_2[-2]",
      "snac_2[-3]",
      "snac_2[-3,-2]",
      "snac_one",
      "snac_4",
    ),
    ("humanoid", "walker2d"),
    "Tables 2 and 3 and the depth study in one program per task, each compared apart",
    ("table2", "table3", "depth"),
  ),
  # Beyond the paper: its closing hypothesis, that a relaxed constraint (c above 1, or
  # the actor or the critics left free) trades stability for performance better.
  "lipschitz": Study(
    (
      "sac",
      "snac[lipschitz=0.5]",
      "snac[lipschitz=1]",
      "snac[lipschitz=2]",
      "snac[lipschitz=4]",
      "snac_actor",
      "snac_critic",
    ),
    ("humanoid",),
    "beyond the paper: SNAC's Lipschitz constant c, and the actor or critics alone",
  ),
}
# The paper's protocol where it differs from `cli.DEFAULTS`: 3M steps, one environment per
# seed (logging and 10 evaluation episodes every 1000 steps), 5 seeds (with 5, the paired
# signed-rank test across seeds cannot reach p < 0.05; the unpaired tests can).
PAPER = dict(steps=3_000_000, num_envs=1, seeds=5)

# The final returns the paper reports (mean ± std over 5 seeds, at 3M steps, on Gym's -v2
# tasks: comparable in kind, not to the digit), by task and preset, with the table.
PAPER_RETURNS = {
  ("hopper", "snac"): (3260.2, 46.5, "Table 1"),
  ("hopper", "sac"): (2980.6, 546.1, "Table 1"),
  ("walker2d", "snac"): (5428.6, 169.7, "Tables 1-3"),
  ("walker2d", "sac"): (5524.9, 726.9, "Tables 1-3"),
  ("halfcheetah", "snac"): (15212.8, 697.3, "Table 1"),
  ("halfcheetah", "sac"): (14263.0, 608.1, "Table 1"),
  ("ant", "snac"): (6716.6, 225.41, "Table 1"),
  ("ant", "sac"): (4911.7, 1638.6, "Table 1"),
  ("humanoid", "snac"): (7765.1, 256.42, "Tables 1-3"),
  ("humanoid", "sac"): (5701.4, 1286.0, "Tables 1-3"),
  ("humanoid", "snac_2[-1]"): (7571.8, 312.5, "Table 2"),
  ("humanoid", "snac_2[-2]"): (7761.3, 161.3, "Table 2"),
  ("humanoid", "snac_2[-3]"): (7552.0, 179.5, "Table 2"),
  ("humanoid", "snac_2[-3,-2]"): (8390.4, 187.1, "Table 2"),
  ("walker2d", "snac_2[-1]"): (5325.7, 233.5, "Table 2"),
  ("walker2d", "snac_2[-2]"): (5384.9, 479.1, "Table 2"),
  ("walker2d", "snac_2[-3]"): (5214.3, 243.4, "Table 2"),
  ("walker2d", "snac_2[-3,-2]"): (5560.1, 204.6, "Table 2"),
  ("humanoid", "snac_one"): (4524.8, 1312.2, "Table 3"),
  ("walker2d", "snac_one"): (4391.5, 618.4, "Table 3"),
}


class Look(NamedTuple):
  """A test chosen after its data were seen: its verdict is exploratory on any run of those
  algorithms and task that shares a seen seed's number and the `train` settings that, with
  it, fix the seed's environment keys and warm-up data, whatever the study or program."""

  # the claim rows it covers: "early" (the early window: learning faster, a steadier start
  # and a concentrated policy), "early_spread" (a steadier start), "policy" (a
  # concentrated policy), "gradients" (two runs' gradient sizes) or "decline" (one run's
  # falling norms)
  test: str
  task: str
  algos: tuple[str, ...]
  seeds: tuple[int, ...]
  train: dict  # the runs' config["train"] settings the seen data had
  why: str


# Every test chosen after a look at its data (experiments/results/PREDICTIONS.md).
_HUMANOID_RUN = dict(num_envs=16, warmup=10_000)  # 2026-12-14_humanoid_sac_snac
LOOKS = (
  Look(
    "early",
    "humanoid",
    ("sac", "snac"),
    (0, 1, 2, 3, 4),
    _HUMANOID_RUN,
    "the test's window (500k steps) was chosen after a look at these seeds' data (humanoid's "
    "sac and snac seeds 0-4 at 16 environments per seed; PREDICTIONS.md, 2026-12-21 07:55 "
    "UTC)",
  ),
  Look(
    "early_spread",
    "humanoid",
    ("sac", "snac"),
    (0, 1, 2, 3, 4),
    _HUMANOID_RUN,
    "the test was chosen (2026-12-21) after these seeds' early curves had been plotted and "
    "their early returns tested (humanoid's sac and snac seeds 0-4 at 16 environments per "
    "seed; PREDICTIONS.md, 16:30 UTC)",
  ),
  Look(
    "gradients",
    "humanoid",
    ("sac", "snac"),
    (0, 1, 2, 3, 4),
    _HUMANOID_RUN,
    "the test was chosen (2026-12-21) after these seeds' gradients had been plotted and "
    "described (humanoid's sac and snac seeds 0-4 at 16 environments per seed)",
  ),
  Look(
    "decline",
    "humanoid",
    ("snac",),
    (0, 1, 2, 3, 4),
    _HUMANOID_RUN,
    "the test was chosen (2026-12-21) after these seeds' norms had been plotted and "
    "described, and it replaced a test of the last tenth against the first whose verdicts "
    "on them (opposite for the actor, not confirmed for the critics) turned on the window "
    "(humanoid's snac seeds 0-4 at 16 environments per seed; PREDICTIONS.md, 13:51 UTC)",
  ),
)


def looked_at(test: str, runs: list[results.RunData]) -> str | None:
  """Why a `test` row over `runs` (a pair's) is exploratory: the `LOOKS` whose data one
  of them shares (a seed and its settings), or None."""
  why = [
    look.why
    for look in LOOKS
    if look.test == test
    and any(
      r.env == look.task
      and r.algo in look.algos
      and set(r.seeds.tolist()) & set(look.seeds)
      and all(r.config.get("train", {}).get(k) == v for k, v in look.train.items())
      for r in runs
    )
  ]
  return "; ".join(why) or None


@dataclasses.dataclass(frozen=True)
class Plan:
  """A study ready to train: its directory, its record and one checked program per task."""

  dir: pathlib.Path
  record: dict  # study.json: study, algos, tasks, flags (those given)
  programs: tuple[cli.Program, ...]


def settings(flags: dict) -> dict:
  """Every setting of a study from the flags given: else the paper's, else `cli.DEFAULTS`."""
  given = {k: v for k, v in flags.items() if v is not None}
  return cli.derived(cli.DEFAULTS | PAPER | given) | {
    "agent": {k: given.get(k) for k in cli.AGENT_FLAGS},
    "brax_solver": given.get("brax_solver", False),
  }


def parse_tasks(text: str | None, study: str) -> tuple[str, ...]:
  """--tasks (comma-separated task names), or the study's own tasks when None; a one-line
  ValueError for an unknown study or task."""
  from snac_jax.config import ENV_NAMES

  if study not in STUDIES:
    raise ValueError(f"unknown study {study!r}; valid: {', '.join(STUDIES)}")
  if text is None:
    return STUDIES[study].tasks
  tasks = tuple(t.strip() for t in text.split(",") if t.strip())
  if not tasks or len(set(tasks)) != len(tasks):
    raise ValueError(f"--tasks must name distinct tasks, got {text!r}")
  for task in tasks:
    if task not in ENV_NAMES:
      raise ValueError(f"unknown task {task!r}; valid: {', '.join(ENV_NAMES)}")
  return tasks


def _program(directory: pathlib.Path, record: dict, task: str) -> cli.Program:
  """The program of `task` in the study `record`: continued if started, else new; checked
  (one-line ValueError naming the task), nothing is created."""
  program_dir, s = directory / task, settings(record["flags"])
  if not (program_dir / "config.json").exists() and any(program_dir.glob("*")):
    raise ValueError(
      f"{program_dir} holds a started program without its config.json: put the file back to resume"
    )
  try:
    if (program_dir / "config.json").exists():
      return cli.resumed_program(program_dir, {k: s[k] for k in cli.RESUMABLE}, record["algos"])
    return cli.make_program(
      program_dir,
      record["algos"],
      s | {"env": task},
      fast_solver=not s["brax_solver"],
      agent=s["agent"],
    )
  except ValueError as e:
    raise ValueError(f"{task}: {cli.flag_names(e)}") from None


def new_plan(name: str, tasks: str | None, flags: dict, out) -> Plan:
  """A new study `out/<name>_<date-time>/`; `flags` (`cli.TRAIN_FLAGS` less env,
  `cli.AGENT_FLAGS` and brax_solver) are None where not given. Every task's program is
  checked, nothing is created."""
  tasks = parse_tasks(tasks, name)
  stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
  directory = pathlib.Path(out) / f"{name}_{stamp}"
  if (directory / "study.json").exists():
    raise ValueError(f"{directory} holds a study already")
  cli.creatable(directory.parent)
  cli.not_results(directory.parent)
  given = {k: v for k, v in flags.items() if v is not None}
  record = {"study": name, "algos": list(STUDIES[name].algos), "tasks": list(tasks), "flags": given}
  return Plan(directory, record, tuple(_program(directory, record, t) for t in tasks))


def _flag_types() -> dict:
  """What study.json's flags hold, by flag: the JSON types their values may have, by how
  the training command's parser reads each (a switch: bool; a list of layers: list)."""
  parser = argparse.ArgumentParser(add_help=False)
  cli.add_run_flags(parser)
  json_types = {int: int, float: (int, float), cli.layer_list: list, None: str}
  taken = {*cli.TRAIN_FLAGS, *cli.AGENT_FLAGS, "brax_solver"} - {"env"}
  return {
    a.dest: bool if a.nargs == 0 else json_types[a.type] for a in parser._actions if a.dest in taken
  }


_FLAG_TYPES = _flag_types()


def load_record(directory) -> dict:
  """The study.json of a study directory; a one-line ValueError if it holds none."""
  path = pathlib.Path(directory) / "study.json"
  if not path.parent.exists():
    raise ValueError(f"{directory} does not exist")
  if not path.is_file():
    raise ValueError(f"{directory} is not a study directory (no study.json)")
  try:
    record = json.loads(results.read_text(path))
    if not (
      record["study"] and record["algos"] and record["tasks"] and isinstance(record["flags"], dict)
    ):
      raise KeyError
  except (json.JSONDecodeError, KeyError, TypeError):
    raise ValueError(f"{path} is not a snac_jax study record") from None
  if not isinstance(record["study"], str) or record["study"] not in STUDIES:
    raise ValueError(
      f"{path} names the study {record['study']!r}, which this version does not have "
      f"({', '.join(STUDIES)})"
    )
  study = STUDIES[record["study"]]
  if record["algos"] != list(study.algos):
    raise ValueError(
      f"{path} gives the algos {record['algos']!r}, where {record['study']} trains "
      f"{list(study.algos)!r}: it was edited, or written by another version"
    )
  tasks = record["tasks"]
  if not (isinstance(tasks, list) and all(isinstance(t, str) for t in tasks)):
    raise ValueError(f"{path} gives the tasks {tasks!r}, not a list of task names")
  try:
    parse_tasks(",".join(tasks), record["study"])
  except ValueError as e:
    raise ValueError(f"{path}: {e}") from None
  for key, value in record["flags"].items():
    if key not in _FLAG_TYPES:
      raise ValueError(f"{path} gives the flag {key!r}, which a study does not take")
    if not isinstance(value, _FLAG_TYPES[key]) or isinstance(value, bool) != (
      _FLAG_TYPES[key] is bool
    ):
      raise ValueError(f"{path} gives {key} as {value!r}, not what --{key.replace('_', '-')} takes")
  return record


def _pads_depths(program_dir: pathlib.Path) -> bool:
  """Whether the program started in `program_dir` pads depths; False where none started
  (or its config.json cannot be read: `_program` names that)."""
  try:
    return cli.load_program(program_dir).train.pad_depths
  except ValueError:
    return False


def resumed_plan(directory, name: str | None, tasks: str | None, flags: dict) -> Plan:
  """The study of `directory` with the flags a resume may change (`cli.RESUMABLE`) applied;
  a study name, tasks or other flags given must equal the study's (one-line ValueError).
  Started programs continue, unstarted ones start (depths padded where a study from before
  pad_depths was recorded padded its started ones); each is checked, nothing is created."""
  directory = pathlib.Path(directory)
  record = load_record(directory)
  if name is not None and name != record["study"]:
    raise ValueError(f"study {name} conflicts with {directory}'s, {record['study']}")
  if tasks is not None and list(parse_tasks(tasks, record["study"])) != record["tasks"]:
    raise ValueError(f"--tasks {tasks} conflicts with the study's {','.join(record['tasks'])}")
  if "pad_depths" not in record["flags"] and any(
    _pads_depths(directory / task) for task in record["tasks"]
  ):
    record = record | {"flags": record["flags"] | {"pad_depths": True}}
  saved = settings(record["flags"])
  saved |= saved.pop("agent")  # the agent flags given (None: each preset's own)
  programs = lambda record: [_program(directory, record, t) for t in record["tasks"]]
  for key, value in flags.items():
    was = tuple(saved[key]) if isinstance(saved[key], list) else saved[key]  # JSON's lists
    if value is None or key in cli.RESUMABLE or value == was:
      continue
    if key in cli.AGENT_FLAGS and was is None:  # not given: equal if every config has it
      agents = [a for p in programs(record) for a in p.agents]
      if all(cli.sets(a, key, value) for a in agents):
        continue
      own = {cli.acting(a, key) for a in agents}
      was = f"presets' own ({', '.join(sorted(map(repr, own)))})"
    else:
      was = repr(saved[key])
    raise ValueError(
      f"--{key.replace('_', '-')} {value} conflicts with the study's {was}; a resumed "
      f"study may change only {', '.join('--' + r.replace('_', '-') for r in cli.RESUMABLE)}"
    )
  changes = {k: flags[k] for k in cli.RESUMABLE if flags.get(k) is not None}
  record = record | {"flags": record["flags"] | changes}
  return Plan(directory, record, tuple(programs(record)))


def run(plan: Plan, compare: Callable[[list[str]], int], progress: bool = True) -> int:
  """Trains each task's program in turn (skipping finished ones), then calls `compare`
  (`experiments/compare.py`'s main) on them all with the study's claims, or on each of the
  study's `parts` apart (their algorithms' runs, with the part's claims); returns the exit
  status.

  A new study writes study.json first; a resumed one writes its changed flags only once a
  program has taken them (its restore succeeded), so a resume that fails changes nothing.
  """
  from snac_jax.logging import write_json

  record = lambda: write_json(plan.dir / "study.json", plan.record)
  if not (plan.dir / "study.json").exists():
    plan.dir.mkdir(parents=True, exist_ok=True)
    record()
  name, n = plan.record["study"], len(plan.programs)
  for i, program in enumerate(plan.programs):
    task = program.train.env
    if (step := cli.finished(program)) is not None:
      print(f"{name} {i + 1}/{n} {task}: finished at step {step:,}; skipped", file=sys.stderr)
      continue
    print(
      f"{name} {i + 1}/{n} {task}: {', '.join(program.algos)} -> {program.dir}", file=sys.stderr
    )
    resume = f"python experiments/paper.py --resume {plan.dir}"
    if code := cli.train_program(
      program, progress=progress, resume_command=resume, configured=record
    ):
      then = "once what the line above names is mended, " if code == cli.EXIT_ERROR else ""
      print(
        f"{name} stopped at {task} (exit status {code}); {then}continue with {resume}",
        file=sys.stderr,
      )
      return code
  parts = STUDIES[name].parts
  if not parts:
    dirs = [str(p.dir) for p in plan.programs]
    return compare([*dirs, "--study", name, "--out", str(plan.dir / "comparison")])
  for part in parts:
    runs = [str(p.dir / algo) for p in plan.programs for algo in STUDIES[part].algos]
    if code := compare([*runs, "--study", part, "--out", str(plan.dir / "comparison" / part)]):
      return code
  return 0
