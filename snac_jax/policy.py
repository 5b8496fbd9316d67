"""A trained actor on its own: one small file per seed, loaded for acting in any JAX code.

A policy file (flax msgpack, tens to hundreds of kB) holds the actor's parameters and
power-iteration vectors, which layers it normalises and the Lipschitz constant c they
acted with at that step, and what rebuilds the network: the agent config, observation and
action sizes, and where it came from (task, seed, step, preset name). The trainer writes
`<run dir>/policy/seed<N>.msgpack` at every checkpoint and at the end (`snac_jax.run`).

    >>> import jax, jax.numpy as jnp, snac_jax as sj
    >>> agent = sj.make_agent(sj.preset("snac", width=16), obs_size=3, action_size=2)
    >>> policy = from_agent_state(agent.init(jax.random.key(0)), sj.preset("snac", width=16), 3, 2)
    >>> jax.jit(policy.act)(jnp.zeros(3)).shape
    (2,)
"""

import json
import os
import pathlib
import re
import zlib

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization, struct

from snac_jax import networks
from snac_jax.agents import common
from snac_jax.config import AgentConfig, actor_positions
from snac_jax.networks import NetState

# Version 2 wraps the version-1 record's fields as msgpack bytes with their CRC-32.
FORMAT, VERSION = "snac_jax.policy", 2


@struct.dataclass
class Policy:
  """The actor of one trained run; `act` is pure and jit-able, vmap it over observations."""

  actor: NetState
  lipschitz: jax.Array  # c of the normalised layers at the step it was taken
  config: AgentConfig = struct.field(pytree_node=False)
  obs_size: int = struct.field(pytree_node=False)
  action_size: int = struct.field(pytree_node=False)
  info: tuple = struct.field(pytree_node=False, default=())  # (key, value) pairs: task, seed...

  @property
  def module(self):
    """The actor network, with power-iteration state where this actor keeps one."""
    hidden_layers = self.config.hidden_layers
    trunk = dict(
      hidden_layers=hidden_layers,
      width=self.config.width,
      sn_positions=frozenset(networks.position(n, hidden_layers) for n in self.actor.spectral),
      power_steps=self.config.sn_power_steps,
    )
    return common.actor_module(self.config, self.action_size, trunk)

  def act(self, obs: jax.Array, key: jax.Array | None = None, deterministic: bool = True):
    """The action for `obs` (one observation or a batch): the mean action with
    `deterministic` (as the trainer evaluates), else SAC's sample or TD3/DDPG's action
    with its Gaussian exploration noise, drawn from `key`. `deterministic` is a Python
    bool (static under jit). A one-line ValueError where `obs` is not of `obs_size`, or
    where `key` is None and `deterministic` False."""
    common.check_act(obs, self.obs_size, key, deterministic)
    out, _ = networks.apply(
      self.module, self.actor, obs, update_stats=False, lipschitz=self.lipschitz
    )
    return common.action(self.config.algo, out, key, deterministic, self.config.exploration_noise)


def from_agent_state(state, config: AgentConfig, obs_size: int, action_size: int, **info):
  """The policy of one run's agent state (SAC's or TD3's, not vmapped; of an agent deeper
  than `config`, its own layers only); `info` (task, seed, step, name, ...) is kept in the
  file. A one-line ValueError where the state's actor is not one of `config` and these
  sizes (traced, not run)."""
  for name, value in info.items():
    try:
      json.dumps(value, allow_nan=False)
    except (TypeError, ValueError):
      raise ValueError(f"info {name}={value!r} is not JSON (the file keeps it so)") from None
  c = common.lipschitz(state.hyper, state.steps)
  actor = state.actor
  if actor.depth is not None:
    actor = networks.unpad(actor, config.hidden_layers)
  policy = Policy(actor, c, config, obs_size, action_size, tuple(sorted(info.items())))
  heads = ("log_std", "mean") if config.algo == "sac" else ("mean",)
  layers = sorted([f"layer{i}" for i in range(config.hidden_layers + 1)] + list(heads))
  normalised = set(np.flatnonzero(np.asarray(actor.normalised)).tolist())
  try:
    shape = jax.eval_shape(policy.act, jax.ShapeDtypeStruct((obs_size,), jnp.float32)).shape
    error = None if shape == (action_size,) else f"its actions have shape {shape}"
    if sorted(actor.params) != layers:  # Flax ignores parameters a module does not use
      error = f"its layers are {', '.join(sorted(actor.params))}, the config's {', '.join(layers)}"
    elif normalised != set(actor_positions(config)):
      error = (
        f"it normalises its linear layers {sorted(normalised)}, the config "
        f"{sorted(actor_positions(config))}"
      )
  except Exception as e:  # noqa: BLE001 - Flax's errors of a parameter that does not fit
    error = re.sub(r" \(https://\S+\)$", "", (str(e).strip().splitlines() or [type(e).__name__])[0])
  if error:
    raise ValueError(
      f"the agent state's actor is not one of this config with obs_size {obs_size} and "
      f"action_size {action_size} (one run's state, not vmapped?): {error}"
    )
  return policy


