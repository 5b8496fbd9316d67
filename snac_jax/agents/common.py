"""What the agents share: the agent contract, per-run data, the critic ensemble, one
gradient step, the Lipschitz schedule and the per-network diagnostics."""

import dataclasses
import numbers
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from snac_jax import diagnostics, networks
from snac_jax.config import (
  LIPSCHITZ_SCHEDULES,
  PADDED,
  RUN_DATA,
  AgentConfig,
  actor_positions,
  as_configs,
  critic_positions,
  num_linear_layers,
  shape_key,
  validate,
)
from snac_jax.losses.sac import critic_loss
from snac_jax.networks import NetState
from snac_jax.types import Metrics, Transition


class Agent(NamedTuple):
  """Pure functions over an agent state, in the manner of an optax transformation.

  `init(key, member=0)` builds the state of config `member` of the configs the agent was
  made for; `update` and `act` serve all of them (vmap them over a batch of states).
  `act(state, obs, key=None, deterministic=False)` samples the exploring action from
  `key`, or with `deterministic` gives the mean action (as evaluation does) and needs none.
  """

  init: Callable[..., Any]
  update: Callable[[Any, Transition], tuple[Any, Metrics]]
  act: Callable[..., jax.Array]


@struct.dataclass
class Hyper:
  """The per-run hyperparameters an update reads from the state (`config.RUN_DATA`); the
  learning rates live in the optimiser states (`optax.inject_hyperparams`) and which
  layers are normalised in the networks' states. Fields another algorithm does not read
  are carried along unused."""

  gamma: jax.Array
  tau: jax.Array
  lipschitz: jax.Array  # c at the first update ...
  lipschitz_final: jax.Array  # ... and after `lipschitz_steps` updates
  lipschitz_schedule: jax.Array  # int: index into config.LIPSCHITZ_SCHEDULES
  lipschitz_steps: jax.Array
  autotune_alpha: jax.Array  # SAC: bool, α follows its loss or stays at its initial value
  target_entropy: jax.Array
  policy_noise: jax.Array  # TD3/DDPG
  noise_clip: jax.Array
  policy_delay: jax.Array
  exploration_noise: jax.Array
  # int: the critics this config has, where the agent's configs differ in it (the stack
  # holds the most; `present` masks the rest); None, and no leaf, where they do not.
  n_critics: jax.Array | None = None


class Members(NamedTuple):
  """The configs of one agent as arrays with a leading member axis."""

  # the fields of `Hyper`, learning rates, init_alpha and the `PADDED` sizes that differ
  data: dict[str, np.ndarray]
  actor_normalised: np.ndarray  # (members, linear layers) bool
  critic_normalised: np.ndarray

  def hyper(self, member) -> Hyper:
    """Hyper of config `member` (an int, traced or not)."""
    names = [name for name in Hyper.__dataclass_fields__ if name in self.data]
    return Hyper(**{name: jnp.asarray(self.data[name])[member] for name in names})

  def check(self, member) -> None:
    """A one-line ValueError for a `member` that is neither traced nor an index of a config."""
    n = len(self.actor_normalised)
    if not isinstance(member, jax.Array) and not (
      isinstance(member, numbers.Integral) and not isinstance(member, bool) and -n <= member < n
    ):
      raise ValueError(f"member must be an index of the agent's {n} configs, got {member!r}")

  def value(self, name: str, member) -> jax.Array:
    return jnp.asarray(self.data[name])[member]

  def normalised(self, network: str, member) -> jax.Array:
    """Which layers of the "actor" or of each "critic" config `member` normalises."""
    return jnp.asarray(getattr(self, f"{network}_normalised"))[member]

  def choices(self, name: str) -> tuple[int, ...]:
    """The values of field `name` of `PADDED` among the configs where they differ, else ()."""
    return tuple(sorted(set(self.data[name].tolist()))) if name in self.data else ()

  def choice(self, name: str, member):
    """Config `member`'s value of field `name` of `PADDED` where they differ, else None."""
    return self.value(name, member) if name in self.data else None

  @property
  def any_normalised(self) -> bool:
    return bool(self.actor_normalised.any() or self.critic_normalised.any())

  def trunk(self, config: AgentConfig, normalised: np.ndarray) -> dict:
    """The static trunk settings of a network whose members normalise `normalised`."""
    return dict(
      hidden_layers=config.hidden_layers,
      width=config.width,
      sn_positions=frozenset(np.flatnonzero(normalised.any(0)).tolist()),
      power_steps=config.sn_power_steps,
    )


