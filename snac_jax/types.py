"""Records passed between the agent, the replay buffer and the trainer."""

from typing import NamedTuple

import jax

Metrics = dict[str, jax.Array]


class Transition(NamedTuple):
  """One environment step, or a batch of them (leading axis = batch; an update takes one
  batch axis exactly).

  `done` is 1.0 only for a true termination: a time-limit truncation stores
  `done=0` and the real final observation in `next_obs`, so it is bootstrapped.
  """

  obs: jax.Array
  action: jax.Array
  reward: jax.Array
  next_obs: jax.Array
  done: jax.Array
