"""Checkpoint and resume, faults (SIGINT, SIGKILL, NaN), memory and flag checks."""

import contextlib
import dataclasses
import errno
import json
import pathlib
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import (
  TINY,
  TINY_AGENT,
  TINY_FLAGS,
  TINY_SHARED,
  Recorder,
  as_flags,
  checkout_env,
  run_here,
)

import snac_jax as sj
from snac_jax import versions
from snac_jax.checkpoint import CHECKSUMS, Checkpointer
from snac_jax.config import TrainConfig
from snac_jax.run import NonFiniteError, Run
from snac_jax.trainer import preflight

ROOT = pathlib.Path(__file__).resolve().parent.parent
TINY = TINY | dict(checkpoint_every=200)
AGENT = TINY_AGENT


def test_checkpointer_round_trip_keeps_the_last_ones(tmp_path):
  from snac_jax.checkpoint import latest_step

  state = {
    "a": jnp.arange(6.0).reshape(2, 3),
    "empty": jnp.zeros((0, 4)),
    "key": jnp.asarray([7, 9], jnp.uint32),
  }
  checkpointer = Checkpointer(tmp_path, keep=2)
  assert checkpointer.latest_step() is None and latest_step(tmp_path) is None
  for step in (10, 20, 30):
    checkpointer.save(
      step,
      jax.tree.map(lambda x: x + step if x.dtype != jnp.uint32 else x, state),
      {"step": step, "dropped": [1]},
    )
  assert sorted(int(p.name) for p in (tmp_path / "checkpoints").iterdir()) == [20, 30]
  assert latest_step(tmp_path) == checkpointer.latest_step() == 30
  restored, host = checkpointer.restore(state)
  assert host == {"step": 30, "dropped": [1]}
  np.testing.assert_array_equal(restored["a"], np.arange(6.0).reshape(2, 3) + 30)
  assert restored["empty"].shape == (0, 4) and restored["key"].dtype == jnp.uint32
  older, host = checkpointer.restore(state, step=20)
  assert host["step"] == 20 and float(older["a"][0, 0]) == 20.0
  checkpointer.close()


def _largest_file(step_dir: pathlib.Path) -> pathlib.Path:
  return max((f for f in step_dir.rglob("*") if f.is_file()), key=lambda f: f.stat().st_size)


def test_arrays_of_other_shapes_than_the_checkpoints_are_refused_in_one_line(tmp_path):
  checkpointer = Checkpointer(tmp_path)
  checkpointer.save(10, {"a": jnp.ones((4, 16)), "b": jnp.zeros(3)}, {"step": 10})
  with pytest.raises(
    ValueError, match=r"\(array 0 is float32\[4, 16\] in it, float32\[4, 32\] here\)"
  ):
    checkpointer.restore({"a": jnp.ones((4, 32)), "b": jnp.zeros(3)})
  with pytest.raises(ValueError, match=r"\(2 arrays in it, 3 here\)"):
    checkpointer.restore_intact({"a": jnp.ones((4, 16)), "b": jnp.zeros(3), "c": jnp.ones(2)})
  assert checkpointer.restore({"a": jnp.ones((4, 16)), "b": jnp.zeros(3)})[1] == {"step": 10}
  checkpointer.close()


