"""The compact replay buffer against a reference that stores every next_obs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from snac_jax import replay
from snac_jax.types import Transition

OBS, ACT = 3, 2


def episodes(n_envs, adds, episode_length, seed=0):
  """`adds` steps of `n_envs` environments whose observations are unique ids: a list of
  (Transition with leading axis n_envs, truncated). Episodes end by termination at random
  and by truncation at the time limit; at an end next_obs is the final observation
  (−id) and the next transition starts from a fresh one."""
  rng = np.random.default_rng(seed)
  obs = np.arange(n_envs, dtype=np.float32) + 1.0
  length = np.zeros(n_envs, int)
  next_id = n_envs + 1.0
  out = []
  for _ in range(adds):
    length += 1
    terminated = rng.random(n_envs) < 0.15
    truncated = (length >= episode_length) & ~terminated
    ended = terminated | truncated
    following = np.empty(n_envs, np.float32)
    for e in range(n_envs):
      following[e] = next_id
      next_id += 1
    true_next = np.where(ended, -following, following)  # the final observation at an end
    batch = Transition(
      obs=np.repeat(obs[:, None], OBS, 1),
      action=np.repeat(-obs[:, None], ACT, 1),
      reward=obs + 0.5,
      next_obs=np.repeat(true_next[:, None], OBS, 1),
      done=terminated.astype(np.float32),
    )
    out.append((batch, truncated.astype(np.float32)))
    obs = following  # after an end: the fresh episode's first observation
    length = np.where(ended, 0, length)
  return out


def reference(steps, capacity):
  """What a buffer that keeps next_obs holds: (row -> transition) and the insert row."""
  rows, pos = {}, 0
  for batch, _ in steps:
    for e in range(batch.reward.shape[0]):
      rows[pos] = jax.tree.map(lambda x, e=e: np.asarray(x[e]), batch)
      pos = (pos + 1) % capacity
  return rows


def filled(steps, capacity, n_envs, episode_length):
  state = replay.init(capacity, OBS, ACT, rows_per_add=n_envs, episode_length=episode_length)
  add = jax.jit(replay.add)
  for batch, truncated in steps:
    state = add(state, jax.tree.map(jnp.asarray, batch), jnp.asarray(truncated))
  return state


def expected_next(ref, row, capacity, n_envs, newest):
  """The reference next_obs, except at a termination of an older row: the following row's
  observation (the next episode's first), which the compact buffer returns instead."""
  item = ref[row]
  if item.done and not newest:
    return ref[(row + n_envs) % capacity].obs
  return item.next_obs


@pytest.mark.parametrize(
  "capacity, n_envs, adds", [(10, 3, 2), (10, 3, 17), (12, 4, 40), (5, 5, 9), (7, 1, 30)]
)
def test_holds_the_reference_transitions_across_ends_truncations_and_wrap_around(
  capacity, n_envs, adds
):
  episode_length = 4
  steps = episodes(n_envs, adds, episode_length)
  state = filled(steps, capacity, n_envs, episode_length)
  ref = reference(steps, capacity)
  total = n_envs * adds
  assert int(state.size) == min(total, capacity)
  assert int(state.insert_pos) == total % capacity
  stored = replay.transitions(state)
  order = [(total - min(total, capacity) + k) % capacity for k in range(min(total, capacity))]
  newest = set(order[-n_envs:])
  for k, row in enumerate(order):
    got = jax.tree.map(lambda x, k=k: np.asarray(x[k]), stored)
    want = ref[row]
    for field in ("obs", "action", "reward", "done"):
      np.testing.assert_array_equal(getattr(got, field), getattr(want, field), err_msg=field)
    np.testing.assert_array_equal(
      got.next_obs, expected_next(ref, row, capacity, n_envs, row in newest), err_msg=str(row)
    )
  if adds > 2 * episode_length:  # the long cases cover both kinds of end
    assert any(float(t.sum()) for _, t in steps) and any(float(b.done.sum()) for b, _ in steps)


def test_sample_draws_the_rows_the_reference_draws():
  capacity, n_envs, length = 20, 4, 5
  steps = episodes(n_envs, 13, length, seed=3)  # 52 transitions into 20 rows
  state = filled(steps, capacity, n_envs, length)
  ref = reference(steps, capacity)
  key = jax.random.key(7)
  batch = jax.jit(replay.sample_many, static_argnums=(2, 3))(state, key, 3, 64)
  rows = np.asarray(jax.random.randint(key, (3, 64), 0, capacity))
  newest = {(int(state.insert_pos) - 1 - k) % capacity for k in range(n_envs)}
  for index in np.ndindex(rows.shape):
    row = int(rows[index])
    np.testing.assert_array_equal(batch.obs[index], ref[row].obs)
    np.testing.assert_array_equal(batch.reward[index], ref[row].reward)
    np.testing.assert_array_equal(
      batch.next_obs[index], expected_next(ref, row, capacity, n_envs, row in newest)
    )


def test_bootstrapped_targets_equal_the_reference_buffers():
  """What a loss reads: r + γ(1 − d)·f(next_obs) is the same as with the true next_obs."""
  capacity, n_envs, length = 16, 4, 3
  steps = episodes(n_envs, 11, length, seed=1)
  stored = replay.transitions(filled(steps, capacity, n_envs, length))
  ref = reference(steps, capacity)
  total = n_envs * 11
  order = [(total - capacity + k) % capacity for k in range(capacity)]
  value = lambda next_obs: np.sin(next_obs).sum(-1)  # any function of the next observation
  target = lambda r, d, nxt: r + 0.99 * (1 - d) * value(nxt)
  ours = target(np.asarray(stored.reward), np.asarray(stored.done), np.asarray(stored.next_obs))
  theirs = np.asarray([target(ref[r].reward, ref[r].done, ref[r].next_obs) for r in order])
  np.testing.assert_array_equal(ours, theirs)


def test_vmap_over_two_buffers():
  state = jax.vmap(lambda _: replay.init(6, OBS, ACT, rows_per_add=2, episode_length=3))(
    jnp.arange(2)
  )
  assert state.obs.shape == (2, 6, OBS) and state.capacity == 6 and state.rows_per_add == 2
  steps = [episodes(2, 5, 3, seed=s) for s in (0, 1)]
  add = jax.jit(jax.vmap(replay.add))
  for (a, ta), (b, tb) in zip(*steps):
    both = jax.tree.map(lambda x, y: jnp.stack([x, y]), a, b)
    state = add(state, both, jnp.stack([ta, tb]))
  np.testing.assert_array_equal(state.size, [6, 6])
  for i in range(2):
    one = jax.tree.map(lambda x, i=i: x[i], state)
    alone = filled(steps[i], 6, 2, 3)
    jax.tree.map(np.testing.assert_array_equal, replay.transitions(one), replay.transitions(alone))


@pytest.mark.parametrize("sizes", [(7, 3, 2, 1, 1), (1000, 244, 17, 16, 1000), (1, 1, 1, 1, 1)])
def test_nbytes_matches_arrays(sizes):
  state = replay.init(*sizes)
  assert replay.nbytes(*sizes) == sum(x.nbytes for x in jax.tree.leaves(state))


def test_humanoid_needs_about_half_the_bytes_of_a_buffer_with_next_obs():
  ours = replay.nbytes(1_000_000, 244, 17, rows_per_add=16, episode_length=1000)
  with_next_obs = 4 * 1_000_000 * (2 * 244 + 17 + 2)
  assert 0.5 < ours / with_next_obs < 0.53


@pytest.mark.parametrize(
  "sizes", [(0, 3, 2), (5, -1, 2), (5, 3, 0), (2.5, 3, 2), (5, 3, 2, 0), (5, 3, 2, 1, 0)]
)
def test_bad_sizes_raise(sizes):
  with pytest.raises(ValueError, match="must be a positive int"):
    replay.init(*sizes)
  with pytest.raises(ValueError, match="must be a positive int"):
    replay.nbytes(*sizes)


def test_bad_batches_raise():
  state = replay.init(4, OBS, ACT, rows_per_add=2)
  batch, truncated = episodes(2, 1, 5)[0]
  state = replay.add(state, jax.tree.map(jnp.asarray, batch), truncated)
  key = jax.random.key(0)
  with pytest.raises(ValueError, match="batch_size"):
    replay.sample(state, key, 0)
  with pytest.raises(ValueError, match="num_batches"):
    replay.sample_many(state, key, 0, 8)
  with pytest.raises(ValueError, match="add takes 2 transitions at a time, got 1"):
    replay.add(state, jax.tree.map(lambda x: x[:1], batch), truncated[:1])
  with pytest.raises(ValueError, match="rows_per_add \\(5\\) exceeds capacity \\(4\\)"):
    replay.init(4, OBS, ACT, rows_per_add=5)
