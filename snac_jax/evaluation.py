"""Pure deterministic-policy evaluation: fixed-length rollouts from fresh resets."""

from typing import Callable

import jax
import jax.numpy as jnp

from snac_jax.envs import EpisodeEnv
from snac_jax.types import Metrics


def make_evaluate(env: EpisodeEnv, act: Callable, episodes: int) -> Callable:
  """Returns `evaluate(agent_state, key) -> {"eval/return", "eval/return_std", ...}`.

  Each of `episodes` environments runs one episode of at most `env.episode_length`
  steps with the mean action; rewards after its first end (termination or time limit)
  are not counted. Requires an env built with `auto_reset=False`.
  """
  if env.auto_reset:
    raise ValueError("evaluation needs an env built with auto_reset=False")

  def evaluate(agent_state, key) -> Metrics:
    states = jax.vmap(env.reset)(jax.random.split(key, episodes))

    def step(carry, _):
      states, returns, lengths, running = carry
      action = act(agent_state, states.obs, None, deterministic=True)
      states, transition = jax.vmap(env.step)(states, action)
      # where, not a product: physics left running after an end may diverge to NaN.
      returns = returns + jnp.where(running > 0, transition.reward, 0.0)
      lengths = lengths + running
      running = running * (1.0 - states.episode_done)
      return (states, returns, lengths, running), None

    zeros = jnp.zeros((episodes,))
    (_, returns, lengths, _), _ = jax.lax.scan(
        step, (states, zeros, zeros, jnp.ones((episodes,))), None, length=env.episode_length)
    return {"eval/return": jnp.mean(returns), "eval/return_std": jnp.std(returns),
            "eval/length": jnp.mean(lengths)}

  return evaluate
