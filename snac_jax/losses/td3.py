"""TD3's losses (Fujimoto et al., "Addressing Function Approximation Error in Actor-Critic
Methods", ICML 2018) as pure functions of arrays; with one critic and no smoothing they
are DDPG's (Lillicrap et al., "Continuous Control with Deep Reinforcement Learning",
ICLR 2016). The critic loss is SAC's (`losses.sac.critic_loss`): ½ the squared error of
each critic, summed over critics. Critic values come stacked: shape (n_critics, batch).
"""

import jax
import jax.numpy as jnp


def smoothed(action: jax.Array, key: jax.Array, noise: jax.Array, clip: jax.Array) -> jax.Array:
  """Target policy smoothing (TD3 Eq 14): a' + clip(ε, −c, c), ε ~ N(0, σ²), in [-1, 1]."""
  eps = jnp.clip(noise * jax.random.normal(key, action.shape, action.dtype), -clip, clip)
  return jnp.clip(action + eps, -1.0, 1.0)


def target(reward: jax.Array, done: jax.Array, next_q: jax.Array, gamma: jax.Array):
  """Clipped double-Q target (TD3 Eq 10): r + γ(1 − d)·min_i Q̄_i(s', ã); with one critic
  DDPG's r + γ(1 − d)·Q̄(s', μ̄(s')). Gradients stop here."""
  return jax.lax.stop_gradient(reward + gamma * (1.0 - done) * jnp.min(next_q, axis=0))


def actor_loss(q: jax.Array) -> jax.Array:
  """Deterministic policy gradient objective on the first critic: −E[Q_0(s, μ(s))]."""
  return -jnp.mean(q[0])