def test_a_changed_byte_is_named_and_the_older_checkpoint_restores(tmp_path):
  from snac_jax.checkpoint import DamagedCheckpoint

  state = {"a": jnp.arange(50_000.0), "b": jnp.ones(3)}
  checkpointer = Checkpointer(tmp_path, keep=2)
  for step in (10, 20, 30):  # saving 30 deletes 10; 20's checksums still hold
    checkpointer.save(step, jax.tree.map(lambda x: x + step, state), {"step": step})
  step_dir = tmp_path / "checkpoints" / "30"
  target = _largest_file(step_dir)
  data = bytearray(target.read_bytes())
  data[len(data) // 2] ^= 0x10  # one bit: Orbax alone reads it back as a changed number
  target.write_bytes(bytes(data))
  with pytest.raises(DamagedCheckpoint) as raised:
    checkpointer.restore(state)
  assert str(raised.value) == (
    f"checkpoint {step_dir} is damaged: {target} is not the file written (its CRC-32 differs "
    f"from {CHECKSUMS}'s)"
  )
  restored, host, damaged = checkpointer.restore_intact(state)
  assert host == {"step": 20} and [e.step for e in damaged] == [30]
  np.testing.assert_array_equal(restored["a"], np.arange(50_000.0) + 20)
  # The checksums' own file, damaged, is named; without it the step is read unchecked.
  (tmp_path / "checkpoints" / "20" / CHECKSUMS).write_text("{")
  with pytest.raises(DamagedCheckpoint, match=rf"20/{CHECKSUMS} cannot be read$"):
    checkpointer.restore(state, step=20)
  (tmp_path / "checkpoints" / "20" / CHECKSUMS).unlink()
  assert checkpointer.restore(state, step=20)[1] == {"step": 20}
  checkpointer.close()


@pytest.mark.slow
def test_resumed_run_is_identical_to_uninterrupted(tmp_path):
  whole = Recorder()
  uninterrupted = Run(AGENT, TrainConfig(**TINY), whole)
  uninterrupted.advance()

  first, second = Recorder(), Recorder()
  run = Run(AGENT, TrainConfig(**TINY), first, Checkpointer(tmp_path))
  run.advance(until=200)
  assert Checkpointer(tmp_path).latest_step() == 200
  resumed = Run(AGENT, TrainConfig(**TINY), second, Checkpointer(tmp_path), resume=True)
  assert resumed.host.step == 200
  resumed.advance()
  assert int(resumed.state.agents[0].steps[0]) == int(run.state.agents[0].steps[0]) + 200 * 1
  lines = first.lines + second.lines
  assert [s for s, _, _ in lines] == [s for s, _, _ in whole.lines] == [200, 400]
  for (_, a, _), (_, b, _) in zip(lines, whole.lines):
    assert set(a) == set(b)
    for k in a:
      np.testing.assert_array_equal(a[k], b[k], err_msg=k)  # bit-identical on CPU
  assert resumed.summary()["final_return"] == uninterrupted.summary()["final_return"]
  # Each session records what ran it, from the step it started at; the same code twice
  # gives the summary one value per field.
  assert [s["step"] for s in resumed.host.sessions] == [0, 200]
  assert resumed.host.sessions[0] == run.host.sessions[0]
  assert resumed.summary()["versions"] == uninterrupted.summary()["versions"]
  assert resumed.summary()["versions"]["code"] == versions.code_digest()


@pytest.mark.slow
def test_resumed_side_by_side_run_is_identical_to_uninterrupted(tmp_path):
  agents = [AGENT, sj.preset("sac", width=16)]  # one agent: they differ only in sn_layers
  whole = [Recorder(), Recorder()]
  Run(agents, TrainConfig(**TINY), whole).advance()
  first, second = [Recorder(), Recorder()], [Recorder(), Recorder()]
  before = Run(agents, TrainConfig(**TINY), first, Checkpointer(tmp_path))
  before.advance(until=200)
  resumed = Run(agents, TrainConfig(**TINY), second, Checkpointer(tmp_path), resume=True)
  resumed.advance()
  # The compile time adds both sessions': the checkpoint kept the first session's.
  assert resumed.host.compile_s > before.host.compile_s > 0
  assert resumed.summaries()[0]["compile_s"] == resumed.host.compile_s
  for a, b, w in zip(first, second, whole):
    lines = a.lines + b.lines
    assert [s for s, _, _ in lines] == [s for s, _, _ in w.lines] == [200, 400]
    for (_, x, _), (_, y, _) in zip(lines, w.lines):
      assert set(x) == set(y)
      for k in x:
        np.testing.assert_array_equal(x[k], y[k], err_msg=k)


def test_a_checkpoint_grouped_otherwise_is_named_before_it_is_read():
  """One written before snac_one joined sac's agent (no groups in its host dict) resumes
  only with the version that wrote it: a one-line error, before anything is restored, from
  the newest checkpoint whose host dict reads."""
  from snac_jax.checkpoint import DamagedCheckpoint

  class Written:  # the checkpoints of that version (sac and snac_one apart), the newest damaged
    latest_step = lambda self: 200
    directory = pathlib.Path("run/checkpoints")
    manager = types.SimpleNamespace(all_steps=lambda: [100, 200])
    restore_intact = lambda self, like: pytest.fail("restored")

    def read_host(self, step):
      if step == 200:
        raise DamagedCheckpoint(200, "damaged")
      return dict(step=100, episode_sum=[0.0] * 4, episode_count=[0] * 4)

  agents = [sj.preset("sac", width=16), sj.preset("snac_one", width=16)]
  message = r"as the agents \[\[0\], \[1\]\], these settings as \[\[0, 1\]\]: its config.json was "
  with pytest.raises(ValueError, match=message):
    Run(agents, TrainConfig(**TINY), checkpointer=Written(), resume=True)


def test_a_checkpoint_of_another_state_layout_is_named_after_it_is_read():
  """Leaves are kept by index: a version whose state orders or names its arrays otherwise
  (same shapes) must refuse the checkpoint instead of resuming from misplaced arrays."""

  class Written:  # the newest checkpoint of a version with another layout
    latest_step = lambda self: 100
    directory = pathlib.Path("run/checkpoints")
    manager = types.SimpleNamespace(all_steps=lambda: [100])
    host = dict(step=100, episode_sum=[0.0] * 2, episode_count=[0] * 2, run_order="seed")
    read_host = lambda self, step: self.host | {"groups": [[0]]}
    restore_intact = lambda self, like: (like, self.host | {"leaf_paths": "0" * 16}, [])

  with pytest.raises(ValueError, match=r"^checkpoint run/checkpoints/100 was written by a version"):
    Run(AGENT, TrainConfig(**TINY), checkpointer=Written(), resume=True)


@pytest.mark.slow
def test_nan_in_one_seed_stops_run_and_keeps_last_good_checkpoint(tmp_path):
  run = Run(AGENT, TrainConfig(**TINY), Recorder(), Checkpointer(tmp_path))
  run.advance(until=200)
  poisoned = run.state.agents[0].actor.params["layer0"]["kernel"].at[1, 0, 0].set(jnp.nan)
  run.state = run.state.replace(
    agents=(
      run.state.agents[0].replace(
        actor=run.state.agents[0].actor.replace(
          params={
            **run.state.agents[0].actor.params,
            "layer0": {**run.state.agents[0].actor.params["layer0"], "kernel": poisoned},
          }
        )
      ),
    )
  )
  like = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), (run.state, run.last))
  with pytest.raises(
    NonFiniteError,
    match=r"seed 4 \(index 1\) became non-finite by step "
    r"400: .*params/actor.*last good checkpoint: step 200",
  ):
    run.advance()
  checkpointer = Checkpointer(tmp_path)
  assert checkpointer.latest_step() == 200
  assert run.state is None  # donated to the step that went wrong
  (state, _), host = checkpointer.restore(like)
  assert host["step"] == 200
  assert all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree.leaves(state.agents[0].actor.params))


