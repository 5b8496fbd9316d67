"""Evaluation: masked returns equal a plain step-by-step rollout, early stop included."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from snac_jax import envs
from snac_jax.evaluation import make_evaluate


def reference(env, policy, key, episodes):
  """Each episode stepped alone in Python until its first end: (returns, lengths)."""
  returns, lengths = [], []
  for k in jax.random.split(key, episodes):
    state, total, length = env.reset(k), 0.0, 0
    for _ in range(env.episode_length):
      state, transition = env.step(state, policy(state.obs))
      total, length = total + float(transition.reward), length + 1
      if float(state.episode_done):
        break
    returns.append(total)
    lengths.append(length)
  return np.asarray(returns), np.asarray(lengths)


@pytest.mark.slow
@pytest.mark.parametrize("gain", [0.0, 3.0])  # 3.0 pushes the pole over: early ends
def test_evaluate_equals_step_by_step_rollouts(gain):
  env = envs.make_env("inverted_pendulum", episode_length=60, auto_reset=False)
  # A linear policy per run: run r uses gain * (r + 1) on the observation's sum.
  policy = lambda gains, obs: jnp.clip(
    gains[:, None, None] * jnp.sum(obs, -1, keepdims=True), -1, 1
  )
  gains = jnp.asarray([gain, 2 * gain])
  evaluate = jax.jit(make_evaluate(env, policy, episodes=3))
  keys = jax.random.split(jax.random.key(0), 2)
  out = evaluate(gains, keys)
  for r in range(2):
    ret, length = reference(
      env, lambda o: policy(gains[r : r + 1], o[None, None])[0, 0], keys[r], 3
    )
    np.testing.assert_allclose(out["eval/return"][r], ret.mean(), rtol=1e-5)
    np.testing.assert_allclose(out["eval/return_std"][r], ret.std(), rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(out["eval/length"][r], length.mean())
    if gain:
      assert length.max() < 60  # every episode ended early: the rollout stopped there


def test_evaluation_needs_an_env_without_auto_reset():
  with pytest.raises(ValueError, match="auto_reset=False"):
    make_evaluate(envs.make_env("inverted_pendulum"), lambda p, o: o[..., :1], 2)
