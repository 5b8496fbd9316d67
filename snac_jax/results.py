"""Run directories -> arrays: evaluation returns (seed x evaluation step) and logged metrics.

A run directory (`<program>/<algo>/`, written by `experiments/run.py`) holds `config.json`
({"algo", "agent", "train", "solver"}), `metrics.jsonl`, one line per seed per logging point, and,
once the run has finished, `summary.json`. A seed dropped for a NaN stops appearing in
`metrics.jsonl`; only the seeds that reached the run's last evaluation are loaded (the
others are listed in `RunData.dropped`). A file that is not what it should be is a one-line
ValueError naming it (and for `metrics.jsonl` the line), except a last line of
`metrics.jsonl` without its newline: a write in progress, or a run killed mid-write, which
is left out with a note (`RunData.notes`), as a missing `summary.json` (a run not finished)
is noted.
"""

import dataclasses
import json
import pathlib
from collections.abc import Iterable

import numpy as np

from snac_jax import versions
from snac_jax.config import FAST_SOLVER_ENVS, RESUMABLE, AgentConfig

_EVAL_PREFIX = "eval/"


@dataclasses.dataclass(frozen=True, eq=False)
class RunData:
  """One algorithm's run on one task, as arrays over seeds.

  Attributes:
    path: the run directory.
    algo: the run's algorithm (its preset name, `config["algo"]`).
    env: the task, `config["train"]["env"]`.
    config: the run's `config.json`.
    seeds: (S,) seed numbers of the reported seeds (those at the last evaluation).
    eval_steps: (E,) environment steps at which every reported seed has `eval/return`.
    eval_return: (S, E) evaluation return of each seed at each of `eval_steps`.
    log_steps: (L,) environment steps of the logged lines of the reported seeds.
    metrics: name -> (S, L) array of every logged metric other than `eval/...`
      (losses, `alpha`, `q/...`, `grad/...`, `sigma/...`, `train/episode_return`); NaN
      where a seed has no value (lines before learning starts lack the update metrics).
    dropped: seed numbers that stopped before the last evaluation (not in `seeds`).
    summary: the run's `summary.json`; None if it has none (the run has not finished).
    notes: what was noticed while loading: a last line left out, no `summary.json` or
      one older than the metrics (a run being continued to more steps), seeds dropped.
    parts: the run directories a joined run's seeds came from (`join_runs`); () for one.
    origins: a joined run's run directory of each of `seeds`; () for one (see `origin`).
  """

  path: pathlib.Path
  algo: str
  env: str
  config: dict
  seeds: np.ndarray
  eval_steps: np.ndarray
  eval_return: np.ndarray
  log_steps: np.ndarray
  metrics: dict[str, np.ndarray]
  dropped: tuple[int, ...] = ()
  summary: dict | None = None
  notes: tuple[str, ...] = ()
  parts: tuple[pathlib.Path, ...] = ()
  origins: tuple[pathlib.Path, ...] = ()

  def __post_init__(self):
    """A one-line ValueError for arrays whose shapes do not match (seeds x steps)."""
    if self.origins and len(self.origins) != len(self.seeds):
      raise ValueError(f"RunData.origins has {len(self.origins)} paths for {len(self.seeds)} seeds")
    for name in ("seeds", "eval_steps", "log_steps"):
      if np.ndim(getattr(self, name)) != 1:
        raise ValueError(f"RunData.{name} must be 1-D, got shape {np.shape(getattr(self, name))}")
    arrays = {"eval_return": (self.eval_return, "eval_steps")}
    arrays |= {f"metrics[{k!r}]": (v, "log_steps") for k, v in self.metrics.items()}
    for name, (value, steps) in arrays.items():
      expected = (len(self.seeds), len(getattr(self, steps)))
      if np.shape(value) != expected:
        raise ValueError(
          f"RunData.{name} has shape {np.shape(value)}, expected {expected} (seeds x {steps})"
        )

  def origin(self, seed) -> pathlib.Path:
    """The run directory that seed number `seed` came from: `path`, or a joined run's part;
    a one-line ValueError for a seed the run does not report."""
    seeds = self.seeds.tolist()
    if seed not in seeds:
      raise ValueError(f"{self.path} reports no seed {seed} (its seeds: {_span(seeds)})")
    return self.origins[seeds.index(seed)] if self.origins else self.path


