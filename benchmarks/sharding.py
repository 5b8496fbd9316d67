"""The sharded program on one device against the plain one: same numbers, same speed?

  python benchmarks/sharding.py --out DIR            # humanoid, sac+snac, 5 seeds, 16 envs
  python benchmarks/sharding.py --quick --out DIR    # inverted_pendulum (CPU)
  python benchmarks/sharding.py --compile-only --out DIR  # the two compile times alone

Both programs start from the same state and run the same chunks (a warm-up chunk, then
learning chunks with the logged metrics); the output compares every state array and metric
after each chunk (`tree_difference.difference`: arrays of equal values, the largest
absolute difference and the largest relative to its array's scale) and times the chunks. The
plain program also runs a second time from the same start ("repeat"): a difference there
is the device's own run-to-run nondeterminism, which bounds what the sharded one can match.
"""

import argparse
import dataclasses
import datetime
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np
from tree_difference import difference

import snac_jax as sj
from snac_jax.cli import Parser
from snac_jax.config import TrainConfig, schedule
from snac_jax.sharding import make_mesh, make_sharded_train, run_sharding, sharded
from snac_jax.trainer import compile_programs, make_train, seed_keys

FULL = TrainConfig(
  env="humanoid",
  seeds=5,
  num_envs=16,
  steps=6000,
  warmup=2000,
  log_every=2000,
  eval_every=2000,
  buffer_size=100_000,
)
QUICK = TrainConfig(
  env="inverted_pendulum",
  seeds=2,
  num_envs=2,
  steps=600,
  warmup=200,
  log_every=200,
  eval_every=200,
  buffer_size=1000,
  batch_size=32,
  episode_length=50,
)


def main(argv=None) -> dict:
  p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--quick", action="store_true")
  p.add_argument("--compile-only", action="store_true", help="time the two compiles, then stop")
  p.add_argument("--out", required=True)
  args = p.parse_args(argv)
  cfg = dataclasses.replace(QUICK if args.quick else FULL, devices=1)
  width = 16 if args.quick else 256
  agents = [sj.preset("sac", width=width), sj.preset("snac", width=width)]
  sched, keys = schedule(cfg), seed_keys(cfg)
  plain = make_train(agents, cfg)
  mesh = make_mesh(1)
  shard = make_sharded_train(agents, cfg, mesh)
  builds = {
    "plain": lambda: compile_programs(
      plain, jax.eval_shape(plain.init, keys), plain.metrics_like(), keys
    ),
    "sharded": lambda: compile_programs(
      shard,
      sharded(jax.eval_shape(shard.init, keys), mesh),
      sharded(shard.metrics_like(), mesh),
      sharded(keys, mesh),
      run_sharding(mesh),
    ),
  }
  progs, compile_s = {}, {}
  for name, build in builds.items():  # one after the other: each compile's time alone
    t = time.perf_counter()
    progs[name] = build()
    compile_s[name] = time.perf_counter() - t
  print(json.dumps({"compile_s": compile_s}), flush=True)
  summary = {
    "device": jax.devices()[0].device_kind,
    "jax": jax.__version__,
    "date": datetime.date.today().isoformat(),
    "config": cfg.to_dict(),
    "agents": ["sac", "snac"],
    "compile_s": compile_s,  # init, chunk and evaluation programs, in threads
  }
  if not args.compile_only:
    summary |= run_chunks(progs, plain, shard, mesh, keys, sched)
    print(json.dumps(summary["chunk_s"]))
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  (out / "sharding.json").write_text(json.dumps(summary, indent=1))
  return summary


def run_chunks(progs, plain, shard, mesh, keys, sched) -> dict:
  """The plain program twice and the sharded one from the same state, chunk by chunk:
  the sharded run and the plain repeat against the plain run, and the chunk times."""
  runs = {"plain": "plain", "repeat": "plain", "sharded": "sharded"}  # run: its program
  start = {
    "plain": lambda: (progs["plain"].init(keys), plain.metrics_like()),
    "sharded": lambda: (
      progs["sharded"].init(sharded(keys, mesh)),
      sharded(shard.metrics_like(), mesh),
    ),
  }
  states = {run: start[prog]() for run, prog in runs.items()}

  def against_plain(pick) -> dict:
    return {run: difference(pick("plain"), pick(run)) for run in ("sharded", "repeat")}

  rows = [{"after_chunk": 0, "state": against_plain(lambda run: states[run][0])}]
  seconds = {"plain": [], "sharded": []}
  for k in range(sched.steps // sched.chunk_steps):
    step, log = jnp.asarray(k * sched.chunk_steps, jnp.int32), jnp.asarray(True)
    outs = {}
    for run, prog in runs.items():
      t = time.perf_counter()
      state, last, out = progs[prog].chunk(*states[run], step, log)
      outs[run] = jax.device_get(out)
      if run in seconds:
        seconds[run].append(time.perf_counter() - t)
      states[run] = (state, last)
    rows.append(
      {
        "after_chunk": k + 1,
        "state": against_plain(lambda run: states[run][0]),
        "metrics": against_plain(lambda run: states[run][1]),
        "out": against_plain(lambda run: outs[run]),
      }
    )
    print(json.dumps(rows[-1]), flush=True)
  # learning chunks only (the first is the warm-up): seconds per chunk, median
  return {"rows": rows, "chunk_s": {k: float(np.median(v[1:])) for k, v in seconds.items()}}


if __name__ == "__main__":
  main()
