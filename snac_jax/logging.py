"""Host-side sinks for a run directory: config.json, metrics.jsonl, TensorBoard, progress."""

import contextlib
import json
import math
import os
import pathlib
import socket
import time

import jax
import numpy as np
from rich.console import Console
from rich.markup import escape
from rich.progress import (
  BarColumn,
  MofNCompleteColumn,
  Progress,
  SpinnerColumn,
  TextColumn,
  TimeElapsedColumn,
)
from tensorboardX.proto.event_pb2 import Event, SessionLog
from tensorboardX.proto.summary_pb2 import Summary
from tensorboardX.record_writer import RecordWriter

_CPU_WARN_S = 600  # a CPU run expected to last longer than this says so


class EventFile:
  """One seed's TensorBoard events, a file per session in `directory`, written as they come
  (tensorboardX's RecordWriter: no writer thread or exit hook), so that what `flush` returns
  after is on disk (fsync'd), and a write that fails raises here, an OSError naming the
  file. `purge`: a resumed session's first step, from which TensorBoard hides what earlier
  sessions logged (as tensorboardX's SummaryWriter does with purge_step). `failed`: a write
  of it (or of a sibling, `RunLogger` sets it) failed already."""

  def __init__(self, directory: pathlib.Path, purge: int | None = None):
    # the name TensorBoard looks for; the nanoseconds keep two sessions of one second apart
    name = f"events.out.tfevents.{int(time.time())}.{socket.gethostname()}.{time.time_ns()}"
    self.path, self.failed = directory / name, False
    self.records = self._named(self._open)
    self._write(Event(wall_time=time.time(), file_version="brain.Event:2"))
    if purge is not None:
      self._write(Event(step=purge, session_log=SessionLog(status=SessionLog.START)))

  def _open(self) -> RecordWriter:
    self.path.parent.mkdir(parents=True, exist_ok=True)
    return RecordWriter(str(self.path))

  def _named(self, write, *args):
    try:
      return write(*args)
    except OSError as e:
      self.failed = True
      raise OSError(e.errno, e.strerror, str(self.path)) from None

  def _write(self, event: Event) -> None:
    self._named(self.records.write, event.SerializeToString())

  def scalars(self, step: int, values: dict[str, float]) -> None:
    summary = Summary(value=[Summary.Value(tag=k, simple_value=v) for k, v in values.items()])
    self._write(Event(wall_time=time.time(), step=step, summary=summary))

  def flush(self) -> None:
    self._named(self.records.flush)

  def close(self) -> None:
    """Closes the file (its descriptor also where its last bytes cannot be written); raises
    then, unless a write had failed already (the error that stopped the run was that one)."""
    try:
      self.records.close()
    except OSError as e:
      if not self.failed:
        raise OSError(e.errno, e.strerror, str(self.path)) from None


def hms(seconds: float) -> str:
  """`seconds` as h:mm:ss."""
  minutes, secs = divmod(round(seconds), 60)
  return f"{minutes // 60}:{minutes % 60:02d}:{secs:02d}"


def shortest(x: np.generic) -> float:
  """`x` as a float written with its own shortest decimal (metrics.jsonl, summary.json): a
  float32 0.2 is 0.2, not 0.19999998807907104, and reads back as the same float32."""
  return float(str(x)) if isinstance(x, np.floating) else float(x)


def write_json(path: pathlib.Path, data: dict) -> None:
  """Writes `data` atomically (see `replace_text`)."""
  replace_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def replace_text(path: pathlib.Path, text: str) -> None:
  """Replaces `path` by `text` atomically (a temporary file, then a rename); on an OSError
  (a full disk) the temporary file is removed, `path` is as it was and the error names it."""
  tmp = path.with_suffix(path.suffix + ".tmp")
  try:
    tmp.write_text(text)
  except OSError as e:
    tmp.unlink(missing_ok=True)
    raise OSError(e.errno, e.strerror, str(path)) from None
  tmp.replace(path)


