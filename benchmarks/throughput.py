"""Speed of snac_jax against Brax's own SAC on MJX humanoid: one process, one device.

  python benchmarks/throughput.py --out DIR                # every part (GPU: ~20 min)
  python benchmarks/throughput.py --part ours --out DIR    # parts: update stages ours brax
  python benchmarks/throughput.py --part brax --merge DIR/ours.json --out DIR
  python benchmarks/throughput.py --part stages --stage replay --out DIR  # some stage rows
  python benchmarks/throughput.py --quick --out DIR        # tiny CPU configuration (CI)

Parts:
  update   µs per `update` for 1, 5, 10 and 32 vmapped runs: sac, snac, and both as one
           agent (the trainer's grouping), with the logged diagnostics and without.
  stages   where an iteration's time goes: environment step (three ways), replay buffer,
           acting, and the physics step of each task (those of config.FAST_SOLVER_ENVS with
           either solver).
  ours     the trainer's program at the paper protocol (num_envs=1, utd=1) and with
           num_envs=16, for 1, 5, 10 (5 seeds x sac/snac) and 32 (16 x sac/snac) runs.
  brax     Brax's SAC on the same task and settings, one seed. Brax trains seeds one after
           another, so its time for N runs is N times one run's: every "Brax, N runs" figure
           is derived from the one run, and the output says so.
  profile  a profiler trace of one learning chunk with num_envs=16 and 10 runs: the device's
           busy time per iteration against the wall time, and the kernels that take it.
  halfcheetah  returns of SAC trained with Brax's halfcheetah solver and with the fast one.

Each part writes DIR/<part>.json; the ratio table uses every part measured in this call
or merged from an earlier call on the same card (--merge). `--quick` asserts no speed.
"""

import argparse
import collections
import concurrent.futures
import dataclasses
import datetime
import functools
import gzip
import json
import os
import pathlib
import re
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import snac_jax as sj
from snac_jax import envs, replay, studies
from snac_jax.cli import Parser, positive_ints
from snac_jax.config import TrainConfig, padded_fields
from snac_jax.run import Run
from snac_jax.trainer import layout, make_train, seed_keys

PARTS = ("update", "stages", "ours", "brax", "profile", "halfcheetah")
# Speed levers measured before the agents adopt one (issue 24), applied before any agent
# is built; the numbers stay equal to float rounding.
LEVERS = {
  "flat-adam": "Adam over one flat vector per network (optax.flatten)",
  "stacked-critics": "the targets' pass and the critics' pass as one pass of both stacked",
}


def stacked_critic_step(
  critics, tx, net, target_net, opt_state, batch, next_action, target_of, c, present
):
  """`agents.common.critic_step` with the targets on (s', a') and the critics on (s, a)
  as one pass of the two ensembles stacked. The gradient goes to the critics alone, but
  its backward pass runs over both halves: 21% more FLOPs per sac+snac update at
  humanoid's sizes (XLA's cost analysis on a CPU)."""
  from snac_jax.agents import common
  from snac_jax.losses.sac import critic_loss

  both = lambda target, online: jnp.stack([target, online])
  obs, action = both(batch.next_obs, batch.obs), both(next_action, batch.action)

  def loss_fn(params):
    nets = jax.tree.map(both, target_net, net.replace(params=params))
    qs, new = jax.vmap(lambda n, o, a: critics(n, o, a, True, c))(nets, obs, action)
    target = target_of(common.masked(qs[0], present, jnp.inf))
    loss = critic_loss(common.masked(qs[1], present, target), target)
    return loss, (qs[1], target, new.spectral)

  loss, (q, target, spectral), grads, params, opt_state = common.gradient_step(
    loss_fn, net.params, opt_state, tx
  )
  half = lambda i: jax.tree.map(lambda x: x[i], spectral)
  new_target = target_net.replace(spectral=half(0))
  return loss, q, target, grads, net.replace(params=params, spectral=half(1)), new_target, opt_state


def apply_lever(name: str) -> None:
  """Builds every agent of this process with lever `name`."""
  import optax

  from snac_jax.agents import common

  if name == "flat-adam":
    common.adam = lambda lr: optax.flatten(optax.inject_hyperparams(optax.adam)(learning_rate=lr))
  elif name == "stacked-critics":
    common.critic_step = stacked_critic_step


