"""Functional, device-resident ring buffer of transitions that stores each observation once.

The buffer takes `rows_per_add` transitions per `add` (one per environment, the same
environments every time), so the transition that follows row r of an environment is row
r + rows_per_add: its observation is row r's next observation, and no `next_obs` array
is kept. Where that is not so, the buffer keeps what it needs:

- at a time-limit end (truncation, bootstrapped) the true final observation, in a small
  ring `finals` (an environment truncates at most once every `episode_length` adds, so
  `rows_per_add * (ceil(capacity / (rows_per_add * episode_length)) + 1)` slots outlive
  every row that points to them);
- for the newest rows, whose successors are not written yet, their next observations.

At a termination (`done = 1`) the stored next observation is the first observation of
the next episode, not the terminal one: the value never reaches a loss, which multiplies
it by 1 − done = 0, so training is unchanged. Everything else `sample` returns is what was
added. Per transition this stores obs_size + action_size + 3 floats, against
2·obs_size + action_size + 2 for a buffer that keeps `next_obs` (humanoid: 1,056 against
2,028 bytes).

All functions are pure and work under `jax.jit` and `jax.vmap` (one buffer per run:
`jax.vmap(lambda _: init(...))(jnp.arange(runs))`). Sizes are static Python ints.
"""

import math
import numbers

import jax
import jax.numpy as jnp
from flax import struct

from snac_jax.types import Transition


@struct.dataclass
class ReplayState:
  """Contents and write positions of a ring buffer.

  Attributes:
    obs: (capacity, obs_size) observation each transition acted on.
    action: (capacity, action_size).
    reward, done: (capacity,); done is 1.0 only for a termination.
    final: (capacity,) int32 slot in `finals` of the row's true next observation where the
      episode hit its time limit, else -1.
    finals: (final slots, obs_size) final observations of time-limit ends.
    finals_pos: int32 slot that the next time-limit end is written to.
    next_obs: (rows_per_add, obs_size) next observations of the newest rows.
    insert_pos: int32 row that the next item is written to.
    size: int32 number of filled rows, at most the capacity.
  """

  obs: jax.Array
  action: jax.Array
  reward: jax.Array
  done: jax.Array
  final: jax.Array
  finals: jax.Array
  finals_pos: jax.Array
  next_obs: jax.Array
  insert_pos: jax.Array
  size: jax.Array

  @property
  def capacity(self) -> int:
    """Number of rows (static); also right for a stack of vmapped buffers."""
    return self.reward.shape[-1]

  @property
  def rows_per_add(self) -> int:
    return self.next_obs.shape[-2]


def _check_positive(**sizes) -> None:
  """Raises a one-line ValueError unless every size is a positive int."""
  for name, value in sizes.items():
    if not isinstance(value, numbers.Integral) or value < 1:
      raise ValueError(f"{name} must be a positive int, got {value!r}.")


def final_slots(capacity: int, rows_per_add: int, episode_length: int) -> int:
  """Slots of `finals`: enough that none is reused while a row still points to it."""
  _check_positive(capacity=capacity, rows_per_add=rows_per_add, episode_length=episode_length)
  return rows_per_add * (math.ceil(capacity / (rows_per_add * episode_length)) + 1)


def init(
  capacity: int, obs_size: int, action_size: int, rows_per_add: int = 1, episode_length: int = 1
) -> ReplayState:
  """Creates an empty buffer of float32 zeros.

  Args:
    capacity: number of transitions kept; older ones are overwritten.
    obs_size: length of an observation.
    action_size: length of an action.
    rows_per_add: transitions per `add`, one per environment (at most `capacity`).
    episode_length: the environments' time limit, in adds (sizes the ring of final
      observations at time-limit ends).

  Returns:
    A `ReplayState` with `size == insert_pos == 0`.

  Example:
    >>> buffer = init(capacity=1000, obs_size=4, action_size=1, rows_per_add=8)
    >>> batch = Transition(obs=jnp.ones((8, 4)), action=jnp.zeros((8, 1)),
    ...                    reward=jnp.arange(8.0), next_obs=jnp.ones((8, 4)),
    ...                    done=jnp.zeros(8))
    >>> buffer = add(buffer, batch, truncated=jnp.zeros(8))
    >>> int(buffer.size), sample(buffer, jax.random.key(0), batch_size=256).obs.shape
    (8, (256, 4))
  """
  _check_positive(capacity=capacity, obs_size=obs_size, action_size=action_size)
  slots = final_slots(capacity, rows_per_add, episode_length)
  if rows_per_add > capacity:
    raise ValueError(f"rows_per_add ({rows_per_add}) exceeds capacity ({capacity}).")
  # One array per field, so that donating the state never donates a buffer twice.
  zeros = lambda *shape: jnp.zeros(shape, jnp.float32)
  return ReplayState(
    obs=zeros(capacity, obs_size),
    action=zeros(capacity, action_size),
    reward=zeros(capacity),
    done=zeros(capacity),
    final=jnp.full((capacity,), -1, jnp.int32),
    finals=zeros(slots, obs_size),
    finals_pos=jnp.zeros((), jnp.int32),
    next_obs=zeros(rows_per_add, obs_size),
    insert_pos=jnp.zeros((), jnp.int32),
    size=jnp.zeros((), jnp.int32),
  )