@pytest.mark.slow
def test_nan_policy_drop_goes_on_without_the_seed():
  log = Recorder()
  run = Run(AGENT, TrainConfig(**TINY | dict(nan_policy="drop")), log)
  run.advance(until=200)
  params = run.state.agents[0].critic.params
  params = {
    **params,
    "layer1": {**params["layer1"], "bias": params["layer1"]["bias"].at[0].set(jnp.inf)},
  }
  run.state = run.state.replace(
    agents=(run.state.agents[0].replace(critic=run.state.agents[0].critic.replace(params=params)),)
  )
  run.advance()
  summary = run.summary()
  assert summary["final_return"][0] is None and summary["final_return"][1] is not None
  assert log.lines[-1][2] == [1] and "seed 3 (index 0)" in log.notes[0]


def test_impossible_buffer_is_refused_at_once():
  start = time.perf_counter()
  with pytest.raises(ValueError, match=r"replay buffers need .* GiB .* use --buffer-size"):
    preflight(TrainConfig(env="humanoid", seeds=5, buffer_size=10**11))
  assert time.perf_counter() - start < 20


def cli(*flags, wait=True):
  """Runs experiments/run.py of this checkout (not the installed package's); it shares the
  session's compilation cache (conftest.py)."""
  cmd = [sys.executable, str(ROOT / "experiments" / "run.py"), *flags]
  proc = subprocess.Popen(
    cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=checkout_env()
  )
  if wait:
    out, err = proc.communicate(timeout=600)
    return proc.returncode, err
  return proc


def wait_for_checkpoint(run_dir, after, proc, timeout=300):
  """The newest step after `after` whole on disk: Orbax's rename done and its checksums
  written (a step seen between the two is not yet a checkpoint the run keeps)."""
  start = time.perf_counter()
  while time.perf_counter() - start < timeout:
    steps = (
      [
        int(p.name)
        for p in (run_dir / "checkpoints").iterdir()
        if p.name.isdigit() and (p / CHECKSUMS).is_file()
      ]
      if (run_dir / "checkpoints").is_dir()
      else []
    )
    if steps and max(steps) > after:
      return max(steps)
    assert proc.poll() is None, proc.stderr.read()
    time.sleep(0.2)
  raise TimeoutError


@pytest.mark.slow
def test_sigint_checkpoints_and_sigkill_resumes_without_duplicate_lines(tmp_path):
  out = tmp_path / "runs"
  proc = cli(
    *TINY_FLAGS,
    "--steps",
    "8000",
    "--checkpoint-every",
    "400",
    "--out",
    str(out),
    "--no-progress",
    wait=False,
  )
  deadline = time.perf_counter() + 300
  while not out.is_dir() or not any(out.iterdir()):
    assert time.perf_counter() < deadline and proc.poll() is None
    time.sleep(0.2)
  run_dir = next(out.iterdir())  # the program directory: checkpoints, one dir per algorithm
  wait_for_checkpoint(run_dir, 0, proc)
  proc.send_signal(signal.SIGINT)
  _, err = proc.communicate(timeout=120)
  assert proc.returncode == 128 + signal.SIGINT, err
  reached = int(err.split("SIGINT at step ")[1].split(";")[0])
  assert (run_dir / "checkpoints" / str(reached)).is_dir()

  proc = cli("--resume", str(run_dir), "--no-progress", wait=False)
  killed_after = wait_for_checkpoint(run_dir, reached, proc)
  proc.kill()
  proc.communicate(timeout=60)
  latest = max(int(p.name) for p in (run_dir / "checkpoints").iterdir() if p.name.isdigit())
  assert killed_after <= latest < 4000  # killed before the 4,000 steps it resumes to below

  code, err = cli("--resume", str(run_dir), "--steps", "4000", "--no-progress")
  assert code == 0, err
  assert "compiling the training and evaluation programs of snac" in err  # no init: restored
  assert f"resuming from step {latest:,} (checkpoints/{latest})\n" in err, err
  lines = [json.loads(l) for l in (run_dir / "snac" / "metrics.jsonl").read_text().splitlines()]
  keys = [(l["step"], l["seed"]) for l in lines]
  assert keys == [(s, seed) for s in range(200, 4001, 200) for seed in (0, 1)]
  assert killed_after > reached
  summary = json.loads((run_dir / "snac" / "summary.json").read_text())
  assert summary["steps"] == 4000
  # this session's compile time, and summary.json's: the total over the three sessions
  total = f"{summary['compile_s']:.1f} s over every session: summary.json's compile_s"
  assert re.search(rf"\ncompiled in \d+\.\d s \({re.escape(total)}\); training\n", err), err
  assert json.loads((run_dir / "config.json").read_text())["train"]["steps"] == 4000
  assert json.loads((run_dir / "snac" / "config.json").read_text())["train"]["steps"] == 4000


