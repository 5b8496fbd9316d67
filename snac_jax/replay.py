"""Functional, device-resident ring buffer over `Transition` pytrees.

All functions are pure and work under `jax.jit` and `jax.vmap` (one buffer per
seed: `jax.vmap(lambda _: init(...))(jnp.arange(num_seeds))`). Sizes are static
Python ints; the fill level and write position are traced int32 scalars.
"""

import numbers

import jax
import jax.numpy as jnp
from flax import struct

from snac_jax.types import Transition


@struct.dataclass
class ReplayState:
  """Contents and write position of a ring buffer.

  Attributes:
    data: `Transition` of float32 arrays whose leading axis is the capacity.
    insert_pos: int32 slot that the next item is written to.
    size: int32 number of filled slots, at most the capacity.
  """

  data: Transition
  insert_pos: jax.Array
  size: jax.Array

  @property
  def capacity(self) -> int:
    """Number of slots (static); also right for a stack of vmapped buffers."""
    return self.data.reward.shape[-1]


def _check_positive(**sizes) -> None:
  """Raises a one-line ValueError unless every size is a positive int."""
  for name, value in sizes.items():
    if not isinstance(value, numbers.Integral) or value < 1:
      raise ValueError(f"{name} must be a positive int, got {value!r}.")


def init(capacity: int, obs_size: int, action_size: int) -> ReplayState:
  """Creates an empty buffer of float32 zeros.

  Args:
    capacity: number of transitions kept; older ones are overwritten.
    obs_size: length of `obs` and `next_obs`.
    action_size: length of `action`.

  Returns:
    A `ReplayState` with `size == insert_pos == 0`; `reward` and `done` have
    shape `(capacity,)`.

  Example:
    >>> buffer = init(capacity=1000, obs_size=4, action_size=1)
    >>> batch = Transition(obs=jnp.ones((8, 4)), action=jnp.zeros((8, 1)),
    ...                    reward=jnp.arange(8.0), next_obs=jnp.ones((8, 4)),
    ...                    done=jnp.zeros(8))
    >>> buffer = add(buffer, batch)
    >>> int(buffer.size), sample(buffer, jax.random.key(0), batch_size=256).obs.shape
    (8, (256, 4))
  """
  _check_positive(capacity=capacity, obs_size=obs_size, action_size=action_size)
  # One array per field, so that donating the state never donates a buffer
  # twice.
  data = Transition(
    obs=jnp.zeros((capacity, obs_size), jnp.float32),
    action=jnp.zeros((capacity, action_size), jnp.float32),
    reward=jnp.zeros((capacity,), jnp.float32),
    next_obs=jnp.zeros((capacity, obs_size), jnp.float32),
    done=jnp.zeros((capacity,), jnp.float32),
  )
  return ReplayState(
    data=data,
    insert_pos=jnp.zeros((), jnp.int32),
    size=jnp.zeros((), jnp.int32),
  )


def add(state: ReplayState, batch: Transition) -> ReplayState:
  """Writes a batch with leading axis n <= capacity, wrapping around.

  Args:
    state: buffer to write into.
    batch: `Transition` whose leaves share a leading axis of length n.

  Returns:
    The buffer with the n items in slots `insert_pos, ..., insert_pos + n - 1`
    (mod capacity), overwriting the oldest items once full.
  """
  n = batch.reward.shape[0]
  capacity = state.capacity
  if n > capacity:
    raise ValueError(f"Cannot add {n} items to a buffer of capacity {capacity}.")
  slots = (state.insert_pos + jnp.arange(n, dtype=jnp.int32)) % capacity
  data = jax.tree.map(
    lambda buf, x: buf.at[slots].set(x.astype(buf.dtype), unique_indices=True),
    state.data,
    batch,
  )
  return state.replace(
    data=data,
    insert_pos=(state.insert_pos + n) % capacity,
    size=jnp.minimum(state.size + n, capacity),
  )


def _gather(state: ReplayState, key: jax.Array, shape: tuple[int, ...]):
  """Items at uniform random filled slots, with replacement, index `shape`."""
  # An empty buffer yields slot 0 (zeros) rather than an error.
  slots = jax.random.randint(key, shape, 0, jnp.maximum(state.size, 1))
  return jax.tree.map(lambda x: x[slots], state.data)


def sample(state: ReplayState, key: jax.Array, batch_size: int) -> Transition:
  """Samples `batch_size` filled items uniformly, with replacement.

  Args:
    state: buffer to read; should hold at least one item.
    key: rng for the slot indices.
    batch_size: number of items.

  Returns:
    A `Transition` with leading axis `batch_size`.
  """
  _check_positive(batch_size=batch_size)
  return _gather(state, key, (batch_size,))


def sample_many(
  state: ReplayState, key: jax.Array, num_batches: int, batch_size: int
) -> Transition:
  """Samples `num_batches` minibatches at once, e.g. for a scan of updates.

  Args:
    state: buffer to read; should hold at least one item.
    key: rng for the slot indices.
    num_batches: number of minibatches.
    batch_size: items per minibatch.

  Returns:
    A `Transition` with leading axes `(num_batches, batch_size)`.
  """
  _check_positive(num_batches=num_batches, batch_size=batch_size)
  return _gather(state, key, (num_batches, batch_size))


def nbytes(capacity: int, obs_size: int, action_size: int) -> int:
  """Bytes of device memory held by `init(capacity, obs_size, action_size)`."""
  _check_positive(capacity=capacity, obs_size=obs_size, action_size=action_size)
  floats_per_item = 2 * obs_size + action_size + 2
  return 4 * capacity * floats_per_item + 2 * 4
