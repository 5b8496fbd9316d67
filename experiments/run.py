"""Train one or more agents (presets) with all their seeds; one run directory per agent.

  python experiments/run.py --env humanoid                       # snac and sac, 5 seeds
  python experiments/run.py --env inverted_pendulum --steps 20000 --width 64
  python experiments/run.py --resume runs/humanoid_snac_20261213-101500 --steps 3000000
"""

import argparse
import datetime
import json
import pathlib
import re
import sys

DEFAULTS = dict(env="humanoid", algo="snac,sac", steps=1_000_000, seeds=5, num_envs=16,
                utd=1, eval_every=None, eval_episodes=10, buffer_size=1_000_000,
                warmup=10_000, seed=0, out="runs", batch_size=256, log_every=1000,
                episode_length=1000, checkpoint_every=50_000, keep=2, nan_policy="stop")
# TrainConfig fields that the flags set (the rest keep TrainConfig's defaults).
TRAIN_FLAGS = ("env", "steps", "seeds", "seed", "num_envs", "utd", "batch_size",
               "buffer_size", "warmup", "eval_every", "eval_episodes", "log_every",
               "episode_length", "checkpoint_every", "keep", "nan_policy")
# With --num-envs 1 (the paper's protocol) evaluation is every 1000 steps, as in the paper;
# with more environments per seed a step costs less, so evaluating less often keeps it from
# dominating (10 episodes of 1000 steps are 1000 sequential environment steps).
PAPER_EVAL_EVERY, FAST_EVAL_EVERY = 1000, 10_000
# Flags that a resumed run may change; every other flag must match the run's config.
RESUMABLE = ("steps", "checkpoint_every", "keep", "nan_policy")

EXIT_ERROR, EXIT_NONFINITE = 2, 3


