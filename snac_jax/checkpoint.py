"""Checkpoints of a whole run through Orbax's CheckpointManager (atomic, last `keep` kept),
each with a CRC-32 of every file it wrote, checked before it is read."""

import errno
import itertools
import json
import os
import pathlib
import re
import shutil
import zlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
import tensorstore as ts

# The errors of a write that found no room: a full disk, or the user's disk quota reached.
NO_ROOM = (errno.ENOSPC, errno.EDQUOT)
# In each step's directory: {path relative to it: CRC-32 of the file's bytes}.
CHECKSUMS = "checksums.json"


def _crc32(path: pathlib.Path) -> int:
  crc = 0
  with path.open("rb") as f:
    while block := f.read(1 << 24):
      crc = zlib.crc32(block, crc)
  return crc


def _files(step_dir: pathlib.Path) -> dict[str, int]:
  """CRC-32 of every file under `step_dir` but the checksums themselves."""
  return {
    str(f.relative_to(step_dir)): _crc32(f)
    for f in sorted(step_dir.rglob("*"))
    if f.is_file() and f.name != CHECKSUMS
  }


def _nonempty(tree: Any) -> dict[str, Any]:
  """The leaves of `tree` by flat index, without zero-size ones (Orbax refuses those)."""
  return {str(i): x for i, x in enumerate(jax.tree.leaves(tree)) if x.size}


class DamagedCheckpoint(ValueError):
  """A checkpoint that cannot be read; the message names its file (or directory)."""

  def __init__(self, step: int, message: str):
    super().__init__(message)
    self.step = step


def _cause(error: BaseException) -> str:
  """The first line of the innermost cause of `error`."""
  while inner := error.__cause__ or (None if error.__suppress_context__ else error.__context__):
    error = inner
  lines = str(error).strip().splitlines()
  return f"{type(error).__name__}: {lines[0] if lines else ''}"


