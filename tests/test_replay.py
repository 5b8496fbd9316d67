"""Tests for snac_jax.replay."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from snac_jax import replay
from snac_jax.types import Transition

OBS, ACT = 3, 2


def _items(values):
  """Transitions whose every field encodes the float id in `values`."""
  v = jnp.asarray(values, jnp.float32)
  return Transition(
    obs=jnp.stack([v] * OBS, axis=-1),
    action=jnp.stack([-v] * ACT, axis=-1),
    reward=v + 0.5,
    next_obs=jnp.stack([v + 100.0] * OBS, axis=-1),
    done=v % 2,
  )


def _assert_consistent(batch):
  """Every sampled item's fields come from one stored item."""
  ids = np.asarray(batch.obs[..., 0])
  np.testing.assert_array_equal(batch.obs, np.stack([ids] * OBS, -1))
  np.testing.assert_array_equal(batch.action, -np.stack([ids] * ACT, -1))
  np.testing.assert_array_equal(batch.reward, ids + 0.5)
  np.testing.assert_array_equal(batch.next_obs, np.stack([ids + 100] * OBS, -1))
  np.testing.assert_array_equal(batch.done, ids % 2)
  return ids


def test_init_shapes_and_dtypes():
  state = replay.init(7, OBS, ACT)
  assert state.data.obs.shape == (7, OBS)
  assert state.data.next_obs.shape == (7, OBS)
  assert state.data.action.shape == (7, ACT)
  assert state.data.reward.shape == (7,)
  assert state.data.done.shape == (7,)
  assert all(x.dtype == jnp.float32 for x in jax.tree.leaves(state.data))
  assert state.size.dtype == jnp.int32 and state.insert_pos.dtype == jnp.int32
  assert int(state.size) == 0 and int(state.insert_pos) == 0
  assert state.capacity == 7


def test_add_wraps_around_and_saturates():
  add = jax.jit(replay.add)
  state = replay.init(5, OBS, ACT)
  state = add(state, _items([1, 2, 3]))
  assert int(state.size) == 3 and int(state.insert_pos) == 3
  np.testing.assert_array_equal(state.data.reward, [1.5, 2.5, 3.5, 0, 0])
  # Items 4..7: 4, 5 fill slots 3, 4; 6, 7 overwrite the oldest, slots 0, 1.
  state = add(state, _items([4, 5, 6, 7]))
  assert int(state.size) == 5 and int(state.insert_pos) == 2
  np.testing.assert_array_equal(state.data.obs[:, 0], [6, 7, 3, 4, 5])
  np.testing.assert_array_equal(state.data.next_obs[:, 0], [106, 107, 103, 104, 105])
  np.testing.assert_array_equal(state.data.action[:, 1], [-6, -7, -3, -4, -5])
  np.testing.assert_array_equal(state.data.done, [0, 1, 1, 0, 1])
  # A full-capacity add from a non-zero position keeps exactly the newest 5.
  state = add(state, _items([10, 11, 12, 13, 14]))
  assert int(state.size) == 5 and int(state.insert_pos) == 2
  np.testing.assert_array_equal(state.data.obs[:, 0], [13, 14, 10, 11, 12])


def test_add_matches_reference_over_many_adds():
  capacity, rng = 6, np.random.default_rng(0)
  add = jax.jit(replay.add)
  state, history = replay.init(capacity, OBS, ACT), []
  for n in [1, 4, 6, 2, 5, 3, 1]:
    values = rng.integers(0, 1000, n)
    state = add(state, _items(values))
    history.extend(values)
    # Reference: item i of the whole history lives in slot i % capacity.
    expected = np.zeros(capacity)
    for i, v in enumerate(history[-capacity:], max(0, len(history) - capacity)):
      expected[i % capacity] = v
    np.testing.assert_array_equal(state.data.obs[:, 0], expected)
    assert int(state.size) == min(len(history), capacity)
    assert int(state.insert_pos) == len(history) % capacity