@pytest.fixture(scope="module")
def checkpointed(tmp_path_factory):
  """A finished TINY program (checkpoints at 200 and 400 steps), to be copied, not changed."""
  out = tmp_path_factory.mktemp("checkpointed")
  code, err = cli(*TINY_FLAGS, "--steps", "400", "--checkpoint-every", "200", "--out", str(out))
  assert code == 0, err
  (program,) = out.iterdir()
  return program


def damage(program, step, item):
  """Truncates the data files of `item` of checkpoint `step` (state: the arrays' chunks, to
  10 bytes; host: its JSON, to nothing); returns one of them."""
  path = program / "checkpoints" / str(step) / item
  files = [f for f in path.rglob("*") if f.parent.name == "d"] if item == "state" else []
  for f in files or [path / "metadata"]:
    f.write_bytes(f.read_bytes()[:10] if item == "state" else b"")
  return f


def snapshot(directory):
  """Every path under `directory` with its bytes (files) and modification time."""
  return {
    p: (p.read_bytes() if p.is_file() else None, p.stat().st_mtime_ns)
    for p in sorted(directory.rglob("*"))
  }


@pytest.mark.slow
def test_damaged_checkpoints_are_named_in_one_line_and_change_nothing(checkpointed, tmp_path):
  program = tmp_path / "program"
  shutil.copytree(checkpointed, program)
  host = damage(program, 400, "host")
  damage(program, 200, "state")
  before = snapshot(program)
  code, err = cli("--resume", str(program), "--steps", "600", "--no-progress")
  assert code == 2 and len(err.strip().splitlines()) == 1, err
  assert err.startswith(
    f"error: checkpoint {program / 'checkpoints' / '400'} is damaged: {host} "
    "is not the file written (its CRC-32 differs from checksums.json's)"
  ), err
  assert "so is step 200; no intact one to resume from" in err
  assert snapshot(program) == before  # config.json still says 400 steps


@pytest.mark.slow
def test_a_program_whose_checkpoints_were_deleted_is_not_trained_again(checkpointed, tmp_path):
  program = tmp_path / "program"
  shutil.copytree(checkpointed, program)
  shutil.rmtree(program / "checkpoints")
  before = snapshot(program)
  code, err = cli("--resume", str(program), "--steps", "600", "--no-progress")
  summary = program / "snac" / "summary.json"
  assert code == 2 and err == (
    f"error: {program} has no checkpoint to continue from, though {summary} says its run "
    f"finished: starting again would replace its results; train under a new --out\n"
  ), err
  assert snapshot(program) == before
  # To the steps it finished at, it is finished: its summaries say so.
  code, err = cli("--resume", str(program), "--no-progress")
  assert (
    code == 0
    and err == f"{program} finished at step 400; --steps with a larger value continues it\n"
  )
  assert snapshot(program) == before
  # Unfinished (no summary.json), its metrics' lines are what a restart would replace.
  summary.unlink()
  before = snapshot(program)
  code, err = cli("--resume", str(program), "--no-progress")
  assert code == 2 and err.startswith(
    f"error: {program / 'checkpoints'} is missing, though {program / 'snac' / 'metrics.jsonl'} "
    f"holds lines: starting again would replace them"
  ), err
  assert snapshot(program) == before


def test_a_program_stopped_before_its_first_checkpoint_starts_again(tmp_path):
  from snac_jax import cli

  program = cli.make_program(tmp_path / "p", ["snac", "sac"], {"env": "inverted_pendulum"})
  for i in range(2):
    program.run_dir(i).mkdir(parents=True)
    (program.run_dir(i) / "metrics.jsonl").write_text('{"step": 200, "seed": 0}\n')
  (program.dir / "checkpoints").mkdir()  # Orbax makes it before the first chunk
  assert cli.lost_checkpoints(program) is None and cli.finished(program) is None
  (program.dir / "checkpoints").rmdir()
  assert "checkpoints is missing, though" in cli.lost_checkpoints(program)
  (program.run_dir(1) / "summary.json").write_text(json.dumps({"steps": 1_000_000}))
  assert "says its run finished" in cli.lost_checkpoints(program)
  assert cli.finished(program) is None  # snac has no summary
  (program.run_dir(0) / "summary.json").write_text(json.dumps({"steps": 1_000_000}))
  assert cli.finished(program) == 1_000_000
  (program.run_dir(0) / "summary.json").write_text("{")
  assert cli.finished(program) is None


@pytest.mark.slow
def test_a_program_another_process_trains_is_not_resumed(checkpointed, tmp_path):
  from snac_jax.cli import Lock

  program = tmp_path / "program"
  shutil.copytree(checkpointed, program)
  assert (program / ".lock").is_file()  # its training held it
  held = Lock(program)  # as a process training it would
  before = snapshot(program)
  code, err = cli("--resume", str(program), "--steps", "600", "--no-progress")
  assert code == 2 and err == (
    f"error: {program} is being trained by another process (it holds {program / '.lock'}); "
    f"wait for it to end, or stop it\n"
  ), err
  assert snapshot(program) == before
  held.close()
  with pytest.raises(ValueError, match="is being trained by another process"):
    with contextlib.closing(Lock(program)):
      Lock(program)  # one process, two holders: still refused


