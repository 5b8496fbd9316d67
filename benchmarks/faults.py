"""SIGKILL a tiny CPU run at random moments, resume it each time, compare with an uninterrupted run.

python benchmarks/faults.py --n 20 --out /tmp/faults      # --quick: 1 trial

The reference is the tiny pendulum run of the tests (tests/helpers.py TINY_FLAGS) to 1000
steps, checkpointed at every logging point (200 steps), trained twice uninterrupted: the
first fills the persistent compilation cache, the second (which must equal the first) is
the reference and times a run. Each trial starts the same run, kills it with SIGKILL after a
delay drawn with a fixed seed (a quarter of the draws within the reference's time to the
end of compiling, the rest within its training time after the run says it compiled; a
trial whose first draw outlasts the run, or lands once its summary is written, starts
again), once or twice, and then resumes it with `--resume` until it finishes. A trial
passes when its metrics.jsonl (parsed, every key, float equality) and summary.json's
final_return equal the reference's and it holds one line per seed per logging point. Writes
`faults.json` under --out, with the moment each kill hit (starting, compiling, or training
after which step).
"""

import argparse
import json
import math
import os
import pathlib
import random
import shutil
import signal
import subprocess
import sys
import time

from snac_jax.cli import Parser, positive_int

ROOT = pathlib.Path(__file__).resolve().parents[1]
# tests/helpers.py TINY_FLAGS: the tests' compiled programs (any --steps or checkpointing)
FLAGS = (
  "--env inverted_pendulum --algo snac --seeds 2 --num-envs 2 --batch-size 32 --buffer-size 1000 "
  "--warmup 100 --eval-every 200 --log-every 200 --eval-episodes 2 --episode-length 50 "
  "--width 16 --steps 1000 --checkpoint-every 200 --no-progress"
).split()
STEPS, EVERY, SEEDS = 1000, 200, (0, 1)


def cpu_name() -> str:
  """This machine's processor, as /proc/cpuinfo names it."""
  info = pathlib.Path("/proc/cpuinfo")
  names = [l.split(":", 1)[1].strip() for l in info.read_text().splitlines() if "model name" in l]
  return names[0] if names else "unknown CPU"


def command(*args: str) -> list[str]:
  return [sys.executable, str(ROOT / "experiments" / "run.py"), *args]


def environment(cache: pathlib.Path) -> dict:
  """This checkout's package and a persistent compilation cache in `cache` (unless one is
  set already, as the tests' is)."""
  env = dict(os.environ)
  env["PYTHONPATH"] = os.pathsep.join(filter(None, (str(ROOT), env.get("PYTHONPATH"))))
  env.setdefault("JAX_COMPILATION_CACHE_DIR", str(cache))
  env.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
  env.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
  return env


def program_dir(parent: pathlib.Path) -> pathlib.Path | None:
  """The program directory a run made under `parent`, once its config.json exists."""
  found = [p for p in parent.glob("*/config.json")] if parent.is_dir() else []
  return found[0].parent if found else None


def launch(parent: pathlib.Path, env: dict, log) -> subprocess.Popen:
  """Starts the run under `parent`, or resumes it if its program directory exists."""
  directory = program_dir(parent)
  args = (
    ["--resume", str(directory), "--no-progress"] if directory else [*FLAGS, "--out", str(parent)]
  )
  return subprocess.Popen(command(*args), env=env, stdout=log, stderr=log, cwd=ROOT)


def to_end(parent: pathlib.Path, env: dict, log_path: pathlib.Path) -> tuple[int, float, float]:
  """Starts or resumes the run under `parent` and waits for its end: (the step it started
  from, seconds to its "compiled" line, seconds)."""
  start = checkpoint_step(parent)
  t = time.perf_counter()
  with open(log_path, "w") as log:
    proc = launch(parent, env, log)
    compiled = None
    while proc.poll() is None:
      if compiled is None and "compiled in" in log_path.read_text():
        compiled = time.perf_counter() - t
      time.sleep(0.05)
  if proc.returncode:
    raise RuntimeError(f"{parent}: the run exited {proc.returncode}: {log_path.read_text()}")
  return start, compiled or 0.0, time.perf_counter() - t


def checkpoint_step(parent: pathlib.Path) -> int:
  """The step the run under `parent` would resume from (0 for none)."""
  directory = program_dir(parent)
  names = [p.name for p in (directory / "checkpoints").glob("*")] if directory else []
  return max((int(name) for name in names if name.isdigit()), default=0)


def moment(parent: pathlib.Path, log_text: str) -> str:
  """Where a killed run was, from what it left: its output and its run directory."""
  directory = program_dir(parent)
  if directory is None:
    return "starting (no program directory yet)"
  if "compiling the" not in log_text:
    return "starting (imports, set-up)"
  if "compiled in" not in log_text:
    return "compiling"
  entries = [p.name for p in (directory / "checkpoints").glob("*")]
  steps = [int(name) for name in entries if name.isdigit()]
  metrics = directory / "snac" / "metrics.jsonl"
  text = metrics.read_text() if metrics.exists() else ""
  logged = [
    json.loads(line)["step"] for line in text.splitlines(keepends=True) if line[-1:] == "\n"
  ]
  parts = [f"training after step {max(logged, default=0)} (checkpoint {max(steps, default=None)})"]
  if any("tmp" in name for name in entries):
    parts.append("mid-checkpoint write")
  if text and not text.endswith("\n"):
    parts.append("mid-metrics write")
  if (directory / "snac" / "summary.json").exists():
    parts.append("finishing")
  return ", ".join(parts)


