"""Kernels per update and per training iteration as XLA compiles them for an NVIDIA GPU,
counted on any machine, a CPU one included.

JAX's CUDA plugin compiles a program for a card it is only described
(`gpu_specs/h100_sxm.txtpb`), with no GPU present (deviceless ahead-of-time
compilation); this script counts the instructions of the optimised HLO that launch a
kernel, loop body by loop body. It needs the plugin of the installed jaxlib's version,
kept apart from the CPU install (on the path, JAX would look for a GPU at every start):

  v=$(python -c "import jaxlib; print(jaxlib.__version__)")
  pip install --target /tmp/cuda "jax-cuda13-plugin==$v" "jax-cuda13-pjrt==$v"   # ~400 MB
  PYTHONPATH=/tmp/cuda python benchmarks/kernels.py --out DIR        # both parts
  PYTHONPATH=/tmp/cuda python benchmarks/kernels.py --part update --update-algos sac+snac@10 \\
      --lever flat-adam --out DIR

Parts:
  update  kernels per update: the loop body of `throughput.py --part update`'s programs
          (its --update-algos; without the logged metrics unless --update-metrics).
  chunk   kernels per iteration of the trainer's chunk (`--chunk 16x10`: 16 environments
          per run, 10 runs, as throughput.py's ours part builds it; `16xpaper`: its
          whole-paper program, 40 runs, with 1e5-transition buffers; an agent per depth,
          one with --pad-depths): the iteration's own,
          its loops (the physics step's), and each branch of its switch (the trainer's
          order: warm-up, learning, learning with the logged metrics).
  physics kernels per step of --env's environments (--chunk's runs x num_envs of them)
          under each of --settings (solver_fidelity.py's), a loop of unknown trip count
          counted once: the cost of the solver settings on a GPU.

A kernel here is a fusion (GEMM fusions counted apart), a custom call (cuBLAS, cuSOLVER)
or a copy, times the trip counts of the loops around it, and each loop condition once per
trip; parameters, tuples, bitcasts and constants launch none. It estimates what a profile
of the card counts, not exactly: this XLA (the installed jaxlib's) may fuse otherwise than
the GPU machine's, it picks GEMMs by heuristics where a card autotunes, and one custom call
may launch several kernels.
"""

import argparse
import collections
import dataclasses
import datetime
import json
import os
import pathlib
import re
import sys
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import solver_fidelity
import throughput

import snac_jax as sj
from snac_jax.cli import Parser
from snac_jax.trainer import make_train, seed_keys

PARTS = ("update", "chunk", "physics")
SPEC = pathlib.Path(__file__).resolve().parent / "gpu_specs" / "h100_sxm.txtpb"
LAUNCH_NOTHING = {
  "parameter",
  "get-tuple-element",
  "tuple",
  "bitcast",
  "constant",
  "after-all",
  "add-dependency",
  "opt-barrier",
  "partition-id",
  "replica-id",
}
CONTROL = {"while", "conditional", "call"}
# the trainer's switch in each iteration (`trainer.make_train`'s `iteration`)
BRANCHES = ("warm-up", "learning", "learning, logged metrics")


class Loop(NamedTuple):
  body: str
  condition: str
  trip: int | None  # XLA's known trip count; None where it has none
  what: str  # the JAX operation it comes from (op_name)


class Computation(NamedTuple):
  kernels: collections.Counter  # kind -> instructions that launch a kernel
  loops: list[Loop]
  conditionals: list[list[str]]  # each conditional's branch computations, in index order
  calls: list[str]


def kind(line: str) -> str | None:
  """What kind of kernel the HLO instruction `line` launches, None where it launches none."""
  m = re.search(r"= [^=]*? ([a-z][a-z\-]*)\(", line)
  if not m or m.group(1) in LAUNCH_NOTHING | CONTROL:
    return None
  op = m.group(1)
  if op == "fusion":
    calls = re.search(r"calls=%?([\w.\-]+)", line)
    return "gemm" if calls and "gemm" in calls.group(1) else "fusion"
  if op == "custom-call":
    target = re.search(r'custom_call_target="([^"]+)"', line)
    return "custom-call " + (target.group(1) if target else "?")
  return op


