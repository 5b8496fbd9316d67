"""In-jit scalar diagnostics: per-layer gradient statistics and σ of normalised layers."""

from typing import Any

import jax
import jax.numpy as jnp

from snac_jax.spectral import sigmas
from snac_jax.types import Metrics


def gradient_stats(grads: Any, network: str) -> Metrics:
  """`grad/<network>/<layer>/{mean,norm}` over each layer's kernel and bias together."""
  metrics = {}
  for layer, leaves in grads.items():
    flat = jnp.concatenate([jnp.ravel(x) for x in jax.tree.leaves(leaves)])
    metrics[f"grad/{network}/{layer}/mean"] = jnp.mean(flat)
    metrics[f"grad/{network}/{layer}/norm"] = jnp.linalg.norm(flat)
  return metrics


def sigma_stats(spectral: Any, network: str) -> Metrics:
  """`sigma/<network>/<layer>`: the power-iteration σ of each layer that keeps power-
  iteration state (in an agent of several configs, also those a config leaves
  unnormalised: `trainer.own_metrics` keeps each config's own)."""
  return {f"sigma/{network}/{layer}": s for layer, s in sigmas(spectral).items()}
