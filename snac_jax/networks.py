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
  # int: the hidden layers this run uses, where the configs of its agent differ in depth
  # (the trunk holds the most and passes h past the rest); None, and no leaf, where not.
  depth: jax.Array | None = None


class _Trunk(nn.Module):
  """Input layer and hidden layers, ReLU after each; shared by actors and critic.

  `sn_positions` are the linear-layer positions that may be normalised (they keep power
  iteration state); the `normalised` argument says, per position, which are, and
  `lipschitz` is their constant c. With `depth` (traced) hidden layers past it pass their
  input through unchanged (a select, so their parameters get zero gradient).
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

  def trunk(self, x, normalised, lipschitz, update_stats, depth):
    for i in range(self.hidden_layers + 1):
      h = nn.relu(self.layer(x, i, self.width, f"layer{i}", normalised, lipschitz, update_stats))
      x = h if depth is None or i == 0 else jnp.where(i <= depth, h, x)
    return x


class Actor(_Trunk):
  """Gaussian policy before squashing: returns (mean, clipped log std)."""

  action_size: int = 1
  log_std_min: float = -20.0
  log_std_max: float = 2.0

  @nn.compact
  def __call__(self, obs, normalised, lipschitz=1.0, *, update_stats: bool, depth=None):
    x = self.trunk(obs, normalised, lipschitz, update_stats, depth)
    out = self.hidden_layers + 1
    mean = self.layer(x, out, self.action_size, "mean", normalised, lipschitz, update_stats)
    log_std = self.layer(x, out, self.action_size, "log_std", normalised, lipschitz, update_stats)
    return mean, jnp.clip(log_std, self.log_std_min, self.log_std_max)


class DeterministicActor(_Trunk):
  """Deterministic policy μ(s) = tanh(mean head), actions in [-1, 1]."""

  action_size: int = 1

  @nn.compact
  def __call__(self, obs, normalised, lipschitz=1.0, *, update_stats: bool, depth=None):
    x = self.trunk(obs, normalised, lipschitz, update_stats, depth)
    out = self.hidden_layers + 1
    return jnp.tanh(
      self.layer(x, out, self.action_size, "mean", normalised, lipschitz, update_stats)
    )


class Critic(_Trunk):
  """Q(s, a) of one critic: returns shape `obs.shape[:-1]`."""

  @nn.compact
  def __call__(self, obs, action, normalised, lipschitz=1.0, *, update_stats: bool, depth=None):
    inputs = jnp.concatenate([obs, action], axis=-1)
    x = self.trunk(inputs, normalised, lipschitz, update_stats, depth)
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
    return module.apply(variables, *args, update_stats=False, depth=net.depth), net
  out, new = module.apply(
    variables, *args, update_stats=True, depth=net.depth, mutable=["batch_stats"]
  )
  return out, net.replace(spectral=new.get("batch_stats", net.spectral))


def position(name: str, hidden_layers: int) -> int:
  """The linear-layer position of layer `name` of a network of `hidden_layers` hidden
  layers: `layer{i}` is i, the actor's heads (mean, log_std) are its output layer's."""
  return int(name.removeprefix("layer")) if name.startswith("layer") else hidden_layers + 1


def own_layer(name: str, depth: int, hidden_layers: int) -> str | None:
  """The name in a network of `depth` hidden layers of layer `name` of one of
  `hidden_layers` that holds it (None: a hidden layer it passes by); the output layer
  `layer{hidden_layers+1}` is its `layer{depth+1}`, the heads keep their names."""
  if not name.startswith("layer"):
    return name
  i = int(name.removeprefix("layer"))
  if i <= depth:
    return name
  return f"layer{depth + 1}" if i == hidden_layers + 1 else None


def pad(own: NetState, deeper: NetState, depth: int) -> NetState:
  """The network `own` (of `depth` hidden layers) in the shape of `deeper`, whose
  `normalised` it takes (in `deeper`'s positions), with `deeper`'s own arrays for the
  hidden layers it passes by."""
  hidden_layers = deeper.normalised.shape[-1] - 2
  place = lambda tree, mine: {
    name: mine[own_layer(name, depth, hidden_layers)]
    if own_layer(name, depth, hidden_layers) in mine
    else value
    for name, value in tree.items()
  }
  return deeper.replace(
    params=place(deeper.params, own.params),
    spectral=place(deeper.spectral, own.spectral),
    depth=jnp.asarray(depth, jnp.int32),
  )


def unpad(net: NetState, depth: int) -> NetState:
  """The network of `depth` hidden layers that `net` (a deeper trunk's, not stacked)
  holds: the inverse of `pad`."""
  hidden_layers = net.normalised.shape[-1] - 2
  keep = lambda tree: {
    own_layer(name, depth, hidden_layers): value
    for name, value in tree.items()
    if own_layer(name, depth, hidden_layers) is not None
  }
  normalised = jnp.concatenate([net.normalised[: depth + 1], net.normalised[hidden_layers + 1 :]])
  return NetState(keep(net.params), keep(net.spectral), normalised)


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
