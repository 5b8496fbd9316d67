"""Soft Actor-Critic losses as pure functions of arrays.

Equation numbers are those of the SNAC paper ("Variance Reduction in Off-Policy Deep
Reinforcement Learning using Spectral Normalization", Section 2.1), which restates SAC's
(Haarnoja et al., "Soft Actor-Critic: Off-Policy Maximum Entropy Deep Reinforcement
Learning with a Stochastic Actor", ICML 2018); the temperature loss is Eq 18 of Haarnoja
et al., "Soft Actor-Critic Algorithms and Applications", arXiv:1812.05905. Critic values
come stacked over critics: shape (n_critics, batch).
"""

import jax
import jax.numpy as jnp


def soft_target(
  reward: jax.Array,
  done: jax.Array,
  next_q: jax.Array,
  next_log_prob: jax.Array,
  alpha: jax.Array,
  gamma: float,
) -> jax.Array:
  """The regression target of the SNAC paper's Eq 7:
  r + γ(1 − d)·(min_i Q̄_i(s', a') − α log π(a'|s')).

  With one critic the min is that critic's own value (SNAC_One). Gradients stop here.
  """
  soft_value = jnp.min(next_q, axis=0) - alpha * next_log_prob
  return jax.lax.stop_gradient(reward + gamma * (1.0 - done) * soft_value)


def critic_loss(q: jax.Array, target: jax.Array) -> jax.Array:
  """The SNAC paper's Eq 7: J_Q = E[½(Q(s, a) − y)²] for each critic, summed over critics."""
  return 0.5 * jnp.sum(jnp.mean(jnp.square(q - target), axis=-1))


def actor_loss(q: jax.Array, log_prob: jax.Array, alpha: jax.Array) -> jax.Array:
  """The SNAC paper's Eq 8 up to a constant, with the reparameterised action:
  E[α log π(a|s) − min_i Q_i(s, a)]."""
  return jnp.mean(alpha * log_prob - jnp.min(q, axis=0))


def alpha_loss(log_alpha: jax.Array, log_prob: jax.Array, target_entropy: float) -> jax.Array:
  """Temperature loss, Eq 18 of arXiv:1812.05905: E[−α (log π(a|s) + H̄)]."""
  return -jnp.exp(log_alpha) * jnp.mean(jax.lax.stop_gradient(log_prob) + target_entropy)