@pytest.mark.slow
def test_a_damaged_metrics_file_stops_the_resume_in_one_line_before_compiling(
  checkpointed, tmp_path
):
  program = tmp_path / "program"
  shutil.copytree(checkpointed, program)
  metrics = program / "snac" / "metrics.jsonl"
  lines = metrics.read_text().splitlines(keepends=True)
  metrics.write_text("".join([lines[0], "garbage\n", *lines[2:]]))
  before = snapshot(program)
  code, err = cli("--resume", str(program), "--steps", "600", "--no-progress")
  assert code == 2 and err == (
    f"error: {metrics} line 2 is not JSON (Expecting value): 'garbage'\n"
  ), err
  assert snapshot(program) == before  # snac/config.json still says 400 steps


@pytest.mark.slow
@pytest.mark.parametrize("loss", ["emptied", "removed", "cut"])
def test_lost_metrics_stop_the_resume_in_one_line_before_compiling(checkpointed, tmp_path, loss):
  program = tmp_path / "program"
  shutil.copytree(checkpointed, program)
  metrics = program / "snac" / "metrics.jsonl"
  lines = metrics.read_text().splitlines(keepends=True)
  if loss == "removed":
    metrics.unlink()
  else:  # cut: the lines of the evaluation at 400 lost
    metrics.write_text(
      "" if loss == "emptied" else "".join(l for l in lines if '"step": 400' not in l)
    )
  before = snapshot(program)
  code, err = cli("--resume", str(program), "--steps", "600", "--no-progress")
  holds = "ends at step 200" if loss == "cut" else "holds no line"
  assert code == 2 and err.endswith(
    f"error: {metrics} {holds}, but the checkpoint of step 400 follows the evaluation of "
    "step 400: its lines were lost; put the file back to resume\n"
  ), err
  assert "compiling" not in err
  assert snapshot(program) == before


@pytest.mark.slow
@pytest.mark.parametrize("step, seed", [(400, 1), (200, 0)])  # the last line, one mid-file
def test_a_seeds_lost_line_stops_the_resume_in_one_line(checkpointed, tmp_path, step, seed):
  # The steps stay, so only the seeds of each logging point show the loss (resumed, the
  # line would be gone for good, and compare.py would take the seed for one dropped).
  program = tmp_path / "program"
  shutil.copytree(checkpointed, program)
  metrics = program / "snac" / "metrics.jsonl"
  lines = metrics.read_text().splitlines(keepends=True)
  lost = f'{{"step": {step}, "seed": {seed},'
  assert sum(l.startswith(lost) for l in lines) == 1
  metrics.write_text("".join(l for l in lines if not l.startswith(lost)))
  before = snapshot(program)
  code, err = cli("--resume", str(program), "--steps", "600", "--no-progress")
  assert code == 2 and err.endswith(
    f"error: {metrics} has no line of seed {seed} at step {step}, which the checkpoint of "
    "step 400 follows: it was lost; put the file back to resume\n"
  ), err
  assert "compiling" not in err and snapshot(program) == before


@pytest.mark.slow
def test_lost_metrics_stop_a_resume_with_a_damaged_checkpoint_before_setting_it_aside(
  checkpointed, tmp_path
):
  program = tmp_path / "program"
  shutil.copytree(checkpointed, program)
  damage(program, 400, "state")
  metrics = program / "snac" / "metrics.jsonl"
  metrics.unlink()
  before = snapshot(program)
  code, err = cli("--resume", str(program), "--steps", "600", "--no-progress")
  assert code == 2 and err.endswith(
    f"error: {metrics} holds no line, but the checkpoint of step 200 follows the evaluation "
    "of step 200: its lines were lost; put the file back to resume\n"
  ), err
  assert "set aside" not in err and snapshot(program) == before


@pytest.mark.slow
def test_a_config_changed_after_its_checkpoint_is_named_in_one_line(checkpointed, tmp_path):
  program = tmp_path / "program"
  shutil.copytree(checkpointed, program)
  config = json.loads((program / "config.json").read_text())
  config["agents"][0]["width"] *= 2
  (program / "config.json").write_text(json.dumps(config))
  before = snapshot(program)
  code, err = cli("--resume", str(program), "--steps", "600", "--no-progress")
  (line,) = err.strip().splitlines()[-1:]
  assert code == 2 and line.startswith(
    f"error: checkpoint {program / 'checkpoints' / '400'} holds other arrays than this run's "
    "settings make (array "
  ), err
  assert line.endswith(
    "its config.json was changed after the checkpoint was written, or the "
    "checkpoint is another run's"
  )
  assert "Traceback" not in err and "damaged" not in err, err
  assert snapshot(program) == before


@pytest.mark.slow
@pytest.mark.parametrize(
  "part, key, words",
  [("agents", "gamma", "agents[0].gamma is 0.99 in it, 0.9 here"), ("train", "warmup", None)],
)
def test_a_config_changed_without_changing_shapes_is_named_in_one_line(
  checkpointed, tmp_path, part, key, words
):
  """The checkpoint holds gamma (and the learning rates, ...) as data: an edited config.json
  would be recorded but not trained with; a warmup edited would hold from the resume on."""
  program = tmp_path / "program"
  shutil.copytree(checkpointed, program)
  config = json.loads((program / "config.json").read_text())
  held = config[part][0] if part == "agents" else config[part]
  was, held[key] = held[key], 0.9 if key == "gamma" else held[key] + 1
  (program / "config.json").write_text(json.dumps(config))
  before = snapshot(program)
  code, err = cli("--resume", str(program), "--steps", "600", "--no-progress")
  words = words or f"train.warmup is {was} in it, {was + 1} here"
  assert code == 2 and err == (
    f"error: checkpoint {program / 'checkpoints' / '400'} was written with other settings "
    f"than these ({words}): its config.json was changed after the checkpoint was written, "
    "or the checkpoint is another run's\n"
  ), err
  assert snapshot(program) == before


