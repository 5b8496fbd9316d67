"""How far apart two pytrees of one structure are (the benchmarks that compare programs)."""

import jax
import jax.numpy as jnp
import numpy as np


def _values(x) -> np.ndarray:
  if jnp.issubdtype(x.dtype, jax.dtypes.prng_key):
    x = jax.random.key_data(x)
  return np.asarray(x)


def difference(a, b) -> dict:
  """The leaves of equal values (every non-empty array), and over the float ones the
  largest absolute difference and the largest relative to its leaf's scale (max |a - b|
  over max |a|, leaf by leaf) with that leaf's path (None where none differs)."""
  if jax.tree.structure(a) != jax.tree.structure(b):
    raise ValueError("the two trees differ in structure")
  pairs = [
    (jax.tree_util.keystr(path), _values(x), _values(y))
    for (path, x), y in zip(jax.tree_util.tree_leaves_with_path(a), jax.tree.leaves(b))
    if np.size(x)
  ]
  floating = lambda x: np.issubdtype(x.dtype, np.floating)
  floats = [(path, x.astype(np.float64), y) for path, x, y in pairs if floating(x)]
  gaps = {path: float(np.abs(x - y).max()) for path, x, y in floats}
  scaled = {path: gaps[path] / float(np.abs(x).max()) for path, x, _ in floats if np.any(x)}
  worst = max(scaled, key=scaled.get, default=None)
  worst = worst if scaled.get(worst) else None  # no leaf differs
  return {
    "leaves": len(pairs),
    "equal": sum(bool(np.array_equal(x, y)) for _, x, y in pairs),
    "max_abs_diff": max(gaps.values(), default=0.0),
    "max_scaled_diff": scaled.get(worst, 0.0),
    "max_scaled_at": worst,
  }