def parse(argv):
  p = argparse.ArgumentParser(description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  d = lambda name: f"(default {DEFAULTS[name]})"
  p.add_argument("--env", help=f"Brax task on MJX {d('env')}")
  p.add_argument("--algo", help=f"comma-separated presets, e.g. sac,snac,snac_2[-3,-2] "
                 f"{d('algo')}")
  p.add_argument("--seeds", type=int, help=f"seeds per algorithm {d('seeds')}")
  p.add_argument("--steps", type=int, help=f"environment steps per seed {d('steps')}")
  p.add_argument("--num-envs", type=int, help=f"environments per seed; 1 is the paper's "
                 f"protocol {d('num_envs')}")
  p.add_argument("--utd", type=int, help=f"updates per environment step {d('utd')}")
  p.add_argument("--eval-every", type=int, help=f"environment steps between evaluations "
                 f"(default {PAPER_EVAL_EVERY} with --num-envs 1, as in the paper, else "
                 f"{FAST_EVAL_EVERY})")
  p.add_argument("--eval-episodes", type=int, help=f"episodes per evaluation "
                 f"{d('eval_episodes')}")
  p.add_argument("--log-every", type=int, help=f"environment steps between logged update "
                 f"metrics and gradient diagnostics {d('log_every')}")
  p.add_argument("--episode-length", type=int, help=f"time limit of an episode "
                 f"{d('episode_length')}")
  p.add_argument("--buffer-size", type=int, help=f"replay capacity per seed "
                 f"{d('buffer_size')}")
  p.add_argument("--warmup", type=int, help=f"uniform-random steps per seed before "
                 f"learning {d('warmup')}")
  p.add_argument("--seed", type=int, help=f"first seed; seed i is --seed + i {d('seed')}")
  p.add_argument("--width", type=int, help="override the presets' hidden width (256)")
  p.add_argument("--batch-size", type=int, help=f"{d('batch_size')}")
  p.add_argument("--checkpoint-every", type=int, help=f"environment steps between "
                 f"checkpoints; 0 for only the end and interrupts {d('checkpoint_every')}")
  p.add_argument("--keep", type=int, help=f"checkpoints kept {d('keep')}")
  p.add_argument("--nan-policy", choices=("stop", "drop"), help=f"on a NaN/Inf: stop the "
                 f"run, or drop that seed and go on {d('nan_policy')}")
  p.add_argument("--out", help=f"parent directory of the run directories {d('out')}")
  p.add_argument("--resume", metavar="RUN_DIR", help="continue this run directory to "
                 "--steps (its own, or a larger one given here)")
  p.add_argument("--brax-solver", action="store_true", help="keep Brax's own MJX solver "
                 "settings for halfcheetah (default: the cheaper ones Brax uses for ant and "
                 "humanoid)")
  p.add_argument("--no-progress", action="store_true", help="no progress bar")
  return p.parse_args(argv)


def split_algos(text: str) -> list[str]:
  """Comma-separated preset names; commas inside [...] belong to the name."""
  return [n.strip() for n in re.split(r",(?![^\[]*\])", text) if n.strip()]


def new_runs(args):
  """[(run_dir, config dict)] for a fresh invocation; ValueError on bad input."""
  import snac_jax as sj
  from snac_jax.trainer import TrainConfig, preflight

  given = {k: getattr(args, k) for k in DEFAULTS if getattr(args, k, None) is not None}
  flags = DEFAULTS | given
  if flags["eval_every"] is None:
    flags["eval_every"] = PAPER_EVAL_EVERY if flags["num_envs"] == 1 else FAST_EVAL_EVERY
  train_config = TrainConfig(**{k: flags[k] for k in TRAIN_FLAGS},
                             fast_solver=not args.brax_solver)
  names = split_algos(flags["algo"])
  if not names or len(set(names)) != len(names):
    raise ValueError(f"--algo must name distinct presets, got {flags['algo']!r}")
  overrides = {} if args.width is None else {"width": args.width}
  stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
  runs = []
  for name in names:
    run_dir = pathlib.Path(flags["out"]) / f"{train_config.env}_{name}_{stamp}"
    if run_dir.exists():
      raise ValueError(f"{run_dir} exists already")
    runs.append((run_dir, {"algo": name, "agent": sj.preset(name, **overrides).to_dict(),
                           "train": train_config.to_dict()}))
  preflight(train_config)
  return runs


def resumed_run(args):
  """(run_dir, config dict) of `--resume`, with the flags allowed to change applied."""
  from snac_jax.trainer import TrainConfig, preflight

  run_dir = pathlib.Path(args.resume)
  path = run_dir / "config.json"
  if not path.is_file():
    raise ValueError(f"{run_dir} is not a run directory (no config.json)")
  try:
    config = json.loads(path.read_text())
    saved = config["train"]
  except (json.JSONDecodeError, KeyError, TypeError):
    raise ValueError(f"{path} is not a snac_jax run config") from None
  if not (run_dir / "checkpoints").is_dir():
    raise ValueError(f"{run_dir} has no checkpoints to resume from")
  for name in TRAIN_FLAGS:
    value = getattr(args, name)
    if value is not None and name not in RESUMABLE and value != saved.get(name):
      raise ValueError(f"--{name.replace('_', '-')} {value} conflicts with the run's "
                       f"{saved.get(name)!r}; a resumed run may change only "
                       f"{', '.join('--' + r.replace('_', '-') for r in RESUMABLE)}")
  if args.algo is not None and split_algos(args.algo) != [config["algo"]]:
    raise ValueError(f"--algo {args.algo} conflicts with the run's {config['algo']!r}")
  if args.width is not None and args.width != config["agent"]["width"]:
    raise ValueError(f"--width {args.width} conflicts with the run's "
                     f"{config['agent']['width']}")
  if args.out is not None:
    raise ValueError("--out cannot be combined with --resume (the run stays where it is)")
  saved.setdefault("fast_solver", False)  # runs from before the option had Brax's solver
  if args.brax_solver and saved["fast_solver"]:
    raise ValueError("--brax-solver conflicts with the run's solver settings (the fast ones)")
  changes = {k: getattr(args, k) for k in RESUMABLE if getattr(args, k) is not None}
  train_config = TrainConfig(**(saved | changes))
  preflight(train_config)
  config["train"] = train_config.to_dict()
  return run_dir, config


def main(argv=None) -> int:
  args = parse(argv)
  try:
    runs = [resumed_run(args)] if args.resume else new_runs(args)
  except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    return EXIT_ERROR

  from snac_jax.checkpoint import Checkpointer
  from snac_jax.config import AgentConfig
  from snac_jax.logging import RunLogger
  from snac_jax.trainer import Interrupted, NonFiniteError, TrainConfig, train

  for n, (run_dir, config) in enumerate(runs):
    train_config = TrainConfig(**config["train"])
    seeds = [train_config.seed + i for i in range(train_config.seeds)]
    logger = checkpointer = None
    not_run = ", ".join(c["algo"] for _, c in runs[n + 1:])
    not_run = f" ({not_run} not run)" if not_run else ""
    try:
      logger = RunLogger(run_dir, config, seeds, progress=not args.no_progress,
                         resume=bool(args.resume))
      checkpointer = Checkpointer(run_dir, keep=train_config.keep)
      train(AgentConfig.from_dict(config["agent"]), train_config, logger, checkpointer,
            resume=bool(args.resume))
    except ValueError as e:
      print(f"error: {e}{not_run}", file=sys.stderr)
      return EXIT_ERROR
    except NonFiniteError as e:
      print(f"error: {e}{not_run}", file=sys.stderr)
      return EXIT_NONFINITE
    except Interrupted as e:
      print(f"interrupted: {e}; checkpoint written; continue with --resume {run_dir}"
            f"{not_run}", file=sys.stderr)
      return 128 + e.signum
    finally:
      for sink in (logger, checkpointer):
        if sink is not None:
          sink.close()
  return 0


if __name__ == "__main__":
  sys.exit(main())
