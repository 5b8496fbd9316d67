"""Test session set-up: XLA's CPU backend at optimisation level 0 without its fusion
emitters, and a persistent XLA compilation cache shared by the tests (and by the
pytest-xdist workers).

The suite is compile-bound. At level 0 XLA compiles about twice as fast (the tiny
sac+snac training program: 44 s against 24 s on a 2-core CPU) and the programs run about
3.5 times slower, which only the learning tests feel; they run in their own process with
XLA's defaults (`helpers.default_optimisation`). Without the fusion emitters (the older
loop emitters) the tests' snac program's three compiles at level 0 take about half as
long (chunk 12.9 → 6.8 s, evaluation 6.4 → 3.8 s, init 5.4 → 2.2 s) and the
program runs as fast. Several tests build identical programs (same agent, same shapes,
fresh closures); the cache turns their second compilation into a load, in subprocesses
too.
"""

import os
import subprocess
import sys

SUITE_FLAGS = ("--xla_backend_optimization_level=0", "--xla_cpu_use_fusion_emitters=false")


def known(flag: str) -> bool:
  """Whether this jaxlib's XLA knows `flag` (it aborts on an unknown one)."""
  probe = [sys.executable, "-c", "import jax; jax.devices()"]
  return (
    subprocess.run(probe, env=os.environ | {"XLA_FLAGS": flag}, capture_output=True).returncode == 0
  )


# Before JAX starts its backend; the pytest-xdist workers and the tests' subprocesses
# inherit them. A flag the user gave stays as given.
given = os.environ.get("XLA_FLAGS", "")
added = [f for f in SUITE_FLAGS if f.split("=")[0] not in given and known(f)]
os.environ["XLA_FLAGS"] = " ".join(filter(None, (given, *added)))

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
