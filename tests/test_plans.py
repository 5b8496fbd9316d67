"""The device plans (experiments/device/plans): each training step makes a program of this
version, so a plan that a lease runs does not stop at its first line."""

import pathlib
import shlex

import pytest

from snac_jax import cli


def steps(plan: pathlib.Path):
  """(name, argv) of each step of `plan` that runs experiments/run.py."""
  for line in plan.read_text().splitlines():
    if line.strip() and not line.lstrip().startswith("#"):
      name, command = line.split(None, 1)
      argv = shlex.split(command)
      if argv[:2] == ["python3", "experiments/run.py"]:
        yield name, argv[2:]


PLANS = [
  p
  for p in sorted(
    (pathlib.Path(__file__).resolve().parent.parent / "experiments/device/plans").glob("*.txt")
  )
  if any(steps(p))
]


@pytest.mark.parametrize("plan", PLANS, ids=lambda p: p.stem)
def test_every_training_step_of_a_plan_makes_its_program(plan, monkeypatch, tmp_path):
  programs = []
  monkeypatch.setattr(cli, "train_program", lambda program, **k: programs.append(program) or 0)
  for name, argv in steps(plan):
    argv = [str(tmp_path / name) if a == "$STEP" else a for a in argv]
    assert cli.main(argv) == 0, (plan.name, name)
    algos = argv[argv.index("--algo") + 1]
    assert ",".join(programs[-1].algos) == algos
    assert programs[-1].train.steps >= 1_000_000 or "--steps" in argv  # a cell's, or as given
  assert not any(tmp_path.iterdir())  # checked only: nothing was created


def test_the_plans_have_training_steps_to_check():
  assert len(PLANS) >= 19  # those of 2026-12-21 (a, b, ... m) among them
