"""Linear layers whose spectral normalisation is per-run data, and the σ readout.

The power step is `flax.linen.SpectralNorm`'s (one step from the stored u, gradients
through σ(W) but not through u and v; `tests/test_spectral.py` checks u, σ, output and
gradient against it), written here so that whether a layer divides by σ is an array
(`normalise`), not a Python branch: runs that normalise a layer and runs that do not share
one parameter structure and one compiled update.
"""

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

_EPS = 1e-12  # flax's SpectralNorm epsilon


def _l2_normalize(x: jax.Array) -> jax.Array:
  return x * jax.lax.rsqrt(jnp.sum(jnp.square(x)) + _EPS)


def power_step(kernel: jax.Array, u: jax.Array, steps: int = 1) -> tuple[jax.Array, jax.Array]:
  """Power-iteration steps from u (1, out) on kernel (in, out): (new u, σ estimate).

  No gradient flows through u or v; σ = v W uᵀ carries W's gradient.
  """
  for _ in range(steps):
    v = _l2_normalize(u @ kernel.T)
    u = _l2_normalize(v @ kernel)
  u, v = jax.lax.stop_gradient(u), jax.lax.stop_gradient(v)
  return u, (v @ kernel @ u.T)[0, 0]


class Linear(nn.Module):
  """Dense layer (Xavier-uniform kernel, zero bias) that uses c·W/σ(W) where `normalise`
  is true (c = `lipschitz`, 1 in the paper), W otherwise.

  With `may_normalise` it keeps the power-iteration state `u` (drawn N(0, I)) and the last
  `sigma` in `batch_stats` and takes `power_steps` power steps per call; with
  `update_stats` the new u and σ are kept. Without `may_normalise` it is a plain dense
  layer.
  """

  features: int
  may_normalise: bool = False
  power_steps: int = 1

  @nn.compact
  def __call__(
    self, x: jax.Array, normalise: jax.Array, lipschitz: jax.Array = 1.0, *, update_stats: bool
  ) -> jax.Array:
    kernel = self.param("kernel", nn.initializers.xavier_uniform(), (x.shape[-1], self.features))
    bias = self.param("bias", nn.initializers.zeros_init(), (self.features,))
    if self.may_normalise:
      u = self.variable(
        "batch_stats",
        "u",
        jax.random.normal,
        self.make_rng("params") if self.is_initializing() else None,
        (1, self.features),
      )
      sigma = self.variable("batch_stats", "sigma", jnp.ones, ())
      new_u, new_sigma = power_step(kernel, u.value, self.power_steps)
      if update_stats and not self.is_initializing():
        u.value, sigma.value = new_u, new_sigma
      sigma_safe = jnp.where(new_sigma != 0, new_sigma, 1)
      kernel = jnp.where(normalise, kernel / sigma_safe * lipschitz, kernel)  # exact for c = 1
    return x @ kernel + bias


def sigmas(spectral: Any) -> dict[str, jax.Array]:
  """σ estimate of every layer of one network that keeps one, keyed by layer name."""
  return {layer: jnp.asarray(value["sigma"]) for layer, value in spectral.items()}
