"""How far MJX solver settings step a task from Brax's own settings, and their cost (issue 23).

  python benchmarks/solver_fidelity.py --env hopper --out DIR     # every setting (CPU: ~7 min)
  python benchmarks/solver_fidelity.py --env walker2d --only brax,fast --out DIR
  python benchmarks/solver_fidelity.py --env hopper --policy RUN/sac/policy/seed0.msgpack ...

States come from rollouts under Brax's settings, `--envs` environments for `--steps` steps,
with fresh resets where an episode ends. Their actions are uniform random, or with
`--policy` a trained policy's as the trainer collects them (SAC's sampled action, TD3's
with its exploration noise), so that the states are those of a task being learnt. At every
tenth state, each setting takes one step with the same action as Brax's. The one-step
figure is the norm of the difference between their velocities after it, over the norm of
the velocity change that Brax's step made. A state is stepped otherwise where its
position, velocity or acceleration differs at all after the step, and the largest such
difference is kept. The horizon figure runs `--horizon` steps from the first five of those
states under each setting, with actions drawn from one key sequence (random ones, or the
policy's for each setting's own states). It compares each environment's summed reward
until its episode ends, as the mean absolute difference over the mean absolute sum. The
time is per step of all the environments on the device it ran on, over up to five sampled
states spread over the rollouts, twice each: a GPU's only when run on one. A setting's
returns after training are another question (`solver_returns.py`); this only says which
settings are worth that question.
"""

import datetime
import importlib.metadata
import json
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax import envs as brax_envs

import snac_jax
from snac_jax import envs
from snac_jax.cli import Parser, positive_int
from snac_jax.config import ENV_NAMES

_N, _E = mujoco.mjtSolver.mjSOL_NEWTON, mujoco.mjtDisableBit.mjDSBL_EULERDAMP
# name -> the options replaced in Brax's system ("brax" replaces none; "fast" is
# `snac_jax.envs.FAST_SOLVER`); "euler" keeps the implicit Euler damping the fast one drops.
SETTINGS = {
  "brax": {},
  "fast": envs.FAST_SOLVER,
  "newton1-ls4-euler": {"opt.solver": _N, "opt.iterations": 1, "opt.ls_iterations": 4},
  "newton2-ls4-euler": {"opt.solver": _N, "opt.iterations": 2, "opt.ls_iterations": 4},
  "newton2-ls8-euler": {"opt.solver": _N, "opt.iterations": 2, "opt.ls_iterations": 8},
  "newton4-ls4-euler": {"opt.solver": _N, "opt.iterations": 4, "opt.ls_iterations": 4},
  "brax-no-euler": {"opt.disableflags": _E},
}
# what "stepped otherwise" compares after a step: position, velocity and the acceleration the
# next step's solver starts from
_COMPARED = ("qpos", "qvel", "qacc")


def stepper(env_name: str, options: dict):
  env = brax_envs.get_environment(env_name, backend="mjx")
  if options:
    env.sys = env.sys.tree_replace(options)
  return env, jax.jit(jax.vmap(env.step))


def random_actions(action_size: int):
  """`act(obs, key)`: uniform actions in [-1, 1], one row per observation."""
  return lambda obs, key: jax.random.uniform(key, (obs.shape[0], action_size), minval=-1, maxval=1)


def policy_actions(policy):
  """`act(obs, key)`: the policy's actions as the trainer collects them, one key per row."""
  one = lambda o, k: policy.act(o, k, deterministic=False)
  return jax.jit(lambda obs, key: jax.vmap(one)(obs, jax.random.split(key, obs.shape[0])))


def load_policy(path: pathlib.Path, env_name: str, env):
  """The policy file for `env_name`; a one-line error naming the file where it is not."""
  policy = snac_jax.load_policy(path)
  task = dict(policy.info).get("env")
  sizes = (policy.obs_size, policy.action_size)
  if task not in (None, env_name) or sizes != (env.observation_size, env.action_size):
    raise ValueError(
      f"{path} is a policy of {task or 'an unnamed task'} with {sizes[0]} observations and "
      f"{sizes[1]} actions, not of {env_name} ({env.observation_size} and {env.action_size})"
    )
  return policy


def sample_states(env, step, act, num_envs: int, steps: int, key) -> list:
  """(state, action) at every tenth step of rollouts acting with `act`, reset where done."""
  reset = jax.jit(jax.vmap(env.reset))
  state, samples = reset(jax.random.split(key, num_envs)), []
  for t in range(steps):
    key, k_action, k_reset = jax.random.split(key, 3)
    action = act(state.obs, k_action)
    if t % 10 == 5:
      samples.append((state, action))
    after, fresh = step(state, action), reset(jax.random.split(k_reset, num_envs))
    ended = lambda x, after=after: jnp.reshape(after.done > 0, (-1,) + (1,) * (x.ndim - 1))
    state = jax.tree.map(lambda f, x: jnp.where(ended(x), f, x), fresh, after)
  return samples


def horizon_return(step, state, horizon: int, act, key) -> jax.Array:
  total, alive = jnp.zeros(state.reward.shape), jnp.ones(state.reward.shape)
  for _ in range(horizon):
    key, k = jax.random.split(key)
    state = step(state, act(state.obs, k))
    total, alive = total + alive * state.reward, alive * (1 - state.done)
  return total