def read_text(file: pathlib.Path) -> str:
  """The text of `file` (undecodable bytes replaced); a one-line ValueError naming it where
  it cannot be read (permissions, a device error)."""
  try:
    return file.read_text(errors="replace")
  except OSError as e:
    raise ValueError(f"{file} cannot be read ({e.strerror or e})") from None


def read_json(file: pathlib.Path):
  """The parsed JSON of `file`; a one-line ValueError naming it if it is not JSON."""
  try:
    return json.loads(read_text(file))
  except json.JSONDecodeError as e:
    raise ValueError(f"{file} is not JSON (line {e.lineno}: {e.msg})") from None


def _read_config(path: pathlib.Path) -> dict | None:
  """The parsed `config.json` of `path`, or None if it has none."""
  file = path / "config.json"
  return read_json(file) if file.is_file() else None


def metrics_line(text: str, file: pathlib.Path, i: int) -> dict:
  """Line `i` of `file` (a run's metrics.jsonl) parsed; a one-line ValueError naming them
  unless it is a JSON object with integer step and seed and numbers (NaN included) for the
  rest."""
  try:
    line = json.loads(text)
  except json.JSONDecodeError as e:
    raise ValueError(f"{file} line {i} is not JSON ({e.msg}): {text[:60]!r}") from None
  if not (isinstance(line, dict) and all(isinstance(line.get(k), int) for k in ("step", "seed"))):
    raise ValueError(f"{file} line {i} is not a metrics line (no integer step and seed)")
  for key, value in line.items():
    if key not in ("step", "seed") and (
      not isinstance(value, (int, float)) or isinstance(value, bool)
    ):
      raise ValueError(
        f"{file} line {i} is not a metrics line ({key} is {value!r:.60}, not a number)"
      )
  return line


def _read_lines(file: pathlib.Path) -> tuple[list[dict], str | None]:
  """The lines of `metrics.jsonl` (`metrics_line` each) and a note if its last line lacks
  its newline (a write in progress, or a run killed mid-write: that line is left out).
  A one-line ValueError names a line repeating a step of a seed (a run writes one)."""
  *complete, last = read_text(file).split("\n")
  lines = [metrics_line(text, file, i) for i, text in enumerate(complete, 1)]
  seen = {}  # (step, seed) -> its first line
  for i, line in enumerate(lines, 1):
    if (first := seen.setdefault((line["step"], line["seed"]), i)) != i:
      raise ValueError(
        f"{file} line {i} repeats step {line['step']:,} of seed {line['seed']} (line "
        f"{first}): a run writes one line per seed and step"
      )
  note = (
    f"{file} line {len(complete) + 1} has no newline (a write in progress, or a run killed "
    f"mid-write): left out"
    if last
    else None
  )
  return lines, note


def _finished(summary: dict | None, last: int) -> set:
  """The seeds a run's summary.json gives a final return (not those dropped for NaN), if
  it was written at `last`, the last evaluation step (not before a resume to more steps)."""
  seeds, returns = (summary or {}).get("seeds"), (summary or {}).get("final_return")
  if (summary or {}).get("steps") != last or not (
    isinstance(seeds, list) and isinstance(returns, list)
  ):
    return set()
  return {s for s, r in zip(seeds, returns) if isinstance(s, int) and r is not None}