def parse(text: str) -> tuple[str, dict[str, Computation]]:
  """The entry computation's name and every computation of an HLO module's text."""
  lines, name, entry = collections.defaultdict(list), None, None
  for line in text.splitlines():
    m = re.match(r"^(ENTRY )?%?([\w.\-]+) .*\{$", line)
    if m:
      name = m.group(2)
      entry = name if m.group(1) else entry
      lines[name] = []
    elif name and line.startswith("  "):
      lines[name].append(line)
  comps = {}
  for name, body in lines.items():
    kernels, loops, conditionals, calls = collections.Counter(), [], [], []
    for line in body:
      if " while(" in line:
        trip = re.search(r'"known_trip_count":\{"n":"(\d+)"', line)
        what = re.search(r'op_name="([^"]+)"', line)
        loops.append(
          Loop(
            re.search(r"body=%?([\w.\-]+)", line).group(1),
            re.search(r"condition=%?([\w.\-]+)", line).group(1),
            int(trip.group(1)) if trip else None,
            what.group(1) if what else "",
          )
        )
      elif " conditional(" in line:
        branches = re.search(r"branch_computations=\{([^}]*)\}", line)
        if branches:
          conditionals.append([b.strip().lstrip("%") for b in branches.group(1).split(",")])
        else:  # a predicate: true_computation, false_computation
          true, false = (
            re.search(rf"{k}=%?([\w.\-]+)", line) for k in ("true_computation", "false_computation")
          )
          conditionals.append([false.group(1), true.group(1)])
      elif re.search(r" call\(", line):
        calls.append(re.search(r"to_apply=%?([\w.\-]+)", line).group(1))
      elif k := kind(line):
        kernels[k] += 1
    comps[name] = Computation(kernels, loops, conditionals, calls)
  if entry is None:
    raise ValueError("no ENTRY computation: not an HLO module's text")
  return entry, comps


def total(
  comps: dict[str, Computation], name: str, branch: Callable | None = None
) -> collections.Counter:
  """Kernels of one run of computation `name`: its own, its calls', each loop's body and
  condition times its trip count (once where unknown), and of each conditional the branch
  `branch(branches)` names (without `branch`: its branch of most kernels)."""
  comp = comps[name]
  out = collections.Counter(comp.kernels)
  for called in comp.calls:
    out += total(comps, called, branch)
  for loop in comp.loops:
    for k, v in per_trip(comps, loop, branch).items():
      out[k] += v * (loop.trip or 1)
  for branches in comp.conditionals:
    out += largest(comps, branches) if branch is None else total(comps, branch(branches), branch)
  return out


def per_trip(comps: dict[str, Computation], loop: Loop, branch: Callable | None = None):
  """Kernels of one trip of `loop`: its body's and its condition's (`total`)."""
  return total(comps, loop.body, branch) + total(comps, loop.condition, branch)


def largest(comps: dict[str, Computation], branches: list[str]) -> collections.Counter:
  """`total` of the branch of most kernels."""
  return max((total(comps, b) for b in branches), key=lambda c: sum(c.values()))


def summary(kernels: collections.Counter) -> dict:
  return {
    "kernels": sum(kernels.values()),
    "gemm": kernels["gemm"],
    "by_kind": dict(kernels.most_common()),
  }


def only_loop(comps: dict[str, Computation], name: str) -> Loop:
  """The one loop of computation `name` (a program's scan over updates or iterations)."""
  loops = comps[name].loops
  if len(loops) != 1:
    raise ValueError(f"{name} has {len(loops)} loops where one was expected")
  return loops[0]


def gpu_sharding(spec: pathlib.Path) -> jax.sharding.Sharding:
  """The one device of the card `spec` describes, to compile for without it."""
  from jax.experimental import topologies

  try:
    topology = topologies.get_topology_desc(
      platform="cuda", target_config=spec.read_text(), topology="1x1x1"
    )
  except Exception as e:  # noqa: BLE001 - the plugin's errors are bare RuntimeErrors
    raise SystemExit(
      f"error: cannot compile for {spec.name} without a GPU ({str(e).splitlines()[0]}): put "
      "jax-cuda13-plugin and jax-cuda13-pjrt of jaxlib's version on PYTHONPATH "
      "(benchmarks/kernels.py's docstring)"
    ) from None
  return jax.sharding.SingleDeviceSharding(topology.devices[0])


