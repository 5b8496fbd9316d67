"""TD3 and DDPG, with spectral norm on configured layers as SNAC does for SAC: their state,
losses and acting rule (the shared pieces are in `agents.common`).

DDPG is this agent with one critic, no target smoothing and no delay (`preset("ddpg")`):
Fujimoto et al.'s re-tuned DDPG ("OurDDPG"), not Lillicrap et al.'s. Unlike Fujimoto's
code, the kernels start Xavier-uniform (with zero biases, as in every network here) rather
than PyTorch's default, and learning starts after `TrainConfig.warmup` (10,000) random
steps rather than 25,000.
"""

from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from snac_jax import networks
from snac_jax.agents import common
from snac_jax.config import AgentConfig
from snac_jax.losses import td3 as losses
from snac_jax.networks import NetState


@struct.dataclass
class TD3State:
  """Everything TD3's `update` reads and writes; critic fields are stacked over critics."""

  actor: NetState
  target_actor: NetState  # own parameters (Polyak) and own power-iteration vectors
  critic: NetState
  target_critic: NetState
  actor_opt: Any
  critic_opt: Any
  hyper: common.Hyper
  key: jax.Array
  steps: jax.Array  # gradient (critic) updates done


def make_td3(
  config: AgentConfig | Sequence[AgentConfig], obs_size: int, action_size: int
) -> common.Agent:
  """The TD3 (or DDPG) agent of `config` (or of several that differ only in `RUN_DATA`
  and `PADDED`); see `snac_jax.agents.make_agent`.

  One update: a critic step towards the clipped double-Q target of the smoothed target
  action; every `policy_delay`-th update also an actor step (deterministic policy
  gradient on the first critic, against the critics just updated) and a Polyak step of
  both targets. Each network takes one power step per update where it is used to learn:
  the critics in the critic loss, the targets in the target, the actor in its loss (kept
  on the updates that step the actor).
  """
  config, members = common.members(config, obs_size, action_size)
  actor = common.actor_module(config, action_size, members.trunk(config, members.actor_normalised))
  n_critics = config.n_critics
  init_critics, critics = common.make_critics(
    networks.Critic(**members.trunk(config, members.critic_normalised)), n_critics, members
  )
  actor_tx = critic_tx = common.adam(0.0)  # the rates are in the states

  def init(key, member=0):
    members.check(member)
    key_actor, key_critic, key_state = jax.random.split(key, 3)
    obs, action = jnp.zeros((1, obs_size)), jnp.zeros((1, action_size))
    actor_net = common.init_actor(actor, members, key_actor, member, obs)
    critic_net = init_critics(key_critic, members.normalised("critic", member), obs, action, member)
    return TD3State(
      actor=actor_net,
      target_actor=jax.tree.map(jnp.copy, actor_net),  # own buffers: a state may be donated
      critic=critic_net,
      target_critic=jax.tree.map(jnp.copy, critic_net),
      actor_opt=common.adam(members.value("actor_lr", member)).init(actor_net.params),
      critic_opt=common.adam(members.value("critic_lr", member)).init(critic_net.params),
      hyper=members.hyper(member),
      key=key_state,
      steps=jnp.zeros((), jnp.int32),
    )

  def actor_loss_fn(params, state, critic_net, obs, c):
    action, net = networks.apply(
      actor, state.actor.replace(params=params), obs, update_stats=True, lipschitz=c
    )
    q, _ = critics(critic_net, obs, action, False, c)
    return losses.actor_loss(q), net.spectral

  def update(state, batch):
    common.check_state(state, init)
    common.check_batch(batch, obs_size, action_size)
    key, key_noise = jax.random.split(state.key)
    hyper, c = state.hyper, common.lipschitz(state.hyper, state.steps)
    present = common.present(hyper, n_critics)

    next_action, target_actor = networks.apply(
      actor, state.target_actor, batch.next_obs, update_stats=True, lipschitz=c
    )
    next_action = losses.smoothed(next_action, key_noise, hyper.policy_noise, hyper.noise_clip)
    target_of = lambda next_q: losses.target(batch.reward, batch.done, next_q, hyper.gamma)
    critic_loss, q, target, critic_grads, critic_net, target_critic, critic_opt = (
      common.critic_step(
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
    )

    # Delayed: the actor and both targets move on every `policy_delay`-th update, the 2nd,
    # 4th, ... for a delay of 2 (Fujimoto's TD3 counts the update before testing it).
    delayed = (state.steps + 1) % hyper.policy_delay == 0
    keep = lambda new, old: jax.tree.map(lambda n, o: jnp.where(delayed, n, o), new, old)
    actor_loss, actor_spectral, actor_grads, actor_params, actor_opt = common.gradient_step(
      actor_loss_fn, state.actor.params, state.actor_opt, actor_tx, state, critic_net, batch.obs, c
    )
    actor_net = keep(state.actor.replace(params=actor_params, spectral=actor_spectral), state.actor)
    polyak = lambda new, old: optax.incremental_update(new, old, hyper.tau)
    target_actor = target_actor.replace(
      params=keep(polyak(actor_net.params, state.target_actor.params), state.target_actor.params)
    )
    target_critic = target_critic.replace(
      params=keep(polyak(critic_net.params, state.target_critic.params), state.target_critic.params)
    )
    metrics = {
      "loss/critic": critic_loss,
      "loss/actor": actor_loss,
      "q/mean": common.q_mean(q, present),
      "q/target": jnp.mean(target),
    }
    if members.any_normalised:
      metrics["lipschitz"] = c
    metrics |= common.network_metrics(
      actor_grads, actor_spectral, critic_grads, critic_net.spectral
    )
    new_state = state.replace(
      actor=actor_net,
      target_actor=target_actor,
      critic=critic_net,
      target_critic=target_critic,
      actor_opt=keep(actor_opt, state.actor_opt),
      critic_opt=critic_opt,
      key=key,
      steps=state.steps + 1,
    )
    return new_state, metrics

  def act(state, obs, key=None, deterministic=False):
    common.check_act(obs, obs_size, key, deterministic)
    c = common.lipschitz(state.hyper, state.steps)
    out, _ = networks.apply(actor, state.actor, obs, update_stats=False, lipschitz=c)
    return common.action("td3", out, key, deterministic, state.hyper.exploration_noise)

  return common.Agent(init=init, update=update, act=act)
