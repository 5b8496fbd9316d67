"""In-jit diagnostics: gradient mean and norm per layer, σ per normalised layer."""

import jax.numpy as jnp
import numpy as np

from snac_jax import diagnostics


def test_gradient_stats_are_over_kernel_and_bias_together():
  grads = {
    "layer0": {"kernel": jnp.asarray([[1.0, -3.0], [2.0, 0.0]]), "bias": jnp.asarray([4.0, 0.0])},
    "mean": {"kernel": jnp.asarray([[0.5], [0.5]]), "bias": jnp.asarray([-1.0])},
  }
  metrics = diagnostics.gradient_stats(grads, "actor")
  assert set(metrics) == {
    f"grad/actor/{l}/{s}" for l in ("layer0", "mean") for s in ("mean", "norm")
  }
  values = np.asarray([1.0, -3.0, 2.0, 0.0, 4.0, 0.0])
  np.testing.assert_allclose(metrics["grad/actor/layer0/mean"], values.mean())
  np.testing.assert_allclose(metrics["grad/actor/layer0/norm"], np.linalg.norm(values))
  np.testing.assert_allclose(metrics["grad/actor/mean/mean"], 0.0)
  np.testing.assert_allclose(metrics["grad/actor/mean/norm"], np.sqrt(1.5))


def test_sigma_stats_name_each_layer_that_keeps_sigma():
  spectral = {
    "layer1": {"u": jnp.ones((1, 3)), "sigma": jnp.asarray(1.7)},
    "layer3": {"u": jnp.ones((1, 1)), "sigma": jnp.asarray(0.4)},
  }
  metrics = diagnostics.sigma_stats(spectral, "critic1")
  assert metrics.keys() == {"sigma/critic1/layer1", "sigma/critic1/layer3"}
  np.testing.assert_allclose(metrics["sigma/critic1/layer1"], 1.7)
  assert diagnostics.sigma_stats({}, "actor") == {}