def test_sample_returns_only_filled_items():
  state = replay.init(100, OBS, ACT)
  state = replay.add(state, _items([7, 8, 9]))  # slots 3..99 stay zero
  batch = jax.jit(replay.sample, static_argnums=2)(state, jax.random.key(0), 512)
  assert batch.obs.shape == (512, OBS) and batch.reward.shape == (512,)
  ids = _assert_consistent(batch)
  assert set(ids.tolist()) == {7.0, 8.0, 9.0}  # all three, nothing else


def test_sample_many_shapes_and_contents():
  state = replay.add(replay.init(50, OBS, ACT), _items(np.arange(1, 21)))
  sample_many = jax.jit(replay.sample_many, static_argnums=(2, 3))
  batches = sample_many(state, jax.random.key(1), 4, 64)
  assert batches.obs.shape == (4, 64, OBS)
  assert batches.action.shape == (4, 64, ACT)
  assert batches.reward.shape == (4, 64) and batches.done.shape == (4, 64)
  ids = _assert_consistent(batches)
  assert set(ids.ravel().tolist()) <= set(range(1, 21))
  assert not np.array_equal(ids[0], ids[1])  # independent minibatches
  # Roughly uniform over the 20 filled slots: 256 draws, 12.8 expected each.
  counts = np.bincount(ids.ravel().astype(int), minlength=21)[1:]
  assert counts.min() >= 2 and counts.max() <= 30


def test_vmap_over_two_buffers():
  init = jax.vmap(lambda _: replay.init(4, OBS, ACT))
  state = init(jnp.arange(2))
  assert state.data.obs.shape == (2, 4, OBS) and state.capacity == 4
  batches = jax.tree.map(lambda a, b: jnp.stack([a, b]), _items([1, 2, 3]), _items([11, 12, 13]))
  add = jax.jit(jax.vmap(replay.add))
  state = add(add(state, batches), batches)  # 6 items each into 4 slots
  np.testing.assert_array_equal(state.size, [4, 4])
  np.testing.assert_array_equal(state.insert_pos, [2, 2])
  np.testing.assert_array_equal(state.data.obs[0, :, 0], [2, 3, 3, 1])
  np.testing.assert_array_equal(state.data.obs[1, :, 0], [12, 13, 13, 11])
  keys = jax.random.split(jax.random.key(0), 2)
  batch = jax.jit(jax.vmap(lambda s, k: replay.sample(s, k, 32)))(state, keys)
  assert batch.obs.shape == (2, 32, OBS)
  ids = _assert_consistent(batch)
  assert set(ids[0].tolist()) <= {1, 2, 3} and set(ids[1].tolist()) <= {11, 12, 13}


@pytest.mark.parametrize("sizes", [(7, 3, 2), (1000, 244, 17), (1, 1, 1)])
def test_nbytes_matches_arrays(sizes):
  state = replay.init(*sizes)
  assert replay.nbytes(*sizes) == sum(x.nbytes for x in jax.tree.leaves(state))


@pytest.mark.parametrize("sizes", [(0, 3, 2), (5, -1, 2), (5, 3, 0), (2.5, 3, 2)])
def test_bad_sizes_raise(sizes):
  with pytest.raises(ValueError, match="must be a positive int"):
    replay.init(*sizes)
  with pytest.raises(ValueError, match="must be a positive int"):
    replay.nbytes(*sizes)


def test_bad_batch_sizes_raise():
  state = replay.add(replay.init(4, OBS, ACT), _items([1]))
  key = jax.random.key(0)
  with pytest.raises(ValueError, match="batch_size"):
    replay.sample(state, key, 0)
  with pytest.raises(ValueError, match="num_batches"):
    replay.sample_many(state, key, 0, 8)
  with pytest.raises(ValueError, match="batch_size"):
    replay.sample_many(state, key, 2, -1)
  with pytest.raises(ValueError, match="capacity 4"):
    replay.add(state, _items([1, 2, 3, 4, 5]))