def append_whole(file, data: bytes, path: pathlib.Path) -> None:
  """Appends `data` to the unbuffered binary `file` (of `path`) entirely or, on an OSError
  (a full disk), not at all: the file is cut back to its previous end and the error names
  `path`."""
  end = file.seek(0, os.SEEK_END)
  view = memoryview(data)
  try:
    while view:
      view = view[file.write(view) :]
  except OSError as e:
    file.truncate(end)
    raise OSError(e.errno, e.strerror, str(path)) from None


class ProgressDisplay:
  """One progress line per algorithm of a program, shared by its loggers.

  On a terminal a rich bar per algorithm: steps done, environment steps/s per seed (since
  learning began), elapsed time, the estimated time left and the last evaluation return
  (mean over seeds); on anything else (a file, nohup) a plain line at each logging point.
  While the programs compile, a terminal shows the seconds elapsed.
  """

  def __init__(self, console: Console | None = None, enabled: bool = True):
    self.console = console or Console(stderr=True)
    self.enabled = enabled
    self.bar = self.clock = None
    self.tasks = {}
    if enabled and self.console.is_terminal:
      self.bar = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]} steps/s per seed"),
        TimeElapsedColumn(),
        TextColumn("ETA {task.fields[eta]}"),
        TextColumn("eval (mean over seeds) {task.fields[ret]}"),
        console=self.console,
      )

  def compiling(self) -> None:
    """Shows the seconds elapsed (on a terminal) until `compiled`."""
    if self.bar is not None:
      self.clock = Progress(
        SpinnerColumn(),
        TextColumn("compiling"),
        TimeElapsedColumn(),
        console=self.console,
        transient=True,
      )
      self.clock.add_task("compiling", total=None)
      self.clock.start()

  def compiled(self) -> None:
    if self.clock is not None:
      self.clock.stop()
      self.clock = None

  def add(self, name: str, total: int, first_step: int) -> None:
    """A line for algorithm `name`, at `first_step` of `total`."""
    if self.bar is not None:
      if not self.tasks:
        self.bar.start()
      self.tasks[name] = self.bar.add_task(
        escape(name), total=total, completed=first_step, rate="-", eta="-", ret="-"
      )
    else:
      self.tasks[name] = total

  def update(
    self,
    name: str,
    step: int,
    rate: float | None,
    eval_return: float | None,
    remaining_s: float | None = None,
  ):
    """Shows `step`, the `rate` (steps/s per seed), the last `eval_return` and the
    estimated seconds left, each where known."""
    if not self.enabled:
      return
    fields = {} if rate is None else {"rate": f"{rate:,.0f}"}
    if eval_return is not None:
      fields["ret"] = f"{eval_return:.1f}"
    if remaining_s is not None:
      fields["eta"] = hms(remaining_s)
    if self.bar is not None:
      self.bar.update(self.tasks[name], completed=step, **fields)
      return
    parts = [f"{name}: step {step:,}/{self.tasks[name]:,}"]
    if rate is not None:
      parts.append(f"{rate:,.0f} steps/s per seed")
    if remaining_s is not None:
      parts.append(f"ETA {hms(remaining_s)}")
    if eval_return is not None:
      parts.append(f"eval {eval_return:.1f} (mean over seeds)")
    self.console.print(", ".join(parts), markup=False, highlight=False, soft_wrap=True)

  def stop(self) -> None:
    self.compiled()
    if self.bar is not None and self.tasks:
      self.bar.stop()
    self.tasks = {}


def logged_lines(path: pathlib.Path) -> list[tuple[int, int, str]]:
  """(step, seed, line) of each line of a run's metrics.jsonl (none if absent), read before a
  resume changes anything. A last line cut short by a kill (its logging point was past
  every checkpoint) is left out; a last line whole but for its newline gets it back; any
  other line that is not a metrics line is `results.metrics_line`'s one-line ValueError."""
  from snac_jax.results import metrics_line, read_text

  if not path.exists():
    return []
  lines = read_text(path).splitlines(keepends=True)
  out = []
  for number, line in enumerate(lines, 1):
    try:
      parsed = metrics_line(line.removesuffix("\n"), path, number)
    except ValueError:
      if number == len(lines) and not line.endswith("\n"):
        break  # cut short by a kill
      raise
    out.append((parsed["step"], parsed["seed"], line if line.endswith("\n") else line + "\n"))
  return out


