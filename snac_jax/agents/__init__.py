"""Agents: `make_agent(config, obs_size, action_size) -> Agent(init, update, act)`, one
module per algorithm (its state, losses and acting rule) over `agents.common`."""

from collections.abc import Sequence

import numpy as np

from snac_jax.agents.common import Agent, param_count
from snac_jax.config import AgentConfig, as_configs


def make_agent(
  config: AgentConfig | Sequence[AgentConfig], obs_size: int, action_size: int
) -> Agent:
  """Builds the agent of `config`'s algorithm for the given observation and action sizes.

  Args:
    config: an AgentConfig, e.g. `preset("snac")` or `preset("td3")`; validated here,
      before any tracing. Or several that differ only in the fields of `config.RUN_DATA`
      (e.g. sac and snac, or learning rates) and `config.PADDED` (depth, critics): one
      agent whose states hold those values, at the largest shape, so one update serves a
      batch of states of all of them.
    obs_size: length of an observation vector.
    action_size: length of an action vector; actions lie in [-1, 1].

  Returns:
    Agent(init, update, act):
      `init(key, member=0) -> state` of config `member` (an int, traced or not);
      `update(state, batch) -> (state, metrics)`, one gradient step of the critics, the
      actor and the targets (for TD3 the actor and targets every `policy_delay`-th
      update; its actor metrics are computed every update); metrics is a flat dict of
      scalars named as README.md lists them (with several configs, the agent's: every
      layer of the deepest network, every critic, every σ kept; `diagnostics.own_metrics`
      gives one config's own); `batch` has one batch axis (vmap `update`
      for more), and one whose shapes do not fit obs_size and action_size is a one-line
      ValueError when traced;
      `act(state, obs, key, deterministic=False) -> action` for one or a batch of obs
      (`deterministic` a Python bool: static under jit).

  Example:
    >>> import jax, jax.numpy as jnp, snac_jax as sj
    >>> agent = sj.make_agent(sj.preset("snac", width=16), obs_size=3, action_size=2)
    >>> state = agent.init(jax.random.key(0))
    >>> agent.act(state, jnp.zeros(3), jax.random.key(1), deterministic=True).shape
    (2,)

  References:
    Haarnoja et al., "Soft Actor-Critic: Off-Policy Maximum Entropy Deep Reinforcement
    Learning with a Stochastic Actor", ICML 2018, and "Soft Actor-Critic Algorithms and
    Applications", arXiv:1812.05905.
    Fujimoto et al., "Addressing Function Approximation Error in Actor-Critic Methods"
    (TD3), ICML 2018; Lillicrap et al., "Continuous Control with Deep Reinforcement
    Learning" (DDPG), ICLR 2016.
    "Variance Reduction in Off-Policy Deep Reinforcement Learning using Spectral
    Normalization" (SNAC): spectral norm on the hidden layers of actor and critics.
    Miyato et al., "Spectral Normalization for Generative Adversarial Networks", ICLR
    2018: the power iteration.
  """
  from snac_jax.agents import sac, td3

  first = next(iter(as_configs(config)), None)
  make = td3.make_td3 if first is not None and first.algo in ("td3", "ddpg") else sac.make_sac
  size = lambda n: int(n) if isinstance(n, np.integer) else n  # e.g. an array's shape[-1]
  return make(config, size(obs_size), size(action_size))


__all__ = ["Agent", "make_agent", "param_count"]