def compiled_text(fn, args_like, sharding, donate=()) -> str:
  placed = jax.tree.map(
    lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=sharding), args_like
  )
  return jax.jit(fn, donate_argnums=donate).lower(*placed).compile().as_text()


def part_update(s: throughput.Settings, sharding) -> list[dict]:
  rows, stages = [], throughput.update_stages(s)
  label_width = max([62, *(len(stage.row["label"]) for stage in stages)])
  for stage in stages:
    entry, comps = parse(compiled_text(stage.fn, jax.eval_shape(stage.args), sharding))
    per_update = per_trip(comps, only_loop(comps, entry))
    rows.append(stage.row | {"per_update": summary(per_update)})
    print(
      f"{stage.row['label']:{label_width}s} runs {stage.row['runs']:3d}: "
      f"{sum(per_update.values()):5d} kernels ({per_update['gemm']} GEMMs)",
      flush=True,
    )
  return rows


def part_chunk(s: throughput.Settings, sharding, num_envs: int, runs: int | str) -> list[dict]:
  names, cfg = throughput._train_config(s, num_envs, runs)
  fns = make_train([sj.preset(name, width=s.width) for name in names], cfg)
  like = (
    jax.eval_shape(fns.init, seed_keys(cfg)),
    jax.eval_shape(fns.metrics_like),
    jax.ShapeDtypeStruct((), jnp.int32),
    jax.ShapeDtypeStruct((), bool),
  )
  entry, comps = parse(compiled_text(fns.chunk, like, sharding, (0, 1)))
  iteration = only_loop(comps, entry)
  body = comps[iteration.body]
  own = collections.Counter(body.kernels) + total(comps, iteration.condition)
  for called in body.calls:
    own += total(comps, called)
  loops = []
  for loop in body.loops:
    loops.append({"what": loop.what, "trip": loop.trip, "per_trip": summary(per_trip(comps, loop))})
  in_loops = sum(l["per_trip"]["kernels"] * (l["trip"] or 1) for l in loops)
  # The trainer's switch is the conditional of most kernels; any other counts its largest branch.
  sizes = [sum(largest(comps, c).values()) for c in body.conditionals]
  switch = body.conditionals[sizes.index(max(sizes))]
  for other in body.conditionals:
    if other is not switch:
      own += largest(comps, other)
  labels = BRANCHES if len(switch) == len(BRANCHES) else [f"branch {i}" for i in range(len(switch))]
  branches = []
  for label, b in zip(labels, switch):
    k = total(comps, b)
    per_iteration = sum(own.values()) + in_loops + sum(k.values())
    branches.append({"branch": label, "own": summary(k), "per_iteration": per_iteration})
  row = {
    "agents": names,
    "seeds_per_agent": cfg.seeds,
    "runs": cfg.seeds * len(names),
    "num_envs": num_envs,
    "iterations": iteration.trip,
    "iteration_own": summary(own),
    "loops": loops,
    "branches": branches,
  }
  print(
    f"chunk {row['runs']} runs x {num_envs} envs, per iteration: own {sum(own.values())}",
    flush=True,
  )
  for l in loops:
    print(f"  loop x{l['trip']}: {l['per_trip']['kernels']} per trip  ({l['what'][-60:]})")
  for b in branches:
    print(f"  branch {b['branch']!r}: {b['own']['kernels']}; iteration total {b['per_iteration']}")
  return [row]


