"""Linear layers with optional `flax.linen.SpectralNorm`, and the σ readout."""

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

_PREFIX = "sn_"


def linear(x: jax.Array, features: int, name: str, *, normalised: bool, update_stats: bool,
           power_steps: int = 1) -> jax.Array:
  """Dense layer `name`; with `normalised`, W/σ(W) by power iteration (u in `batch_stats`).

  Must be called inside a compact module. Parameters live at `params/<name>` either
  way; the power-iteration state at `batch_stats/sn_<name>/<name>/kernel/{u,sigma}`.
  """
  dense = nn.Dense(features, name=name, kernel_init=nn.initializers.xavier_uniform())
  if not normalised:
    return dense(x)
  return nn.SpectralNorm(dense, n_steps=power_steps, name=_PREFIX + name)(
      x, update_stats=update_stats)


def sigmas(spectral: Any) -> dict[str, jax.Array]:
  """σ estimate of every normalised layer of one network, keyed by layer name."""
  return {key[len(_PREFIX):]: jnp.asarray(value[f"{key[len(_PREFIX):]}/kernel/sigma"])
          for key, value in spectral.items()}