def stack(policies) -> Policy:
  """Policies of one config and sizes (e.g. every seed's of a run) as one, each array with a
  leading axis over them: `jax.vmap(Policy.act)` acts with all at once. Its info keeps what
  they all share. A one-line ValueError for policies that are not of one network."""
  policies = list(policies)
  if not policies:
    raise ValueError("stack needs at least one policy")
  first = policies[0]
  network = lambda p: (p.config, p.obs_size, p.action_size, jax.tree.structure(p.actor))
  for p in policies[1:]:
    if network(p) != network(first):
      raise ValueError(
        "stack takes policies of one agent config, obs_size and action_size: "
        f"{dict(first.info) or 'the first'} and {dict(p.info) or 'another'} differ"
      )
  shared = tuple(item for item in first.info if all(item in p.info for p in policies))
  arrays = jax.tree.map(lambda *x: jnp.stack(x), *[p.replace(info=()) for p in policies])
  return arrays.replace(info=shared)


def evaluate(policy: Policy, episodes: int | None = None, key: jax.Array | None = None) -> dict:
  """`episodes` episodes of the deterministic policy on its task (as its info names it),
  as the trainer evaluates: by default as many as the trainer's evaluation (its info's
  eval_episodes; 10 where a file written before 2026-12-20 lacks it), from the resets of
  the trainer's evaluation of this seed at this step, else from `key`. Returns the return's
  mean and std over the episodes and the mean length (floats). A one-line ValueError for
  `episodes` not a positive integer, or a policy whose info lacks what this needs (a
  trainer's policy file has it)."""
  from snac_jax import envs, trainer
  from snac_jax.evaluation import make_evaluate

  info = dict(policy.info)
  if episodes is None:
    episodes = info.get("eval_episodes", 10)
  if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes <= 0:
    raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
  needs = ("env", "episode_length", "fast_solver") + (("seed", "step") if key is None else ())
  if missing := [name for name in needs if name not in info]:
    raise ValueError(
      f"evaluate needs the policy's {', '.join(needs)} in its info (a trainer's policy file "
      f"has them); this one lacks {', '.join(missing)}"
    )
  env = envs.make_env(
    info["env"], info["episode_length"], auto_reset=False, fast_solver=info["fast_solver"]
  )
  if key is None:
    key = trainer.evaluation_key(jax.random.PRNGKey(info["seed"]), info["step"])
  run = make_evaluate(env, lambda p, obs: jax.vmap(Policy.act)(p, obs), episodes)
  stacked = jax.tree.map(lambda x: x[None], policy)
  metrics = jax.jit(run)(stacked, key[None])
  return {k: float(v[0]) for k, v in metrics.items()}


def save(policy: Policy, path) -> pathlib.Path:
  """Writes `policy` to `path` atomically (a temporary file, then a rename); on an OSError
  (a full disk) the temporary file is removed and the error names `path`."""
  path = pathlib.Path(path)
  record = {
    "config": json.dumps(policy.config.to_dict()),
    "obs_size": policy.obs_size,
    "action_size": policy.action_size,
    "info": json.dumps(dict(policy.info)),
    "lipschitz": np.asarray(policy.lipschitz),
    "actor": {  # a policy's actor is never padded: no depth
      k: v
      for k, v in serialization.to_state_dict(jax.device_get(policy.actor)).items()
      if k != "depth"
    },
  }
  body = serialization.msgpack_serialize(record)
  wrapped = {"format": FORMAT, "version": VERSION, "crc32": zlib.crc32(body), "record": body}
  path.parent.mkdir(parents=True, exist_ok=True)
  tmp = path.with_name(path.name + ".tmp")
  try:
    tmp.write_bytes(serialization.msgpack_serialize(wrapped))
  except OSError as e:
    tmp.unlink(missing_ok=True)
    raise OSError(e.errno, e.strerror, str(path)) from None
  os.replace(tmp, path)
  return path


def load(path) -> Policy:
  """The policy in `path`. A one-line error names the file: FileNotFoundError if it does
  not exist, IsADirectoryError for a directory, ValueError if it is not a policy file (or
  its record differs from the CRC-32 written with it)."""
  path = pathlib.Path(path)
  if path.is_dir():
    raise IsADirectoryError(f"{path} is a directory, not a policy file")
  if not path.is_file():
    raise FileNotFoundError(f"{path} does not exist")
  damaged = ValueError(f"{path} is not a snac_jax policy file (damaged or truncated)")
  try:
    record = serialization.msgpack_restore(path.read_bytes())
    version = record.get("version")
    if record.get("format") != FORMAT or not isinstance(version, int) or isinstance(version, bool):
      raise damaged
  except Exception:
    raise damaged from None
  if record["version"] > VERSION:
    raise ValueError(
      f"{path} is a policy file of version {record['version']}; this snac_jax reads "
      f"version {VERSION} and older"
    )
  if record["version"] >= 2:
    body = record.get("record")
    if not isinstance(body, bytes) or zlib.crc32(body) != record.get("crc32"):
      raise ValueError(f"{path} is damaged: its record differs from the CRC-32 written with it")
    try:
      record = serialization.msgpack_restore(body)
    except Exception:
      raise damaged from None
  try:
    actor = record["actor"]
    net = NetState(
      params=actor["params"], spectral=actor.get("spectral") or {}, normalised=actor["normalised"]
    )
    return Policy(
      jax.tree.map(jnp.asarray, net),
      jnp.asarray(record["lipschitz"]),
      AgentConfig.from_dict(json.loads(record["config"])),
      int(record["obs_size"]),
      int(record["action_size"]),
      tuple(sorted(json.loads(record["info"]).items())),
    )
  except Exception:
    raise damaged from None
