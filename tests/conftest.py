"""Test session set-up: XLA's CPU backend at optimisation level 0, and a persistent XLA
compilation cache shared by the tests (and by the pytest-xdist workers).

The suite is compile-bound: at level 0 XLA compiles about twice as fast (the tiny
sac+snac training program: 44 s against 24 s on a 2-core CPU) and the programs run about
3.5 times slower, which only the learning tests feel; they run in their own process at the
default level (`helpers.default_optimisation`). Several tests build identical programs
(same agent, same shapes, fresh closures); the cache turns their second compilation into
a load, in subprocesses too.
"""

import os

OPTIMISATION = "--xla_backend_optimization_level=0"
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
  # Before JAX starts its backend; subprocesses inherit it.
  os.environ["XLA_FLAGS"] = " ".join(filter(None, (os.environ.get("XLA_FLAGS"), OPTIMISATION)))

import jax  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture(scope="session", autouse=True)
def compilation_cache(tmp_path_factory):
  # Under pytest-xdist each worker's temporary root is a folder of the session's own.
  root = tmp_path_factory.getbasetemp()
  cache = (root.parent if os.environ.get("PYTEST_XDIST_WORKER") else root) / "xla_cache"
  cache.mkdir(exist_ok=True)
  settings = {
    "jax_compilation_cache_dir": str(cache),
    "jax_persistent_cache_min_compile_time_secs": 0.5,
    "jax_persistent_cache_min_entry_size_bytes": 0,
  }
  for name, value in settings.items():
    jax.config.update(name, value)
    os.environ[name.upper()] = str(value)  # for the CLI tests' subprocesses
  yield
