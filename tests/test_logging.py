"""Host sinks: metrics lines per active seed, resume truncation, summary, plain progress."""

import io
import json
import re
import time

import numpy as np
import pytest
from helpers import checkout_env
from rich.console import Console

from snac_jax.config import TrainConfig, schedule
from snac_jax.logging import ProgressDisplay, RunLogger

CONFIG = {"algo": "snac", "train": {"warmup": 0}}
SCHED = schedule(
  TrainConfig(env="inverted_pendulum", steps=300, log_every=100, eval_every=100, num_envs=1)
)


def plain():
  """A progress display that writes plain lines into a buffer (not a terminal)."""
  out = io.StringIO()
  return ProgressDisplay(Console(file=out, width=200)), out


def test_no_time_left_is_estimated_from_warm_up_steps_alone(tmp_path):
  # Warm-up steps take no update: timed alone they put the end far too near.
  display, out = plain()
  config = {"algo": "snac", "train": {"warmup": 150}}
  logger = RunLogger(tmp_path / "run", config, seeds=[0], progress=display)
  logger.start(SCHED)
  for step in (100, 200, 300):
    logger.log(step, {"loss/critic": np.asarray([1.0])})
  printed = out.getvalue().splitlines()
  assert printed[:2] == ["snac: step 100/300", "snac: step 200/300"]
  assert re.fullmatch(r"snac: step 300/300, [\d,]+ steps/s per seed, ETA 0:00:00", printed[2])


def test_a_float32_is_written_with_its_shortest_decimal(tmp_path):
  # alpha 0.2 as float32 was written 0.19999998807907104; the same float32 reads back.
  logger = RunLogger(tmp_path / "run", CONFIG, seeds=[0, 1], progress=plain()[0])
  logger.start(SCHED)
  values = np.asarray([0.2, 1 / 3], np.float32)
  logger.log(100, {"alpha": values, "eval/length": np.asarray([7, 8], np.int32)})
  logger.close()
  text = (tmp_path / "run" / "metrics.jsonl").read_text()
  assert '"alpha": 0.2,' in text and "0.19999998" not in text
  lines = [json.loads(l) for l in text.splitlines()]
  np.testing.assert_array_equal(np.asarray([l["alpha"] for l in lines], np.float32), values)
  assert [l["eval/length"] for l in lines] == [7.0, 8.0]


