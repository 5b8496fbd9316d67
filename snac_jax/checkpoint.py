"""Checkpoints of a whole run through Orbax's CheckpointManager (atomic, last `keep` kept)."""

import pathlib
from typing import Any

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp


def _nonempty(tree: Any) -> dict[str, Any]:
  """The leaves of `tree` by flat index, without zero-size ones (Orbax refuses those)."""
  return {str(i): x for i, x in enumerate(jax.tree.leaves(tree)) if x.size}


def latest_step(run_dir) -> int | None:
  """The step of the newest complete checkpoint under `run_dir`, without creating anything."""
  directory = pathlib.Path(run_dir) / "checkpoints"
  steps = (
    [int(p.name) for p in directory.iterdir() if p.name.isdigit()] if directory.is_dir() else []
  )
  return max(steps, default=None)


class Checkpointer:
  """Saves and restores (device state pytree, host JSON) pairs under `run_dir/checkpoints`.

  Orbax writes each step into a temporary directory and renames it when complete, so a
  process killed mid-write leaves the previous checkpoints as they were.
  """

  def __init__(self, run_dir, keep: int = 2):
    if keep <= 0:
      raise ValueError(f"keep must be a positive integer, got {keep!r}")
    self.directory = pathlib.Path(run_dir).resolve() / "checkpoints"
    self.manager = ocp.CheckpointManager(
      self.directory,
      options=ocp.CheckpointManagerOptions(
        max_to_keep=keep, create=True, enable_async_checkpointing=False
      ),
    )

  def latest_step(self) -> int | None:
    return self.manager.latest_step()

  def save(self, step: int, state: Any, host: dict) -> None:
    """Writes step `step`; returns when it is on disk."""
    self.manager.save(
      step,
      args=ocp.args.Composite(
        state=ocp.args.StandardSave(_nonempty(state)), host=ocp.args.JsonSave(host)
      ),
      force=True,
    )
    self.manager.wait_until_finished()

  def restore(self, like: Any, step: int | None = None) -> tuple[Any, dict]:
    """(state structured like `like`, host dict) of `step`, by default the latest."""
    step = self.latest_step() if step is None else step
    abstract = jax.tree.map(
      lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=getattr(x, "sharding", None)),
      _nonempty(like),
    )
    restored = self.manager.restore(
      step,
      args=ocp.args.Composite(
        state=ocp.args.StandardRestore(abstract), host=ocp.args.JsonRestore()
      ),
    )
    leaves, treedef = jax.tree.flatten(like)
    empty = lambda x: jax.device_put(jnp.zeros(x.shape, x.dtype), getattr(x, "sharding", None))
    leaves = [restored.state.get(str(i), empty(x)) for i, x in enumerate(leaves)]
    return jax.tree.unflatten(treedef, leaves), restored.host

  def close(self) -> None:
    self.manager.close()