def load_run(path) -> RunData:
  """Loads one run directory.

  Args:
    path: a run directory (`config.json` with "algo", and `metrics.jsonl`).

  Returns:
    A `RunData`; seeds in increasing order (those that evaluated at the last evaluation
    step), evaluation steps those where every one of them evaluated (the others are left
    out with a note).

  Raises:
    ValueError: (one line, naming the path, or the file and line) if `path` does not
      exist, is not a run directory, a file of it is not JSON (but for a last line of
      `metrics.jsonl` without its newline, left out with a note), its metrics hold no
      evaluation, or they lack the last evaluation of a seed summary.json says finished.
  """
  path = pathlib.Path(path)
  if not path.exists():
    raise ValueError(f"{path} does not exist")
  config = _read_config(path)
  if config is None:
    raise ValueError(f"{path} is not a run directory (no config.json)")
  train = config.get("train") if isinstance(config, dict) else None
  if not (
    isinstance(train, dict)
    and isinstance(config.get("algo"), str)
    and isinstance(train.get("env"), str)
  ):
    raise ValueError(
      f'{path / "config.json"} is not a run\'s config (no "algo" and train.env, or not names)'
    )
  if not (path / "metrics.jsonl").is_file():
    raise ValueError(f"{path} is not a run directory (no metrics.jsonl)")
  lines, note = _read_lines(path / "metrics.jsonl")
  notes = [] if note is None else [note]
  summary = None
  if (path / "summary.json").is_file():
    summary = read_json(path / "summary.json")
    if not isinstance(summary, dict):
      raise ValueError(f"{path / 'summary.json'} is not a run's summary (not a JSON object)")
  else:
    notes.append(f"{path} has no summary.json: the run has not finished")
  evals = [l for l in lines if "eval/return" in l]
  if not evals:
    raise ValueError(f"{path} has no evaluation (no eval/return in metrics.jsonl)")
  last, logged = max(l["step"] for l in evals), max(l["step"] for l in lines)
  if summary is not None and isinstance(summary.get("steps"), int) and summary["steps"] < logged:
    notes.append(
      f"{path / 'summary.json'} is of step {summary['steps']:,} and metrics.jsonl goes on to "
      f"{logged:,}: the run was continued past its summary and has not finished"
    )
  seeds = np.array(sorted({l["seed"] for l in evals if l["step"] == last}))
  if lost := sorted(_finished(summary, last) - set(seeds.tolist())):
    raise ValueError(
      f"{path / 'metrics.jsonl'} has no evaluation of seed {lost[0]} at its last step "
      f"{last:,}, though summary.json gives that seed's final return: lines were lost"
    )
  dropped = tuple(sorted({l["seed"] for l in lines} - set(seeds.tolist())))
  if dropped:
    notes.append(
      f"{path}: seed {', '.join(map(str, dropped))} stopped before the last evaluation (step "
      f"{last:,}), as a seed dropped for a non-finite value does, and is left out: the "
      f"statistics are over the {len(seeds)} other seeds"
    )
  row = {s: i for i, s in enumerate(seeds.tolist())}
  lines = [l for l in lines if l["seed"] in row]

  eval_by_step = {}
  for l in lines:
    if "eval/return" in l:
      eval_by_step.setdefault(l["step"], {})[l["seed"]] = l["eval/return"]
  eval_steps = np.array(sorted(t for t, v in eval_by_step.items() if len(v) == len(seeds)))
  if partial := sorted(t for t, v in eval_by_step.items() if len(v) < len(seeds)):
    shown = ", ".join(map(str, partial[:5])) + (", ..." if len(partial) > 5 else "")
    notes.append(
      f"{path}: {len(partial)} evaluation step(s) where not every seed evaluated left out ({shown})"
    )
  eval_return = np.array(
    [[eval_by_step[t][s] for t in eval_steps] for s in seeds.tolist()], dtype=float
  )

  log_steps = np.array(sorted({l["step"] for l in lines}))
  column = {t: j for j, t in enumerate(log_steps.tolist())}
  names = sorted({k for l in lines for k in l} - {"step", "seed"})
  metrics = {
    k: np.full((len(seeds), len(log_steps)), np.nan)
    for k in names
    if not k.startswith(_EVAL_PREFIX)
  }
  for l in lines:
    for k, v in l.items():
      if k in metrics:
        metrics[k][row[l["seed"]], column[l["step"]]] = v
  return RunData(
    path=path,
    algo=config["algo"],
    env=config["train"]["env"],
    config=config,
    seeds=seeds,
    eval_steps=eval_steps,
    eval_return=eval_return,
    log_steps=log_steps,
    metrics=metrics,
    dropped=dropped,
    summary=summary,
    notes=tuple(notes),
  )


def at_steps(run: RunData, steps) -> RunData:
  """`run` with only its evaluations at `steps` (eval_steps and eval_return)."""
  keep = np.isin(run.eval_steps, steps)
  return dataclasses.replace(
    run, eval_steps=run.eval_steps[keep], eval_return=run.eval_return[:, keep]
  )