def members(
  config: AgentConfig | Sequence[AgentConfig], obs_size: int, action_size: int
) -> tuple[AgentConfig, Members]:
  """Validates the configs of one agent (they may differ only in `RUN_DATA` and `PADDED`)
  and the sizes; returns the config of the agent's static shape (the first, with the
  largest values of `PADDED`) and every config's data (layer positions in that shape)."""
  configs = as_configs(config)
  if not configs:
    raise ValueError("make_agent needs at least one config")
  differ_in = ", ".join(RUN_DATA + PADDED)
  for c in configs:
    validate(c)
    if shape_key(c) != shape_key(configs[0]):
      differ = [a for (a, x), (_, y) in zip(shape_key(c), shape_key(configs[0])) if x != y]
      raise ValueError(
        f"configs of one agent may differ only in {differ_in}; these differ in {', '.join(differ)}"
      )
  for name, size in (("obs_size", obs_size), ("action_size", action_size)):
    if not isinstance(size, int) or isinstance(size, bool) or size <= 0:
      raise ValueError(f"{name} must be a positive integer, got {size!r}")
  column = lambda f, dtype=np.float32: np.asarray([f(c) for c in configs], dtype)
  data = {
    name: column(lambda c, name=name: getattr(c, name))
    for name in ("actor_lr", "critic_lr", "alpha_lr", "gamma", "tau", "init_alpha", "lipschitz")
    + ("policy_noise", "noise_clip", "exploration_noise")
  }
  data |= {
    "lipschitz_final": column(
      lambda c: c.lipschitz if c.lipschitz_final is None else c.lipschitz_final
    ),
    "lipschitz_schedule": column(
      lambda c: LIPSCHITZ_SCHEDULES.index(c.lipschitz_schedule), np.int32
    ),
    "lipschitz_steps": column(lambda c: c.lipschitz_steps, np.int32),
    "policy_delay": column(lambda c: c.policy_delay, np.int32),
    "autotune_alpha": column(lambda c: c.autotune_alpha, bool),
    "target_entropy": column(
      lambda c: -float(action_size) if c.target_entropy is None else c.target_entropy
    ),
  }
  for name in PADDED:
    if len({getattr(c, name) for c in configs}) > 1:
      data[name] = column(lambda c, name=name: getattr(c, name), np.int32)
  largest = dataclasses.replace(
    configs[0], **{name: max(getattr(c, name) for c in configs) for name in PADDED}
  )
  # Positions in the deepest trunk: a shallower config's output layer is its last.
  layers, out = range(num_linear_layers(largest)), largest.hidden_layers + 1
  place = lambda c, i: out if i == c.hidden_layers + 1 else i
  mask = lambda positions: np.asarray(
    [[i in {place(c, p) for p in positions(c)} for i in layers] for c in configs]
  )
  return largest, Members(data, mask(actor_positions), mask(critic_positions))


def adam(learning_rate) -> optax.GradientTransformation:
  """Adam whose learning rate is state: `update` reads it from the optimiser state, so
  one transformation serves runs with different rates."""
  return optax.inject_hyperparams(optax.adam)(learning_rate=learning_rate)


