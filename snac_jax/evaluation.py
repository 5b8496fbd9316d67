"""Pure deterministic-policy evaluation: fixed-length rollouts from fresh resets."""

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

from snac_jax.envs import EpisodeEnv
from snac_jax.types import Metrics


def make_evaluate(
  env: EpisodeEnv,
  policy: Callable[[Any, jax.Array], jax.Array],
  episodes: int,
  per_episode: bool = False,
) -> Callable:
  """Returns `evaluate(actors, keys) -> {"eval/return", "eval/return_std", "eval/length"}`
  (and with `per_episode`, "eval/returns": each episode's return).

  Every run (one per key) plays `episodes` episodes side by side, each of at most
  `env.episode_length` steps; rewards after an episode's first end (termination or time
  limit) are not counted, and the rollout stops once every episode of every run has
  ended. The environment steps of all runs are batched together.

  Args:
    env: built with `auto_reset=False`.
    policy: `policy(actors, obs) -> action` for obs of shape (runs, episodes, obs_size),
      e.g. the mean action of each run's actor (`actors`: the runs' agent states, or a
      stacked `snac_jax.policy.Policy`).
    episodes: episodes per run.
    per_episode: also return each episode's return, of shape (runs, episodes).

  Returns:
    `evaluate(actors, keys)`, whose metrics have one entry per key (run).
  """
  if env.auto_reset:
    raise ValueError("evaluation needs an env built with auto_reset=False")

  def evaluate(actors, keys) -> Metrics:
    states = jax.vmap(lambda k: jax.vmap(env.reset)(jax.random.split(k, episodes)))(keys)

    def step(carry):
      t, states, returns, lengths, running = carry
      states, transition = env.step_batch(states, policy(actors, states.obs))
      # where, not a product: physics left running after an end may diverge to NaN.
      returns = returns + jnp.where(running > 0, transition.reward, 0.0)
      lengths = lengths + running
      running = running * (1.0 - states.episode_done)
      return t + 1, states, returns, lengths, running

    def any_running(carry):  # stop once every episode has ended (or at the time limit)
      t, *_, running = carry
      return (t < env.episode_length) & jnp.any(running > 0)

    zeros = jnp.zeros(keys.shape[:1] + (episodes,))
    _, _, returns, lengths, _ = jax.lax.while_loop(
      any_running, step, (jnp.zeros((), jnp.int32), states, zeros, zeros, jnp.ones_like(zeros))
    )
    metrics = {
      "eval/return": jnp.mean(returns, -1),
      "eval/return_std": jnp.std(returns, -1),
      "eval/length": jnp.mean(lengths, -1),
    }
    return metrics | {"eval/returns": returns} if per_episode else metrics

  return evaluate