class RunLogger:
  """Writes one algorithm's run: a line per seed per logging point, TensorBoard, summary.

  Args:
    run_dir: the run's directory; created, and must not hold a run already.
    config: everything that defines the run (saved as `config.json`).
    seeds: the seed number of each vmapped run, in order.
    progress: a `ProgressDisplay` (shared by the algorithms of a program), True for one of
      this logger's own, or False for none.
    resume: continue the run in `run_dir`: config.json is rewritten with `config` once
      the run has restored, and logged lines past the step it restarts from are dropped.
  """

  def __init__(
    self,
    run_dir,
    config: dict,
    seeds: list[int],
    progress: "ProgressDisplay | bool" = True,
    resume: bool = False,
  ):
    self.dir = pathlib.Path(run_dir)
    self.resume, self.config = resume, config
    self.metrics_file, self.writers = None, []
    self.metrics_path = self.dir / "metrics.jsonl"
    self.logged = logged_lines(self.metrics_path) if resume else []
    if not resume:
      if (self.dir / "config.json").exists():
        raise ValueError(f"{self.dir} already holds a run; choose another --out")
      self.dir.mkdir(parents=True, exist_ok=True)
      write_json(self.dir / "config.json", config)
    self.seeds = seeds
    shared = isinstance(progress, ProgressDisplay)
    self.progress = progress if shared else ProgressDisplay(enabled=progress)
    self.console = self.progress.console
    self.name = config.get("algo", self.dir.name)
    self.warmup = config.get("train", {}).get("warmup", 0)

  def check_logged(self, eval_every: int, step: int, active: list[int]) -> None:
    """A one-line ValueError where a resumed run's metrics.jsonl lost lines that its
    checkpoint of `step` follows (the lines up to a checkpoint are on disk before it, so
    resuming would lose them for good): it is absent, emptied or cut short before the last
    evaluation, or a logging point lacks the line of a seed of `active` (those the
    checkpoint still trains, which were logged at every point)."""
    last = step - step % eval_every
    reached = max((s for s, _, _ in self.logged if s <= step), default=None)
    if last > 0 and (reached is None or reached < last):
      holds = "holds no line" if reached is None else f"ends at step {reached:,}"
      raise ValueError(
        f"{self.metrics_path} {holds}, but the checkpoint of step {step:,} follows the "
        f"evaluation of step {last:,}: its lines were lost; put the file back to resume"
      )
    seeds = {}
    for s, seed, _ in self.logged:
      seeds.setdefault(s, set()).add(seed)
    for s in sorted(t for t in seeds if t <= step):
      if missing := sorted(set(active) - seeds[s]):
        raise ValueError(
          f"{self.metrics_path} has no line of seed {missing[0]} at step {s:,}, which the "
          f"checkpoint of step {step:,} follows: it was lost; put the file back to resume"
        )

  def note(self, message: str) -> None:
    self.console.print(f"[yellow]note:[/] {escape(message)}")

  def start(self, schedule, first_step: int = 0) -> None:
    """Opens the sinks; a resumed run keeps what was logged up to `first_step`."""
    if self.resume:  # a new --steps or checkpoint setting is the run's from now on
      self.dir.mkdir(parents=True, exist_ok=True)  # absent if its start was killed early
      write_json(self.dir / "config.json", self.config)
    self.total = schedule.steps
    path = self.metrics_path
    if self.resume and path.exists():
      replace_text(path, "".join(line for step, _, line in self.logged if step <= first_step))
    # unbuffered: a logging point's lines are written whole or not at all (`append_whole`)
    self.metrics_file = open(path, "ab" if self.resume else "wb", buffering=0)
    purge = first_step + 1 if self.resume else None  # TensorBoard drops events past it
    self.writers = []  # those opened, for `close`, if one cannot be
    with self._tensorboard():
      for s in self.seeds:
        self.writers.append(EventFile(self.dir / "tb" / f"seed{s}", purge))
    self.progress.add(self.name, self.total, first_step)
    self.started, self.first_step = time.perf_counter(), first_step
    self.t0 = None
    self.warned_remaining = None

  def log(self, step: int, metrics: dict, active: list[int] | None = None) -> None:
    """Writes the metrics (arrays with a leading seed axis) of the `active` seeds."""
    now = time.perf_counter()
    if self.t0 is None and step >= self.warmup:  # the rate counts learning iterations only
      self.t0, self.step0 = now, step
    lines = {}
    for i, seed in enumerate(self.seeds):
      if active is None or i in active:
        lines[i] = {"step": step, "seed": seed}
        lines[i] |= {k: shortest(np.asarray(v)[i]) for k, v in sorted(metrics.items())}
    text = "".join(json.dumps(line) + "\n" for line in lines.values())
    append_whole(self.metrics_file, text.encode(), self.metrics_path)
    with self._tensorboard():
      for i, line in lines.items():
        finite = {k: v for k, v in line.items() if k not in ("step", "seed") and math.isfinite(v)}
        self.writers[i].scalars(step, finite)
      for writer in self.writers:  # what a checkpoint covers must be on disk before it
        writer.flush()
    # The time left at the rate since learning began, or at the first logging point of a
    # session that started learning, since its first step. None while warm-up steps (much
    # cheaper than learning ones) are all it has timed.
    rate = remaining = None
    if self.t0 is not None and step > self.step0:
      rate = (step - self.step0) / (now - self.t0)
      remaining = (self.total - step) / rate
      self._warn_if_slow_on_cpu(rate, step)
    elif step > self.first_step >= self.warmup:
      remaining = (self.total - step) * (now - self.started) / (step - self.first_step)
    eval_return = None
    if "eval/return" in metrics:
      returns = np.asarray(metrics["eval/return"])
      eval_return = float(np.mean(returns if active is None else returns[active]))
    self.progress.update(self.name, step, rate, eval_return, remaining)

  def _warn_if_slow_on_cpu(self, rate: float, step: int) -> None:
    """Says how long a long CPU run needs, and again when that estimate doubles or halves."""
    remaining = (self.total - step) / rate
    if jax.default_backend() != "cpu" or remaining < _CPU_WARN_S:
      return
    if self.warned_remaining is None or not 0.5 < remaining / self.warned_remaining < 2:
      self.console.print(
        f"[yellow]CPU only:[/] {escape(self.name)} learns at {rate:,.0f} steps/s "
        f"per seed; about {remaining / 3600:.1f} h more"
      )
      self.warned_remaining = remaining

  def policies(self, step: int, policies: list) -> None:
    """Writes each seed's `snac_jax.policy.Policy` at `step` to `policy/seed<N>.msgpack`
    (atomically: a reader sees the previous file or this one)."""
    from snac_jax import policy

    for seed, p in zip(self.seeds, policies):
      p = p.replace(info=tuple(sorted(dict(p.info, name=self.name).items())))
      policy.save(p, self.dir / "policy" / f"seed{seed}.msgpack")

  @contextlib.contextmanager
  def _tensorboard(self):
    """Where a TensorBoard write fails, the other seeds' files hold unwritten bytes too:
    their closing then raises nothing more (the error raised is this one)."""
    try:
      yield
    except OSError:
      for writer in self.writers:
        writer.failed = True
      raise

  def close(self) -> None:
    """Stops the progress display (a shared one too: the run is over) and the sinks, every
    one; raises the first error of the last writes, if any."""
    if self.metrics_file is None:
      return
    self.progress.stop()
    self.metrics_file.close()
    self.metrics_file = None
    error = None
    for writer in self.writers:  # each closes; after a failure, silently
      try:
        with self._tensorboard():
          writer.close()
      except OSError as e:
        error = error or e
    if error:
      raise error

  def finish(self, summary: dict) -> None:
    self.close()
    write_json(self.dir / "summary.json", summary)
    self.console.print(
      f"{self.name}: final return {summary['return_mean']:.1f} ± "
      f"{summary['return_std']:.1f} over {len(self.seeds)} seeds -> {self.dir}",
      markup=False,
      soft_wrap=True,
    )
