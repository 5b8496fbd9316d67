"""experiments/render.py: a policy's episode drawn by MuJoCo (EGL, headless) into a video."""

import json
import pathlib
import subprocess
import sys
import warnings

import imageio.v3 as iio
import jax
import numpy as np
import pytest
from helpers import checkout_env, main_here

import snac_jax as sj
from snac_jax import policy

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _run_dir(tmp_path, episode_length=30):
  """A run directory holding an (untrained) pendulum policy for seeds 0 and 1."""
  run = tmp_path / "sac"
  config = sj.preset("sac", width=16)
  agent = sj.make_agent(config, obs_size=4, action_size=1)
  for seed in (0, 1):
    p = policy.from_agent_state(
      agent.init(jax.random.key(seed)),
      config,
      4,
      1,
      env="inverted_pendulum",
      episode_length=episode_length,
      fast_solver=True,
      seed=seed,
      step=0,
      name="sac",
    )
    policy.save(p, run / "policy" / f"seed{seed}.msgpack")
  summary = {"seeds": [0, 1], "final_return": [3.0, 7.0]}
  (run / "summary.json").write_text(json.dumps(summary))
  return run


def _render(*args, **env):
  return subprocess.run(
    [sys.executable, str(ROOT / "experiments" / "render.py"), *args, "--no-progress"],
    capture_output=True,
    text=True,
    env=checkout_env() | env,
  )


def test_renders_an_episode_to_a_gif_headless(tmp_path):
  run = _run_dir(tmp_path)
  out = tmp_path / "best.gif"
  done = _render(str(run), "--best", "--out", str(out), "--width", "96", "--height", "64")
  assert done.returncode == 0, done.stderr
  # --best is seed 1 (final return 7); the episode ends by its fall or the 30-step limit.
  (line,) = done.stdout.splitlines()
  assert "seed 1, step 0: return" in line
  episode_return = float(line.rsplit("return ", 1)[1].replace(",", ""))
  steps = round(episode_return)  # the pendulum's reward is 1 per step it stands
  frames = iio.imread(out)
  assert frames.shape == (steps + 1, 64, 96, 3)  # the reset and every step after it
  assert 0 < steps <= 30
  assert np.abs(frames[-1].astype(int) - frames[0]).mean() > 0.01  # the pole moved


def test_a_long_caption_is_wrapped_to_the_frame_not_cut():
  # A sweep run's caption was cut after "seed 0, step" at 320 px.
  from PIL import Image, ImageDraw

  from snac_jax.render import wrap

  length = ImageDraw.Draw(Image.new("RGB", (320, 240))).textlength
  caption = "snac[lipschitz=2,actor_lr=3e-4] on inverted_pendulum, seed 0, step 400: return 10.5"
  lines = wrap(caption, 308, length)
  assert len(lines) == 2 and " ".join(lines) == caption
  assert all(length(line) <= 308 for line in lines)
  assert wrap("short", 308, length) == ["short"]


def test_an_mp4_is_written_without_jaxs_fork_warning(tmp_path):
  from snac_jax import render

  jax.numpy.zeros(1).block_until_ready()  # JAX's threads (and its at-fork warning) are up
  frames = [np.full((16, 16, 3), 40 * i, np.uint8) for i in range(3)]
  with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    render.write(frames, tmp_path / "a.mp4", fps=10)
  assert [str(w.message) for w in caught if "fork" in str(w.message)] == []
  assert iio.imread(tmp_path / "a.mp4").shape == (3, 16, 16, 3)


def _refused(capsys, monkeypatch, *args):
  """render.py's main on `args` in this process, which must refuse them before it plays an
  episode: the one line of its stderr."""
  from snac_jax import render

  monkeypatch.setenv("MUJOCO_GL", "egl")  # what the script sets when it is left unset
  monkeypatch.setattr(render, "rollout", lambda *a: pytest.fail("it went on to play"))
  code, err = main_here("render", [*args, "--no-progress"], capsys)
  assert code == 2, (args, err)
  (line,) = err.strip().splitlines()
  return line


def test_errors_are_one_line(tmp_path, capsys, monkeypatch):
  run = _run_dir(tmp_path)
  (tmp_path / "d.gif").mkdir()
  (tmp_path / "afile").write_text("")
  for args, message in [
    ([str(run), "--out", str(tmp_path / "d.gif")], "is a directory, not a video file"),
    (
      [str(run), "--out", str(tmp_path / "afile" / "a.gif")],
      f"--out: {tmp_path / 'afile'} is a file, not a directory",
    ),
    ([str(tmp_path / "nothing")], "does not exist"),
    ([str(tmp_path)], f"{tmp_path} is a program directory: give one of its runs (sac)"),
    ([str(run), "--out", str(tmp_path / "a.avi")], "must end in .gif or .mp4"),
    ([str(run), "--seed", "5"], "has policies of seeds [0, 1]"),
    ([str(run), "--seed", "1", "--best"], "argument --best: not allowed with argument"),
    ([str(run), "--camera", "nope"], "--camera nope: the task's model has the cameras "),
  ]:
    line = _refused(capsys, monkeypatch, *args)
    assert line.startswith("error: ") and message in line, line
  # Without a display or EGL MuJoCo cannot draw: said in one line, in a fresh process (the
  # GL backend is chosen when MuJoCo is imported).
  done = _render(str(run), "--out", str(tmp_path / "a.gif"), MUJOCO_GL="glfw", DISPLAY="")
  assert done.returncode == 2, done.stderr
  (line,) = done.stderr.strip().splitlines()
  assert line.startswith("error: ") and "cannot render here" in line, line
  assert not (tmp_path / "a.gif").exists()


def test_a_damaged_summary_or_config_is_named_in_one_line(tmp_path, capsys, monkeypatch):
  run = _run_dir(tmp_path)
  summary, config = run / "summary.json", run / "config.json"
  for file, text, message in [
    (summary, '{"seeds": [0, 1], "final_', f"error: {summary} is not JSON (line 1: "),
    (summary, "[]", f"error: {summary} is not a run's summary (seeds and final_return)"),
    (
      summary,
      '{"seeds": [0, 1], "final_return": [null, null]}',
      f"error: --best: {summary} has no final return (every seed was dropped)",
    ),
    (
      summary,
      '{"seeds": [0, 1], "final_return": ["a", "b"]}',
      f"error: {summary} is not a run's summary (seeds and final_return)",
    ),
    (config, '{"algo": "sac", "tr', f"error: {config} is not JSON (line 1: "),
  ]:
    before = summary.read_text()
    file.write_text(text)
    line = _refused(capsys, monkeypatch, str(run), "--best")
    assert line.startswith(message), line
    summary.write_text(before)
    config.unlink(missing_ok=True)
  assert not (run / "videos").exists()
