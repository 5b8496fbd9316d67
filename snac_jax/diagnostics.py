"""Scalar diagnostics: per-layer gradient statistics and σ of normalised layers (in jit),
and one config's own metrics of an agent of several."""

from typing import Any

import jax
import jax.numpy as jnp

from snac_jax import networks
from snac_jax.config import AgentConfig, actor_positions, critic_positions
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
  unnormalised: `own_metrics` keeps each config's own)."""
  return {f"sigma/{network}/{layer}": s for layer, s in sigmas(spectral).items()}


def own_metrics(metrics: Metrics, config: AgentConfig, hidden_layers: int) -> Metrics:
  """`metrics` of a run of `config` in an agent of `hidden_layers` (the deepest of its
  configs', `config.PADDED`) in its own names, without what `config` does not have: the
  hidden layers it passes by, the critics past its `n_critics`, the σ of layers it does
  not normalise, the Lipschitz constant when it normalises none and the α loss when it
  does not tune α (its group's agent reports them for every run where some config of the
  group has them)."""
  actor, critic = actor_positions(config), critic_positions(config)

  def own(name):
    """`name` as `config` alone names it, or None where it has no such metric."""
    if not name.startswith(("grad/", "sigma/")):
      if name == "lipschitz" and not (actor or critic):
        return None
      return None if name == "loss/alpha" and not config.autotune_alpha else name
    kind, network, layer, *rest = name.split("/")
    layer = networks.own_layer(layer, config.hidden_layers, hidden_layers)
    if layer is None:
      return None
    if network.startswith("critic") and int(network.removeprefix("critic")) >= config.n_critics:
      return None
    if kind == "sigma" and networks.position(layer, config.hidden_layers) not in (
      actor if network == "actor" else critic
    ):
      return None
    return "/".join([kind, network, layer, *rest])

  return {name: v for k, v in metrics.items() if (name := own(k)) is not None}
