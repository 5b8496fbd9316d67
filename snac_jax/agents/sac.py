"""SAC, and SNAC as SAC with spectral norm on configured layers: `init`, `update`, `act`."""

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from snac_jax import diagnostics, networks
from snac_jax.config import (
  RUN_DATA,
  AgentConfig,
  num_linear_layers,
  shape_key,
  sn_positions,
  validate,
)
from snac_jax.losses import sac as losses
from snac_jax.networks import NetState
from snac_jax.types import Metrics, Transition


@struct.dataclass
class Hyper:
  """The per-run hyperparameters `update` reads from the state (`config.RUN_DATA`); the
  learning rates live in the optimiser states (`optax.inject_hyperparams`)."""

  gamma: jax.Array
  tau: jax.Array
  autotune_alpha: jax.Array  # bool: α follows its loss, or stays at its initial value
  target_entropy: jax.Array


@struct.dataclass
class AgentState:
  """Everything `update` reads and writes; critic fields are stacked over critics."""

  actor: NetState
  critic: NetState
  target_critic: NetState  # own parameters (Polyak) and own power-iteration vectors
  actor_opt: Any
  critic_opt: Any
  alpha_opt: Any
  log_alpha: jax.Array
  hyper: Hyper
  key: jax.Array
  steps: jax.Array  # gradient updates done


class Agent(NamedTuple):
  """Pure functions over `AgentState`, in the manner of an optax transformation.

  `init(key, member=0)` builds the state of config `member` of the configs the agent was
  made for; `update` and `act` serve all of them (vmap them over a batch of states).
  """

  init: Callable[..., AgentState]
  update: Callable[[AgentState, Transition], tuple[AgentState, Metrics]]
  act: Callable[..., jax.Array]


