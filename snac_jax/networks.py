"""Actor and critic MLPs, counted as in the paper, and the tanh-Gaussian policy.

Each network has `hidden_layers + 2` linear layers: `layer0` (input), `layer1 ...
layerH` (hidden), then the output: `layer{H+1}` for a critic, the `mean` and `log_std`
heads for SAC's actor (one position, so index -1 normalises both heads), the `mean` head
alone for the deterministic actor of TD3 and DDPG.
"""

import math
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct

from snac_jax.spectral import Linear


@struct.dataclass
class NetState:
  """One network's (or a stack of networks') parameters and spectral-norm state."""

  params: Any
  spectral: Any  # the `batch_stats` collection: u and σ per layer that keeps them; {} if none
  normalised: jax.Array  # bool per linear-layer position: which layers use c·W/σ(W)


class _Trunk(nn.Module):
  """Input layer and hidden layers, ReLU after each; shared by actors and critic.

  `sn_positions` are the linear-layer positions that may be normalised (they keep power
  iteration state); the `normalised` argument says, per position, which are, and
  `lipschitz` is their constant c.
  """

  hidden_layers: int
  width: int
  sn_positions: frozenset[int]
  power_steps: int = 1

  def layer(self, x, position, features, name, normalised, lipschitz, update_stats):
    return Linear(
      features,
      may_normalise=position in self.sn_positions,
      power_steps=self.power_steps,
      name=name,
    )(x, normalised[position], lipschitz, update_stats=update_stats)

  def trunk(self, x, normalised, lipschitz, update_stats):
    for i in range(self.hidden_layers + 1):
      x = nn.relu(self.layer(x, i, self.width, f"layer{i}", normalised, lipschitz, update_stats))
    return x


class Actor(_Trunk):
  """Gaussian policy before squashing: returns (mean, clipped log std)."""

  action_size: int = 1
  log_std_min: float = -20.0
  log_std_max: float = 2.0

  @nn.compact
  def __call__(self, obs, normalised, lipschitz=1.0, *, update_stats: bool):
    x = self.trunk(obs, normalised, lipschitz, update_stats)
    out = self.hidden_layers + 1
    mean = self.layer(x, out, self.action_size, "mean", normalised, lipschitz, update_stats)
    log_std = self.layer(x, out, self.action_size, "log_std", normalised, lipschitz, update_stats)
    return mean, jnp.clip(log_std, self.log_std_min, self.log_std_max)


class DeterministicActor(_Trunk):
  """Deterministic policy μ(s) = tanh(mean head), actions in [-1, 1]."""

  action_size: int = 1

  @nn.compact
  def __call__(self, obs, normalised, lipschitz=1.0, *, update_stats: bool):
    x = self.trunk(obs, normalised, lipschitz, update_stats)
    out = self.hidden_layers + 1
    return jnp.tanh(
      self.layer(x, out, self.action_size, "mean", normalised, lipschitz, update_stats)
    )


class Critic(_Trunk):
  """Q(s, a) of one critic: returns shape `obs.shape[:-1]`."""

  @nn.compact
  def __call__(self, obs, action, normalised, lipschitz=1.0, *, update_stats: bool):
    x = self.trunk(jnp.concatenate([obs, action], axis=-1), normalised, lipschitz, update_stats)
    out = self.hidden_layers + 1
    return self.layer(x, out, 1, f"layer{out}", normalised, lipschitz, update_stats)[..., 0]


def init(module: _Trunk, key: jax.Array, normalised: jax.Array, *inputs) -> NetState:
  """Initial parameters (the initialisers' raw draws, never W/σ) and power-iteration state
  (u ~ N(0, I), σ = 1); `normalised` (bool per linear-layer position) is kept with them."""
  variables = module.init(key, *inputs, normalised, update_stats=False)
  return NetState(
    params=variables["params"],
    spectral=variables.get("batch_stats", {}),
    normalised=jnp.asarray(normalised, bool),
  )


def apply(module: nn.Module, net: NetState, *inputs, update_stats: bool, lipschitz=1.0):
  """Runs `module` with Lipschitz constant `lipschitz` on its normalised layers; with
  `update_stats`, one power step whose vectors are kept.

  Returns:
    (output, net) where net carries the new vectors (unchanged if not `update_stats`).
  """
  variables = {"params": net.params, "batch_stats": net.spectral}
  args = (*inputs, net.normalised, lipschitz)
  if not update_stats:
    return module.apply(variables, *args, update_stats=False), net
  out, new = module.apply(variables, *args, update_stats=True, mutable=["batch_stats"])
  return out, net.replace(spectral=new.get("batch_stats", net.spectral))


def sample_tanh_gaussian(mean: jax.Array, log_std: jax.Array, key: jax.Array):
  """a = tanh(mean + std·ε) and log π(a|s), with the change-of-variables correction.

  log(1 − tanh(u)²) is computed as 2(log 2 − u − softplus(−2u)) for stability
  (Haarnoja et al. 2018, Appendix C).
  """
  eps = jax.random.normal(key, mean.shape, mean.dtype)
  u = mean + jnp.exp(log_std) * eps
  log_gauss = -0.5 * jnp.square(eps) - log_std - 0.5 * math.log(2 * math.pi)
  log_jacobian = 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))
  return jnp.tanh(u), jnp.sum(log_gauss - log_jacobian, axis=-1)
