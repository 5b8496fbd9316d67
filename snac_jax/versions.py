"""What trained a run: a digest of this package's source and the versions of the libraries
its numbers depend on, recorded in each run's summary.json."""

import functools
import hashlib
import importlib.metadata
import pathlib
import platform

LIBRARIES = ("jax", "jaxlib", "flax", "optax", "orbax-checkpoint", "brax", "mujoco", "mujoco-mjx")


def source_digest(package: pathlib.Path) -> str:
  """The first 12 hex digits of the SHA-256 of the Python sources under `package` (each
  file's path within it and its bytes, in path order)."""
  digest = hashlib.sha256()
  for path in sorted(package.rglob("*.py")):
    digest.update(path.relative_to(package).as_posix().encode() + b"\0")
    digest.update(path.read_bytes() + b"\0")
  return digest.hexdigest()[:12]


@functools.cache
def code_digest() -> str:
  """snac_jax's `source_digest`: equal for equal code wherever it runs, with or without
  its git history."""
  return source_digest(pathlib.Path(__file__).parent)


def versions() -> dict:
  """{"code": `code_digest()`, "python": ..., and each of `LIBRARIES`: its installed version,
  or None where it is not installed}."""
  installed = {}
  for name in LIBRARIES:
    try:
      installed[name] = importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
      installed[name] = None
  return {"code": code_digest(), "python": platform.python_version(), **installed}