def make_agent(
  config: AgentConfig | Sequence[AgentConfig], obs_size: int, action_size: int
) -> Agent:
  """Builds the SAC/SNAC agent of `config` for the given observation and action sizes.

  Args:
    config: an AgentConfig, e.g. `preset("snac")`; validated here, before any tracing.
      Or several that differ only in the fields of `config.RUN_DATA` (e.g. sac and snac,
      or learning rates): one agent whose states hold those values, so one update serves a
      batch of states of all of them.
    obs_size: length of an observation vector.
    action_size: length of an action vector; actions lie in [-1, 1].

  Returns:
    Agent(init, update, act):
      `init(key, member=0) -> AgentState` of config `member` (an int, traced or not);
      `update(state, batch) -> (state, metrics)`, one gradient step on critics, actor
      (and α if auto-tuned) and a Polyak step of the targets; metrics is a flat dict of
      scalars named as in DESIGN.md;
      `act(state, obs, key, deterministic=False) -> action` for one or a batch of obs.

  Example:
    >>> import jax, jax.numpy as jnp, snac_jax as sj
    >>> agent = sj.make_agent(sj.preset("snac", width=16), obs_size=3, action_size=2)
    >>> state = agent.init(jax.random.key(0))
    >>> agent.act(state, jnp.zeros(3), jax.random.key(1), deterministic=True).shape
    (2,)

  References:
    Haarnoja et al., "Soft Actor-Critic: Off-Policy Maximum Entropy Deep Reinforcement
    Learning with a Stochastic Actor", ICML 2018.
    Haarnoja et al., "Soft Actor-Critic Algorithms and Applications", arXiv:1812.05905.
    "Variance Reduction in Off-Policy Deep Reinforcement Learning using Spectral
    Normalization" (SNAC): spectral norm on the hidden layers of actor and critics.
    Miyato et al., "Spectral Normalization for Generative Adversarial Networks", ICLR
    2018: the power iteration.
  """
  configs = (config,) if isinstance(config, AgentConfig) else tuple(config)
  if not configs:
    raise ValueError("make_agent needs at least one config")
  for c in configs:
    validate(c)
    if shape_key(c) != shape_key(configs[0]):
      differ = [a for (a, x), (_, y) in zip(shape_key(c), shape_key(configs[0])) if x != y]
      raise ValueError(
        f"configs of one agent may differ only in {', '.join(RUN_DATA)}; these differ in "
        f"{', '.join(differ)}"
      )
  config = configs[0]
  for name, size in (("obs_size", obs_size), ("action_size", action_size)):
    if not isinstance(size, int) or isinstance(size, bool) or size <= 0:
      raise ValueError(f"{name} must be a positive integer, got {size!r}")
  layers = num_linear_layers(config)
  # Which layers each config normalises (member x position); any of them keeps u and σ.
  normalised = np.asarray([[i in sn_positions(c) for i in range(layers)] for c in configs])
  trunk = dict(
    hidden_layers=config.hidden_layers,
    width=config.width,
    sn_positions=frozenset(np.flatnonzero(normalised.any(0)).tolist()),
    power_steps=config.sn_power_steps,
  )
  actor = networks.Actor(
    action_size=action_size, log_std_min=config.log_std_min, log_std_max=config.log_std_max, **trunk
  )
  critic = networks.Critic(**trunk)
  n_critics = config.n_critics
  # Per member: the values the states carry (one row per config).
  data = {
    name: np.asarray([getattr(c, name) for c in configs], np.float32)
    for name in ("actor_lr", "critic_lr", "alpha_lr", "gamma", "tau", "init_alpha")
  }
  data["target_entropy"] = np.asarray(
    [-float(action_size) if c.target_entropy is None else c.target_entropy for c in configs],
    np.float32,
  )
  data["autotune_alpha"] = np.asarray([c.autotune_alpha for c in configs])
  may_autotune = bool(data["autotune_alpha"].any())
  # Adam whose learning rate is state: `update` reads it from the optimiser state.
  adam = lambda lr: optax.inject_hyperparams(optax.adam)(learning_rate=lr)
  actor_tx, critic_tx, alpha_tx = adam(0.0), adam(0.0), adam(0.0)

  def critics(net, obs, action, update_stats):
    """Q of every critic, (n_critics, batch), and the critics' new vectors."""
    return jax.vmap(lambda n: networks.apply(critic, n, obs, action, update_stats=update_stats))(
      net
    )

  def init(key, member=0):
    key_actor, key_critic, key_state = jax.random.split(key, 3)
    obs, action = jnp.zeros((1, obs_size)), jnp.zeros((1, action_size))
    mine = {name: jnp.asarray(values)[member] for name, values in data.items()}
    mask = jnp.asarray(normalised)[member]
    actor_net = networks.init(actor, key_actor, mask, obs)
    critic_net = jax.vmap(lambda k: networks.init(critic, k, mask, obs, action))(
      jax.random.split(key_critic, n_critics)
    )
    log_alpha = jnp.log(mine["init_alpha"])
    return AgentState(
      actor=actor_net,
      critic=critic_net,
      target_critic=critic_net,
      actor_opt=adam(mine["actor_lr"]).init(actor_net.params),
      critic_opt=adam(mine["critic_lr"]).init(critic_net.params),
      alpha_opt=adam(mine["alpha_lr"]).init(log_alpha),
      log_alpha=log_alpha,
      hyper=Hyper(
        gamma=mine["gamma"],
        tau=mine["tau"],
        autotune_alpha=mine["autotune_alpha"],
        target_entropy=mine["target_entropy"],
      ),
      key=key_state,
      steps=jnp.zeros((), jnp.int32),
    )

  def critic_loss_fn(params, state, batch, target):
    q, net = critics(state.critic.replace(params=params), batch.obs, batch.action, True)
    return losses.critic_loss(q, target), (q, net.spectral)

  def actor_loss_fn(params, state, critic_net, obs, alpha, key):
    (mean, log_std), net = networks.apply(
      actor, state.actor.replace(params=params), obs, update_stats=True
    )
    action, log_prob = networks.sample_tanh_gaussian(mean, log_std, key)
    q, _ = critics(critic_net, obs, action, False)
    return losses.actor_loss(q, log_prob, alpha), (log_prob, net.spectral)

  def update(state, batch):
    key, key_next, key_actor = jax.random.split(state.key, 3)
    alpha = jnp.exp(state.log_alpha)

    # Target: a' from the current actor (no power step), Q̄ with the targets' own step.
    (mean, log_std), _ = networks.apply(actor, state.actor, batch.next_obs, update_stats=False)
    next_action, next_log_prob = networks.sample_tanh_gaussian(mean, log_std, key_next)
    next_q, target_net = critics(state.target_critic, batch.next_obs, next_action, True)
    target = losses.soft_target(
      batch.reward, batch.done, next_q, next_log_prob, alpha, state.hyper.gamma
    )

    (critic_loss, (q, critic_spectral)), critic_grads = jax.value_and_grad(
      critic_loss_fn, has_aux=True
    )(state.critic.params, state, batch, target)
    critic_updates, critic_opt = critic_tx.update(critic_grads, state.critic_opt)
    critic_net = state.critic.replace(
      params=optax.apply_updates(state.critic.params, critic_updates), spectral=critic_spectral
    )

    # The actor improves against the critics just updated (as in the reference PyTorch SAC).
    (actor_loss, (log_prob, actor_spectral)), actor_grads = jax.value_and_grad(
      actor_loss_fn, has_aux=True
    )(state.actor.params, state, critic_net, batch.obs, alpha, key_actor)
    actor_updates, actor_opt = actor_tx.update(actor_grads, state.actor_opt)
    actor_net = state.actor.replace(
      params=optax.apply_updates(state.actor.params, actor_updates), spectral=actor_spectral
    )

    metrics = {
      "loss/critic": critic_loss,
      "loss/actor": actor_loss,
      "alpha": alpha,
      "q/mean": jnp.mean(q),
      "q/target": jnp.mean(target),
      "entropy": -jnp.mean(log_prob),
    }
    log_alpha, alpha_opt = state.log_alpha, state.alpha_opt
    if may_autotune:  # some config of this agent tunes α: its states keep the step
      alpha_loss, alpha_grad = jax.value_and_grad(losses.alpha_loss)(
        state.log_alpha, log_prob, state.hyper.target_entropy
      )
      alpha_updates, tuned_opt = alpha_tx.update(alpha_grad, state.alpha_opt)
      keep = lambda new, old: jnp.where(state.hyper.autotune_alpha, new, old)
      log_alpha = keep(optax.apply_updates(state.log_alpha, alpha_updates), log_alpha)
      alpha_opt = jax.tree.map(keep, tuned_opt, alpha_opt)
      metrics["loss/alpha"] = alpha_loss

    target_net = target_net.replace(
      params=optax.incremental_update(
        critic_net.params, state.target_critic.params, state.hyper.tau
      )
    )

    metrics |= diagnostics.gradient_stats(actor_grads, "actor")
    metrics |= diagnostics.sigma_stats(actor_spectral, "actor")
    for i in range(n_critics):
      metrics |= diagnostics.gradient_stats(
        jax.tree.map(lambda g: g[i], critic_grads), f"critic{i}"
      )
      metrics |= diagnostics.sigma_stats(
        jax.tree.map(lambda s: s[i], critic_spectral), f"critic{i}"
      )
    new_state = state.replace(
      actor=actor_net,
      critic=critic_net,
      target_critic=target_net,
      actor_opt=actor_opt,
      critic_opt=critic_opt,
      alpha_opt=alpha_opt,
      log_alpha=log_alpha,
      key=key,
      steps=state.steps + 1,
    )
    return new_state, metrics

  def act(state, obs, key, deterministic=False):
    (mean, log_std), _ = networks.apply(actor, state.actor, obs, update_stats=False)
    if deterministic:
      return jnp.tanh(mean)
    return networks.sample_tanh_gaussian(mean, log_std, key)[0]

  return Agent(init=init, update=update, act=act)


def param_count(state: AgentState) -> dict[str, int]:
  """Trainable parameters of the actor and of all critics (targets not counted)."""
  count = lambda tree: sum(x.size for x in jax.tree.leaves(tree))
  return {"actor": count(state.actor.params), "critics": count(state.critic.params)}
