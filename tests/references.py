"""NumPy references (float64) of the agents' networks and a random batch, shared by the
agent, spectral-norm and TD3 tests."""

import math

import jax
import jax.numpy as jnp
import numpy as np

import snac_jax as sj

OBS, ACT = 3, 2


def random_batch(key, size, obs=OBS, act=ACT):
  k = jax.random.split(key, 5)
  return sj.Transition(
    obs=jax.random.normal(k[0], (size, obs)),
    action=jax.random.uniform(k[1], (size, act), minval=-1, maxval=1),
    reward=jax.random.normal(k[2], (size,)),
    next_obs=jax.random.normal(k[3], (size, obs)),
    done=(jax.random.uniform(k[4], (size,)) < 0.5).astype(jnp.float32),
  )


# NumPy reference of one network pass (float64), one power step from the stored u.


def f64(x):
  """`x` as a float64 NumPy array."""
  return np.asarray(x, np.float64)


def ref_layer(x, params, spectral, name):
  w, b = f64(params[name]["kernel"]), f64(params[name]["bias"])
  sn = spectral.get(name)
  if sn is not None:
    u = f64(sn["u"])
    v = u @ w.T
    v /= np.linalg.norm(v)
    u = v @ w
    u /= np.linalg.norm(u)
    w = w / (v @ w @ u.T)[0, 0]
  return x @ w + b


def ref_actor(net, obs, hidden):
  x = obs
  for i in range(hidden + 1):
    x = np.maximum(ref_layer(x, net.params, net.spectral, f"layer{i}"), 0)
  mean = ref_layer(x, net.params, net.spectral, "mean")
  log_std = np.clip(ref_layer(x, net.params, net.spectral, "log_std"), -20, 2)
  return mean, log_std


def ref_critics(net, obs, action, hidden, n_critics):
  qs = []
  for c in range(n_critics):
    params = jax.tree.map(lambda p: p[c], net.params)
    spectral = jax.tree.map(lambda s: s[c], net.spectral)
    x = np.concatenate([obs, action], -1)
    for i in range(hidden + 1):
      x = np.maximum(ref_layer(x, params, spectral, f"layer{i}"), 0)
    qs.append(ref_layer(x, params, spectral, f"layer{hidden + 1}")[:, 0])
  return np.stack(qs)


def ref_sample(mean, log_std, key):
  eps = f64(jax.random.normal(key, mean.shape))
  u = mean + np.exp(log_std) * eps
  log_prob = np.sum(
    -0.5 * eps**2 - log_std - 0.5 * math.log(2 * math.pi) - np.log(1 - np.tanh(u) ** 2), -1
  )
  return np.tanh(u), log_prob
