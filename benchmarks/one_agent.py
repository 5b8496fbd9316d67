"""sac and snac as one agent against each trained alone: how far apart after k updates?

  python benchmarks/one_agent.py --out DIR            # humanoid's sizes, width 256, 5 seeds each
  python benchmarks/one_agent.py --quick --out DIR    # tiny sizes

The trainer runs sac and snac as one agent vmapped over all their runs; each run gets the
keys and data it gets alone, so its numbers can differ from its config trained alone only
by how XLA rounds the two programs. From the same initial states and batches (one fixed
random batch per run), this applies 1, then up to 100 updates of the one agent (10 runs)
and of each config's own agent vmapped over its 5 runs (what `--algo snac` alone trains),
and compares every network parameter, optimiser state and logged metric of each run:
bitwise-equal arrays, the largest absolute difference, and the largest relative to its
array's scale.
"""

import argparse
import datetime
import json
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

import snac_jax as sj

ALGOS = ("sac", "snac")
CHECKS = (1, 10, 100)  # update counts at which the two are compared


def difference(a, b) -> dict:
  """Bitwise-equal float leaves of two pytrees, the largest absolute difference, and the
  largest one relative to its leaf's scale (max |a - b| over max |a|, leaf by leaf)."""
  pairs = [
    (np.asarray(x, np.float64), np.asarray(y, np.float64))
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b))
    if x.size and jnp.issubdtype(x.dtype, jnp.floating)
  ]
  gaps = [float(np.abs(x - y).max()) for x, y in pairs]
  scales = [float(np.abs(x).max()) for x, _ in pairs]
  return {
    "leaves": len(pairs),
    "bitwise_equal": sum(gap == 0 for gap in gaps),
    "max_abs_diff": max(gaps, default=0.0),
    "max_scaled_diff": max((g / s for g, s in zip(gaps, scales) if s), default=0.0),
  }


def learned(state):
  """What every agent's state holds: the networks' parameters, optimiser states and α."""
  nets = (state.actor, state.critic, state.target_critic)
  return [net.params for net in nets], state.actor_opt, state.critic_opt, state.log_alpha


def main(argv=None) -> dict:
  p = argparse.ArgumentParser(
    description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
  )
  p.add_argument("--quick", action="store_true")
  p.add_argument("--out", required=True)
  args = p.parse_args(argv)
  obs_size, action_size, width, batch, seeds = (
    (3, 1, 16, 32, 2) if args.quick else (244, 17, 256, 256, 5)  # humanoid's sizes
  )
  configs = [sj.preset(a, width=width) for a in ALGOS]
  together = sj.make_agent(configs, obs_size, action_size)
  alone = [sj.make_agent(c, obs_size, action_size) for c in configs]
  # Runs member by member: sac's seeds, then snac's; seed i of each has key i.
  keys = jnp.concatenate([jax.random.split(jax.random.key(0), seeds)] * len(ALGOS))
  member = jnp.repeat(jnp.arange(len(ALGOS)), seeds)
  k = jax.random.split(jax.random.key(1), 5)
  shape = (len(ALGOS) * seeds, batch)
  batches = sj.Transition(
    obs=jax.random.normal(k[0], shape + (obs_size,)),
    action=jax.random.uniform(k[1], shape + (action_size,), minval=-1, maxval=1),
    reward=jax.random.normal(k[2], shape),
    next_obs=jax.random.normal(k[3], shape + (obs_size,)),
    done=(jax.random.uniform(k[4], shape) < 0.1).astype(jnp.float32),
  )
  rows = lambda tree, m: jax.tree.map(lambda x: x[m * seeds : (m + 1) * seeds], tree)
  states = {"together": jax.jit(jax.vmap(together.init))(keys, member)}
  for m, agent in enumerate(alone):
    states[m] = jax.jit(jax.vmap(agent.init))(rows(keys, m))
  steps = {"together": jax.jit(jax.vmap(together.update))}
  steps |= {m: jax.jit(jax.vmap(agent.update)) for m, agent in enumerate(alone)}
  data = {"together": batches} | {m: rows(batches, m) for m in range(len(ALGOS))}
  out = []
  for n in range(1, max(CHECKS) + 1):
    metrics = {}
    for name, step in steps.items():
      states[name], metrics[name] = step(states[name], data[name])
    if n not in CHECKS:
      continue
    for m, algo in enumerate(ALGOS):
      mine = {key: rows(metrics["together"][key], m) for key in metrics[m]}  # its own metrics
      theirs = rows(states["together"], m)
      whole = jax.tree.structure(states[m]) == jax.tree.structure(theirs)
      pick = (lambda s: s) if whole else learned  # sac alone holds no power-iteration u
      row = {
        "updates": n,
        "algo": algo,
        "compared": "the whole state" if whole else "parameters, optimiser states, log α",
        "state": difference(pick(states[m]), pick(theirs)),
        "metrics": difference(metrics[m], mine),
      }
      out.append(row)
      print(json.dumps(row), flush=True)
  summary = {
    "device": jax.devices()[0].device_kind,
    "jax": jax.__version__,
    "date": datetime.date.today().isoformat(),
    "settings": {
      "algos": ALGOS,
      "seeds_per_algo": seeds,
      "obs_size": obs_size,
      "action_size": action_size,
      "width": width,
      "batch_size": batch,
    },
    "rows": out,
  }
  path = pathlib.Path(args.out)
  path.mkdir(parents=True, exist_ok=True)
  (path / "one_agent.json").write_text(json.dumps(summary, indent=1))
  return summary


if __name__ == "__main__":
  main()