def lipschitz(hyper: Hyper, updates: jax.Array) -> jax.Array:
  """c after `updates` gradient updates: constant, or moving from `lipschitz` to
  `lipschitz_final` over `lipschitz_steps` updates, linearly or along a half cosine."""
  start, final = hyper.lipschitz, hyper.lipschitz_final
  done = jnp.clip(updates / hyper.lipschitz_steps, 0.0, 1.0)
  linear = start + (final - start) * done
  cosine = final + (start - final) * 0.5 * (1.0 + jnp.cos(jnp.pi * done))
  return jnp.select(
    [hyper.lipschitz_schedule == 1, hyper.lipschitz_schedule == 2], [linear, cosine], start
  )


def choose(value, choices: Sequence[int], make: Callable[[int], Any]):
  """`make(value)`, for `value` traced or not: `make(c)` of every c of `choices`, selected."""
  if not isinstance(value, jax.Array) or not choices:
    return make(value)
  trees = [make(c) for c in choices]
  return jax.tree.map(lambda *xs: jnp.select([value == c for c in choices], xs, xs[-1]), *trees)


def init_net(module, key, normalised, *inputs, depth=None, depths: Sequence[int] = ()):
  """`networks.init` of `module`; with `depth` (traced or not; one of `depths`) the network
  a config of `depth` hidden layers draws from `key`, padded into `module`'s deeper trunk
  (`networks.pad`; `normalised` in the deeper trunk's positions)."""
  deeper = networks.init(module, key, normalised, *inputs)
  if depth is None:
    return deeper
  out = module.hidden_layers + 1

  def shallower(d):
    own = lambda p: d + 1 if p == out else p
    positions = frozenset(own(p) for p in module.sn_positions if p <= d or p == out)
    net = networks.init(
      module.clone(hidden_layers=d, sn_positions=positions),
      key,
      jnp.concatenate([normalised[: d + 1], normalised[out:]]),
      *inputs,
    )
    return networks.pad(net, deeper, d)

  return choose(depth, depths, shallower)


def init_actor(actor, members: "Members", key, member, obs) -> NetState:
  """The actor config `member` (traced or not) draws from `key` (padded as `init_net` pads)."""
  return init_net(
    actor,
    key,
    members.normalised("actor", member),
    obs,
    depth=members.choice("hidden_layers", member),
    depths=members.choices("hidden_layers"),
  )


def make_critics(critic: networks.Critic, n_critics: int, members: "Members"):
  """(init, apply) of an ensemble of `n_critics` critics stacked on a leading axis.

  `init(key, normalised, obs, action, member) -> NetState`: the critics config `member`
  (traced or not) draws from `key`; with fewer than `n_critics`, its first critic repeated
  after them (`present` masks them in the losses, so they never move); with fewer hidden
  layers, padded as `init_net` pads;
  `apply(net, obs, action, update_stats, c) -> (q of shape (n_critics, batch), net)`.
  """
  depths = members.choices("hidden_layers")

  def stack(key, normalised, obs, action, depth, count):
    nets = jax.vmap(
      lambda k: init_net(critic, k, normalised, obs, action, depth=depth, depths=depths)
    )(jax.random.split(key, count))
    return jax.tree.map(lambda x: jnp.concatenate([x] + [x[:1]] * (n_critics - count)), nets)

  def init(key, normalised, obs, action, member):
    depth = members.choice("hidden_layers", member)
    count = members.choice("n_critics", member)
    make = lambda k: stack(key, normalised, obs, action, depth, k)
    return choose(n_critics if count is None else count, members.choices("n_critics"), make)

  def apply(net, obs, action, update_stats, c):
    return jax.vmap(
      lambda n: networks.apply(critic, n, obs, action, update_stats=update_stats, lipschitz=c)
    )(net)

  return init, apply