@dataclasses.dataclass(frozen=True)
class Settings:
  env: str = "humanoid"
  width: int = 256
  batch_size: int = 256
  buffer_size: int = 1_000_000
  update_runs: tuple = (1, 5, 10, 32)
  # Agents of the update part ("+" joins presets into one agent, runs split evenly; "@N"
  # times it at N runs only, else at every `update_runs`), and whether it times only
  # updates without logged metrics (at every runs count).
  update_algos: tuple = ("sac", "snac", "sac+snac")
  update_unlogged_only: bool = False
  count_kernels: bool = False  # trace each timed program once more: kernels per step (GPU)
  iterations: int = 200  # scan length of each stage and update timing
  stage_runs: int = 10
  solver_envs: tuple = ("humanoid", "halfcheetah", "hopper", "walker2d")
  # (num_envs, runs): runs 1 and 5 are sac seeds; 10 and 32 are half sac, half snac.
  ours: tuple = ((1, 1), (1, 5), (1, 10), (1, 32), (16, 1), (16, 5), (16, 10))
  big_buffer_runs: int = 10  # more runs than this get `small_buffer_size` (device memory)
  small_buffer_size: int = 500_000
  chunk_steps: int = 1000  # environment steps per run per timed chunk (num_envs=1)
  warmup: int | None = None  # None: one chunk of random actions before the timed chunks
  episode_length: int = 1000
  stage_num_envs: tuple = (1, 16)
  timed_chunks: int = 2
  brax_num_envs: tuple = (1, 16)
  brax_epoch_steps: int = 1000  # environment steps per Brax training epoch (num_envs=1)
  cheetah_steps: int = 30_000
  cheetah_seeds: int = 3
  compile_threads: int = 8  # programs compiled at once (each part's; the host has 16 cores)
  stage_filter: tuple = ()  # only the stage rows whose label contains one of these
  profile: tuple = (16, 10)  # (num_envs, runs) of the profiled program
  profile_top: int = 40  # kernels kept in the profile's row
  profile_keep: str = ""  # copy the trace (perfetto JSON, gzipped) here
  pad_depths: bool = False  # the ours part's programs: TrainConfig.pad_depths


# The tests' tiny run (tests/helpers.py TINY, sac and snac): its program is in their cache.
QUICK = Settings(
  env="inverted_pendulum",
  width=16,
  batch_size=32,
  buffer_size=1000,
  update_runs=(2,),
  iterations=10,
  stage_runs=2,
  solver_envs=("inverted_pendulum",),
  ours=((2, 4),),
  big_buffer_runs=4,
  chunk_steps=200,
  warmup=100,
  episode_length=50,
  stage_num_envs=(1,),
  timed_chunks=1,
  brax_num_envs=(2,),
  brax_epoch_steps=40,
  cheetah_steps=0,
  profile=(2, 4),
)


def median_time(fn, *args, repeat: int = 3) -> float:
  """Median wall seconds of `fn(*args)` after one warm-up call, waiting for the device."""
  jax.block_until_ready(fn(*args))
  times = []
  for _ in range(repeat):
    t = time.perf_counter()
    jax.block_until_ready(fn(*args))
    times.append(time.perf_counter() - t)
  return statistics.median(times)


def compile_parallel(jobs: dict, threads: int) -> dict:
  """Runs `{name: () -> compiled program}` at once in threads (XLA compiles without the GIL).

  Returns `{name: (compiled, seconds)}`; the seconds of programs compiled together overlap,
  so they bound each program's compile time from above.
  """

  def timed(thunk):
    t = time.perf_counter()
    compiled = thunk()
    return compiled, time.perf_counter() - t

  with concurrent.futures.ThreadPoolExecutor(max(1, min(threads, len(jobs)))) as pool:
    futures = {name: pool.submit(timed, thunk) for name, thunk in jobs.items()}
    return {name: future.result() for name, future in futures.items()}


def sizes(env_name: str) -> tuple[int, int]:
  env = envs.make_env(env_name)
  return env.observation_size, env.action_size


def device_memory() -> dict:
  """Bytes in use on the device now and at most so far in this process (GPU; {} on CPU)."""
  stats = jax.devices()[0].memory_stats() or {}
  names = {"bytes_in_use": "device_bytes_in_use", "peak_bytes_in_use": "device_peak_bytes"}
  return {ours: stats[theirs] for theirs, ours in names.items() if theirs in stats}


def checksum(tree) -> jax.Array:
  """The sum of every entry of every leaf: using all of `tree` keeps XLA from dropping any
  of the work that made it."""
  return sum(jnp.sum(x) for x in jax.tree.leaves(tree))


def random_batch(key, runs, batch_size, obs_size, action_size) -> sj.Transition:
  k = jax.random.split(key, 4)
  return sj.Transition(
    obs=jax.random.normal(k[0], (runs, batch_size, obs_size)),
    action=jax.random.uniform(k[1], (runs, batch_size, action_size), minval=-1, maxval=1),
    reward=jax.random.normal(k[2], (runs, batch_size)),
    next_obs=jax.random.normal(k[3], (runs, batch_size, obs_size)),
    done=jnp.zeros((runs, batch_size)),
  )


# Every config the paper's humanoid studies train, in one program (issue 24's "whole-paper"
# row, `--ours 16xpaper`; the `paper` study's): 8 presets, 5 seeds each, an agent per depth
# (three; one with --pad-depths).
WHOLE_PAPER = studies.STUDIES["paper"].algos


def agent_presets(runs: int | str) -> tuple[list[str], int]:
  """Presets and seeds each: sac alone for 1 or 5 runs, else half sac, half snac; "paper":
  `WHOLE_PAPER` at 5 seeds."""
  if runs == "paper":
    return list(WHOLE_PAPER), 5
  if runs > 1 and runs % 2 == 0:
    return ["sac", "snac"], runs // 2
  return ["sac"], runs


class Stage(NamedTuple):
  """A scan of `Settings.iterations` steps of one stage, timed on its own."""

  row: dict  # what it measures: stage, runs, num_envs, ...
  fn: Callable  # (carry, key) -> (carry, scalar)
  args: Callable[[], tuple]  # built only just before timing (replay buffers are large)
  donate: bool = False  # the carry is donated: each call is fed the last one's