# Train settings that do not shape a run's data: its seeds, what a resume may change, and
# whether depths shared one padded agent (the same computation; its numbers differ by
# float rounding, which training compounds, as between runs on two cards).
_NOT_DATA = ("seed", "seeds", "pad_depths", *(k for k in RESUMABLE if k != "steps"))


def _span(seeds) -> str:
  """'0-4', or '0, 2' where the numbers are not consecutive."""
  seeds = sorted(seeds)
  if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
    return f"{seeds[0]}-{seeds[-1]}"
  return ", ".join(map(str, seeds))


def _data_settings(config: dict) -> dict:
  """A run config's settings that shape its seeds' data, flat ("agent.tau", "train.utd",
  "solver"; train.fast_solver only where it changes the solver); the agent's as this
  version reads them (`AgentConfig.from_dict`: a field a version before it lacked at its
  default, what that version did), else as written."""
  agent = config.get("agent") or {}
  try:
    agent = AgentConfig.from_dict(agent).to_dict()
  except (TypeError, ValueError):
    pass
  flat = {f"agent.{k}": v for k, v in agent.items()}
  train = config.get("train") or {}
  # fast_solver changes only FAST_SOLVER_ENVS' settings (the solver record says what ran)
  ignored = _NOT_DATA + (() if train.get("env") in FAST_SOLVER_ENVS else ("fast_solver",))
  flat |= {f"train.{k}": v for k, v in train.items() if k not in ignored}
  return flat | {"solver": config.get("solver")}


def _seeds_text(seeds) -> str:
  """'seed 3' or 'seeds 0-4'."""
  return f"seed{'s' if len(seeds) > 1 else ''} {_span(seeds)}"


def _versions_differ(runs: list[RunData]) -> str:
  """Where the runs' summary.json `versions` differ, each value with the seeds it trained
  ("code 629ada2be453 (seeds 0-4) against 1f0c3e9a7d22 (seeds 5-9)"; `versions.shown`,
  a field not recorded "unrecorded"), and the runs that recorded none ("unrecorded for
  seed 9"); empty where they agree."""
  recorded = [(r.summary or {}).get("versions") for r in runs]
  seeds = [_seeds_text([*r.seeds.tolist(), *r.dropped]) for r in runs]
  have = [(v, s) for v, s in zip(recorded, seeds) if isinstance(v, dict)]
  missing = [s for v, s in zip(recorded, seeds) if not isinstance(v, dict)]
  clauses = [f"unrecorded for {', '.join(missing)}"] if have and missing else []

  shown = lambda v, k: "unrecorded" if k not in v else versions.shown(k, v[k])
  for key in dict.fromkeys(k for v, _ in have for k in v):
    values = [shown(v, key) for v, _ in have]
    if len(set(values)) > 1:
      clauses.append(f"{key} " + " against ".join(f"{x} ({s})" for x, (_, s) in zip(values, have)))
  return "; ".join(clauses)