def check_state(state, init) -> None:
  """A one-line TypeError or ValueError, at trace time, for a state that is not one of
  this agent's (`init`'s): another algorithm's, other sizes, or one with a leading run axis
  (vmap the update for that). The key may be a typed or a raw uint32 key."""
  like = jax.eval_shape(init, jax.random.key(0))
  if type(state) is not type(like):
    raise TypeError(f"state must be this agent's {type(like).__name__}, got {type(state).__name__}")
  got = jax.tree_util.tree_flatten_with_path(state.replace(key=None))[0]
  want = jax.tree_util.tree_flatten_with_path(like.replace(key=None))[0]
  paths = [{jax.tree_util.keystr(path) for path, _ in leaves} for leaves in (got, want)]
  if paths[0] != paths[1]:
    extra, missing = sorted(paths[0] - paths[1]), sorted(paths[1] - paths[0])
    what = f"has state{extra[0]}" if extra else f"lacks state{missing[0]}"
    raise ValueError(f"state is not one of this agent's (another config's?): it {what}")
  for (path, x), (_, y) in zip(got, want, strict=True):
    if jnp.shape(x) != y.shape:
      raise ValueError(
        f"state{jax.tree_util.keystr(path)} has shape {jnp.shape(x)}, this agent's "
        f"{y.shape} (a state of other sizes, or of several runs: vmap the update)"
      )


def check_batch(batch, obs_size: int, action_size: int) -> None:
  """A one-line TypeError or ValueError, at trace time, for a batch that does not fit the
  agent: obs and next_obs (batch, obs_size), action (batch, action_size), reward and done
  (batch,), with one batch axis of at least one transition (the losses average over it:
  vmap an update for more axes)."""
  if not all(hasattr(batch, name) for name in Transition._fields):
    raise TypeError(f"batch must be a Transition, got {type(batch).__name__}")
  lead = jnp.shape(batch.obs)[:-1]
  if len(lead) != 1 or not lead[0]:
    raise ValueError(
      f"batch.obs has shape {jnp.shape(batch.obs)}, expected (batch, {obs_size}) with a "
      "batch of at least one: an update takes one batch axis (vmap it for more)"
    )
  sizes = {"obs": (obs_size,), "action": (action_size,), "next_obs": (obs_size,)}
  for name in Transition._fields:
    shape, expected = jnp.shape(getattr(batch, name)), (*lead, *sizes.get(name, ()))
    if shape != expected:
      raise ValueError(
        f"batch.{name} has shape {shape}, expected {expected} (obs_size {obs_size}, "
        f"action_size {action_size}, batch shape {lead})"
      )


def check_act(obs, obs_size: int, key, deterministic) -> None:
  """A one-line TypeError or ValueError, at trace time, for a `deterministic` that is not a
  Python bool (under jit, a static argument), observations not of shape (..., obs_size), or
  sampling without a key."""
  if not isinstance(deterministic, (bool, np.bool_)):
    raise TypeError(
      f"deterministic must be a Python bool, got {type(deterministic).__name__}: under "
      "jax.jit, mark it static (static_argnames='deterministic')"
    )
  if not deterministic and key is None:
    raise ValueError("act with deterministic=False draws from key: pass one")
  if jnp.shape(obs)[-1:] != (obs_size,):
    raise ValueError(f"obs has shape {jnp.shape(obs)}, expected (..., {obs_size})")


def actor_module(config: AgentConfig, action_size: int, trunk: dict):
  """SAC's tanh-Gaussian actor of `config`, or TD3/DDPG's deterministic one, on `trunk`."""
  if config.algo == "sac":
    return networks.Actor(
      action_size=action_size,
      log_std_min=config.log_std_min,
      log_std_max=config.log_std_max,
      **trunk,
    )
  return networks.DeterministicActor(action_size=action_size, **trunk)


def action(algo: str, out, key, deterministic: bool, exploration_noise=None) -> jax.Array:
  """The action of the actor's output `out`: with `deterministic` the mean action (tanh of
  SAC's mean, TD3/DDPG's action), else SAC's tanh-Gaussian sample or TD3/DDPG's action
  with Gaussian noise of std `exploration_noise`, clipped to [-1, 1], drawn from `key`."""
  if algo == "sac":
    mean, log_std = out
    if deterministic:
      return jnp.tanh(mean)
    return networks.sample_tanh_gaussian(mean, log_std, key)[0]
  if deterministic:
    return out
  noise = exploration_noise * jax.random.normal(key, out.shape, out.dtype)
  return jnp.clip(out + noise, -1.0, 1.0)