def test_lines_per_active_seed_then_summary(tmp_path):
  display, out = plain()
  logger = RunLogger(tmp_path / "run", CONFIG, seeds=[3, 4], progress=display)
  assert json.loads((tmp_path / "run" / "config.json").read_text()) == CONFIG
  logger.start(SCHED)
  logger.log(100, {"loss/critic": np.asarray([1.0, 2.0])})
  logger.log(
    200,
    {"loss/critic": np.asarray([3.0, np.nan]), "eval/return": np.asarray([5.0, 7.0])},
    active=[0],
  )
  logger.finish({"return_mean": 5.0, "return_std": 0.0})
  lines = [json.loads(l) for l in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
  assert lines == [
    {"step": 100, "seed": 3, "loss/critic": 1.0},
    {"step": 100, "seed": 4, "loss/critic": 2.0},
    {"step": 200, "seed": 3, "eval/return": 5.0, "loss/critic": 3.0},
  ]
  assert json.loads((tmp_path / "run" / "summary.json").read_text())["return_mean"] == 5.0
  printed = out.getvalue().splitlines()
  assert re.fullmatch(r"snac: step 100/300, ETA 0:00:\d\d", printed[0]), printed[0]
  assert re.fullmatch(
    r"snac: step 200/300, [\d,]+ steps/s per seed, ETA 0:00:\d\d, eval 5.0 \(mean over seeds\)",
    printed[1],
  ), printed[1]  # only the active seed's return
  with pytest.raises(ValueError, match="already holds a run"):
    RunLogger(tmp_path / "run", CONFIG, seeds=[3, 4], progress=False)


def test_resume_drops_lines_past_the_checkpoint_and_keeps_the_rest(tmp_path):
  logger = RunLogger(tmp_path / "run", CONFIG, seeds=[0], progress=False)
  logger.start(SCHED)
  for step in (100, 200, 300):
    logger.log(step, {"loss/critic": np.asarray([float(step)])})
  logger.close()
  with open(tmp_path / "run" / "metrics.jsonl", "a") as f:
    f.write('{"step": 400, "seed"')  # a line cut short by a kill
  changed = CONFIG | {"train": {"warmup": 0, "steps": 600}}
  resumed = RunLogger(tmp_path / "run", changed, seeds=[0], progress=False, resume=True)
  resumed.start(SCHED, first_step=200)
  resumed.log(300, {"loss/critic": np.asarray([-1.0])})
  resumed.close()
  lines = [json.loads(l) for l in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
  assert [(l["step"], l["loss/critic"]) for l in lines] == [(100, 100.0), (200, 200.0), (300, -1.0)]
  assert json.loads((tmp_path / "run" / "config.json").read_text()) == changed


def _logged(tmp_path, text: str) -> None:
  """A run directory whose metrics.jsonl is `text`."""
  RunLogger(tmp_path / "run", CONFIG, seeds=[0], progress=False).close()
  (tmp_path / "run" / "metrics.jsonl").write_text(text)


def test_resume_keeps_a_whole_last_line_that_lost_only_its_newline(tmp_path):
  _logged(tmp_path, '{"step": 100, "seed": 0}\n{"step": 200, "seed": 0}')  # no newline
  resumed = RunLogger(tmp_path / "run", CONFIG, seeds=[0], progress=False, resume=True)
  resumed.start(SCHED, first_step=200)
  resumed.log(300, {"loss/critic": np.asarray([1.0])})
  resumed.close()
  lines = [json.loads(l) for l in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
  assert [l["step"] for l in lines] == [100, 200, 300]


@pytest.mark.parametrize(
  "text, line, why",
  [
    (
      '{"step": 100, "seed": 0}\ngarbage\n{"step": 300, "seed": 0}\n',
      2,
      "is not JSON (Expecting value): 'garbage'",
    ),
    (
      '{"step": 100, "seed": 0}\n{"seed": 0}\n',
      2,
      "is not a metrics line (no integer step and seed)",
    ),
    ('["step", 100]\n', 1, "is not a metrics line (no integer step and seed)"),
    ('{"step": 100, "seed": 0}\ngarbage', None, None),  # the last line, cut short: dropped
  ],
)
def test_a_damaged_metrics_file_stops_the_resume_before_it_changes_anything(
  tmp_path, text, line, why
):
  _logged(tmp_path, text)
  config = (tmp_path / "run" / "config.json").read_text()
  path = tmp_path / "run" / "metrics.jsonl"
  if line is None:  # a kill's leftover, not damage
    resumed = RunLogger(tmp_path / "run", CONFIG, seeds=[0], progress=False, resume=True)
    resumed.start(SCHED, first_step=100)
    resumed.close()
    assert path.read_text() == '{"step": 100, "seed": 0}\n'
    return
  with pytest.raises(ValueError) as raised:
    RunLogger(tmp_path / "run", CONFIG, seeds=[0], progress=False, resume=True)
  assert str(raised.value) == f"{path} line {line} {why}"
  assert path.read_text() == text and (tmp_path / "run" / "config.json").read_text() == config


def test_terminal_shows_the_compile_clock_then_the_time_left():
  out = io.StringIO()
  display = ProgressDisplay(Console(file=out, width=200, force_terminal=True, color_system=None))
  display.compiling()
  time.sleep(1.2)
  display.compiled()
  assert re.search(r"compiling 0:00:01", out.getvalue()), out.getvalue()
  display.add("snac", 300, 0)
  display.update("snac", 100, 50.0, None, remaining_s=3725)
  display.stop()
  assert "ETA 1:02:05" in out.getvalue()


def terminal():
  """A progress display on a (pretend) terminal, writing into a buffer."""
  out = io.StringIO()
  return ProgressDisplay(Console(file=out, width=200, force_terminal=True, color_system=None)), out


def test_final_and_interrupted_lines_print_below_the_bars_last_frame(tmp_path):
  from snac_jax.cli import stopped

  display, out = terminal()  # shared by two loggers, as experiments/run.py does
  loggers = [
    RunLogger(tmp_path / name, CONFIG | {"algo": name}, seeds=[0], progress=display)
    for name in ("sac", "snac")
  ]
  for logger in loggers:
    logger.start(SCHED)
    logger.log(300, {"eval/return": np.asarray([5.0])})
  for logger in loggers:
    logger.finish({"return_mean": 5.0, "return_std": 0.0})
  text = out.getvalue()
  assert text.rindex("steps/s per seed") < text.index("sac: final return 5.0"), text
  assert text.rstrip().endswith(f"snac: final return 5.0 ± 0.0 over 1 seeds -> {tmp_path / 'snac'}")

  display, out = terminal()
  display.add("snac", 300, 0)
  display.update("snac", 100, 50.0, None, remaining_s=10)
  assert stopped(display, "interrupted: SIGINT at step 100; [snac] kept", 130) == 130
  text = out.getvalue()
  assert text.rindex("ETA 0:00:10") < text.index("interrupted: SIGINT at step 100; [snac] kept")
  assert text.rstrip().endswith("[snac] kept")  # the line as given: no markup


def test_names_with_brackets_print_whole(tmp_path):
  name = "snac[lipschitz=2]"  # a sweep's run: rich would take [lipschitz=2] for markup
  display, out = plain()
  logger = RunLogger(tmp_path / name, {"algo": name}, seeds=[0], progress=display)
  logger.start(SCHED)
  logger.note(f"seed 0 of {name} dropped")
  logger.log(100, {"loss/critic": np.asarray([1.0])})
  logger.finish({"return_mean": 5.0, "return_std": 0.0})
  printed = out.getvalue().splitlines()
  assert printed[0] == f"note: seed 0 of {name} dropped"
  assert printed[1].startswith(f"{name}: step 100/300")
  assert printed[2] == f"{name}: final return 5.0 ± 0.0 over 1 seeds -> {tmp_path / name}"
  display, out = terminal()
  display.add(name, 300, 0)
  display.stop()
  assert name in out.getvalue()


def events(directory) -> list:
  """Every Event of the TensorBoard files in `directory`, file by file (TFRecord: length,
  its CRC, the Event, its CRC)."""
  import struct

  from tensorboardX.proto.event_pb2 import Event

  found = []
  for path in sorted(directory.glob("events.out.tfevents.*")):
    data, at = path.read_bytes(), 0
    while at < len(data):
      (n,) = struct.unpack("<Q", data[at : at + 8])
      found.append(Event.FromString(data[at + 12 : at + 12 + n]))
      at += 12 + n + 4
  return found


def test_tensorboard_gets_each_seeds_finite_metrics_and_a_resume_hides_what_it_redoes(tmp_path):
  logger = RunLogger(tmp_path / "run", CONFIG, seeds=[3, 4], progress=False)
  logger.start(SCHED)
  for step in (100, 200):
    logger.log(step, {"loss/critic": np.asarray([step, np.nan]), "alpha": np.asarray([0.2, 0.3])})
  logger.close()
  resumed = RunLogger(tmp_path / "run", CONFIG, seeds=[3, 4], progress=False, resume=True)
  resumed.start(SCHED, first_step=100)
  resumed.log(200, {"loss/critic": np.asarray([-1.0, -2.0]), "alpha": np.asarray([0.5, 0.6])})
  resumed.close()
  scalars = lambda seed: [
    (e.step, v.tag, round(v.simple_value, 6))
    for e in events(tmp_path / "run" / "tb" / f"seed{seed}")
    for v in e.summary.value
  ]
  assert scalars(3) == [
    (100, "alpha", 0.2),
    (100, "loss/critic", 100.0),
    (200, "alpha", 0.2),
    (200, "loss/critic", 200.0),
    (200, "alpha", 0.5),
    (200, "loss/critic", -1.0),
  ]
  assert scalars(4) == [
    (100, "alpha", 0.3),
    (200, "alpha", 0.3),
    (200, "alpha", 0.6),
    (200, "loss/critic", -2.0),
  ]
  # the resumed session's file starts by hiding the steps from 101 on (TensorBoard's purge)
  starts = [e.step for e in events(tmp_path / "run" / "tb" / "seed3") if e.HasField("session_log")]
  assert starts == [101]


def test_a_full_disk_under_tensorboard_is_one_named_error_and_nothing_at_exit(tmp_path):
  # The run's tb/ on a small disk of its own (its metrics.jsonl has room), filled once the
  # logger starts; in a process of its own, whose stderr (-X dev: unclosed files too) shows
  # what a writer thread, an exit hook or a sibling seed's unwritten bytes would print.
  import subprocess
  import sys

  run = tmp_path / "run"
  (run / "tb").mkdir(parents=True)
  subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(run / "tb")], check=True)
  try:
    script = f"""
import errno, pathlib
import numpy as np
from snac_jax.config import TrainConfig, schedule
from snac_jax.logging import RunLogger
run = pathlib.Path({str(run)!r})
config = {{"algo": "snac", "train": {{"warmup": 0}}}}
logger = RunLogger(run, config, seeds=[0, 1, 2], progress=False)
train = TrainConfig(env="inverted_pendulum", steps=10**6, log_every=100, eval_every=100)
logger.start(schedule(train))
with open(run / "tb" / "filler", "wb", buffering=0) as f:
  try:
    while True:
      f.write(bytes(4096))
  except OSError:
    pass
try:
  for step in range(100, 10**6, 100):
    logger.log(step, {{"loss/critic": np.ones(3), "alpha": np.ones(3)}})
except OSError as e:
  print(e.errno == errno.ENOSPC, pathlib.Path(e.filename).parent.parent == run / "tb")
logger.close()
"""
    proc = subprocess.run(
      [sys.executable, "-X", "dev", "-c", script],
      capture_output=True,
      text=True,
      timeout=120,
      env=checkout_env(),
    )
  finally:
    subprocess.run(["umount", str(run / "tb")], check=True)
  assert proc.returncode == 0 and proc.stdout == "True True\n", proc
  assert proc.stderr == ""
