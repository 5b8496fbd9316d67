"""SAC returns with Brax's solver settings against the fast ones (issue 12, item 6).

  python benchmarks/solver_returns.py DIR --out solver.json

Reads the runs of the returns step that `benchmarks/run_gpu.sh` had in the ninth session
(in `benchmarks/results/2026-12-15_h100_session9_runs.tgz`), DIR/solver/<task>-<brax|fast>/
(one program directory each, its `sac` run inside), and writes per task the final return
of each seed under both settings, Welch's test and the verdict: the settings agree when
the means differ by no more than the larger of the two seeds' standard deviations (ddof
0, over the final evaluation of each seed).
"""

import json
import pathlib
import sys

from snac_jax import results, stats
from snac_jax.cli import Parser


def compare(brax: results.RunData, fast: results.RunData) -> dict:
  """Final performance under both settings, Welch's test and whether they agree."""
  b, f = stats.final_performance(brax), stats.final_performance(fast)
  difference, spread = f["mean"] - b["mean"], max(b["std"], f["std"])
  return {
    "brax": b,
    "fast": f,
    "difference": difference,
    "spread": spread,
    "agree": abs(difference) <= spread,
    "welch": stats.welch(fast, brax),
    "steps": [int(brax.eval_steps[-1]), int(fast.eval_steps[-1])],
  }


def main(argv=None) -> dict:
  p = Parser(description=__doc__.splitlines()[0])
  p.add_argument("dir", type=pathlib.Path, help="the run_gpu.sh directory")
  p.add_argument("--out", type=pathlib.Path, required=True, help="the JSON written")
  args = p.parse_args(argv)
  if not (args.dir / "solver").is_dir():
    p.error(f"{args.dir} holds no solver/ directory (the returns step of run_gpu.sh)")
  out = {}
  for task in ("hopper", "walker2d"):
    found = {  # each program directory's run directories (results.run_paths)
      solver: [
        run
        for program in sorted((args.dir / "solver" / f"{task}-{solver}").glob("*/"))
        for run in results.run_paths(program)
      ]
      for solver in ("brax", "fast")
    }
    if any(len(paths) > 1 for paths in found.values()):
      p.error(f"{task}: several runs of one setting: {found}")
    if all(len(paths) == 1 for paths in found.values()):
      out[task] = compare(*(results.load_run(paths[0]) for paths in found.values()))
      r = out[task]
      print(
        f"{task}: brax {r['brax']['mean']:.0f} ± {r['brax']['std']:.0f}, "
        f"fast {r['fast']['mean']:.0f} ± {r['fast']['std']:.0f} "
        f"(Welch p = {r['welch']['pvalue']:.2f}): {'agree' if r['agree'] else 'differ'}"
      )
    else:
      print(f"{task}: not compared, a run is missing: {found}", file=sys.stderr)
  if not out:
    p.error(f"{args.dir / 'solver'} holds no task with a run of both settings")
  args.out.write_text(json.dumps(out, indent=2) + "\n")
  return out


if __name__ == "__main__":
  main()
