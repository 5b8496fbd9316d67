"""Run directories -> arrays: evaluation returns (seed x evaluation step) and logged metrics.

A run directory (`<program>/<algo>/`, written by `experiments/run.py`) holds `config.json`
({"algo", "agent", "train"}) and `metrics.jsonl`, one line per seed per logging point.
A seed dropped for a NaN stops appearing in `metrics.jsonl`; only the seeds that reached
the run's last evaluation are loaded (the others are listed in `RunData.dropped`).
"""

import dataclasses
import json
import pathlib
from collections.abc import Iterable

import numpy as np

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


def _read_config(path: pathlib.Path) -> dict | None:
  """The parsed `config.json` of `path`, or None if it is missing or not JSON."""
  try:
    return json.loads((path / "config.json").read_text())
  except (OSError, json.JSONDecodeError):
    return None


def _read_lines(path: pathlib.Path) -> list[dict]:
  """The complete lines of `metrics.jsonl` (a line still being written is left out)."""
  text = (path / "metrics.jsonl").read_text()
  return [json.loads(l) for l in text.splitlines(keepends=True) if l.endswith("\n")]


def load_run(path) -> RunData:
  """Loads one run directory.

  Args:
    path: a run directory (`config.json` with "algo", and `metrics.jsonl`).

  Returns:
    A `RunData`; seeds in increasing order.

  Raises:
    ValueError: (one line, naming the path) if `path` does not exist, is not a run
      directory or its metrics hold no evaluation.
  """
  path = pathlib.Path(path)
  if not path.exists():
    raise ValueError(f"{path} does not exist")
  config = _read_config(path)
  if not isinstance(config, dict) or "algo" not in config or "env" not in config.get("train", {}):
    raise ValueError(f'{path} is not a run directory (no config.json with "algo" and train.env)')
  if not (path / "metrics.jsonl").is_file():
    raise ValueError(f"{path} is not a run directory (no metrics.jsonl)")
  lines = _read_lines(path)
  evals = [l for l in lines if "eval/return" in l]
  if not evals:
    raise ValueError(f"{path} has no evaluation (no eval/return in metrics.jsonl)")
  last = max(l["step"] for l in evals)
  seeds = np.array(sorted({l["seed"] for l in evals if l["step"] == last}))
  dropped = tuple(sorted({l["seed"] for l in lines} - set(seeds.tolist())))
  row = {s: i for i, s in enumerate(seeds.tolist())}
  lines = [l for l in lines if l["seed"] in row]

  eval_by_step = {}
  for l in lines:
    if "eval/return" in l:
      eval_by_step.setdefault(l["step"], {})[l["seed"]] = l["eval/return"]
  eval_steps = np.array(sorted(t for t, v in eval_by_step.items() if len(v) == len(seeds)))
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