def flip_group_bit(program, step):
  """Flips one bit of checkpoint `step`'s host dict, in the first digit of its agent
  groups (0 reads 1, or 1 reads 0: still JSON); returns the file."""
  path = program / "checkpoints" / str(step) / "host" / "metadata"
  data = bytearray(path.read_bytes())
  groups = data.index(b'"groups"')
  digit = min(data.find(d, groups) for d in (b"0", b"1") if data.find(d, groups) > 0)
  data[digit] ^= 1
  path.write_bytes(bytes(data))
  return path


@pytest.mark.slow
@pytest.mark.parametrize("item", ["state", "host"])
def test_damaged_newest_checkpoint_resumes_from_the_intact_one(checkpointed, tmp_path, item):
  program = tmp_path / "program"
  shutil.copytree(checkpointed, program)
  if item == "state":
    damage(program, 400, "state")
  else:  # read before the state to check the agents' grouping: checked all the same
    flip_group_bit(program, 400)
  code, err = cli("--resume", str(program), "--steps", "600", "--no-progress")
  assert code == 0, err
  damaged = f"note: checkpoint {program / 'checkpoints' / '400'} is damaged: "
  files = program / "checkpoints" / "400" / item
  assert re.match(rf"{re.escape(damaged)}{re.escape(str(files))}/\S+ is not the file written", err)
  assert "Traceback" not in err and "set aside as checkpoints/400.damaged\n" in err, err
  assert "note: resuming from step 200, the newest intact checkpoint\n" in err
  assert "\nresuming from step" not in err  # said once, as the note
  assert sorted(p.name for p in (program / "checkpoints").iterdir()) == [
    "400",
    "400.damaged",
    "600",
  ]
  lines = [json.loads(l) for l in (program / "snac" / "metrics.jsonl").read_text().splitlines()]
  assert [(l["step"], l["seed"]) for l in lines] == [
    (s, seed) for s in (200, 400, 600) for seed in (0, 1)
  ]
  assert json.loads((program / "config.json").read_text())["train"]["steps"] == 600


@pytest.mark.parametrize(
  "flags, message",
  [
    (["--resume", "/nonexistent/run"], "error: /nonexistent/run does not exist"),
    (["--checkpoint-every", "-1"], "error: --checkpoint-every must be a non-negative integer"),
    (["--keep", "0"], "error: --keep must be a positive integer"),
    (["--env", "humanoid", "--buffer-size", "100000000000"], "replay buffers need"),
  ],
)
def test_bad_checkpoint_flags(flags, message, tmp_path, monkeypatch, capsys):
  code, err = run_here([*flags, "--out", str(tmp_path)], monkeypatch, capsys)
  assert code == 2 and message in err, err
  assert not any(tmp_path.iterdir())


def test_resume_with_conflicting_flags_is_refused(tmp_path, monkeypatch, capsys):
  run_dir = tmp_path / "run"
  (run_dir / "snac").mkdir(parents=True)
  config = {"algos": ["snac"], "agents": [AGENT.to_dict()], "train": TrainConfig(**TINY).to_dict()}
  (run_dir / "config.json").write_text(json.dumps(config))
  (run_dir / "snac" / "config.json").write_text(
    json.dumps({"algo": "snac", "agent": AGENT.to_dict(), "train": config["train"]})
  )
  before = (run_dir / "config.json").read_text()
  for flags, message in (
    (["--seeds", "5"], "--seeds 5 conflicts with the run's 2"),
    (["--algo", "sac"], "--algo sac conflicts"),
    (["--brax-solver"], "--brax-solver conflicts"),
    (["--width", "8"], "--width 8 conflicts"),
  ):
    code, err = run_here(["--resume", str(run_dir), *flags], monkeypatch, capsys)
    assert code == 2 and message in err, err
  assert (run_dir / "config.json").read_text() == before
  code, err = run_here(["--resume", str(run_dir / "snac")], monkeypatch, capsys)
  assert code == 2 and "is the run directory of one algorithm" in err, err
  # A program stepped with other solver settings than this version gives its task.
  solver = {"solver": 2, "iterations": 99, "ls_iterations": 4, "disableflags": 0}
  other = config | {"solver": solver}
  (run_dir / "config.json").write_text(json.dumps(other))
  code, err = run_here(["--resume", str(run_dir)], monkeypatch, capsys)
  assert code == 2 and "stepped inverted_pendulum with MJX solver settings" in err, err
  assert "'iterations': 99" in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.slow
