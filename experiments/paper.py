"""The paper's studies, one command each: `python experiments/paper.py STUDY`.

A study (`snac_jax.studies.STUDIES`, listed in --help) trains its algorithms side by side
in one program per task, one task after another; then compare.py compares them all.
The defaults are the paper's protocol: 3,000,000 steps, --num-envs 1 (logging and 10
evaluation episodes every 1000 steps) and 5 seeds: with 5, the paired signed-rank test
across seeds cannot reach p < 0.05 (the unpaired tests can). Each study's comparison tests
the paper's claims of it (`snac_jax.studies`), each pair in the paper's direction.

Writes studies/<study>_<date-time>/: study.json, one program directory per task (see
experiments/run.py) and comparison/.
"""

import argparse
import sys

import compare

from snac_jax import cli, studies

OUT = "studies"
EXAMPLES = """
  python experiments/paper.py table1 --seeds 10
  python experiments/paper.py depth --tasks walker2d --steps 1000000
  python experiments/paper.py --resume studies/table1_20261213-101500 --steps 4000000"""


def parse(argv):
  table = "".join(
    f"\n  {name:7} {s.about}:\n          {', '.join(s.algos)} on {', '.join(s.tasks)}"
    for name, s in studies.STUDIES.items()
  )
  p = cli.Parser(
    description=__doc__ + table + "\n" + EXAMPLES,
    formatter_class=argparse.RawDescriptionHelpFormatter,
  )
  p.add_argument("study", nargs="?", help=f"one of {', '.join(studies.STUDIES)}")
  p.add_argument(
    "--tasks", help="comma-separated tasks, any of snac_jax.envs.ENV_NAMES (default the study's)"
  )
  p.add_argument(
    "--steps",
    type=int,
    help=f"environment steps per seed (default {studies.PAPER['steps']:,}, as in the paper)",
  )
  p.add_argument(
    "--seeds",
    type=int,
    help=f"seeds per algorithm (default "
    f"{studies.PAPER['seeds']}, as in the paper; the paired signed-rank test needs 6 or more)",
  )
  p.add_argument(
    "--num-envs",
    type=int,
    help=f"environments per seed (default {studies.PAPER['num_envs']}, the paper's protocol)",
  )
  # A study trains on one host (--devices splits it over that host's devices).
  host = ("distributed", "coordinator", "num_processes", "process_id")
  cli.add_run_flags(p, skip=("env", "algo", "steps", "seeds", "num_envs", "sweep", *host))
  p.add_argument("--out", help=f"parent directory of the study directories (default {OUT})")
  p.add_argument(
    "--resume",
    metavar="STUDY_DIR",
    help="continue this study: finished tasks "
    "are skipped, the others continue or start, then the comparison runs again; "
    "it may change only --steps, --checkpoint-every, --keep, --nan-policy and --devices",
  )
  p.add_argument(
    "--paper-numbers",
    action="store_true",
    help="print the study's claims tested on the final returns the paper reports (its mean "
    "± std over 5 seeds) and exit: nothing is trained or written",
  )
  return p.parse_args(argv)


def main(argv=None) -> int:
  """Trains a study's tasks one after another, or --resume STUDY_DIR, then compares them."""
  args = parse(argv)
  flags = {k: getattr(args, k) for k in (*cli.TRAIN_FLAGS, *cli.AGENT_FLAGS) if k != "env"}
  flags["brax_solver"] = args.brax_solver or None  # a switch: None when not given
  if args.paper_numbers:
    return paper_numbers(args, [k for k, v in flags.items() if v is not None])
  try:
    if args.resume:
      if args.out is not None:
        raise ValueError("--out cannot be combined with --resume (the study stays where it is)")
      plan = studies.resumed_plan(args.resume, args.study, args.tasks, flags)
    elif args.study is None:
      raise ValueError(f"name a study ({', '.join(studies.STUDIES)}) or --resume STUDY_DIR")
    else:
      plan = studies.new_plan(args.study, args.tasks, flags, args.out or OUT)
  except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    return cli.EXIT_ERROR
  if not args.resume and args.steps is None and (note := cli.cpu_note(plan.programs[0])):
    print(note, file=sys.stderr)  # the paper's protocol, on a CPU
  return studies.run(plan, compare.main, progress=not args.no_progress)


def paper_numbers(args, given: list[str]) -> int:
  """--paper-numbers: the study's claims on the paper's own final returns, as markdown;
  `given`: the training flags given, which it refuses (it trains nothing)."""
  try:
    if args.study is None or args.resume or args.out or given:
      flags = ", ".join(f"--{k.replace('_', '-')}" for k in given) or "--resume or --out"
      raise ValueError(
        f"--paper-numbers takes a study and --tasks only, not {flags}: it trains nothing"
        if args.study
        else "--paper-numbers needs a study"
      )
    tasks = studies.parse_tasks(args.tasks, args.study)
  except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    return cli.EXIT_ERROR
  lines = compare.paper_table(compare.study_paper_claims(args.study, tasks))
  none = f"{args.study}: the paper reports no final returns that its claims could be tested on"
  print("\n".join(lines[1:]) if lines else none)
  return 0


if __name__ == "__main__":
  sys.exit(main())
