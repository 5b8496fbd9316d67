"""Train one or more agents (presets) with all their seeds; one run directory per agent.

  python experiments/run.py --env humanoid                       # snac and sac, 5 seeds
  python experiments/run.py --env inverted_pendulum --steps 20000 --width 64
"""

import argparse
import datetime
import pathlib
import re
import sys

DEFAULTS = dict(env="humanoid", algo="snac,sac", steps=1_000_000, seeds=5, num_envs=16,
                utd=1, eval_every=10_000, eval_episodes=10, buffer_size=1_000_000,
                warmup=10_000, seed=0, out="runs")


def parse(argv):
  p = argparse.ArgumentParser(description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument("--env", help="Brax task on MJX (default %(default)s)")
  p.add_argument("--algo", help="comma-separated presets, e.g. sac,snac,snac_2[-3,-2] "
                 "(default %(default)s)")
  p.add_argument("--seeds", type=int, help="seeds per algorithm (default %(default)s)")
  p.add_argument("--steps", type=int, help="environment steps per seed (default %(default)s)")
  p.add_argument("--num-envs", type=int, help="environments per seed; 1 is the paper's "
                 "protocol (default %(default)s)")
  p.add_argument("--utd", type=int, help="updates per environment step (default %(default)s)")
  p.add_argument("--eval-every", type=int, help="environment steps between evaluations; "
                 "the paper uses 1000 (default %(default)s)")
  p.add_argument("--eval-episodes", type=int, help="episodes per evaluation "
                 "(default %(default)s)")
  p.add_argument("--buffer-size", type=int, help="replay capacity per seed "
                 "(default %(default)s)")
  p.add_argument("--warmup", type=int, help="uniform-random steps per seed before learning "
                 "(default %(default)s)")
  p.add_argument("--seed", type=int, help="first seed; seed i is --seed + i "
                 "(default %(default)s)")
  p.add_argument("--out", help="parent directory of the run directories "
                 "(default %(default)s)")
  p.add_argument("--width", type=int, help="override the presets' hidden width (256)")
  p.add_argument("--batch-size", type=int, default=256, help="(default %(default)s)")
  p.add_argument("--no-progress", action="store_true", help="no progress bar")
  p.set_defaults(**DEFAULTS)
  return p.parse_args(argv)


def configs(args):
  """(name, AgentConfig) pairs and the TrainConfig; ValueError on bad input."""
  import snac_jax as sj
  from snac_jax.trainer import TrainConfig, validate

  train_config = validate(TrainConfig(
      env=args.env, steps=args.steps, seeds=args.seeds, seed=args.seed,
      num_envs=args.num_envs, utd=args.utd, batch_size=args.batch_size,
      buffer_size=args.buffer_size, warmup=args.warmup, eval_every=args.eval_every,
      eval_episodes=args.eval_episodes))
  names = [n.strip() for n in re.split(r",(?![^\[]*\])", args.algo) if n.strip()]
  if not names or len(set(names)) != len(names):
    raise ValueError(f"--algo must name distinct presets, got {args.algo!r}")
  overrides = {} if args.width is None else {"width": args.width}
  return [(n, sj.preset(n, **overrides)) for n in names], train_config


def main(argv=None) -> int:
  args = parse(argv)
  try:
    agents, train_config = configs(args)
  except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    return 2

  from snac_jax.logging import RunLogger
  from snac_jax.trainer import train

  stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
  for name, agent_config in agents:
    run_dir = pathlib.Path(args.out) / f"{train_config.env}_{name}_{stamp}"
    config = {"algo": name, "agent": agent_config.to_dict(), "train": train_config.to_dict()}
    seeds = [train_config.seed + i for i in range(train_config.seeds)]
    train(agent_config, train_config,
          RunLogger(run_dir, config, seeds, progress=not args.no_progress))
  return 0


if __name__ == "__main__":
  sys.exit(main())
