"""sac and snac as one agent against each trained alone: how far apart after k updates?

  python benchmarks/one_agent.py --out DIR            # humanoid's sizes, width 256, 5 seeds each
  python benchmarks/one_agent.py --quick --out DIR    # tiny sizes

The trainer runs sac and snac as one agent vmapped over all their runs; each run gets the
keys and data it gets alone, so its numbers can differ from its config trained alone only
by how XLA rounds the two programs. From the same keys and batches (one fixed random batch
per run), this initialises and then updates, up to 100 times, the one agent (10 runs,
laid out member by member, where the trainer goes seed by seed: the same under vmap) and
each config's own agent vmapped over its 5 runs (what `--algo snac` alone trains). It
compares each run's state before the first update and after 1, 10 and 100 (for snac the
whole state; for sac the parameters, optimiser states and α, since alone it holds no
power-iteration vectors) and the logged metrics: the arrays of equal values, the largest
absolute difference, and the largest relative to its array's scale, with that array.
"""

import argparse
import datetime
import json
import pathlib

import jax
import jax.numpy as jnp
from tree_difference import difference

import snac_jax as sj
from snac_jax.cli import Parser

ALGOS = ("sac", "snac")
CHECKS = (1, 10, 100)  # update counts at which the two are compared


def learned(state):
  """What every agent's state holds: the networks' parameters, optimiser states and α."""
  names = ("actor", "critic", "target_critic")
  return {name: getattr(state, name).params for name in names} | {
    name: getattr(state, name) for name in ("actor_opt", "critic_opt", "alpha_opt", "log_alpha")
  }


def main(argv=None) -> dict:
  p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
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

  def compare(m: int, metrics: dict | None) -> dict:
    theirs = rows(states["together"], m)
    whole = jax.tree.structure(states[m]) == jax.tree.structure(theirs)
    pick = (lambda s: s) if whole else learned  # sac alone holds no power-iteration u
    row = {
      "algo": ALGOS[m],
      "compared": "the whole state" if whole else "parameters, optimiser states, log α",
      "state": difference(pick(states[m]), pick(theirs)),
    }
    if metrics is not None:  # its own metrics, from the one agent's
      mine = {key: rows(metrics["together"][key], m) for key in metrics[m]}
      row["metrics"] = difference(metrics[m], mine)
    return row

  for m in range(len(ALGOS)):  # before any update: the same initial states?
    out.append({"updates": 0} | compare(m, None))
    print(json.dumps(out[-1]), flush=True)
  for n in range(1, max(CHECKS) + 1):
    metrics = {}
    for name, step in steps.items():
      states[name], metrics[name] = step(states[name], data[name])
    if n not in CHECKS:
      continue
    for m in range(len(ALGOS)):
      out.append({"updates": n} | compare(m, metrics))
      print(json.dumps(out[-1]), flush=True)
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