def part_physics(env_name: str, names: list[str], sharding, num_envs: int) -> list[dict]:
  rows = []
  for name in names:
    env = solver_fidelity.stepper(env_name, solver_fidelity.SETTINGS[name])[0]
    keys = jax.random.split(jax.random.PRNGKey(0), num_envs)
    like = (
      jax.eval_shape(jax.vmap(env.reset), keys),
      jax.ShapeDtypeStruct((num_envs, env.action_size), jnp.float32),
    )
    entry, comps = parse(compiled_text(jax.vmap(env.step), like, sharding))
    loops = [{"what": l.what, "trip": l.trip} for c in comps.values() for l in c.loops]
    rows.append(
      {
        "env": env_name,
        "setting": name,
        "num_envs": num_envs,
        "per_step": summary(total(comps, entry)),
        "loops": loops,
      }
    )
    print(
      f"physics {env_name} {name}: {rows[-1]['per_step']['kernels']} kernels per step of "
      f"{num_envs} environments (loops: {[l['trip'] for l in loops]}, None: once)",
      flush=True,
    )
  return rows


def main(argv=None) -> dict:
  p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument(
    "--part", action="append", choices=PARTS, help="part to count (default: update and chunk)"
  )
  p.add_argument("--update-algos", help="as throughput.py's (default: sac+snac@10)")
  p.add_argument(
    "--update-metrics", action="store_true", help="count the updates that log metrics too"
  )
  p.add_argument(
    "--chunk",
    default="16x10",
    help="num_envs x runs of the chunk part (default 16x10; runs 'paper': throughput.py's "
    "WHOLE_PAPER program, 40 runs)",
  )
  p.add_argument(
    "--pad-depths", action="store_true", help="the chunk's presets of different depths as one agent"
  )
  p.add_argument("--env", default="humanoid", help="task (default humanoid)")
  p.add_argument(
    "--settings",
    default="brax,newton4-ls4-euler",
    help="the physics part's solver settings, comma-separated: names of "
    "solver_fidelity.py's SETTINGS (default brax,newton4-ls4-euler)",
  )
  p.add_argument("--lever", choices=throughput.LEVERS, help="count with this speed lever applied")
  p.add_argument(
    "--spec", type=pathlib.Path, default=SPEC, help="the card (a GpuTargetConfigProto)"
  )
  p.add_argument("--out", required=True, help="directory for kernels.json")
  args = p.parse_args(argv)
  settings = dataclasses.replace(
    throughput.Settings(),
    small_buffer_size=100_000,  # above 10 runs: the buffers must fit this machine's memory
    env=args.env,
    update_algos=("sac+snac@10",),
    update_unlogged_only=not args.update_metrics,
    pad_depths=args.pad_depths,
  )
  if args.update_algos:
    try:
      settings = dataclasses.replace(
        settings,
        update_algos=throughput.parse_update_algos(args.update_algos, settings.update_runs),
      )
    except ValueError as e:
      p.error(f"--update-algos: {e}")
  try:
    num_envs, runs = args.chunk.split("x")
    num_envs, runs = int(num_envs), runs if runs == "paper" else int(runs)
  except ValueError:
    p.error(f"--chunk: {args.chunk!r} is not NUM_ENVSxRUNS, e.g. 16x10 or 16xpaper")
  solver_settings = args.settings.split(",")
  if unknown := [name for name in solver_settings if name not in solver_fidelity.SETTINGS]:
    p.error(f"--settings: {unknown[0]!r} is not one of {', '.join(solver_fidelity.SETTINGS)}")
  if not args.spec.is_file():
    p.error(f"--spec: {args.spec} is not a file")
  jax.config.update("jax_platforms", "cpu")  # compile for the card, run nothing on it
  sharding = gpu_sharding(args.spec)
  if args.lever:
    throughput.apply_lever(args.lever)
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  import jaxlib

  result = {
    "spec": args.spec.name,
    "jaxlib": jaxlib.__version__,
    "date": datetime.date.today().isoformat(),
    "command": " ".join(sys.argv),
    "xla_flags": os.environ.get("XLA_FLAGS", ""),
    "lever": args.lever,
    "results": {},
  }
  for part in args.part or ("update", "chunk"):
    if part == "update":
      rows = part_update(settings, sharding)
    elif part == "chunk":
      rows = part_chunk(settings, sharding, num_envs, runs)
    else:
      names, seeds = throughput.agent_presets(runs)  # the chunk's runs
      rows = part_physics(args.env, solver_settings, sharding, num_envs * seeds * len(names))
    result["results"][part] = rows
    (out / "kernels.json").write_text(json.dumps(result, indent=1))
  return result


if __name__ == "__main__":
  main()
