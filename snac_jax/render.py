"""A policy's episode as a video: rolled out on MJX, drawn by MuJoCo's renderer
(`mujoco.Renderer`), captioned with Pillow and encoded by imageio (GIF, or MP4 with
imageio-ffmpeg).

Without a display, MuJoCo needs `MUJOCO_GL=egl` (GPU or Mesa) or `osmesa` set before it
is imported; `experiments/render.py` sets egl unless told otherwise.
"""

import pathlib
import types
import warnings
from collections.abc import Callable, Iterable

import jax
import numpy as np

from snac_jax.policy import Policy


class Episode(types.SimpleNamespace):
  """One episode: `q`, `qd` (steps + 1, ...) from the reset on, `rewards` (steps,),
  `episode_return`, `dt` (seconds per step) and the `env` it ran on."""


def task_env(policy: Policy):
  """The policy's task (as its info names it), without auto-reset."""
  from snac_jax import envs

  info = dict(policy.info)
  return envs.make_env(
    info["env"], info["episode_length"], auto_reset=False, fast_solver=info["fast_solver"]
  )


def rollout(policy: Policy, key: jax.Array, env=None) -> Episode:
  """The deterministic policy's episode on its task (`env`, default `task_env(policy)`)
  from `env.reset(key)`, up to the episode's end or its time limit."""
  env = task_env(policy) if env is None else env

  def body(state, _):
    state, transition = env.step(state, Policy.act(policy, state.obs))
    pipeline = state.inner.pipeline_state
    return state, (pipeline.q, pipeline.qd, transition.reward, state.episode_done)

  def run(policy_key):
    first = env.reset(policy_key)
    _, (q, qd, reward, done) = jax.lax.scan(body, first, None, length=env.episode_length)
    start = first.inner.pipeline_state
    return start.q, start.qd, q, qd, reward, done

  q0, qd0, q, qd, reward, done = jax.device_get(jax.jit(run)(key))
  steps = int(np.argmax(done > 0)) + 1 if (done > 0).any() else len(done)
  return Episode(
    q=np.concatenate([q0[None], q[:steps]]),
    qd=np.concatenate([qd0[None], qd[:steps]]),
    rewards=reward[:steps],
    episode_return=float(reward[:steps].sum()),
    dt=float(env.env.dt),
    env=env,
  )


def cameras(env) -> list[str]:
  """The names of the cameras of the task's model."""
  import mujoco

  model = env.env.sys.mj_model
  return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]


def default_camera(env) -> str | int:
  """The task's tracking camera where its model has one ("track"), else MuJoCo's free one."""
  return "track" if "track" in cameras(env) else -1


def camera(env, name: str | None) -> str | int:
  """The camera `name` names on the task's model (default: `default_camera`): one of its
  cameras or -1 (MuJoCo's free camera); a one-line ValueError otherwise."""
  if name is None:
    return default_camera(env)
  if name in cameras(env) or name == "-1":
    return -1 if name == "-1" else name
  have = ", ".join(cameras(env)) or "none"
  raise ValueError(f"--camera {name}: the task's model has the cameras {have}, and -1 (free)")


def wrap(text: str, width: float, length: Callable[[str], float]) -> list[str]:
  """`text` in lines of whole words, each at most `width` long by `length` (a word longer
  than that is a line of its own)."""
  lines = []
  for word in text.split(" "):
    if lines and length(f"{lines[-1]} {word}") <= width:
      lines[-1] += f" {word}"
    else:
      lines.append(word)
  return lines


def frames(
  episode: Episode,
  every: int = 1,
  size: tuple[int, int] = (320, 240),
  camera: str | int | None = None,
  caption: str = "",
  progress: Callable[[Iterable], Iterable] = iter,
) -> list[np.ndarray]:
  """RGB frames (height, width, 3) of every `every`-th state, with `caption` drawn in the
  bottom corner (over as many lines as the width needs). A one-line RuntimeError when
  MuJoCo has no OpenGL context here."""
  import mujoco
  from PIL import Image, ImageDraw

  width, height = size
  model = episode.env.env.sys.mj_model
  camera = default_camera(episode.env) if camera is None else camera
  try:
    with warnings.catch_warnings():  # GLFW warns on its way to the error below
      warnings.simplefilter("ignore")
      renderer = mujoco.Renderer(model, height=height, width=width)
  except Exception as e:  # no display, no EGL/OSMesa: MuJoCo raises at the context
    raise RuntimeError(
      f"MuJoCo cannot render here ({type(e).__name__}: {str(e).splitlines()[0]}); without a "
      f"display set MUJOCO_GL=egl (NVIDIA or Mesa EGL) or MUJOCO_GL=osmesa"
    ) from None
  data, out = mujoco.MjData(model), []
  with renderer:
    for i in progress(range(0, len(episode.q), every)):
      data.qpos, data.qvel = episode.q[i], episode.qd[i]
      mujoco.mj_forward(model, data)
      renderer.update_scene(data, camera=camera)
      frame = Image.fromarray(renderer.render())
      if caption:
        draw = ImageDraw.Draw(frame)
        lines = wrap(caption, width - 12, draw.textlength)
        for j, line in enumerate(lines):
          draw.text((6, height - 16 - 12 * (len(lines) - 1 - j)), line, fill=(255, 255, 255))
      out.append(np.asarray(frame))
  return out


def write(frames: list[np.ndarray], path, fps: float) -> pathlib.Path:
  """Encodes `frames` to `path` (.gif, or .mp4 with imageio-ffmpeg installed)."""
  import imageio.v3 as iio

  path = pathlib.Path(path)
  if path.suffix == ".gif":
    iio.imwrite(path, np.stack(frames), duration=1000 / fps, loop=0)
  else:
    with warnings.catch_warnings():
      # imageio-ffmpeg starts ffmpeg with preexec_fn=os.setpgrp, which runs JAX's at-fork
      # warning; the child only calls setpgrp and execs, so none of JAX's locks matter.
      warnings.filterwarnings("ignore", r"os\.fork\(\) was called", RuntimeWarning)
      iio.imwrite(path, np.stack(frames), fps=fps, codec="libx264", macro_block_size=8)
  return path