def outcome(parent: pathlib.Path) -> tuple[list[dict], list[float]]:
  """(parsed metrics.jsonl lines, summary.json's final_return) of a finished run."""
  run = program_dir(parent) / "snac"
  lines = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
  return lines, json.loads((run / "summary.json").read_text())["final_return"]


def same(a, b) -> bool:
  """Equal to the bit for floats (NaN equal to NaN), key by key."""
  if isinstance(a, dict):
    return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
  if isinstance(a, list):
    return isinstance(b, list) and len(a) == len(b) and all(map(same, a, b))
  if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
    return math.isnan(b)
  return a == b and type(a) is type(b)


def one_line_each(lines: list[dict]) -> bool:
  """One line per seed per logging point, in order."""
  points = range(EVERY, STEPS + 1, EVERY)
  return [(l["step"], l["seed"]) for l in lines] == [(s, seed) for s in points for seed in SEEDS]


def trial(i: int, rng: random.Random, parent: pathlib.Path, env: dict, t_compiled, pace):
  """Kills the run once or twice, resumes it to the end: a quarter of the kills `t_compiled`
  or less after the start, the others after the run says it compiled, within the time its
  steps left take at `pace["s_per_step"]` (the latest run's: the machine's load varies).
  Draws that outlast the run (or kill it once its summary is written) are `missed`."""
  kills, missed = [], []
  while not kills:  # a trial whose first draw outlasts the run starts again
    shutil.rmtree(parent, ignore_errors=True)
    parent.mkdir(parents=True)
    for _ in range(rng.choice((1, 2))):
      early, left = rng.random() < 0.25, STEPS - checkpoint_step(parent)
      delay = rng.uniform(0, t_compiled) if early else rng.uniform(0, left * pace["s_per_step"])
      log_path = parent / f"attempt{len(kills)}.log"
      with open(log_path, "w") as log:
        proc = launch(parent, env, log)
        while not early and proc.poll() is None and "compiled in" not in log_path.read_text():
          time.sleep(0.05)
        try:
          proc.wait(delay)
          missed.append(dict(delay_s=delay, rc=proc.returncode))  # it finished first
          break
        except subprocess.TimeoutExpired:
          os.kill(proc.pid, signal.SIGKILL)
          proc.wait()
      hit = moment(parent, log_path.read_text())
      if "finishing" in hit:  # its summary.json is written: nothing left to resume
        missed.append(dict(delay_s=delay, moment=hit))
        break
      kills.append(dict(delay_s=delay, moment=hit))
  resumes = 0
  while not (p := program_dir(parent)) or not (p / "snac" / "summary.json").exists():
    start, compiled, total = to_end(parent, env, parent / f"resume{resumes}.log")
    if start < STEPS:
      pace["s_per_step"] = (total - compiled) / (STEPS - start)
    resumes += 1
  return dict(trial=i, kills=kills, resumes=resumes, missed=missed)


def main(argv=None) -> dict:
  p = Parser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  p.add_argument("--n", type=positive_int, help="trials (default 20)")
  p.add_argument("--quick", action="store_true", help="1 trial")
  p.add_argument("--seed", type=int, default=0, help="of the kill delays (default 0)")
  p.add_argument("--out", required=True, help="a directory for the runs and faults.json")
  args = p.parse_args(argv)
  if args.quick and args.n is not None:
    p.error("--quick is 1 trial: it cannot be combined with --n")
  n, out = 1 if args.quick else args.n or 20, pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  env, rng, start = environment(out / "xla_cache"), random.Random(args.seed), time.perf_counter()
  to_end(out / "cold", env, out / "cold.log")
  _, t_compiled, t_run = to_end(out / "reference", env, out / "reference.log")
  pace = {"s_per_step": (t_run - t_compiled) / STEPS}
  reference = outcome(out / "reference")
  if not same(outcome(out / "cold"), reference) or not one_line_each(reference[0]):
    raise RuntimeError("two uninterrupted runs differ, or the reference misses lines")
  trials = []
  for i in range(1, n + 1):
    parent = out / f"trial{i}"
    result = trial(i, rng, parent, env, t_compiled, pace)
    lines, final = outcome(parent)
    result |= dict(equal=same((lines, final), reference), one_line_each=one_line_each(lines))
    trials.append(result)
    print(json.dumps(result), flush=True)
  passed = sum(t["equal"] and t["one_line_each"] for t in trials)
  summary = dict(
    result=f"{passed} of {n} resumed runs equal the uninterrupted run bitwise, "
    f"metrics.jsonl one line per seed per point",
    passed=passed,
    n=n,
    kills=sum(len(t["kills"]) for t in trials),
    reference_compiled_s=t_compiled,
    reference_run_s=t_run,
    wall_s=time.perf_counter() - start,
    cpu=cpu_name(),
    cores=os.cpu_count(),
    date=time.strftime("%Y-%m-%d"),
    command=" ".join(["python", "benchmarks/faults.py", *(argv or sys.argv[1:])]),
    trials=trials,
  )
  (out / "faults.json").write_text(json.dumps(summary, indent=2) + "\n")
  print(summary["result"], f"({summary['wall_s']:.0f} s)")
  return summary


if __name__ == "__main__":
  main()
