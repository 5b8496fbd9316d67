"""A trained actor on its own: one small file per seed, loaded for acting in any JAX code.

A policy file (flax msgpack, tens to hundreds of kB) holds the actor's parameters and
power-iteration vectors, which layers it normalises and the Lipschitz constant c they
acted with at that step, and what rebuilds the network: the agent config, observation and
action sizes, and where it came from (task, seed, step, preset name). The trainer writes
`<run dir>/policy/seed<N>.msgpack` at every checkpoint and at the end (`snac_jax.run`).

    >>> import jax, jax.numpy as jnp, snac_jax as sj
    >>> agent = sj.make_agent(sj.preset("snac", width=16), obs_size=3, action_size=2)
    >>> policy = from_agent_state(agent.init(jax.random.key(0)), sj.preset("snac", width=16), 3, 2)
    >>> policy.act(jnp.zeros(3)).shape
    (2,)

`act` and `evaluate` compile once per network (`Policy.network`) and serve every seed and
run of it. A jitted function of your own that takes a policy as its argument compiles once
per policy file, since its config and info (seed, step) are static; stack the seeds
(`stack`) to act with all of them in one compiled call.
"""

import functools
import json
import os
import pathlib
import re
import zlib
from typing import NamedTuple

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


class Network(NamedTuple):
  """What acting computes with besides a policy's arrays: policies of one network (every
  seed of a run, runs that differ in learning rates or c) share one compiled `act` and
  one compiled evaluation."""

  algo: str
  obs_size: int
  action_size: int
  hidden_layers: int
  width: int
  sn_positions: frozenset  # linear-layer positions that keep power-iteration state
  power_steps: int
  log_std_min: float | None  # SAC's (None for TD3/DDPG)
  log_std_max: float | None
  exploration_noise: float | None  # TD3/DDPG's (None for SAC)


def _module(network: Network):
  trunk = dict(
    hidden_layers=network.hidden_layers,
    width=network.width,
    sn_positions=network.sn_positions,
    power_steps=network.power_steps,
  )
  return common.actor_module(network, network.action_size, trunk)