def present(hyper: Hyper, n_critics: int) -> jax.Array | None:
  """(n_critics, 1) bool: which critics of the stack a config has (None: all of them)."""
  return None if hyper.n_critics is None else (jnp.arange(n_critics) < hyper.n_critics)[:, None]


def masked(q: jax.Array, present: jax.Array | None, fill) -> jax.Array:
  """q of shape (n_critics, batch) with `fill` for the critics a config lacks, so that a
  minimum or a squared error against `fill` ignores them and they get zero gradient."""
  return q if present is None else jnp.where(present, q, fill)


def q_mean(q: jax.Array, present: jax.Array | None) -> jax.Array:
  """The mean of the values of the critics a config has."""
  if present is None:
    return jnp.mean(q)
  return jnp.sum(masked(q, present, 0.0)) / (jnp.sum(present) * q.shape[-1])


def gradient_step(loss_fn, params, opt_state, tx, *args):
  """loss → gradients → optimiser → new parameters.

  Returns:
    (loss, aux, grads, params, opt_state) for `loss_fn(params, *args) -> (loss, aux)`.
  """
  (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, *args)
  updates, opt_state = tx.update(grads, opt_state)
  return loss, aux, grads, optax.apply_updates(params, updates), opt_state


def critic_step(
  critics,
  tx,
  net: NetState,
  target_net: NetState,
  opt_state,
  batch: Transition,
  next_action,
  target_of,
  c,
  present,
):
  """The targets' Q̄(s', a') (with their own power step), the regression target
  y = `target_of(Q̄)` (the critics not `present` give +inf, so a minimum ignores them),
  then one gradient step of the critic ensemble on ½(Q(s, a) − y)² (each critic takes its
  power step in this pass; the critics not `present` add 0).

  Returns:
    (loss, q, y, grads, new net, new target_net, new opt_state); target_net's parameters
    are left for the caller's Polyak step.
  """
  next_q, target_net = critics(target_net, batch.next_obs, next_action, True, c)
  target = target_of(masked(next_q, present, jnp.inf))

  def loss_fn(params):
    q, new = critics(net.replace(params=params), batch.obs, batch.action, True, c)
    return critic_loss(masked(q, present, target), target), (q, new.spectral)

  loss, (q, spectral), grads, params, opt_state = gradient_step(loss_fn, net.params, opt_state, tx)
  return (
    loss,
    q,
    target,
    grads,
    net.replace(params=params, spectral=spectral),
    target_net,
    opt_state,
  )


def network_metrics(actor_grads, actor_spectral, critic_grads, critic_spectral) -> Metrics:
  """`grad/<network>/<layer>/{mean,norm}` and `sigma/<network>/<layer>` of the actor and
  of every critic (the critic trees are stacked over critics)."""
  metrics = diagnostics.gradient_stats(actor_grads, "actor")
  metrics |= diagnostics.sigma_stats(actor_spectral, "actor")
  for i in range(jax.tree.leaves(critic_grads)[0].shape[0]):
    pick = lambda tree, i=i: jax.tree.map(lambda x: x[i], tree)
    metrics |= diagnostics.gradient_stats(pick(critic_grads), f"critic{i}")
    metrics |= diagnostics.sigma_stats(pick(critic_spectral), f"critic{i}")
  return metrics


def param_count(state) -> dict[str, int]:
  """Trainable parameters of the actor and of all critics of the stack (targets not
  counted; the state of a config padded into a larger agent counts the agent's shape)."""
  count = lambda tree: sum(x.size for x in jax.tree.leaves(tree))
  return {"actor": count(state.actor.params), "critics": count(state.critic.params)}