def add(state: ReplayState, batch: Transition, truncated: jax.Array) -> ReplayState:
  """Writes one transition per environment, wrapping around.

  Args:
    state: buffer to write into.
    batch: `Transition` with leading axis `rows_per_add`, environment i in row i as in
      every add; `next_obs` the true next observation (the final one at an episode end).
    truncated: (rows_per_add,) 1.0 where the step hit the time limit (not a termination).

  Returns:
    The buffer with the rows in `insert_pos, ..., insert_pos + rows_per_add - 1` (mod
    capacity), overwriting the oldest once full.
  """
  n, capacity = batch.reward.shape[0], state.capacity
  if n != state.rows_per_add:
    raise ValueError(f"add takes {state.rows_per_add} transitions at a time, got {n}.")
  rows = (state.insert_pos + jnp.arange(n, dtype=jnp.int32)) % capacity
  ended = jnp.asarray(truncated) > 0
  slots = state.finals_pos + jnp.cumsum(ended, dtype=jnp.int32) - 1
  slots = jnp.where(ended, slots % state.finals.shape[0], -1)
  put = lambda buf, x: buf.at[rows].set(x.astype(buf.dtype), unique_indices=True)
  return state.replace(
    obs=put(state.obs, batch.obs),
    action=put(state.action, batch.action),
    reward=put(state.reward, batch.reward),
    done=put(state.done, batch.done),
    final=put(state.final, slots),
    # Rows that did not truncate write out of range, which `drop` skips.
    finals=state.finals.at[jnp.where(ended, slots, state.finals.shape[0])].set(
      batch.next_obs, mode="drop"
    ),
    finals_pos=state.finals_pos + jnp.sum(ended, dtype=jnp.int32),
    next_obs=batch.next_obs.astype(jnp.float32),
    insert_pos=(state.insert_pos + n) % capacity,
    size=jnp.minimum(state.size + n, capacity),
  )


def _transitions(state: ReplayState, rows: jax.Array) -> Transition:
  """The transitions in `rows` (any shape), their next observations rebuilt."""
  n, capacity = state.rows_per_add, state.capacity
  newest = (rows - state.insert_pos + n) % capacity  # < n for the rows of the last add
  following = state.obs[(rows + n) % capacity]
  final = state.final[rows]
  next_obs = jnp.where(
    (newest < n)[..., None],
    state.next_obs[jnp.minimum(newest, n - 1)],
    jnp.where((final >= 0)[..., None], state.finals[jnp.maximum(final, 0)], following),
  )
  return Transition(
    obs=state.obs[rows],
    action=state.action[rows],
    reward=state.reward[rows],
    next_obs=next_obs,
    done=state.done[rows],
  )


def _gather(state: ReplayState, key: jax.Array, shape: tuple[int, ...]) -> Transition:
  """Items at uniform random filled rows (0 .. size - 1: the filled ones until the buffer
  wraps, every row after), with replacement, index `shape`."""
  # An empty buffer yields row 0 (zeros) rather than an error.
  return _transitions(state, jax.random.randint(key, shape, 0, jnp.maximum(state.size, 1)))


def sample(state: ReplayState, key: jax.Array, batch_size: int) -> Transition:
  """Samples `batch_size` filled items uniformly, with replacement.

  Args:
    state: buffer to read; should hold at least one item.
    key: rng for the rows.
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
    key: rng for the rows.
    num_batches: number of minibatches.
    batch_size: items per minibatch.

  Returns:
    A `Transition` with leading axes `(num_batches, batch_size)`.
  """
  _check_positive(num_batches=num_batches, batch_size=batch_size)
  return _gather(state, key, (num_batches, batch_size))


def transitions(state: ReplayState) -> Transition:
  """Every stored transition, oldest first (leading axis `size`; not for use under jit)."""
  oldest = int(state.insert_pos) if int(state.size) == state.capacity else 0
  return _transitions(state, (oldest + jnp.arange(int(state.size))) % state.capacity)


def nbytes(
  capacity: int, obs_size: int, action_size: int, rows_per_add: int = 1, episode_length: int = 1
) -> int:
  """Bytes of device memory held by `init` with the same arguments."""
  _check_positive(capacity=capacity, obs_size=obs_size, action_size=action_size)
  slots = final_slots(capacity, rows_per_add, episode_length)
  per_row = obs_size + action_size + 3  # obs, action, reward, done, final (int32)
  return 4 * (capacity * per_row + (slots + rows_per_add) * obs_size + 3)