def _check_ocdbt(path: pathlib.Path) -> None:
  """Reads the index and the last byte of every value of the OCDBT database at `path`, so
  that a truncated file fails here, before Orbax's concurrent reads (which, failing, leave
  reads in flight that print tracebacks as they finish)."""
  store = ts.KvStore.open({"driver": "ocdbt", "base": f"file://{path}"}).result()
  reads = [(key, store.read(key, byte_range=slice(-1, None))) for key in store.list().result()]
  for key, read in reads:
    try:
      read.result()
    except ValueError as e:
      raise ValueError(f"value {key.decode()!r}: {e}") from None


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
  process killed mid-write leaves the previous checkpoints as they were. Then the first
  process writes `CHECKSUMS` into it; a restore compares every file with it first, so a
  file changed on disk (a flipped bit that Orbax would read as a changed number) is a
  `DamagedCheckpoint`. A step without `CHECKSUMS` (killed between the two writes, or
  written before they existed) is read unchecked.
  """

  def __init__(self, run_dir, keep: int = 2):
    if keep <= 0:
      raise ValueError(f"keep must be a positive integer, got {keep!r}")
    self.directory, self.keep = pathlib.Path(run_dir).resolve() / "checkpoints", keep
    # Old steps are deleted here once a new one is whole, checksums and all (Orbax's
    # max_to_keep deletes them before the checksums are written).
    self.manager = ocp.CheckpointManager(
      self.directory,
      options=ocp.CheckpointManagerOptions(create=True, enable_async_checkpointing=False),
    )

  def latest_step(self) -> int | None:
    return self.manager.latest_step()

  def save(self, step: int, state: Any, host: dict) -> None:
    """Writes step `step`, then deletes all but the newest `keep`; returns when it is on
    disk.

    Raises:
      OSError: the write failed (ENOSPC or EDQUOT: no room, `NO_ROOM`); the error names the
        step's directory, which is removed with its half-written temporary directory, so
        the checkpoints before it are all there is, all of them kept.
    """
    try:
      self.manager.save(
        step,
        args=ocp.args.Composite(
          state=ocp.args.StandardSave(_nonempty(state)), host=ocp.args.JsonSave(host)
        ),
        force=True,
      )
      self.manager.wait_until_finished()
      if jax.process_index() == 0:
        step_dir = self.directory / str(step)
        tmp = step_dir / f"{CHECKSUMS}.tmp"
        tmp.write_text(json.dumps(_files(step_dir), indent=1))
        tmp.replace(step_dir / CHECKSUMS)
    except (OSError, ValueError) as e:
      # TensorStore reports a full disk as a ValueError ("RESOURCE_EXHAUSTED: ...
      # [os_error_code='28']"), Python's writes as OSError.
      found = re.search(r"os_error_code='(\d+)'", str(e)) if isinstance(e, ValueError) else None
      code = int(found[1]) if found else None
      if not (isinstance(e, OSError) or code in NO_ROOM):
        raise
      for tmp in self.directory.glob(f"{step}.orbax-checkpoint-tmp*"):
        shutil.rmtree(tmp, ignore_errors=True)
      if (self.directory / str(step)).is_dir():  # written, but its checksums could not be
        shutil.rmtree(self.directory / str(step), ignore_errors=True)
        self.manager.reload()
      code, text = (e.errno, e.strerror) if isinstance(e, OSError) else (code, os.strerror(code))
      raise OSError(code, text, str(self.directory / str(step))) from None
    for old in sorted(self.manager.all_steps())[: -self.keep]:
      self.manager.delete(old)

  def restore(self, like: Any, step: int | None = None) -> tuple[Any, dict]:
    """(state structured like `like`, host dict) of `step`, by default the latest.

    Raises:
      DamagedCheckpoint: a file of the checkpoint differs from its checksum or cannot be
        read (the message names it).
      ValueError: it holds other arrays than `like` (one line naming it).
    """
    step = self.latest_step() if step is None else step
    self._verify(step)
    abstract = jax.tree.map(
      lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=getattr(x, "sharding", None)),
      _nonempty(like),
    )
    host = self._read(step, "host", ocp.args.JsonRestore())
    self._check_shapes(step, abstract)
    state = self._read(step, "state", ocp.args.StandardRestore(abstract))
    leaves, treedef = jax.tree.flatten(like)
    empty = lambda x: jax.device_put(jnp.zeros(x.shape, x.dtype), getattr(x, "sharding", None))
    leaves = [state.get(str(i), empty(x)) for i, x in enumerate(leaves)]
    return jax.tree.unflatten(treedef, leaves), host

  def _check_shapes(self, step: int, abstract: dict) -> None:
    """A one-line ValueError where checkpoint `step` holds other arrays than `abstract`
    (the state this run's settings make); nothing where its metadata cannot be read
    (`_read` names that)."""
    path = self.directory / str(step) / "state"
    try:
      tree = ocp.StandardCheckpointHandler().metadata(path)  # the item's alone: no warning
      stored = {k: (tuple(v.shape), np.dtype(v.dtype)) for k, v in tree.items()}
    except Exception:  # noqa: BLE001 - damaged metadata: the restore names the file
      return
    here = {k: (tuple(x.shape), np.dtype(x.dtype)) for k, x in abstract.items()}
    if stored == here:
      return
    if stored.keys() != here.keys():
      what = f"{len(stored)} arrays in it, {len(here)} here"
    else:
      k = next(k for k in here if stored[k] != here[k])
      show = lambda shape, dtype: f"{dtype}{list(shape)}"
      what = f"array {k} is {show(*stored[k])} in it, {show(*here[k])} here"
    raise ValueError(
      f"checkpoint {path.parent} holds other arrays than this run's settings make ({what}): "
      "its config.json was changed after the checkpoint was written, or the checkpoint is "
      "another run's"
    )

  def read_host(self, step: int) -> dict:
    """The host dict of `step` alone (its files checked against `CHECKSUMS`); a
    DamagedCheckpoint if damaged or unreadable."""
    self._verify(step, "host")
    return self._read(step, "host", ocp.args.JsonRestore())

  def restore_intact(self, like: Any) -> tuple[Any, dict, list[DamagedCheckpoint]]:
    """`restore` of the newest checkpoint that can be read, and the newer ones that cannot
    (`set_aside` moves them out of the way); with none intact, raises the newest one's
    DamagedCheckpoint."""
    damaged = []
    for step in sorted(self.manager.all_steps(), reverse=True):
      try:
        return *self.restore(like, step), damaged
      except DamagedCheckpoint as e:
        damaged.append(e)
    if not damaged:
      raise ValueError(f"{self.directory} holds no checkpoint")
    older = "".join(f"; so is step {e.step}" for e in damaged[1:])
    raise DamagedCheckpoint(damaged[0].step, f"{damaged[0]}{older}; no intact one to resume from")

  def aside(self, step: int) -> pathlib.Path:
    """Where `set_aside` moves step `step`: `checkpoints/<step>.damaged`, or where a step
    of that number was set aside before, the first free `<step>.damaged.<n>`."""
    names = (f"{step}.damaged" + (f".{n}" if n > 1 else "") for n in itertools.count(1))
    return next(path for name in names if not (path := self.directory / name).exists())

  def set_aside(self, damaged: list[DamagedCheckpoint]) -> None:
    """Renames damaged checkpoints to `aside(step)`, out of Orbax's sight."""
    for e in damaged:
      (self.directory / str(e.step)).rename(self.aside(e.step))
    self.manager.reload()

  def _verify(self, step: int, item: str | None = None) -> None:
    """Raises a DamagedCheckpoint naming the first file of step `step` (of its `item`
    alone, if given) that is missing or differs from `CHECKSUMS` (nothing to check
    without it)."""
    step_dir = self.directory / str(step)
    damaged = lambda what: DamagedCheckpoint(step, f"checkpoint {step_dir} is damaged: {what}")
    listed = step_dir / CHECKSUMS
    if not listed.is_file():
      return
    try:
      expected = json.loads(listed.read_text())
    except ValueError:  # UnicodeDecodeError included
      expected = None
    if not isinstance(expected, dict) or not all(isinstance(v, int) for v in expected.values()):
      raise damaged(f"{listed} cannot be read")
    for name, crc in expected.items():
      if item is not None and not name.startswith(f"{item}/"):
        continue
      path = step_dir / name
      if not path.is_file():
        raise damaged(f"{path} is missing")
      if _crc32(path) != crc:
        raise damaged(f"{path} is not the file written (its CRC-32 differs from {CHECKSUMS}'s)")

  def _read(self, step: int, item: str, args) -> Any:
    """Item `item` of checkpoint `step`, or a DamagedCheckpoint naming what failed."""
    path = self.directory / str(step) / item
    try:
      if (path / "manifest.ocdbt").is_file():
        _check_ocdbt(path)
      return getattr(self.manager.restore(step, args=ocp.args.Composite(**{item: args})), item)
    except Exception as e:  # Orbax and TensorStore raise bare Exceptions too
      error = _cause(e)
    files = [f for f in path.iterdir() if f.name != "commit_success.txt"] if path.is_dir() else []
    where = files[0] if len(files) == 1 else path
    raise DamagedCheckpoint(
      step, f"checkpoint {self.directory / str(step)} is damaged: {where} cannot be read ({error})"
    )

  def close(self) -> None:
    self.manager.close()
