"""Shared by the tests: one tiny run (so the compilation cache serves it), a logger, in-process
script mains, and runs built by hand for the statistics tests."""

import json
import os
import pathlib
import sys

import jax
import numpy as np

import snac_jax as sj
from snac_jax import results

# A pendulum run small enough for a CPU; every test that trains this agent with these
# settings (any seed, steps or checkpointing) builds the same programs.
TINY = dict(
  env="inverted_pendulum",
  steps=400,
  num_envs=2,
  batch_size=32,
  buffer_size=1000,
  warmup=100,
  eval_every=200,
  log_every=200,
  eval_episodes=2,
  episode_length=50,
  seeds=2,
  seed=3,
)
TINY_AGENT = sj.preset("snac", width=16)


def as_flags(**fields) -> list[str]:
  """The command-line flags of these fields: num_envs=2 is --num-envs 2."""
  return [x for name, value in fields.items() for x in (f"--{name.replace('_', '-')}", str(value))]


# TINY's settings every test command shares (not its task, steps or seed), --width last;
# commands of the same settings compile TINY_AGENT's programs, which the cache then serves.
TINY_SHARED = {k: v for k, v in TINY.items() if k not in ("env", "steps", "seed")} | {
  "width": TINY_AGENT.width
}
TINY_FLAGS = ["--env", TINY["env"], "--algo", "snac", *as_flags(**TINY_SHARED)]


def checkout_env() -> dict:
  """The environment for a subprocess that runs this checkout's package (not whichever
  one is installed)."""
  root = str(pathlib.Path(__file__).resolve().parent.parent)
  return os.environ | {
    "PYTHONPATH": os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH"))))
  }


def with_xla_flags(env: dict, *flags: str) -> dict:
  """`env` with `flags` added to its XLA_FLAGS (so the suite's optimisation level stays)."""
  return env | {"XLA_FLAGS": " ".join(filter(None, (env.get("XLA_FLAGS"), *flags)))}


def default_optimisation(env: dict) -> dict:
  """`env` with XLA's default optimisation level and fusion emitters (conftest.py turns
  both down for the suite)."""
  suite = ("xla_backend_optimization_level", "xla_cpu_use_fusion_emitters")
  kept = [f for f in env.get("XLA_FLAGS", "").split() if not f.lstrip("-").startswith(suite)]
  return env | {"XLA_FLAGS": " ".join(kept)}


class Recorder:
  """A logger that keeps what it is given."""

  def start(self, sched, first_step=0):
    self.lines, self.notes = [], []

  def log(self, step, metrics, active):
    self.lines.append((step, jax.tree.map(np.asarray, metrics), list(active)))

  def note(self, message):
    self.notes.append(message)

  def finish(self, summary):
    self.summary = summary


def script(name: str):
  """The module of `experiments/<name>.py`, imported in this process."""
  import importlib

  experiments = str(pathlib.Path(__file__).resolve().parent.parent / "experiments")
  if experiments not in sys.path:
    sys.path.insert(0, experiments)
  return importlib.import_module(name)


def main_here(name: str, flags, capsys) -> tuple[int, str]:
  """`experiments/<name>.py`'s main on `flags` in this process: its exit status (argparse's
  own errors included) and stderr. A subprocess would import JAX again."""
  try:
    code = script(name).main(list(flags))
  except SystemExit as e:  # argparse's own errors
    code = e.code
  return code, capsys.readouterr().err


def run_here(flags, monkeypatch, capsys) -> tuple[int, str]:
  """experiments/run.py's main on `flags` in this process, which must stop before it
  compiles or trains: its exit status and stderr."""
  import pytest

  from snac_jax import cli

  monkeypatch.setattr(cli, "train_program", lambda *a, **k: pytest.fail("it went on to train"))
  return main_here("run", flags, capsys)


def make_run(
  returns, steps=None, seeds=None, algo="sac", env="hopper", metrics=None
) -> results.RunData:
  """A RunData of evaluation returns (S, E), and `metrics` (name -> (S, E)) logged at the
  same steps."""
  returns = np.asarray(returns, dtype=float)
  steps = np.arange(1, returns.shape[1] + 1) * 1000 if steps is None else np.asarray(steps)
  seeds = np.arange(returns.shape[0]) if seeds is None else np.asarray(seeds)
  return results.RunData(
    path=pathlib.Path(f"/runs/{env}/{algo}"),
    algo=algo,
    env=env,
    config={"algo": algo, "train": {"env": env}},
    seeds=seeds,
    eval_steps=steps,
    eval_return=returns,
    log_steps=steps,
    metrics=metrics or {},
  )


# The MJX solver settings a run directory records (`envs.solver_settings`' form).
SOLVER = {"disableflags": 32768, "iterations": 1, "ls_iterations": 4, "solver": 2}


def write_run(
  path: pathlib.Path,
  lines: list[dict],
  algo="sac",
  env="hopper",
  tail="",
  train=None,
  agent=None,
  solver=SOLVER,
) -> None:
  """A run directory: config.json (agent: `agent`; train: env and `train`; `solver`, None
  for none, as versions before they were recorded wrote) and metrics.jsonl of `lines`
  (then `tail`, unterminated)."""
  path.mkdir(parents=True)
  config = {"algo": algo, "agent": agent or {}, "train": {"env": env, **(train or {})}}
  if solver is not None:
    config["solver"] = solver
  (path / "config.json").write_text(json.dumps(config))
  (path / "metrics.jsonl").write_text("".join(json.dumps(l) + "\n" for l in lines) + tail)
