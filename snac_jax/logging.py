"""Host-side sinks for a run directory: config.json, metrics.jsonl, TensorBoard, progress."""

import json
import math
import pathlib
import time

import jax
import numpy as np
from rich.console import Console
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                           TimeElapsedColumn, TimeRemainingColumn)
from tensorboardX import SummaryWriter

_CPU_WARN_S = 600  # a CPU run expected to last longer than this says so


def write_json(path: pathlib.Path, data: dict) -> None:
  """Writes `data` atomically (temporary file, then rename)."""
  tmp = path.with_suffix(path.suffix + ".tmp")
  tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
  tmp.replace(path)


class RunLogger:
  """Writes one algorithm's run: a line per seed per logging point, TensorBoard, summary.

  Args:
    run_dir: the run's directory; created, and must not hold a run already.
    config: everything that defines the run (saved as `config.json`).
    seeds: the seed number of each vmapped run, in order.
    progress: show a rich progress bar (steps, steps/s, ETA, last evaluation return).
    console: where the bar and messages go.
    resume: continue the run in `run_dir`: config.json is rewritten with `config` once
      the run has restored, and logged lines past the step it restarts from are dropped.
  """

  def __init__(self, run_dir, config: dict, seeds: list[int], progress: bool = True,
               console: Console | None = None, resume: bool = False):
    self.dir = pathlib.Path(run_dir)
    self.resume, self.config = resume, config
    self.metrics_file = None
    if not resume:
      if (self.dir / "config.json").exists():
        raise ValueError(f"{self.dir} already holds a run; choose another --out")
      self.dir.mkdir(parents=True, exist_ok=True)
      write_json(self.dir / "config.json", config)
    self.seeds = seeds
    self.console = console or Console(stderr=True)
    self.show_progress = progress
    self.name = config.get("algo", self.dir.name)

  def note(self, message: str) -> None:
    self.console.print(f"[yellow]note:[/] {message}")

  def start(self, schedule, first_step: int = 0) -> None:
    """Opens the sinks; a resumed run keeps what was logged up to `first_step`."""
    for note in schedule.notes:
      self.note(note)
    if self.resume:  # a new --steps or checkpoint setting is the run's from now on
      write_json(self.dir / "config.json", self.config)
    self.total = schedule.steps
    path = self.dir / "metrics.jsonl"
    if self.resume and path.exists():
      kept = [l for l in path.read_text().splitlines(keepends=True)
              if l.endswith("\n") and json.loads(l)["step"] <= first_step]
      tmp = path.with_suffix(".jsonl.tmp")
      tmp.write_text("".join(kept))
      tmp.replace(path)
    self.metrics_file = open(path, "a" if self.resume else "w")
    purge = first_step + 1 if first_step else None  # TensorBoard drops events past it
    self.writers = [SummaryWriter(str(self.dir / "tb" / f"seed{s}"), purge_step=purge)
                    for s in self.seeds]
    self.progress = Progress(
        TextColumn(f"{self.name}"), BarColumn(), MofNCompleteColumn(),
        TextColumn("{task.fields[rate]} steps/s"), TimeElapsedColumn(),
        TimeRemainingColumn(), TextColumn("eval {task.fields[ret]}"),
        console=self.console, disable=not self.show_progress)
    self.progress.start()
    self.task = self.progress.add_task("train", total=self.total, completed=first_step,
                                       rate="-", ret="-")
    self.t0 = None
    self.warned = False

  def log(self, step: int, metrics: dict, active: list[int] | None = None) -> None:
    """Writes the metrics (arrays with a leading seed axis) of the `active` seeds."""
    now = time.perf_counter()
    if self.t0 is None:  # the first point includes no compilation; rate from here on
      self.t0, self.step0 = now, step
    for i, seed in enumerate(self.seeds):
      if active is not None and i not in active:
        continue
      line = {"step": step, "seed": seed}
      line |= {k: float(np.asarray(v)[i]) for k, v in sorted(metrics.items())}
      self.metrics_file.write(json.dumps(line) + "\n")
      for k, v in line.items():
        if k not in ("step", "seed") and math.isfinite(v):
          self.writers[i].add_scalar(k, v, step)
    self.metrics_file.flush()
    for writer in self.writers:  # what a checkpoint covers must be on disk before it
      writer.flush()
    fields = {}
    if step > self.step0:
      rate = (step - self.step0) / (now - self.t0)
      fields["rate"] = f"{rate:,.0f}"
      self._warn_if_slow_on_cpu(rate, step)
    if "eval/return" in metrics:
      fields["ret"] = f"{float(np.mean(np.asarray(metrics['eval/return'])[active])):.1f}"
    self.progress.update(self.task, completed=step, **fields)

  def _warn_if_slow_on_cpu(self, rate: float, step: int) -> None:
    remaining = (self.total - step) / rate
    if not self.warned and jax.default_backend() == "cpu" and remaining > _CPU_WARN_S:
      self.console.print(f"[yellow]CPU only:[/] {rate:,.0f} steps/s per seed; this run "
                         f"needs about {remaining / 3600:.1f} h more")
    self.warned = True

  def close(self) -> None:
    if self.metrics_file is None:
      return
    self.progress.stop()
    self.metrics_file.close()
    self.metrics_file = None
    for writer in self.writers:
      writer.close()

  def finish(self, summary: dict) -> None:
    self.close()
    write_json(self.dir / "summary.json", summary)
    self.console.print(f"{self.name}: final return {summary['return_mean']:.1f} ± "
                       f"{summary['return_std']:.1f} over {len(self.seeds)} seeds -> {self.dir}")