def test_ctrl_c_while_compiling_exits_at_once_with_one_line(tmp_path):
  out = tmp_path / "runs"
  # A width no other test compiles: no cache entry, so the interrupt lands while compiling.
  wider = ["--env", TINY["env"], "--algo", "snac", *as_flags(**TINY_SHARED | {"width": 12})]
  proc = cli(*wider, "--steps", "400", "--out", str(out), "--no-progress", wait=False)
  # The line that says it compiles comes once the run's SIGINT handler is in place (a run
  # stalled before it is killed after 120 s, which ends the wait).
  before, stalled = [], threading.Timer(120, proc.kill)
  stalled.start()
  while not (line := proc.stderr.readline()).startswith("compiling the training"):
    assert line, "".join(before)  # it ended before compiling
    before.append(line)
  stalled.cancel()
  sent = time.perf_counter()
  proc.send_signal(signal.SIGINT)
  _, err = proc.communicate(timeout=60)
  assert time.perf_counter() - sent < 10
  assert proc.returncode == 130, err
  program = next(out.iterdir())
  assert err.strip().splitlines()[-1] == (
    f"interrupted before training began; python experiments/run.py --resume {program}: "
    f"it starts again"
  ), err
  assert "Traceback" not in err
  code, err = cli("--resume", str(program), "--no-progress")
  assert code == 0, err
  assert "evaluation and init programs" in err  # no checkpoint: it starts again
  assert (program / "snac" / "summary.json").is_file()


@pytest.fixture
def small_disk(tmp_path):
  """A 8 MiB tmpfs (mounted: the tests run as root, here and in CI), to be filled."""
  disk = tmp_path / "disk"
  disk.mkdir()
  subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(disk)], check=True)
  yield disk
  subprocess.run(["umount", str(disk)], check=True)


def fill(disk, leave: int = 0) -> pathlib.Path:
  """Fills `disk` with a file, then frees `leave` bytes of it; returns the file."""
  filler = disk / "filler"
  with open(filler, "wb", buffering=0) as f:
    try:
      while True:
        f.write(b"\0" * 65536)
    except OSError as e:
      assert e.errno == errno.ENOSPC
    f.truncate(max(f.tell() - leave, 0))
  return filler


def test_full_disk_while_checkpointing_keeps_the_previous_checkpoint(small_disk):
  state = {"a": jnp.arange(50_000.0)}
  checkpointer = Checkpointer(small_disk / "run")
  checkpointer.save(10, state, {"step": 10})
  filler = fill(small_disk, leave=8192)  # room for part of the next one
  with pytest.raises(OSError) as error:
    checkpointer.save(20, jax.tree.map(lambda x: x + 1, state), {"step": 20})
  assert error.value.errno == errno.ENOSPC
  assert error.value.filename == str(small_disk / "run" / "checkpoints" / "20")
  # the half-written step is gone (Orbax wrote it into a temporary directory)
  assert [p.name for p in (small_disk / "run" / "checkpoints").iterdir()] == ["10"]
  restored, host = Checkpointer(small_disk / "run").restore_intact(state)[:2]
  assert host == {"step": 10} and float(restored["a"][1]) == 1.0
  filler.unlink()
  checkpointer.save(20, jax.tree.map(lambda x: x + 1, state), {"step": 20})
  assert sorted(p.name for p in (small_disk / "run" / "checkpoints").iterdir()) == ["10", "20"]
  checkpointer.close()


def test_changed_setting_names_the_first_difference_and_skips_fields_of_one_version():
  from snac_jax.presets import preset
  from snac_jax.run import changed_setting, identity

  train = TrainConfig(env="inverted_pendulum", steps=400)
  written = identity([preset("sac"), preset("snac")], train)
  assert changed_setting(written, written) is None
  resumed = identity([preset("sac"), preset("snac")], dataclasses.replace(train, steps=800))
  assert changed_setting(written, resumed) is None  # --steps may change
  older = json.loads(json.dumps(written))
  del older["agents"][1]["gamma"], older["train"]["warmup"]  # fields a later version added
  assert changed_setting(older, written) is None
  edited = identity([preset("sac"), dataclasses.replace(preset("snac"), tau=0.01)], train)
  assert changed_setting(written, edited) == "agents[1].tau is 0.005 in it, 0.01 here"
  assert changed_setting(written, identity([preset("sac")], train)) == (
    "2 agent configs in it, 1 here"
  )


@pytest.mark.parametrize("host", [{}, [], {"step": 10}])
def test_a_host_dict_without_the_counters_is_named_in_one_line(host):
  from snac_jax.run import HostState

  with pytest.raises(ValueError, match="^checkpoint run/10 holds no snac_jax host state$"):
    HostState.from_dict(host, "run/10")
  written = {"step": 10, "episode_sum": [0.0], "episode_count": [0], "run_order": "seed"}
  assert HostState.from_dict(written, "run/10").step == 10


def test_a_step_set_aside_twice_keeps_both(tmp_path):
  from snac_jax.checkpoint import DamagedCheckpoint

  state = {"a": jnp.arange(5.0)}
  checkpointer = Checkpointer(tmp_path / "run")
  for _ in range(2):  # written, found damaged, set aside, written again
    checkpointer.save(10, state, {"step": 10})
    checkpointer.set_aside([DamagedCheckpoint(10, "damaged")])
  assert sorted(p.name for p in checkpointer.directory.iterdir()) == ["10.damaged", "10.damaged.2"]
  assert checkpointer.latest_step() is None and checkpointer.aside(10).name == "10.damaged.3"
  checkpointer.close()