@functools.partial(jax.jit, static_argnums=(0, 5))
def _act(network: Network, actor: NetState, lipschitz, obs, key, deterministic: bool):
  out, _ = networks.apply(_module(network), actor, obs, update_stats=False, lipschitz=lipschitz)
  return common.action(network.algo, out, key, deterministic, network.exploration_noise)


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
  def network(self) -> Network:
    """The network `act` computes with (its config's acting fields and the sizes)."""
    c = self.config
    return Network(
      c.algo,
      self.obs_size,
      self.action_size,
      c.hidden_layers,
      c.width,
      frozenset(networks.position(n, c.hidden_layers) for n in self.actor.spectral),
      c.sn_power_steps,
      *(
        (c.log_std_min, c.log_std_max, None)
        if c.algo == "sac"
        else (None, None, c.exploration_noise)
      ),
    )

  def act(self, obs: jax.Array, key: jax.Array | None = None, deterministic: bool = True):
    """The action for `obs` (one observation or a batch): the mean action with
    `deterministic` (as the trainer evaluates), else SAC's sample or TD3/DDPG's action
    with its Gaussian exploration noise, drawn from `key`. `deterministic` is a Python
    bool (static under jit). A one-line ValueError where `obs` is not of `obs_size`, where
    `key` is None and `deterministic` False, or for a stacked policy (vmap act over it)."""
    common.check_act(obs, self.obs_size, key, deterministic)
    if jnp.ndim(self.lipschitz):
      n = jnp.shape(self.lipschitz)[0]
      raise ValueError(
        f"this policy is stacked ({n} polic{'y' if n == 1 else 'ies'}): act with "
        "jax.vmap(Policy.act) over it"
      )
    return _act(self.network, self.actor, self.lipschitz, obs, key, deterministic)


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
    if jnp.ndim(c):
      raise ValueError(f"its arrays have a leading axis of {jnp.shape(c)[0]} runs")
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
  leading axis over them: `jax.vmap(Policy.act)` acts with all at once, `evaluate` plays
  each. Its info keeps what they all share, and `members`: each one's own info. A one-line
  ValueError for policies that are not of one config and network, naming what differs."""
  policies = list(policies)
  if not policies:
    raise ValueError("stack needs at least one policy")
  first = policies[0]
  for i, p in enumerate(policies[1:], 1):
    if p.config != first.config:
      a, b = first.config.to_dict(), p.config.to_dict()
      fields = ", ".join(f"{k} ({a[k]!r} and {b[k]!r})" for k in a if a[k] != b[k])
      raise ValueError(
        f"stack takes policies of one agent config: policies 0 and {i} differ in {fields}"
      )
    if p.network != first.network or jax.tree.structure(p.actor) != jax.tree.structure(first.actor):
      raise ValueError(
        f"stack takes policies of one network: policies 0 and {i} differ ({first.network} and "
        f"{p.network})"
      )
  shared = tuple(item for item in first.info if all(item in p.info for p in policies))
  arrays = jax.tree.map(lambda *x: jnp.stack(x), *[p.replace(info=()) for p in policies])
  return arrays.replace(info=shared + (("members", tuple(p.info for p in policies)),))


@functools.lru_cache(maxsize=16)
def _evaluation(env_name: str, episode_length: int, fast_solver: bool, episodes: int, network):
  """The compiled evaluation of policies of `network` on a task, shared by every call."""
  from snac_jax import envs
  from snac_jax.evaluation import make_evaluate

  env = envs.make_env(env_name, episode_length, auto_reset=False, fast_solver=fast_solver)
  act = lambda nets, obs: jax.vmap(lambda a, c, o: _act(network, a, c, o, None, True))(*nets, obs)
  return jax.jit(make_evaluate(env, act, episodes, per_episode=True))


def evaluate(policy: Policy, episodes: int | None = None, key: jax.Array | None = None) -> dict:
  """`episodes` episodes of the deterministic policy on its task (as its info names it),
  as the trainer evaluates: by default as many as the trainer's evaluation (its info's
  eval_episodes; 10 where a file written before 2026-12-20 lacks it), from the resets of
  the trainer's evaluation of this seed at this step, else from `key`'s. Returns the
  return's mean and std over the episodes, the mean length (floats) and each episode's
  return (`eval/returns`, a list). Of a stacked policy (`stack`), each member's: lists over
  the members, each from its own seed's resets (or all from `key`'s, as each alone). Compiled
  once per task, episode count and network. A one-line ValueError for `episodes` not a
  positive integer, or a policy whose info lacks what this needs (a trainer's policy file
  has it) or whose members differ in it."""
  from snac_jax import trainer

  if episodes is not None and (
    not isinstance(episodes, int) or isinstance(episodes, bool) or episodes <= 0
  ):
    raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
  info = dict(policy.info)
  stacked = bool(jnp.ndim(policy.lipschitz))
  n = jnp.shape(policy.lipschitz)[0] if stacked else 1
  members = [dict(m) for m in info["members"]] if "members" in info else [info] * n
  task = ("env", "episode_length", "fast_solver")
  needs = task + (("seed", "step") if key is None else ())
  if lacks := [k for k in needs if any(k not in m for m in members)]:
    raise ValueError(
      f"evaluate needs the policy's {', '.join(needs)} in its info (a trainer's policy file "
      f"has them); this one lacks {', '.join(lacks)}"
    )
  for k in task + (("eval_episodes",) if episodes is None else ()):
    if len(values := list(dict.fromkeys(m.get(k) for m in members))) > 1:
      raise ValueError(
        f"evaluate plays a stacked policy's members alike; they differ in {k}: {values}"
      )
  if episodes is None:
    episodes = members[0].get("eval_episodes", 10)
  if key is None:
    keys = [trainer.evaluation_key(jax.random.PRNGKey(m["seed"]), m["step"]) for m in members]
  else:
    keys = [key] * n
  # Deterministic actions never read TD3's exploration noise: one compile for any.
  network = policy.network._replace(exploration_noise=None)
  run = _evaluation(*(members[0][k] for k in task), episodes, network)
  nets = (policy.actor, policy.lipschitz)
  nets = nets if stacked else jax.tree.map(lambda x: x[None], nets)
  metrics = jax.device_get(run(nets, jnp.stack(keys)))
  out = {k: np.asarray(v).tolist() for k, v in metrics.items()}
  return out if stacked else {k: v[0] for k, v in out.items()}


def save(policy: Policy, path) -> pathlib.Path:
  """Writes `policy` to `path` atomically (a temporary file, then a rename); on an OSError
  (a full disk) the temporary file is removed and the error names `path`. A stacked policy
  is a one-line ValueError: a file holds one."""
  path = pathlib.Path(path)
  if jnp.ndim(policy.lipschitz):
    raise ValueError(f"{path}: a policy file holds one policy; this one is stacked (save each)")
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
