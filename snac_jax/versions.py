"""What trained a run: a digest of this package's source and the versions of the libraries
its numbers depend on, recorded at the start of each session and merged into each run's
summary.json."""

import functools
import hashlib
import importlib.metadata
import json
import pathlib
import platform

_ABSENT = "\0absent"  # a field a session did not record
LIBRARIES = (
  "jax",
  "jaxlib",
  "jax-cuda12-plugin",
  "jax-cuda13-plugin",
  "flax",
  "optax",
  "orbax-checkpoint",
  "brax",
  "mujoco",
  "mujoco-mjx",
  "numpy",
  "scipy",
)


def source_digest(package: pathlib.Path) -> str:
  """The first 12 hex digits of the SHA-256 of the Python sources under `package` (each
  file's path within it and its bytes, in path order; files and folders named with a
  leading dot, and links to nothing, left out)."""
  digest = hashlib.sha256()
  for path in sorted(package.rglob("*.py")):
    inner = path.relative_to(package).parts
    if path.is_file() and not any(part.startswith(".") for part in inner):  # no editor files
      digest.update("/".join(inner).encode() + b"\0")
      digest.update(path.read_bytes() + b"\0")
  return digest.hexdigest()[:12]


@functools.cache
def code_digest() -> str | None:
  """snac_jax's `source_digest` when first asked (a `Run` asks as it starts): equal for
  equal code wherever it runs, with or without its git history; None where a source
  cannot be read."""
  try:
    return source_digest(pathlib.Path(__file__).parent)
  except OSError:
    return None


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


def shown(key: str, value) -> str:
  """A recorded value in words: a library recorded as None "not installed", the code's
  digest as None "unreadable"."""
  if value is None:
    return "unreadable" if key == "code" else "not installed"
  return value if isinstance(value, str) else json.dumps(value)


def session_versions(sessions: list[dict]) -> dict:
  """What trained a run over its sessions (each `{"step": ..., **versions()}`; a session
  recorded as `{"step": 0}` alone, one of checkpoints from before sessions were recorded):
  each field's value, or where the sessions differ each of their values in the order first
  used, "a then b" (`shown`; a field a session did not record "unrecorded"); {} where no
  session was recorded."""
  merged = {}
  for key in dict.fromkeys(k for session in sessions for k in session if k != "step"):
    values = []  # distinct, in order (a list: a damaged value may be unhashable)
    for value in (session.get(key, _ABSENT) for session in sessions):
      values += [] if value in values else [value]
    words = ["unrecorded" if v == _ABSENT else shown(key, v) for v in values]
    merged[key] = values[0] if len(values) == 1 else " then ".join(words)
  return merged