def measure(stages: list[Stage], s: Settings) -> Iterator[dict]:
  """Compiles every stage at once, then times them one after another: µs per step. With
  `s.count_kernels` each program is traced once more after all are timed (no profiler
  session before a timing): kernels per step."""
  compiled = compile_parallel(
    {
      i: functools.partial(
        lambda st: (
          jax.jit(st.fn, donate_argnums=(0,) if st.donate else ())
          .lower(*jax.eval_shape(st.args))
          .compile()
        ),
        st,
      )
      for i, st in enumerate(stages)
    },
    s.compile_threads,
  )
  rows, label_width = [], max([62, *(len(st.row["label"]) for st in stages)])
  for i, stage in enumerate(stages):
    program, compile_s = compiled[i]
    args = stage.args()
    if stage.donate:
      out = jax.block_until_ready(program(*args))
      t = time.perf_counter()
      out = jax.block_until_ready(program(out[0], *args[1:]))
      seconds = time.perf_counter() - t
    else:
      seconds = median_time(program, *args)
      out = program(*args)
    row = stage.row | {
      "us_per_step": seconds / s.iterations * 1e6,
      "compile_s": compile_s,
      "compiled_with": len(stages),
      "checksum": float(out[1]),
    }
    del args, out
    print(
      f"{row['label']:{label_width}s} runs {row['runs']:3d} x {row['num_envs']:2d}: "
      f"{row['us_per_step']:9.1f} µs",
      flush=True,
    )
    if s.count_kernels:
      rows.append(row)
    else:
      yield row
  for i, (stage, row) in enumerate(zip(stages, rows)) if s.count_kernels else ():
    if not stage.donate:  # one more call, traced
      program, args = compiled[i][0], stage.args()
      events, _ = device_trace(lambda: jax.block_until_ready(program(*args)))
      row["kernels_per_step"] = len(events) / s.iterations if events else None
      del args
    if kernels := row.get("kernels_per_step"):
      print(f"{row['label']:{label_width}s} {kernels:.0f} kernels per step", flush=True)
    yield row


# --- update -------------------------------------------------------------------------------


