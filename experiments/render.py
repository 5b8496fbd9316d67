"""Renders a trained policy's episode to a video.

  python experiments/render.py runs/humanoid_20261213-101500/snac --best --out snac.mp4
  python experiments/render.py runs/humanoid_20261213-101500/sac --seed 2     # -> RUN/videos/

Plays the deterministic policy of one seed (`RUN_DIR/policy/seed<N>.msgpack`, the last the
run wrote) on its task, from the resets of the first episode of the trainer's evaluation at
that step, and writes every `--every`-th frame, captioned with the run, seed, step and the
episode's return, as .gif or .mp4 (imageio; MP4 needs imageio-ffmpeg). Without a display
MuJoCo renders through EGL (`MUJOCO_GL=egl`, set here unless given).
"""

import argparse
import os
import pathlib
import sys

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
  os.environ["MUJOCO_GL"] = "egl"  # before MuJoCo is imported

from snac_jax import results  # noqa: E402
from snac_jax.cli import Parser, creatable  # noqa: E402

EXIT_ERROR = 2


def parse(argv):
  p = Parser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
  p.add_argument("run_dir", help="a run directory (e.g. runs/<program>/snac) with policy/")
  which = p.add_mutually_exclusive_group()
  which.add_argument("--seed", type=int, help="the seed to play (default: the run's first)")
  which.add_argument("--best", action="store_true", help="the seed of highest final return")
  p.add_argument("--out", help="a .gif or .mp4 file (default RUN_DIR/videos/<seed, return>.mp4)")
  p.add_argument("--every", type=int, help="keep every N-th frame (default: about 30 per second)")
  p.add_argument("--width", type=int, default=320)
  p.add_argument("--height", type=int, default=240)
  p.add_argument("--camera", help="a camera of the task's model (default its 'track' camera)")
  p.add_argument("--no-progress", action="store_true", help="no progress bar")
  return p.parse_args(argv)


def choose_seed(run_dir: pathlib.Path, args) -> int:
  """The seed `--seed` or `--best` names (a one-line ValueError if the run cannot say)."""
  seeds = sorted(
    int(p.stem.removeprefix("seed")) for p in (run_dir / "policy").glob("seed*.msgpack")
  )
  if not seeds:
    runs = sorted(d.name for d in run_dir.iterdir() if (d / "policy").is_dir())
    if runs:
      raise ValueError(
        f"{run_dir} is a program directory: give one of its runs ({', '.join(runs)})"
      )
    raise ValueError(f"{run_dir} holds no policy files (policy/seed<N>.msgpack)")
  if args.best:
    path = run_dir / "summary.json"
    if not path.is_file():
      raise ValueError(f"--best reads {path}, which a finished run writes; give --seed")
    summary = results.read_json(path)
    try:
      finals = dict(zip(summary["seeds"], summary["final_return"], strict=True))
      finals = {s: r for s, r in finals.items() if r is not None}
      if not all(isinstance(r, (int, float)) and not isinstance(r, bool) for r in finals.values()):
        raise TypeError
    except (KeyError, TypeError, ValueError):
      raise ValueError(f"{path} is not a run's summary (seeds and final_return)") from None
    if not finals:
      raise ValueError(f"--best: {path} has no final return (every seed was dropped)")
    return max(finals, key=finals.get)
  seed = seeds[0] if args.seed is None else args.seed
  if seed not in seeds:
    raise ValueError(f"--seed {seed}: {run_dir} has policies of seeds {seeds}")
  return seed


def main(argv=None) -> int:
  args = parse(argv)
  run_dir = pathlib.Path(args.run_dir)
  try:
    if not run_dir.is_dir():
      raise ValueError(f"{run_dir} does not exist")
    for flag in ("every", "width", "height"):
      if getattr(args, flag) is not None and getattr(args, flag) <= 0:
        raise ValueError(f"--{flag} must be a positive integer")
    if args.out is not None and pathlib.Path(args.out).suffix not in (".gif", ".mp4"):
      raise ValueError(f"--out {args.out}: the file must end in .gif or .mp4")
    # before the rollout compiles: where the video goes can be made
    if args.out is not None:
      if pathlib.Path(args.out).is_dir():
        raise ValueError(f"--out {args.out} is a directory, not a video file")
      creatable(pathlib.Path(args.out).parent)
    else:
      creatable(run_dir / "videos", "the default video directory")
    seed = choose_seed(run_dir, args)
    config = (
      results.read_json(run_dir / "config.json") if (run_dir / "config.json").is_file() else {}
    )
    if not isinstance(config, dict) or not isinstance(config.get("train", {}), dict):
      raise ValueError(f"{run_dir / 'config.json'} is not a run's config (not a JSON object)")
  except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    return EXIT_ERROR

  import jax
  from rich.progress import track

  from snac_jax import policy, render, trainer

  try:
    played = policy.load(run_dir / "policy" / f"seed{seed}.msgpack")
  except (ValueError, OSError) as e:
    print(f"error: {e}", file=sys.stderr)
    return EXIT_ERROR
  info = dict(played.info)
  episodes = config.get("train", {}).get("eval_episodes", 1)
  key = jax.random.split(trainer.evaluation_key(jax.random.PRNGKey(seed), info["step"]), episodes)
  env = render.task_env(played)
  try:
    camera = render.camera(env, args.camera)  # before the rollout compiles
  except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    return EXIT_ERROR
  episode = render.rollout(played, key[0], env)
  every = args.every or max(1, round(1 / (episode.dt * 30)))
  name = info.get("name", run_dir.name)
  out = pathlib.Path(
    args.out
    or run_dir / "videos" / f"seed{seed}_step{info['step']}_return{episode.episode_return:.0f}.mp4"
  )
  try:
    out.parent.mkdir(parents=True, exist_ok=True)
  except OSError as e:
    print(f"error: --out {out}: {e.strerror}", file=sys.stderr)
    return EXIT_ERROR
  caption = (
    f"{name} on {info['env']}, seed {seed}, step {info['step']:,}: "
    f"return {episode.episode_return:,.1f}"
  )
  progress = iter if args.no_progress else lambda it: track(it, description="rendering")
  try:
    images = render.frames(episode, every, (args.width, args.height), camera, caption, progress)
  except (RuntimeError, ValueError) as e:
    print(f"error: {e}", file=sys.stderr)
    return EXIT_ERROR
  try:
    render.write(images, out, 1 / (episode.dt * every))
  except OSError as e:
    print(f"error: --out {out}: {e.strerror or e}", file=sys.stderr)
    return EXIT_ERROR
  print(f"{out}: {len(images)} frames, {caption}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