def test_no_room_for_the_checksums_keeps_every_older_checkpoint(tmp_path, monkeypatch):
  """Orbax has the new step whole before its checksums are written: with --keep 1, a
  failure there must not leave the run without a checkpoint."""
  from snac_jax import checkpoint

  state = {"a": jnp.arange(5.0)}
  checkpointer = Checkpointer(tmp_path / "run", keep=1)
  checkpointer.save(10, state, {"step": 10})
  full = lambda step_dir: (_ for _ in ()).throw(OSError(errno.ENOSPC, "No space left"))
  monkeypatch.setattr(checkpoint, "_files", full)
  with pytest.raises(OSError) as error:
    checkpointer.save(20, jax.tree.map(lambda x: x + 1, state), {"step": 20})
  assert error.value.errno == errno.ENOSPC
  assert [p.name for p in (tmp_path / "run" / "checkpoints").iterdir()] == ["10"]
  monkeypatch.undo()
  checkpointer.save(20, jax.tree.map(lambda x: x + 1, state), {"step": 20})
  assert [p.name for p in (tmp_path / "run" / "checkpoints").iterdir()] == ["20"]
  assert Checkpointer(tmp_path / "run").restore(state)[1] == {"step": 20}
  checkpointer.close()


def test_full_disk_while_logging_leaves_only_whole_lines(small_disk):
  from snac_jax.config import schedule
  from snac_jax.logging import RunLogger

  sched = schedule(TrainConfig(env="inverted_pendulum", steps=300, log_every=100, num_envs=1))
  logger = RunLogger(small_disk / "run", {"algo": "snac"}, seeds=[0, 1], progress=False)
  logger.start(sched)
  wide = {f"k{i:04d}": np.asarray([0.5, 1.5]) for i in range(400)}  # 2 lines of ~7 kB
  logger.log(100, wide)
  path = small_disk / "run" / "metrics.jsonl"
  before = path.read_bytes()
  filler = fill(small_disk, leave=4096)  # the next lines fit in part only
  with pytest.raises(OSError) as error:
    logger.log(200, wide)
  assert error.value.errno == errno.ENOSPC and error.value.filename == str(path)
  assert path.read_bytes() == before  # cut back to the whole lines of step 100
  filler.unlink()
  logger.log(200, wide)
  logger.close()
  lines = [json.loads(l) for l in path.read_text().splitlines()]
  assert [(l["step"], l["seed"]) for l in lines] == [(100, 0), (100, 1), (200, 0), (200, 1)]


def test_a_quota_reached_while_checkpointing_is_no_room_like_a_full_disk(tmp_path, monkeypatch):
  """TensorStore's EDQUOT (a ValueError naming os_error_code 122) becomes the OSError a full
  disk gives, naming the step; other ValueErrors pass as they are."""
  from types import SimpleNamespace

  from snac_jax.cli import no_room

  checkpointer = Checkpointer(tmp_path / "run")
  errors = iter([ValueError("RESOURCE_EXHAUSTED: ... [os_error_code='122']"), ValueError("x")])

  def save(*args, **kwargs):
    raise next(errors)

  monkeypatch.setattr(checkpointer.manager, "save", save)
  with pytest.raises(OSError) as error:
    checkpointer.save(20, {"a": jnp.ones(3)}, {"step": 20})
  assert error.value.errno == errno.EDQUOT
  assert error.value.filename == str(tmp_path / "run" / "checkpoints" / "20")
  with pytest.raises(ValueError, match="^x$"):
    checkpointer.save(20, {"a": jnp.ones(3)}, {"step": 20})
  checkpointer.close()
  (tmp_path / "run" / "config.json").write_text("{}")
  line = no_room(SimpleNamespace(dir=tmp_path / "run"), error.value, "HOW")
  assert line == (
    f"error: disk quota exceeded writing {error.value.filename}; no checkpoint yet: the run "
    "starts again; free space and continue with HOW"
  )


@pytest.mark.slow
def test_full_disk_stops_the_run_in_one_line_and_it_resumes(small_disk):
  flags = [*TINY_FLAGS, "--steps", "8000", "--checkpoint-every", "200", "--no-progress"]
  proc = cli(*flags, "--out", str(small_disk), wait=False)
  deadline = time.perf_counter() + 300
  while not (programs := [p for p in small_disk.iterdir() if (p / "config.json").is_file()]):
    assert time.perf_counter() < deadline and proc.poll() is None
    time.sleep(0.2)
  (program,) = programs
  wait_for_checkpoint(program, 0, proc)
  filler = fill(small_disk)
  _, err = proc.communicate(timeout=120)
  last = err.strip().splitlines()[-1]
  match = re.fullmatch(
    r"error: no space left on device writing (\S+); the checkpoint of step (\d+) and the "
    r"metrics up to it are intact; free space and continue with "
    rf"python experiments/run\.py --resume {re.escape(str(program))}",
    last,
  )
  assert proc.returncode == 2 and match, err
  assert "Traceback" not in err and "WARNING" not in err, err
  assert pathlib.Path(match[1]).is_relative_to(program)
  step = int(match[2])
  checkpoints = sorted(p.name for p in (program / "checkpoints").iterdir())
  assert str(step) in checkpoints and all(name.isdigit() for name in checkpoints), checkpoints
  text = (program / "snac" / "metrics.jsonl").read_text()
  assert text.endswith("\n") and all(json.loads(l) for l in text.splitlines())
  filler.unlink()
  code, err = cli("--resume", str(program), "--steps", str(step + 400), "--no-progress")
  assert code == 0, err
  lines = [json.loads(l) for l in (program / "snac" / "metrics.jsonl").read_text().splitlines()]
  keys = [(l["step"], l["seed"]) for l in lines]
  assert keys == [(s, seed) for s in range(200, step + 401, 200) for seed in (0, 1)]