def update_stages(s: Settings) -> list[Stage]:
  """The update part's programs: `s.iterations` updates of each agent of `s.update_algos`
  (its presets as one agent, runs split evenly) on one fixed batch, with the diagnostics
  the trainer logs at a logging point and without (every other update; without, at 10 and
  the most runs only, unless `s.update_unlogged_only`)."""
  obs_size, action_size = sizes(s.env)
  stages = []
  for entry in s.update_algos:
    algo, _, pinned = entry.partition("@")
    presets = [sj.preset(a, width=s.width) for a in algo.split("+")]
    agent, members = sj.make_agent(presets, obs_size, action_size), len(presets)
    for runs in (int(pinned),) if pinned else s.update_runs:
      if runs % members:
        continue
      for keep_metrics in (False,) if s.update_unlogged_only else (True, False):
        if not (keep_metrics or s.update_unlogged_only or runs in (10, max(s.update_runs))):
          continue

        def many(states, batch, agent=agent, keep_metrics=keep_metrics):
          def body(states, _):
            states, metrics = jax.vmap(agent.update)(states, batch)
            return states, metrics if keep_metrics else metrics["loss/critic"]

          states, metrics = jax.lax.scan(body, states, None, length=s.iterations)
          return states, checksum(metrics)  # else XLA drops the diagnostics' work

        def args(agent=agent, runs=runs, members=members):
          keys = jax.random.split(jax.random.PRNGKey(0), runs)
          member = jnp.repeat(jnp.arange(members), runs // members)
          return (
            jax.jit(jax.vmap(agent.init))(keys, member),
            random_batch(jax.random.PRNGKey(1), runs, s.batch_size, obs_size, action_size),
          )

        label = f"update {algo}" + (" (one agent)" if members > 1 else "")
        label += "" if keep_metrics else " without logged metrics"
        stages.append(
          Stage(
            {
              "label": label,
              "algo": algo,
              "runs": runs,
              "num_envs": 1,
              "metrics": keep_metrics,
              "batch_size": s.batch_size,
              "width": s.width,
            },
            many,
            args,
          )
        )
  return stages


def part_update(s: Settings) -> Iterator[dict]:
  """sac and snac each as their own agent, and both as one agent (half the runs each, the
  trainer's grouping), or `s.update_algos`, with the diagnostics the trainer logs at a
  logging point and without (`update_stages`)."""
  yield from measure(update_stages(s), s)


# --- stages -------------------------------------------------------------------------------


def _env_stage(label, env, step_fn, runs, num_envs, s, **extra) -> Stage:
  """Steps of `runs x num_envs` envs under random actions; the scalar counts ended episodes."""

  def many(states, key):
    def body(carry, _):
      states, key = carry
      key, key_action = jax.random.split(key)
      action = jax.random.uniform(
        key_action, (runs, num_envs, env.action_size), minval=-1, maxval=1
      )
      states, _ = step_fn(states, action)
      return (states, key), jnp.sum(states.episode_done)

    (states, _), ended = jax.lax.scan(body, (states, key), None, length=s.iterations)
    return states, jnp.sum(ended)

  def args():
    keys = jax.random.split(jax.random.PRNGKey(0), runs * num_envs).reshape(runs, num_envs, -1)
    return jax.jit(jax.vmap(jax.vmap(env.reset)))(keys), jax.random.PRNGKey(1)

  return Stage({"label": label, "runs": runs, "num_envs": num_envs} | extra, many, args)


def part_stages(s: Settings) -> Iterator[dict]:
  runs = s.stage_runs
  env = envs.make_env(s.env, s.episode_length)
  physics = envs.make_env(s.env, s.episode_length, auto_reset=False)
  stages = [
    _env_stage(
      "env step, reset every step (vmap of step)", env, jax.vmap(jax.vmap(env.step)), runs, 1, s
    ),
    _env_stage(
      "env step, reset when an episode ended (step_batch)", env, env.step_batch, runs, 1, s
    ),
    _env_stage("env step, physics only (no reset)", physics, physics.step_batch, runs, 1, s),
  ]
  stages += [
    _env_stage(
      "env step, reset when an episode ended (step_batch)", env, env.step_batch, runs, num_envs, s
    )
    for num_envs in s.stage_num_envs[1:]
  ]
  for name in s.solver_envs:
    for fast in (True, False) if name in envs.FAST_SOLVER_ENVS else (True,):
      one = envs.make_env(name, auto_reset=False, fast_solver=fast)
      label = (
        ""
        if name not in envs.FAST_SOLVER_ENVS
        else " (fast solver)"
        if fast
        else " (Brax's solver)"
      )
      stages.append(
        _env_stage(
          f"{name} physics{label}", one, one.step_batch, 1, 1, s, task=name, fast_solver=fast
        )
      )

  obs_size, action_size = env.observation_size, env.action_size
  for num_envs in s.stage_num_envs:

    def add_sample(buffers, key, num_envs=num_envs):
      batch = random_batch(jax.random.PRNGKey(2), runs, num_envs, obs_size, action_size)

      def body(carry, _):
        buffers, key = carry
        key, key_sample = jax.random.split(key)
        buffers = jax.vmap(replay.add)(buffers, batch, jnp.zeros((runs, num_envs)))
        sample = jax.vmap(lambda b, k: replay.sample_many(b, k, num_envs, s.batch_size))(
          buffers, jax.random.split(key_sample, runs)
        )
        return (buffers, key), checksum(sample)  # else XLA gathers only what is summed

      (buffers, _), total = jax.lax.scan(body, (buffers, key), None, length=s.iterations)
      return buffers, jnp.sum(total)

    buffers = lambda: (
      jax.jit(
        jax.vmap(
          lambda _: replay.init(s.buffer_size, obs_size, action_size, num_envs, s.episode_length)
        )
      )(jnp.arange(runs)),
      jax.random.PRNGKey(3),
    )
    stages.append(
      Stage(
        {
          "label": f"replay add {num_envs} + sample {num_envs} batches of {s.batch_size}",
          "runs": runs,
          "num_envs": num_envs,
          "buffer_size": s.buffer_size,
        },
        add_sample,
        buffers,
        donate=True,
      )
    )

  agent = sj.make_agent(sj.preset("sac", width=s.width), obs_size, action_size)

  def act_many(states, key):
    obs = jax.random.normal(jax.random.PRNGKey(5), (runs, 1, obs_size))

    def body(key, _):
      key, key_act = jax.random.split(key)
      return key, jnp.sum(jax.vmap(agent.act)(states, obs, jax.random.split(key_act, runs)))

    key, total = jax.lax.scan(body, key, None, length=s.iterations)
    return key, jnp.sum(total)

  agents = lambda: (
    jax.jit(jax.vmap(agent.init))(jax.random.split(jax.random.PRNGKey(0), runs)),
    jax.random.PRNGKey(6),
  )
  stages.append(
    Stage(
      {"label": "act (sac actor, one observation per run)", "runs": runs, "num_envs": 1},
      act_many,
      agents,
    )
  )
  if s.stage_filter:
    stages = [st for st in stages if any(text in st.row["label"] for text in s.stage_filter)]
    if not stages:
      raise ValueError(f"--stage {' '.join(s.stage_filter)} matches no stage row")
  yield from measure(stages, s)


# --- ours ---------------------------------------------------------------------------------


def _train_config(s: Settings, num_envs: int, runs: int | str) -> tuple[list, TrainConfig]:
  names, seeds = agent_presets(runs)
  chunk = -(-s.chunk_steps // num_envs) * num_envs
  big = len(names) * seeds <= s.big_buffer_runs
  buffer_size = s.buffer_size if big else s.small_buffer_size
  cfg = TrainConfig(
    env=s.env,
    seeds=seeds,
    num_envs=num_envs,
    utd=1,
    batch_size=s.batch_size,
    buffer_size=buffer_size,
    warmup=chunk if s.warmup is None else s.warmup,
    log_every=chunk,
    eval_every=chunk,
    steps=chunk * (1 + s.timed_chunks),
    episode_length=s.episode_length,
    pad_depths=s.pad_depths,
  )
  return names, cfg


def _run_chunks(
  s: Settings, names: list, cfg: TrainConfig, program, state, last, extra: dict
) -> dict:
  """One chunk of random actions, then `s.timed_chunks` timed chunks of training."""
  chunk = cfg.log_every
  log = jnp.asarray(True)  # every chunk ends at a logging point, as in the trainer
  state, last, out = program(state, last, jnp.asarray(0, jnp.int32), log)
  jax.device_get(out)
  times = []
  for k in range(s.timed_chunks):
    t = time.perf_counter()
    state, last, out = program(state, last, jnp.asarray(chunk * (k + 1), jnp.int32), log)
    out = jax.device_get(out)
    times.append(time.perf_counter() - t)
  per_run = chunk / statistics.median(times)
  runs = cfg.seeds * len(names)
  row = (
    {
      "runs": runs,
      "num_envs": cfg.num_envs,
      "utd": 1,
      "agents": names,
      # updates per step: one per agent group (critic counts padded, depths with pad_depths)
      "groups": len(layout([sj.preset(n) for n in names], 1, padded_fields(cfg)).groups),
      "pad_depths": cfg.pad_depths,
      "seeds_per_agent": cfg.seeds,
      "buffer_size": cfg.buffer_size,
      "chunk_steps": chunk,
      "steps_per_s_per_run": per_run,
      "steps_per_s_total": per_run * runs,
      "us_per_iteration": 1e6 * statistics.median(times) / (chunk // cfg.num_envs),
      "finite": bool(all(np.all(v) for v in out["finite"].values())),
      "replay_bytes": sum(x.nbytes for x in jax.tree.leaves(state.replay)),
    }
    | device_memory()
    | extra
  )
  when = (
    f"first update {row['time_to_first_update_s']:.0f} s"
    if "time_to_first_update_s" in row
    else f"compile {row['compile_s']:.0f} s ({row['compiled_with']} at once)"
  )
  print(
    f"ours runs {runs:3d} num_envs {cfg.num_envs:2d}: {per_run:8.1f} steps/s/run, "
    f"{per_run * runs:9.1f} total, {row['us_per_iteration']:.0f} µs/iteration, {when}",
    flush=True,
  )
  return row


def part_ours(s: Settings) -> Iterator[dict]:
  """The first row is a trainer `Run` (building it is the time to first update); the other
  rows' programs then compile together, and each runs on its own."""
  plans = [_train_config(s, num_envs, runs) for num_envs, runs in s.ours]
  agents = lambda names: [sj.preset(name, width=s.width) for name in names]
  (names, cfg), rest = plans[0], plans[1:]
  t0 = time.perf_counter()
  run = Run(agents(names), cfg)
  state = jax.block_until_ready(run.state)
  first_update_s = time.perf_counter() - t0
  yield _run_chunks(
    s, names, cfg, run.chunk, state, run.last, {"time_to_first_update_s": first_update_s}
  )
  del run, state

  jobs, lasts = {}, {}
  for i, (names, cfg) in enumerate(rest):
    fns = make_train(agents(names), cfg)
    keys, lasts[i] = seed_keys(cfg), fns.metrics_like()
    jobs[i, "init"] = functools.partial(
      lambda fns, keys: jax.jit(fns.init).lower(keys).compile(), fns, keys
    )
    jobs[i, "chunk"] = functools.partial(
      lambda fns, keys, last: (
        jax.jit(fns.chunk, donate_argnums=(0, 1))
        .lower(jax.eval_shape(fns.init, keys), last, jnp.asarray(0, jnp.int32), jnp.asarray(True))
        .compile()
      ),
      fns,
      keys,
      lasts[i],
    )
  compiled = compile_parallel(jobs, s.compile_threads)
  for i, (names, cfg) in enumerate(rest):
    (init, _), (program, compile_s) = compiled.pop((i, "init")), compiled.pop((i, "chunk"))
    yield _run_chunks(
      s,
      names,
      cfg,
      program,
      init(seed_keys(cfg)),
      lasts.pop(i),
      {"compile_s": compile_s, "compiled_with": len(rest)},
    )
    del program


# --- profile ------------------------------------------------------------------------------


def _device_events(trace: dict) -> list[dict]:
  """The complete events of a Chrome/Perfetto trace that ran on a device (GPU) stream."""
  devices = {
    e["pid"]
    for e in trace["traceEvents"]
    if e.get("ph") == "M"
    and e.get("name") == "process_name"
    and "/device:" in e.get("args", {}).get("name", "")
  }
  return [e for e in trace["traceEvents"] if e.get("ph") == "X" and e.get("pid") in devices]


def device_trace(fn: Callable[[], Any]) -> tuple[list[dict], pathlib.Path]:
  """The device's kernel events while `fn()` runs under `jax.profiler`, and the trace."""
  trace_dir = pathlib.Path(tempfile.mkdtemp())
  options = jax.profiler.ProfileOptions()
  options.python_tracer_level = options.host_tracer_level = 0  # the device's kernels only
  with jax.profiler.trace(trace_dir, create_perfetto_trace=True, profiler_options=options):
    fn()
  (path,) = trace_dir.glob("**/perfetto_trace.json.gz")
  return _device_events(json.loads(gzip.decompress(path.read_bytes()))), path


def busy_us(events: list[dict]) -> float:
  """µs during which at least one of `events` ran (the union of their intervals)."""
  total, end = 0.0, -float("inf")
  for start, stop in sorted((e["ts"], e["ts"] + e["dur"]) for e in events):
    if stop > end:
      total += stop - max(start, end)
      end = stop
  return total


def part_profile(s: Settings) -> Iterator[dict]:
  """A profiler trace (`jax.profiler`) of one learning chunk of the 16-env, 10-run program:
  the device's busy time against the chunk's wall time, and the kernels that take it."""
  names, cfg = _train_config(s, *s.profile)
  run = Run([sj.preset(name, width=s.width) for name in names], cfg)
  state, last, chunk, log = run.state, run.last, cfg.log_every, jnp.asarray(True)
  for k in range(2):  # the warm-up chunk, then one learning chunk untraced
    t = time.perf_counter()
    state, last, out = run.chunk(state, last, jnp.asarray(k * chunk, jnp.int32), log)
    jax.device_get(out)
  untraced_us = 1e6 * (time.perf_counter() - t)  # XLA runs op by op while it is traced
  timed = {}

  def traced():
    t = time.perf_counter()
    jax.device_get(run.chunk(state, last, jnp.asarray(2 * chunk, jnp.int32), log)[2])
    timed["wall_us"] = 1e6 * (time.perf_counter() - t)

  events, path = device_trace(traced)
  wall_us = timed["wall_us"]
  iterations = chunk // cfg.num_envs
  kernels = collections.defaultdict(lambda: [0.0, 0])
  for e in events:
    kernels[e["name"]][0] += e["dur"]
    kernels[e["name"]][1] += 1
  top = sorted(kernels.items(), key=lambda kv: -kv[1][0])[: s.profile_top]
  row = {
    "runs": cfg.seeds * len(names),
    "num_envs": cfg.num_envs,
    "iterations": iterations,
    "wall_us_per_iteration": wall_us / iterations,
    "untraced_wall_us_per_iteration": untraced_us / iterations,
    "device_busy_us_per_iteration": busy_us(events) / iterations,
    "kernel_us_per_iteration": sum(v[0] for v in kernels.values()) / iterations,
    "kernels_per_iteration": len(events) / iterations,
    "trace_events": len(events),  # the trace keeps at most 1e6 events
    "top_kernels": [
      {"name": name, "us_per_iteration": us / iterations, "calls_per_iteration": n / iterations}
      for name, (us, n) in top
    ],
  }
  if s.profile_keep:
    shutil.copy(path, s.profile_keep)
  print(
    f"profile {row['runs']} runs x {row['num_envs']} envs: {row['wall_us_per_iteration']:.0f} "
    f"µs/iteration wall ({row['untraced_wall_us_per_iteration']:.0f} untraced), device busy "
    f"{row['device_busy_us_per_iteration']:.0f}, "
    f"{row['kernels_per_iteration']:.0f} kernels/iteration",
    flush=True,
  )
  for k in row["top_kernels"][:15]:
    print(f"  {k['us_per_iteration']:9.1f} µs  {k['calls_per_iteration']:7.1f}x  {k['name'][:90]}")
  yield row


# --- brax ---------------------------------------------------------------------------------


def _shim_device_put_replicated():
  """Brax 0.14's SAC calls `jax.device_put_replicated`, which current JAX removed."""
  if hasattr(jax, "device_put_replicated"):
    return

  def device_put_replicated(x, devices):
    mesh = jax.sharding.Mesh(np.array(devices), ("d",))
    sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("d"))
    return jax.tree.map(lambda a: jax.device_put(jnp.stack([a] * len(devices)), sharding), x)

  jax.device_put_replicated = device_put_replicated


def part_brax(s: Settings) -> Iterator[dict]:
  from brax import envs as brax_envs
  from brax.training.agents.sac import train as brax_sac

  _shim_device_put_replicated()
  for num_envs in s.brax_num_envs:
    epoch = -(-s.brax_epoch_steps // num_envs)  # actor steps per epoch
    prefill = s.batch_size
    calls = []
    t0 = time.perf_counter()
    brax_sac.train(
      environment=brax_envs.get_environment(s.env, backend="mjx"),
      num_timesteps=-(-prefill // num_envs) * num_envs + 2 * epoch * num_envs,
      episode_length=s.episode_length,
      num_envs=num_envs,
      num_eval_envs=10,
      learning_rate=3e-4,
      discounting=0.99,
      tau=0.005,
      batch_size=s.batch_size,
      num_evals=3,
      min_replay_size=prefill,
      max_replay_size=s.buffer_size,
      grad_updates_per_step=num_envs,
      deterministic_eval=True,
      seed=0,
      network_factory=lambda *a, **k: brax_sac.sac_networks.make_sac_networks(
        *a, hidden_layer_sizes=(s.width, s.width), **k
      ),
      progress_fn=lambda step, metrics: calls.append(
        (time.perf_counter() - t0, step, jax.device_get(metrics))
      ),
    )
    (t_init, _, _), (t_first, _, _), (t_second, _, m2) = calls
    sps = float(m2["training/sps"])
    epoch_s = epoch * num_envs / sps
    eval_s = t_second - t_first - epoch_s
    row = {
      "runs": 1,
      "num_envs": num_envs,
      "grad_updates_per_step": num_envs,
      "batch_size": s.batch_size,
      "buffer_size": s.buffer_size,
      "steps_per_s_per_run": sps,
      "epoch_env_steps": epoch * num_envs,
      "eval_s": eval_s,
      # The call up to the end of the first epoch, less that epoch's steady-state
      # stepping and the initial evaluation's rollout (its compile stays in).
      "time_to_first_update_s": t_first - epoch_s - eval_s,
      "first_progress_s": t_init,
    }
    yield row
    print(
      f"brax num_envs {num_envs:2d}: {sps:8.1f} steps/s (one run), time to first update "
      f"{row['time_to_first_update_s']:.0f} s (derived)",
      flush=True,
    )


# --- halfcheetah --------------------------------------------------------------------------


def part_halfcheetah(s: Settings) -> Iterator[dict]:
  for fast in (False, True):
    cfg = TrainConfig(
      env="halfcheetah",
      seeds=s.cheetah_seeds,
      num_envs=16,
      steps=s.cheetah_steps,
      warmup=5000,
      eval_every=s.cheetah_steps,
      log_every=s.cheetah_steps,
      buffer_size=s.buffer_size,
      batch_size=s.batch_size,
      fast_solver=fast,
    )
    summary = sj.train(sj.preset("sac", width=s.width), cfg)
    yield (
      {
        "fast_solver": fast,
        "steps": summary["steps"],
        "final_return": summary["final_return"],
        "return_mean": summary["return_mean"],
        "return_std": summary["return_std"],
        "train_steps_per_s_per_seed": summary["train_env_steps_per_s_per_seed"],
        "compile_s": summary["compile_s"],
      }
    )
    print(
      f"halfcheetah {'fast' if fast else 'brax'} solver: return "
      f"{summary['return_mean']:.0f} ± {summary['return_std']:.0f} after "
      f"{summary['steps']} steps, {summary['train_env_steps_per_s_per_seed']:.0f} "
      f"steps/s/seed",
      flush=True,
    )


# --- report -------------------------------------------------------------------------------


def ratios(results: dict) -> list[dict]:
  """Ours over Brax at the same num_envs; Brax's N runs take N times one run (derived)."""
  brax = {r["num_envs"]: r for r in results.get("brax", [])}
  out = []
  for r in results.get("ours", []):
    b = brax.get(r["num_envs"])
    if b is None:
      continue
    out.append(
      {
        "num_envs": r["num_envs"],
        "runs": r["runs"],
        "ours_total": r["steps_per_s_total"],
        "brax_total_derived": b["steps_per_s_per_run"],
        "speedup": r["steps_per_s_total"] / b["steps_per_s_per_run"],
        "per_run_ratio": r["steps_per_s_per_run"] / b["steps_per_s_per_run"],
      }
    )
  return out


def print_tables(results: dict) -> None:
  if results.get("update"):
    first = results["update"][0]
    print(
      f"\nUpdate latency, µs per update of every run (vmapped), batch "
      f"{first['batch_size']}, width {first['width']}"
    )
    label_width = max([40, *(len(r["label"]) for r in results["update"])])
    for r in results["update"]:
      print(f"{r['label']:{label_width}s} runs {r['runs']:3d}: {r['us_per_step']:8.1f}")
  if results.get("ours"):
    print("\nTraining throughput, environment steps per second (train only, no evaluation)")
    print(f"{'num_envs':>8} {'runs':>5} {'per run':>10} {'total':>10} {'µs/iter':>9}")
    for r in results["ours"]:
      print(
        f"{r['num_envs']:8d} {r['runs']:5d} {r['steps_per_s_per_run']:10.1f} "
        f"{r['steps_per_s_total']:10.1f} {r['us_per_iteration']:9.0f}"
      )
  if results.get("brax"):
    print("\nBrax SAC (one run; N runs take N times as long: derived, not measured)")
    for r in results["brax"]:
      print(
        f"num_envs {r['num_envs']:2d}: {r['steps_per_s_per_run']:8.1f} steps/s, time to "
        f"first update {r['time_to_first_update_s']:.0f} s"
      )
  table = ratios(results)
  if table:
    print("\nOurs / Brax (same card; Brax's N-run time derived as N x one run)")
    print(f"{'num_envs':>8} {'runs':>5} {'ours total':>11} {'brax total':>11} {'speedup':>8}")
    for r in table:
      print(
        f"{r['num_envs']:8d} {r['runs']:5d} {r['ours_total']:11.1f} "
        f"{r['brax_total_derived']:11.1f} {r['speedup']:7.1f}x"
      )


def parse_update_algos(text: str, update_runs: tuple[int, ...]) -> tuple[str, ...]:
  """The entries of an --update-algos value (presets joined by '+', then '@N'), checked:
  each must time at least one row, its runs splitting evenly over its presets."""
  algos = tuple(re.split(r",(?![^\[]*\])", text))  # not snac_2[-3,-2]'s
  for entry in algos:
    algo, _, pinned = entry.partition("@")
    if pinned and (not pinned.isdigit() or int(pinned) == 0):
      raise ValueError(f"{entry!r}: runs after '@' are a positive number")
    members = algo.split("+")
    for name in members:
      sj.preset(name)
    runs = (int(pinned),) if pinned else update_runs
    if all(r % len(members) for r in runs):
      raise ValueError(
        f"{entry!r}: {' or '.join(map(str, runs))} runs do not split evenly over its "
        f"{len(members)} presets"
      )
  return algos


def parse_ours(item: str) -> tuple[int, int | str]:
  """'16x10' -> (16, 10), '16xpaper' -> (16, 'paper'); ValueError otherwise."""
  envs_, runs = item.split("x")
  envs_, runs = int(envs_), runs if runs == "paper" else int(runs)
  if envs_ <= 0 or (runs != "paper" and runs <= 0):
    raise ValueError(item)
  return envs_, runs


def main(argv=None) -> dict:
  p = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument(
    "--part",
    action="append",
    choices=PARTS,
    help="part to run (repeatable; default: all but profile and halfcheetah)",
  )
  p.add_argument("--quick", action="store_true", help="tiny CPU configuration (CI)")
  p.add_argument(
    "--merge",
    action="append",
    default=[],
    help="JSON of an earlier call on the same card whose parts join the tables",
  )
  p.add_argument(
    "--ours",
    help="only these (num_envs x runs) of the ours part, e.g. 1x10,16x10; runs 'paper' is "
    "the whole-paper humanoid program (WHOLE_PAPER, 5 seeds each: 40 runs)",
  )
  p.add_argument(
    "--update-runs",
    type=positive_ints,
    help="only these vmapped runs of the update part, e.g. 10,32",
  )
  p.add_argument(
    "--update-algos",
    help="the update part's agents, e.g. sac+snac,snac_one@5,sac+snac+snac_one@15 ('+' joins "
    "presets into one agent whose runs split evenly; '@N': at N runs only)",
  )
  p.add_argument(
    "--update-without-metrics",
    action="store_true",
    help="the update part times only updates without logged metrics, at every --update-runs",
  )
  p.add_argument(
    "--stage",
    action="append",
    default=[],
    help="only the stage rows whose label contains this, e.g. replay (repeatable)",
  )
  p.add_argument(
    "--brax-envs", type=positive_ints, help="only these num_envs of the brax part, e.g. 1"
  )
  p.add_argument(
    "--full-buffers",
    action="store_true",
    help="every row of the ours part gets 1e6-transition buffers (default: 5e5 above 10 runs)",
  )
  p.add_argument(
    "--count-kernels",
    action="store_true",
    help="trace each timed update and stage program once more for its kernels per step "
    "(a GPU's; none on a CPU)",
  )
  p.add_argument("--keep-trace", help="copy the profile part's trace (perfetto JSON) here")
  p.add_argument(
    "--pad-depths",
    action="store_true",
    help="the ours part trains presets of different depths as one padded agent",
  )
  p.add_argument("--lever", choices=LEVERS, help="measure with this speed lever applied")
  p.add_argument("--out", required=True, help="directory for the JSON files")
  args = p.parse_args(argv)
  if args.lever:
    apply_lever(args.lever)
  settings = QUICK if args.quick else Settings()
  if args.brax_envs:
    settings = dataclasses.replace(settings, brax_num_envs=args.brax_envs)
  if args.full_buffers:
    settings = dataclasses.replace(settings, big_buffer_runs=10**9)
  if args.keep_trace:
    settings = dataclasses.replace(settings, profile_keep=args.keep_trace)
  if args.count_kernels:
    settings = dataclasses.replace(settings, count_kernels=True)
  if args.pad_depths:
    settings = dataclasses.replace(settings, pad_depths=True)
  if args.ours:
    try:
      chosen = tuple(parse_ours(item) for item in args.ours.split(","))
    except ValueError:
      p.error(
        f"--ours must be comma-separated ENVSxRUNS (RUNS a number or 'paper'), got {args.ours!r}"
      )
    settings = dataclasses.replace(settings, ours=chosen)
  if args.update_runs:
    settings = dataclasses.replace(settings, update_runs=args.update_runs)
  if args.update_algos:
    try:
      algos = parse_update_algos(args.update_algos, settings.update_runs)
    except ValueError as e:
      p.error(f"--update-algos: {e}")
    settings = dataclasses.replace(settings, update_algos=algos)
  if args.update_without_metrics:
    settings = dataclasses.replace(settings, update_unlogged_only=True)
  if args.stage:
    settings = dataclasses.replace(settings, stage_filter=tuple(args.stage))
  parts = args.part or [part for part in PARTS if part not in ("halfcheetah", "profile")]
  if args.stage and "stages" not in parts:
    p.error("--stage selects rows of the stages part: add --part stages")
  if args.quick and "halfcheetah" in parts:
    p.error("--quick has no halfcheetah part")
  out = pathlib.Path(args.out)
  out.mkdir(parents=True, exist_ok=True)
  device = jax.devices()[0].device_kind
  results = {}
  for path in args.merge:
    earlier = json.loads(pathlib.Path(path).read_text())
    if earlier["device"] != device:
      p.error(f"{path} was measured on {earlier['device']}, not {device}")
    results |= earlier["results"]
  header = {
    "device": device,
    "jax": jax.__version__,
    "quick": args.quick,
    "date": datetime.date.today().isoformat(),
    "command": " ".join(sys.argv),
    "xla_flags": os.environ.get("XLA_FLAGS", ""),
    "lever": args.lever,
    "settings": dataclasses.asdict(settings),
  }
  for part in parts:
    results[part] = []
    for row in globals()[f"part_{part}"](settings):  # written row by row: a cut run keeps some
      results[part].append(row)
      (out / f"{part}.json").write_text(
        json.dumps(header | {"results": {part: results[part]}}, indent=1)
      )
  summary = header | {"results": results, "ratios": ratios(results)}
  (out / "throughput.json").write_text(json.dumps(summary, indent=1))
  print_tables(results)
  return summary


if __name__ == "__main__":
  main()