def main(argv=None) -> dict:
  p = Parser(description=__doc__.splitlines()[0])
  p.add_argument("--env", required=True, choices=ENV_NAMES, help="task")
  p.add_argument("--only", help=f"comma-separated settings (default all: {','.join(SETTINGS)})")
  p.add_argument("--envs", type=positive_int, default=64, help="environments (default 64)")
  p.add_argument("--steps", type=positive_int, default=150, help="rollout steps (default 150)")
  p.add_argument("--horizon", type=positive_int, default=30, help="horizon steps (default 30)")
  p.add_argument(
    "--policy",
    type=pathlib.Path,
    help="a trained policy file of --env: act with it (default uniform random actions)",
  )
  p.add_argument("--out", type=pathlib.Path, required=True, help="directory for the JSON")
  args = p.parse_args(argv)
  names = args.only.split(",") if args.only else list(SETTINGS)
  unknown = [n for n in names if n not in SETTINGS]
  if unknown or "brax" not in names:
    p.error(f"--only: settings are {', '.join(SETTINGS)} and must include brax, got {args.only!r}")
  if args.steps < 6:
    p.error(
      f"--steps must be at least 6 (a state is taken at step 5 of every 10), got {args.steps}"
    )
  env, reference = stepper(args.env, SETTINGS["brax"])
  if args.policy is None:
    act, actions = random_actions(env.action_size), "uniform random"
  else:
    try:
      policy = load_policy(args.policy, args.env, env)
    except (OSError, ValueError) as e:
      p.error(f"--policy: {e}")
    act, actions = policy_actions(policy), {"policy": str(args.policy), **dict(policy.info)}
  samples = sample_states(env, reference, act, args.envs, args.steps, jax.random.PRNGKey(0))
  # Brax's own steps, taken once: every setting is compared with them
  theirs_after = [reference(state, action) for state, action in samples]
  key = jax.random.PRNGKey(7)  # one action sequence for every setting's horizon
  theirs_horizon = [
    horizon_return(reference, state, args.horizon, act, key) for state, _ in samples[:5]
  ]
  rows = []
  for name in names:
    step = stepper(args.env, SETTINGS[name])[1] if name != "brax" else reference
    one_step, reward, differ, largest = [], [], 0, 0.0
    for (state, action), theirs in zip(samples, theirs_after, strict=True):
      ours = step(state, action)
      change = theirs.pipeline_state.qvel - state.pipeline_state.qvel
      gap = ours.pipeline_state.qvel - theirs.pipeline_state.qvel
      one_step.append(float(jnp.linalg.norm(gap) / jnp.linalg.norm(change)))
      reward.append(float(jnp.mean(jnp.abs(ours.reward - theirs.reward))))
      moved = jnp.concatenate(
        [getattr(ours.pipeline_state, f) - getattr(theirs.pipeline_state, f) for f in _COMPARED],
        -1,
      )
      differ += int(jnp.sum(jnp.any(moved != 0, axis=-1)))
      largest = max(largest, float(jnp.max(jnp.abs(moved))))
    horizon = []
    for (state, _), theirs in zip(samples[:5], theirs_horizon):
      ours = horizon_return(step, state, args.horizon, act, key)
      horizon.append(float(jnp.mean(jnp.abs(ours - theirs)) / jnp.mean(jnp.abs(theirs))))
    timed = samples[:: max(1, len(samples) // 5)][:5]  # early and late in the rollouts
    jax.block_until_ready(step(*timed[0]))
    start = time.perf_counter()
    for _ in range(2):
      for state, action in timed:
        jax.block_until_ready(step(state, action))
    ms = (time.perf_counter() - start) / (2 * len(timed)) * 1e3
    row = {
      "setting": name,
      "options": {k: int(v) for k, v in SETTINGS[name].items()},
      "one_step_velocity_gap": float(np.mean(one_step)),
      "one_step_reward_gap": float(np.mean(reward)),
      "horizon_return_gap": float(np.mean(horizon)),
      "states_stepped_otherwise": differ,  # of samples x envs: any of _COMPARED differs
      "largest_state_gap": largest,  # the largest absolute difference in any of _COMPARED
      "ms_per_step": ms,
    }
    rows.append(row)
    print(
      f"{args.env} {name:18s} one-step velocity gap {row['one_step_velocity_gap']:.4f}, "
      f"reward gap {row['one_step_reward_gap']:.5f}, {args.horizon}-step return gap "
      f"{row['horizon_return_gap']:.4f}, {differ} of {len(samples) * args.envs} states stepped "
      f"otherwise (largest gap {largest:.1e}), {ms:.1f} ms per step",
      flush=True,
    )
  out = {
    "env": args.env,
    "date": datetime.date.today().isoformat(),
    "command": " ".join(["benchmarks/solver_fidelity.py", *(argv or sys.argv[1:])]),
    "device": jax.devices()[0].device_kind,
    "versions": {
      "jax": jax.__version__,
      "mujoco": mujoco.__version__,
      "mujoco-mjx": importlib.metadata.version("mujoco-mjx"),
    },
    "actions": actions,
    "envs": args.envs,
    "samples": len(samples),
    "horizon": args.horizon,
    "rows": rows,
  }
  args.out.mkdir(parents=True, exist_ok=True)
  (args.out / f"solver_fidelity_{args.env}.json").write_text(json.dumps(out, indent=2) + "\n")
  return out


if __name__ == "__main__":
  main()
