"""SAC losses against hand-computed numbers."""

import math

import jax
import jax.numpy as jnp
import numpy as np

from snac_jax.losses import sac as losses
from snac_jax.networks import sample_tanh_gaussian


def test_soft_target_twin_min_entropy_and_done_masking():
  reward = jnp.array([1.0, 2.0])
  done = jnp.array([0.0, 1.0])
  next_q = jnp.array([[3.0, 5.0], [4.0, -1.0]])  # critic 0, critic 1
  next_log_prob = jnp.array([0.5, 7.0])
  y = losses.soft_target(reward, done, next_q, next_log_prob, alpha=0.2, gamma=0.9)
  # sample 0: 1 + 0.9 * (min(3, 4) - 0.2 * 0.5) = 3.61; sample 1 terminated: reward alone.
  np.testing.assert_allclose(y, [3.61, 2.0], rtol=1e-6)


def test_soft_target_single_critic_uses_its_own_value():
  y = losses.soft_target(
    jnp.array([0.0]), jnp.array([0.0]), jnp.array([[2.0]]), jnp.array([1.0]), alpha=0.5, gamma=1.0
  )
  np.testing.assert_allclose(y, [1.5])


def test_critic_loss_is_half_mse_summed_over_critics():
  q = jnp.array([[1.0, 3.0], [0.0, 0.0]])
  y = jnp.array([0.0, 1.0])
  # critic 0: ½·mean(1, 4) = 1.25; critic 1: ½·mean(0, 1) = 0.25.
  np.testing.assert_allclose(losses.critic_loss(q, y), 1.5)


def test_actor_loss_uses_min_q_and_entropy_term():
  q = jnp.array([[1.0, 4.0], [2.0, 3.0]])
  log_prob = jnp.array([-1.0, 1.0])
  # mean(0.2·(−1) − 1, 0.2·1 − 3) = mean(−1.2, −2.8) = −2.0
  np.testing.assert_allclose(losses.actor_loss(q, log_prob, 0.2), -2.0, rtol=1e-6)


def test_alpha_loss_and_its_gradient_sign():
  log_prob = jnp.array([-1.0, -3.0])  # entropy 2 > target −1: α must fall
  loss, grad = jax.value_and_grad(losses.alpha_loss)(jnp.log(0.5), log_prob, -1.0)
  np.testing.assert_allclose(loss, -0.5 * (-2.0 - 1.0), rtol=1e-6)
  assert grad > 0


def test_tanh_gaussian_log_prob_matches_change_of_variables():
  mean = jnp.array([[0.3, -1.2], [2.0, 0.0]])
  log_std = jnp.array([[-0.5, 0.1], [0.0, -2.0]])
  key = jax.random.key(4)
  action, log_prob = sample_tanh_gaussian(mean, log_std, key)
  eps = np.asarray(jax.random.normal(key, mean.shape), np.float64)
  std = np.exp(np.asarray(log_std, np.float64))
  u = np.asarray(mean, np.float64) + std * eps
  gauss = -0.5 * ((u - np.asarray(mean)) / std) ** 2 - np.log(std) - 0.5 * math.log(2 * math.pi)
  expected = np.sum(gauss - np.log(1 - np.tanh(u) ** 2), axis=-1)
  np.testing.assert_allclose(action, np.tanh(u), rtol=1e-5)
  np.testing.assert_allclose(log_prob, expected, rtol=1e-4)
