"""SAC, and SNAC as SAC with spectral norm on configured layers: its state, losses and
acting rule (the shared pieces are in `agents.common`)."""

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from snac_jax import networks
from snac_jax.agents import common
from snac_jax.config import AgentConfig
from snac_jax.losses import sac as losses
from snac_jax.networks import NetState


@struct.dataclass
class AgentState:
  """Everything SAC's `update` reads and writes; critic fields are stacked over critics."""

  actor: NetState
  critic: NetState
  target_critic: NetState  # own parameters (Polyak) and own power-iteration vectors
  actor_opt: Any
  critic_opt: Any
  alpha_opt: Any
  log_alpha: jax.Array
  hyper: common.Hyper
  key: jax.Array
  steps: jax.Array  # gradient updates done


def make_sac(
  config: AgentConfig | Sequence[AgentConfig], obs_size: int, action_size: int
) -> common.Agent:
  """The SAC/SNAC agent of `config` (or of several that differ only in `RUN_DATA` and `PADDED`);
  see `snac_jax.agents.make_agent`."""
  config, members = common.members(config, obs_size, action_size)
  actor = common.actor_module(config, action_size, members.trunk(config, members.actor_normalised))
  n_critics = config.n_critics
  init_critics, critics = common.make_critics(
    networks.Critic(**members.trunk(config, members.critic_normalised)), n_critics, members
  )
  may_autotune = bool(members.data["autotune_alpha"].any())
  actor_tx = critic_tx = alpha_tx = common.adam(0.0)  # the rates are in the states

  def init(key, member=0):
    members.check(member)
    key_actor, key_critic, key_state = jax.random.split(key, 3)
    obs, action = jnp.zeros((1, obs_size)), jnp.zeros((1, action_size))
    actor_net = common.init_actor(actor, members, key_actor, member, obs)
    critic_net = init_critics(key_critic, members.normalised("critic", member), obs, action, member)
    log_alpha = jnp.log(members.value("init_alpha", member))
    return AgentState(
      actor=actor_net,
      critic=critic_net,
      target_critic=jax.tree.map(jnp.copy, critic_net),  # own buffers: a state may be donated
      actor_opt=common.adam(members.value("actor_lr", member)).init(actor_net.params),
      critic_opt=common.adam(members.value("critic_lr", member)).init(critic_net.params),
      alpha_opt=common.adam(members.value("alpha_lr", member)).init(log_alpha),
      log_alpha=log_alpha,
      hyper=members.hyper(member),
      key=key_state,
      steps=jnp.zeros((), jnp.int32),
    )

  def actor_loss_fn(params, state, critic_net, obs, alpha, key, c, present):
    net = state.actor.replace(params=params)
    (mean, log_std), net = networks.apply(actor, net, obs, update_stats=True, lipschitz=c)
    action, log_prob = networks.sample_tanh_gaussian(mean, log_std, key)
    q, _ = critics(critic_net, obs, action, False, c)
    q = common.masked(q, present, jnp.inf)
    return losses.actor_loss(q, log_prob, alpha), (log_prob, jnp.mean(log_std), net.spectral)

  def update(state, batch):
    common.check_state(state, init)
    common.check_batch(batch, obs_size, action_size)
    key, key_next, key_actor = jax.random.split(state.key, 3)
    alpha, c = jnp.exp(state.log_alpha), common.lipschitz(state.hyper, state.steps)
    present = common.present(state.hyper, n_critics)

    # Target: a' from the current actor (no power step), Q̄ with the targets' own step.
    (mean, log_std), _ = networks.apply(
      actor, state.actor, batch.next_obs, update_stats=False, lipschitz=c
    )
    next_action, next_log_prob = networks.sample_tanh_gaussian(mean, log_std, key_next)
    target_of = lambda next_q: losses.soft_target(
      batch.reward, batch.done, next_q, next_log_prob, alpha, state.hyper.gamma
    )
    critic_loss, q, target, critic_grads, critic_net, target_net, critic_opt = common.critic_step(
      critics,
      critic_tx,
      state.critic,
      state.target_critic,
      state.critic_opt,
      batch,
      next_action,
      target_of,
      c,
      present,
    )

    # The actor improves against the critics just updated (as in the reference PyTorch SAC).
    actor_loss, (log_prob, mean_log_std, actor_spectral), actor_grads, actor_params, actor_opt = (
      common.gradient_step(
        actor_loss_fn,
        state.actor.params,
        state.actor_opt,
        actor_tx,
        state,
        critic_net,
        batch.obs,
        alpha,
        key_actor,
        c,
        present,
      )
    )
    metrics = {
      "loss/critic": critic_loss,
      "loss/actor": actor_loss,
      "alpha": alpha,
      "q/mean": common.q_mean(q, present),
      "q/target": jnp.mean(target),
      "entropy": -jnp.mean(log_prob),
      "policy/log_std": mean_log_std,
    }
    if members.any_normalised:
      metrics["lipschitz"] = c
    log_alpha, alpha_opt = state.log_alpha, state.alpha_opt
    if may_autotune:  # some config of this agent tunes α: its states keep the step
      alpha_loss, _, _, tuned, tuned_opt = common.gradient_step(
        lambda la: (losses.alpha_loss(la, log_prob, state.hyper.target_entropy), None),
        state.log_alpha,
        state.alpha_opt,
        alpha_tx,
      )
      keep = lambda new, old: jnp.where(state.hyper.autotune_alpha, new, old)
      log_alpha, alpha_opt = keep(tuned, log_alpha), jax.tree.map(keep, tuned_opt, alpha_opt)
      metrics["loss/alpha"] = alpha_loss

    target_net = target_net.replace(
      params=optax.incremental_update(
        critic_net.params, state.target_critic.params, state.hyper.tau
      )
    )
    metrics |= common.network_metrics(
      actor_grads, actor_spectral, critic_grads, critic_net.spectral
    )
    new_state = state.replace(
      actor=state.actor.replace(params=actor_params, spectral=actor_spectral),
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

  def act(state, obs, key=None, deterministic=False):
    common.check_act(obs, obs_size, key, deterministic)
    c = common.lipschitz(state.hyper, state.steps)
    out, _ = networks.apply(actor, state.actor, obs, update_stats=False, lipschitz=c)
    return common.action("sac", out, key, deterministic)

  return common.Agent(init=init, update=update, act=act)
