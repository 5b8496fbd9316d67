"""Time and size of one checkpoint of a whole run (all seeds, replay buffers included).

python benchmarks/checkpoint.py --env humanoid --seeds 5 --buffer-size 1000000 --out DIR
"""

import json
import pathlib
import time

import jax

import snac_jax as sj
from snac_jax.checkpoint import Checkpointer
from snac_jax.cli import Parser, positive_int
from snac_jax.config import TrainConfig, validate_train
from snac_jax.run import Run


def main(argv=None):
  p = Parser(description=__doc__)
  p.add_argument("--env", default="humanoid")
  p.add_argument("--algo", default="snac")
  p.add_argument("--seeds", type=positive_int, default=5)
  p.add_argument("--buffer-size", type=positive_int, default=1_000_000)
  p.add_argument("--out", required=True, help="directory for the checkpoints and JSON")
  p.add_argument(
    "--fill",
    action="store_true",
    help="fill the replay buffers with random "
    "numbers first, as a full buffer is (zeros compress to nothing)",
  )
  args = p.parse_args(argv)
  out = pathlib.Path(args.out)
  config = TrainConfig(
    env=args.env,
    seeds=args.seeds,
    buffer_size=args.buffer_size,
    steps=2000,
    num_envs=16,
    warmup=1000,
    eval_every=2000,
  )
  try:  # before anything is written
    agent = sj.preset(args.algo)
    validate_train(config)
  except ValueError as e:
    p.error(str(e))
  checkpointer = Checkpointer(out / "run", keep=2)
  run = Run(agent, config, checkpointer=checkpointer)
  run.advance(until=config.log_every * 1)
  if args.fill:
    buffer = run.state.replay
    noise = lambda x: jax.random.normal(jax.random.PRNGKey(x.size % 997), x.shape, x.dtype)
    fields = ("obs", "action", "reward", "done", "finals", "next_obs")
    run.state = run.state.replace(
      replay=buffer.replace(
        **{name: noise(getattr(buffer, name)) for name in fields},
        size=jax.numpy.full_like(buffer.size, args.buffer_size),
      )
    )
  jax.block_until_ready(run.state)
  t = time.perf_counter()
  run.save()
  save_s = time.perf_counter() - t
  files = [f for f in (out / "run" / "checkpoints").rglob("*") if f.is_file()]
  size = sum(f.stat().st_size for f in files)
  t = time.perf_counter()
  (state, _), host = checkpointer.restore((run.state, run.last))
  jax.block_until_ready(state)
  restore_s = time.perf_counter() - t
  result = {
    "env": args.env,
    "algo": args.algo,
    "seeds": args.seeds,
    "filled": args.fill,
    "buffer_size": args.buffer_size,
    "step": host["step"],
    "save_s": save_s,
    "restore_s": restore_s,
    "bytes": size,
    "state_bytes": sum(x.nbytes for x in jax.tree.leaves(run.state)),
    "device": jax.devices()[0].device_kind,
  }
  print(json.dumps(result, indent=2))
  (out / "checkpoint.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
  main()
