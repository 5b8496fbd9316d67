"""Test session set-up: a persistent XLA compilation cache shared by the tests.

Several tests build identical programs (same agent, same shapes, fresh closures); the
cache turns their second compilation into a load, in subprocesses too.
"""

import os

import jax
import pytest


@pytest.fixture(scope="session", autouse=True)
def compilation_cache(tmp_path_factory):
  settings = {
    "jax_compilation_cache_dir": str(tmp_path_factory.mktemp("xla_cache")),
    "jax_persistent_cache_min_compile_time_secs": 0.5,
    "jax_persistent_cache_min_entry_size_bytes": 0,
  }
  for name, value in settings.items():
    jax.config.update(name, value)
    os.environ[name.upper()] = str(value)  # for the CLI tests' subprocesses
  yield