def join_runs(runs: list[RunData]) -> RunData:
  """One run of the seeds of several: runs of one algorithm and task trained apart (e.g.
  `--seed 0 --seeds 5` and `--seed 5 --seeds 5`, one program each) with the same settings
  but their seeds, which must differ (a seed dropped in one run included), and the same
  evaluation and logging steps. Seeds in increasing order; the path, config and summary
  are the first run's, `parts` every run's path, the metrics those every run logs; the
  notes say which seeds came from which run, and where the runs' code or library versions
  differ (they join), or what an older version did not record: metrics (left out), the
  solver settings (joined outside `FAST_SOLVER_ENVS`, where they never changed; refused
  inside). A one-line ValueError naming the runs where they cannot be joined."""
  first, *others = runs
  if not others:
    return first
  for run in others:
    if (first.algo, first.env) != (run.algo, run.env):
      raise ValueError(f"{first.path} and {run.path} are not runs of one algorithm and task")
  # Outside FAST_SOLVER_ENVS every version stepped with Brax's own solver settings: a part
  # from before they were recorded joins the parts that record them (compared with the
  # first that does). Inside, no such part joins: those tasks' settings changed.
  recorded = [r for r in runs if r.config.get("solver") is not None]
  unrecorded = [r for r in runs if r.config.get("solver") is None]
  if unrecorded and first.env in FAST_SOLVER_ENVS:
    raise ValueError(
      f"{unrecorded[0].path} records no solver settings (a version before they were), and "
      f"{first.env}'s changed between versions: it joins no other run"
    )
  reference = recorded[0] if recorded and unrecorded else first
  owner = {s: reference.path for s in [*reference.seeds.tolist(), *reference.dropped]}
  settings = _data_settings(reference.config)
  for run in (r for r in runs if r is not reference):
    where = f"{reference.path} and {run.path} ({first.algo} on {first.env})"
    other = _data_settings(run.config)
    if run.config.get("solver") is None:
      other["solver"] = settings["solver"]
    if differ := sorted(
      k for k in settings.keys() | other.keys() if settings.get(k) != other.get(k)
    ):
      shown = lambda c, k: json.dumps(c[k]) if k in c else "absent"
      values = ", ".join(f"{k} ({shown(settings, k)} against {shown(other, k)})" for k in differ)
      raise ValueError(f"{where} differ in {values}: only seeds of one setting join")
    trained = [*run.seeds.tolist(), *run.dropped]
    if shared := sorted(set(trained) & set(owner)):
      raise ValueError(
        f"{run.path} and {owner[shared[0]]} both have {_seeds_text(shared)} ({first.algo} on "
        f"{first.env}): give each seed once"
      )
    owner |= {s: run.path for s in trained}
    for steps in ("eval_steps", "log_steps"):
      a, b = getattr(reference, steps), getattr(run, steps)
      if not np.array_equal(a, b):
        ends = lambda x: f"{len(x)} ending at {x[-1]:,}" if len(x) else "none"
        raise ValueError(
          f"{where} have different {steps} ({ends(a)} against {ends(b)}): only runs of the "
          f"same steps join, each finished"
        )
  order = np.argsort(np.concatenate([r.seeds for r in runs]), kind="stable")
  stack = lambda arrays: np.concatenate(arrays)[order]
  whence = "; ".join(f"{_seeds_text(r.seeds.tolist())} from {r.path}" for r in runs)
  trained_by = _versions_differ(runs)
  # Parts of one setting log different metrics only where their versions did.
  kept = [k for k in first.metrics if all(k in r.metrics for r in runs)]
  left = sorted({k for r in runs for k in r.metrics} - set(kept))
  older = []
  if unrecorded and recorded:
    seeds = _seeds_text([s for r in unrecorded for s in [*r.seeds.tolist(), *r.dropped]])
    older.append(
      f"solver settings unrecorded for {seeds} (a version before they were recorded): "
      f"{first.env} steps with Brax's own in every version"
    )
  if left:
    older.append(f"metrics not logged by every part, left out: {', '.join(left)}")
  origins = [r.origin(s) for r in runs for s in r.seeds.tolist()]
  return dataclasses.replace(
    first,
    seeds=stack([r.seeds for r in runs]),
    eval_return=stack([r.eval_return for r in runs]),
    metrics={k: stack([r.metrics[k] for r in runs]) for k in kept},
    dropped=tuple(sorted(s for r in runs for s in r.dropped)),
    notes=tuple(n for r in runs for n in r.notes)
    + (f"joined: {whence}: {len(order)} seeds",)
    + ((f"joined parts trained by different versions: {trained_by}",) if trained_by else ())
    + tuple(older),
    parts=tuple(r.path for r in runs),
    origins=tuple(origins[i] for i in order),
  )


def run_paths(path) -> list[pathlib.Path]:
  """The run directories of `path`: itself, or a program directory's, in config order."""
  path = pathlib.Path(path)
  config = _read_config(path)
  if isinstance(config, dict) and "algos" in config and "algo" not in config:
    return [path / algo for algo in config["algos"]]
  return [path]


def load_runs(paths: Iterable) -> list[RunData]:
  """Loads run directories and program directories.

  Args:
    paths: run directories, or program directories (`config.json` with "algos"), which
      stand for their algorithms' run directories in the order of their config.

  Returns:
    One `RunData` per run directory, in the order given.

  Raises:
    ValueError: (one line, naming the path) for a path that is not a run (see `load_run`).
  """
  return [load_run(p) for path in paths for p in run_paths(path)]
