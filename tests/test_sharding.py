"""The run axis over (CPU-simulated) devices: same numbers as on one device, checkpoints
that move between device counts, and the device counts a run accepts."""

import json
import pathlib
import subprocess
import sys

import pytest
from helpers import checkout_env, with_xla_flags

from snac_jax.config import TrainConfig
from snac_jax.trainer import device_count

ROOT = pathlib.Path(__file__).resolve().parent.parent

# Runs in a fresh process: the device count is fixed when JAX starts.
SCRIPT = r"""
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[2])
from helpers import TINY, Recorder
import jax
import snac_jax as sj
from snac_jax.checkpoint import Checkpointer
from snac_jax.config import TrainConfig
from snac_jax.run import Run

agents = [sj.preset("snac", width=16), sj.preset("sac", width=16)]
cfg = lambda devices: TrainConfig(**TINY | dict(seeds=4, devices=devices, checkpoint_every=200))

def train(devices, checkpointer=None, resume=False):
  logs = [Recorder(), Recorder()]
  run = Run(agents, cfg(devices), logs, checkpointer, resume)
  shards = {len(x.sharding.device_set) for x in jax.tree.leaves(run.state) if x.size}
  run.advance()
  run.save()
  lines = [{str(step): {k: np.asarray(v).tolist() for k, v in m.items()} for step, m, _ in lg.lines}
           for lg in logs]
  return {"shards": sorted(shards), "lines": lines}

out = {"devices": jax.device_count()}
out["whole4"] = train(4, Checkpointer(sys.argv[1] + "/ckpt"))  # checkpoints 200 and 400
out["whole1"] = train(1)
for n in (2, 1):  # each from the 4-device checkpoint at 200
  Checkpointer(sys.argv[1] + "/ckpt").manager.delete(400)
  out[f"resumed{n}"] = train(n, Checkpointer(sys.argv[1] + "/ckpt"), resume=True)
print("RESULT" + json.dumps(out))
"""


@pytest.fixture(scope="module")
def four_devices(tmp_path_factory):
  tmp = tmp_path_factory.mktemp("sharding")
  env = with_xla_flags(checkout_env(), "--xla_force_host_platform_device_count=4")
  proc = subprocess.run(
    [sys.executable, "-c", SCRIPT, str(tmp), str(ROOT / "tests")],
    capture_output=True,
    text=True,
    env=env,
    timeout=900,
  )
  assert proc.returncode == 0, proc.stderr[-3000:]
  (line,) = [x for x in proc.stdout.splitlines() if x.startswith("RESULT")]
  return json.loads(line.removeprefix("RESULT"))


def assert_same_numbers(a, b, rtol=1e-4):
  """Every logged metric of every config, step and seed, to float rounding."""
  import numpy as np

  assert [list(x) for x in a] == [list(x) for x in b]  # the same logging steps
  for x, y in zip(a, b):
    for step in x:
      assert x[step].keys() == y[step].keys()
      for k in x[step]:
        np.testing.assert_allclose(x[step][k], y[step][k], rtol=rtol, atol=1e-6, err_msg=k)


@pytest.mark.slow
def test_four_devices_give_the_numbers_of_one(four_devices):
  assert four_devices["devices"] == 4
  assert four_devices["whole4"]["shards"] == [4] and four_devices["whole1"]["shards"] == [1]
  whole = four_devices["whole4"]["lines"]
  assert [list(x) for x in whole] == [["200", "400"]] * len(whole) and len(whole) >= 1
  assert_same_numbers(whole, four_devices["whole1"]["lines"])


@pytest.mark.slow
def test_a_checkpoint_of_four_devices_resumes_on_two_and_one(four_devices):
  whole = four_devices["whole4"]["lines"]
  for n in (2, 1):
    resumed = four_devices[f"resumed{n}"]
    assert resumed["shards"] == [n]
    # From the 4-device run's checkpoint at 200: its second half, as that run logged it.
    assert_same_numbers(resumed["lines"], [{"400": x["400"]} for x in whole])


@pytest.mark.parametrize(
  "seeds, devices, available, expected",
  [(4, None, 4, 4), (5, None, 4, 1), (6, None, 4, 3), (4, 2, 4, 2), (3, None, 1, 1)],
)
def test_device_count_splits_the_seeds_evenly(seeds, devices, available, expected):
  assert device_count(TrainConfig(seeds=seeds, devices=devices), available) == expected


@pytest.mark.parametrize(
  "seeds, devices, message",
  [
    (5, 2, "5 seeds do not divide over 2 devices .* --devices 1 work here"),
    (6, 4, "6 seeds do not divide over 4 devices .* --devices 1, 2, 3 work here"),
    (4, 8, "devices is 8, but JAX sees 4 here"),
  ],
)
def test_device_counts_that_cannot_work_are_one_line_errors(seeds, devices, message):
  with pytest.raises(ValueError, match=message):
    device_count(TrainConfig(seeds=seeds, devices=devices), 4)


def free_port() -> int:
  import socket

  with socket.socket() as s:
    s.bind(("localhost", 0))
    return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_train_one_program_and_write_one_directory(tmp_path):
  """jax.distributed on this machine's CPU: two processes of one device each train the two
  seeds of one program (one seed each); only process 0 writes the run directory, and its
  metrics are those of one process with two devices, bitwise."""
  sys.path.insert(0, str(ROOT / "tests"))
  from helpers import TINY_FLAGS

  port, out, alone = free_port(), tmp_path / "runs", tmp_path / "alone"
  flags = [*TINY_FLAGS, "--steps", "400", "--no-progress"]
  distributed = ["--out", str(out), "--distributed", "--coordinator", f"localhost:{port}"]
  commands = [  # (flags, devices per process): started together
    *(([*flags, *distributed, "--num-processes", "2", "--process-id", str(i)], 1) for i in (0, 1)),
    ([*flags, "--out", str(alone)], 2),
  ]
  procs = [
    subprocess.Popen(
      [sys.executable, str(ROOT / "experiments" / "run.py"), *command],
      stdout=subprocess.PIPE,
      stderr=subprocess.PIPE,
      text=True,
      env=with_xla_flags(checkout_env(), f"--xla_force_host_platform_device_count={devices}"),
    )
    for command, devices in commands
  ]
  results = [p.communicate(timeout=600) for p in procs]
  for p, (_, err) in zip(procs, results):
    assert p.returncode == 0, err[-3000:]
  assert "on 2 x cpu of 2 processes" in results[0][1] and "compiling" not in results[1][1]
  assert "on 2 x cpu ..." in results[2][1]
  (program,) = out.iterdir()
  summary = json.loads((program / "snac" / "summary.json").read_text())
  assert summary["seeds"] == [0, 1] and None not in summary["final_return"]
  lines = (program / "snac" / "metrics.jsonl").read_text().splitlines()
  assert [(json.loads(x)["step"], json.loads(x)["seed"]) for x in lines] == [
    (200, 0),
    (200, 1),
    (400, 0),
    (400, 1),
  ]
  assert any(k.startswith("grad/") for k in json.loads(lines[-1]))  # gathered from both
  (one,) = alone.iterdir()
  assert lines == (one / "snac" / "metrics.jsonl").read_text().splitlines()
  assert (program / "checkpoints" / "400").is_dir()
  # Each process gathered the policies (a collective); process 0 wrote both seeds'.
  assert sorted(p.name for p in (program / "snac" / "policy").iterdir()) == [
    "seed0.msgpack",
    "seed1.msgpack",
  ]
