"""The host loop: compiled chunks one after another, logging, evaluation, checkpoints.

`Run` holds the device state of every run of a program (`snac_jax.trainer`) and a typed
`HostState` of the host's counters, checkpointed together; everything it reports is
computed by the pure helpers below from what the chunks return.
"""

import dataclasses
import hashlib
import json
import signal
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import multihost_utils

from snac_jax import policy
from snac_jax.config import (
  RESUMABLE,
  AgentConfig,
  TrainConfig,
  as_configs,
  check_updates,
  schedule,
  validate_train,
)
from snac_jax.diagnostics import own_metrics
from snac_jax.logging import shortest
from snac_jax.sharding import device_count, make_mesh, make_sharded_train, run_sharding, sharded
from snac_jax.trainer import Layout, compile_programs, seed_keys
from snac_jax.types import Metrics
from snac_jax.versions import session_versions, versions


class _ActorOnly(NamedTuple):
  """What `policy.from_agent_state` reads of an agent state."""

  actor: Any
  hyper: Any
  steps: Any


class NonFiniteError(RuntimeError):
  """A seed's loss or parameters became NaN/Inf; the last good checkpoint is intact."""


class Interrupted(Exception):
  """SIGINT/SIGTERM arrived at `step`; the run's checkpointer (if any) has written it."""

  def __init__(self, signum: int, step: int):
    super().__init__(f"{signal.Signals(signum).name} at step {step}")
    self.signum, self.step = signum, step


@dataclasses.dataclass
class HostState:
  """The host's counters of a program, checkpointed beside the device state (as JSON)."""

  step: int  # environment steps per run done
  episode_sum: list[float]  # per run: returns of training episodes since the last log
  episode_count: list[int]
  dropped: list[int] = dataclasses.field(default_factory=list)  # runs dropped for NaN
  final_return: list[float] | None = None  # per run: the last evaluation's return
  train_s: float = 0.0  # these four sum over every session of a resumed run
  eval_s: float = 0.0
  compile_s: float = 0.0
  wall_s: float = 0.0  # sessions before this one (this one's: `Run.elapsed`)
  run_order: str = "seed"  # `trainer.Layout`'s; checkpoints before it ordered by "config"
  # `trainer.Layout.groups`; None in checkpoints from before configs of other critic counts
  # and depths joined one agent (2026-12-18), whose groups `layout(..., padded=())` gives
  groups: list[list[int]] | None = None
  # the settings that wrote it (`identity`) and its state's `leaf_paths`; None in
  # checkpoints from before 2026-12-20
  identity: dict | None = None
  leaf_paths: str | None = None
  # per session: the step it started at and what ran it (`versions.versions`); checkpoints
  # from before 2026-12-21 read as one session of no record, from step 0
  sessions: list[dict] = dataclasses.field(default_factory=list)

  @classmethod
  def fresh(cls, runs: int, places: Layout, identity: dict, paths: str) -> "HostState":
    groups = [list(g) for g in places.groups]
    return cls(
      step=0,
      episode_sum=[0.0] * runs,
      episode_count=[0] * runs,
      groups=groups,
      identity=identity,
      leaf_paths=paths,
    )

  @classmethod
  def from_dict(cls, d: dict, where) -> "HostState":
    """From the host dict of checkpoint `where`; those written before a field existed get
    its default. A one-line ValueError naming `where` if it holds no host state."""
    names = {f.name for f in dataclasses.fields(cls)}
    if isinstance(d, dict) and "sessions" not in d and d.get("step"):  # steps of no record
      d = d | {"sessions": [{"step": 0}]}
    try:
      return cls(**{k: v for k, v in ({"run_order": "config"} | d).items() if k in names})
    except TypeError:  # not a dict, or a counter missing
      raise ValueError(f"checkpoint {where} holds no snac_jax host state") from None


def identity(configs: Sequence[AgentConfig], config: TrainConfig) -> dict:
  """The settings a resume may not change (all but `RESUMABLE`), as JSON reads them back."""
  train = {k: v for k, v in config.to_dict().items() if k not in RESUMABLE}
  return json.loads(json.dumps({"agents": [c.to_dict() for c in configs], "train": train}))


def leaf_paths(tree) -> str:
  """A digest of the paths of `tree`'s leaves in order: checkpoints keep leaves by index,
  so a version that orders or names them otherwise must not read them."""
  paths = [jax.tree_util.keystr(path) for path, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]
  return hashlib.sha256("\n".join(paths).encode()).hexdigest()[:16]


def changed_setting(written: dict, now: dict) -> str | None:
  """The first setting of `now` (an `identity`) that differs from `written`'s, in words;
  None if none does. Fields only one of them has (added or removed between the versions
  that wrote them) are left out."""
  if len(written["agents"]) != len(now["agents"]):
    return f"{len(written['agents'])} agent configs in it, {len(now['agents'])} here"
  pairs = [("train", written["train"], now["train"])] + [
    (f"agents[{i}]", a, b)
    for i, (a, b) in enumerate(zip(written["agents"], now["agents"], strict=True))
  ]
  for where, a, b in pairs:  # as config.json names them
    for key in sorted(a.keys() & b.keys()):
      if a[key] != b[key]:
        return f"{where}.{key} is {a[key]!r} in it, {b[key]!r} here"
  return None


def config_of(places: Layout, run: int) -> int:
  """The agent config that run `run` belongs to."""
  return next(g for g, runs in enumerate(places.runs) if run in runs)


def config_updates(last: tuple[Metrics, ...], places: Layout, configs) -> list[Metrics]:
  """Per agent config: its runs' rows of its group's update metrics, its own names only."""
  out = []
  for g, config in enumerate(configs):
    k = next(k for k, group in enumerate(places.groups) if g in group)
    rows = slice(places.groups[k].index(g), None, len(places.groups[k]))  # seed by seed
    depth = max(configs[i].hidden_layers for i in places.groups[k])
    out.append(own_metrics({name: v[rows] for name, v in last[k].items()}, config, depth))
  return out


def non_finite(finite: dict, runs: list[int]) -> dict[int, list[str]]:
  """Per run of `runs` whose flags say so: the non-finite quantities, parameters first."""
  rank = lambda name: (not name.startswith("params/"), not name.startswith("loss/"), name)
  bad = {
    i: sorted((n for n, ok in finite.items() if not np.asarray(ok)[i]), key=rank) for i in runs
  }
  return {i: names for i, names in bad.items() if names}


def summaries(host: HostState, places: Layout, config: TrainConfig, wall_s: float) -> list[dict]:
  """Per agent config: final evaluation return per seed (None if dropped), their mean and
  std (ddof 0), timings over every session, throughput (`env_steps_per_s_total` counts
  every run of the program), the card and what trained it (`versions.session_versions`)."""
  run_s, runs = host.train_s + host.eval_s, sum(len(r) for r in places.runs)
  out = []
  for seeds in places.runs:
    kept = [host.final_return[i] if i not in host.dropped else None for i in seeds]
    returns = np.asarray([r for r in kept if r is not None], np.float64)
    out.append(
      {
        "final_return": kept,
        "seeds": [config.seed + s for s in range(config.seeds)],
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "steps": host.step,
        "wall_clock_s": wall_s,
        "compile_s": host.compile_s,
        "train_s": host.train_s,
        "eval_s": host.eval_s,
        "env_steps_per_s_per_seed": host.step / run_s,
        "env_steps_per_s_total": host.step * runs / run_s,
        "train_env_steps_per_s_per_seed": host.step / host.train_s,
        "device": jax.devices()[0].device_kind,
        "versions": session_versions(host.sessions),
      }
    )
  return out


class Run:
  """A run in progress: compiled programs, the state of all runs and the host's counters.

  Args:
    agent_config: the agent, e.g. `preset("snac")`, or several (e.g. sac and snac), each
      trained on `config.seeds` seeds in the same program.
    config: the run.
    logger: receives `start(schedule, first_step)`, `log(step, metrics, active_seeds)` at
      every logging point, `note(message)` and `finish(summary)`; e.g.
      `snac_jax.logging.RunLogger`. With several agent configs, a list of one logger per
      config (or None).
    checkpointer: a `checkpoint.Checkpointer` of the whole program's state; with `resume`,
      the run continues from its newest intact checkpoint (`damaged` lists the newer ones,
      which are set aside; with none intact, the newest one's `DamagedCheckpoint` is raised).
    compiling: called with this Run once the state is restored (or the run is new), just
      before the programs compile.
  """

  def __init__(
    self,
    agent_config: AgentConfig | Sequence[AgentConfig],
    config: TrainConfig,
    logger=None,
    checkpointer=None,
    resume: bool = False,
    compiling: Callable[["Run"], None] | None = None,
  ):
    self.start_time = time.perf_counter()
    self.agent_configs = as_configs(agent_config)
    check_updates(validate_train(config))
    n = len(self.agent_configs)
    if not isinstance(logger, (list, tuple)) and logger is not None and n > 1:
      raise ValueError(f"{n} agent configs need a list of {n} loggers (or None), got one logger")
    self.loggers = list(logger) if isinstance(logger, (list, tuple)) else [logger] * n
    if len(self.loggers) != n:
      raise ValueError(f"{len(self.loggers)} loggers for {n} agent configs")
    self.mesh = make_mesh(device_count(config))
    # validates the agents and checks the replay memory per device, compiling nothing
    self.fns = make_sharded_train(self.agent_configs, config, self.mesh)
    self.config, self.sched, self.places = config, schedule(config), self.fns.layout
    self.checkpointer, self.runs = checkpointer, n * config.seeds
    self.last = sharded(self.fns.metrics_like(), self.mesh)
    keys = sharded(seed_keys(config), self.mesh)
    like = sharded(jax.eval_shape(self.fns.init, keys), self.mesh)
    settings, paths = identity(self.agent_configs, config), leaf_paths((like, self.last))
    self.host, self.damaged = HostState.fresh(self.runs, self.places, settings, paths), []
    if resume:
      if checkpointer is None or checkpointer.latest_step() is None:
        raise ValueError("nothing to resume: the run directory has no checkpoint")
      self._check_groups(checkpointer)
      (self.state, self.last), host, self.damaged = checkpointer.restore_intact((like, self.last))
      newest = max(set(checkpointer.manager.all_steps()) - {e.step for e in self.damaged})
      where = checkpointer.directory / str(newest)
      self.host = HostState.from_dict(host, where)
      if self.host.run_order != "seed" and n > 1:
        raise ValueError(
          "this checkpoint orders its runs config by config (written before 2026-12-15, "
          "snac_jax 0.1 at commit a270f1a or earlier): resume it with that version"
        )
      if self.host.leaf_paths not in (None, paths):
        raise ValueError(
          f"checkpoint {where} was written by a version whose state is laid out otherwise "
          "(its arrays' paths differ from this version's): resume it with that version"
        )
      changed = self.host.identity and changed_setting(self.host.identity, settings)
      if changed:
        raise ValueError(
          f"checkpoint {where} was written with other "
          f"settings than these ({changed}): its "
          "config.json was changed after the checkpoint was written, or the checkpoint is "
          "another run's"
        )
      if self.host.step > self.sched.steps:
        raise ValueError(f"the run is at step {self.host.step}, past --steps {self.sched.steps}")
    self.host.sessions.append({"step": self.host.step, **versions()})
    if compiling is not None:
      compiling(self)  # may still stop the run: nothing is changed before it
    if self.damaged:
      checkpointer.set_aside(self.damaged)
    t = time.perf_counter()
    programs = compile_programs(
      self.fns, like, self.last, None if resume else keys, run_sharding(self.mesh)
    )
    self.state = self.state if resume else programs.init(keys)
    self.chunk, self.evaluate = programs.chunk, programs.evaluate
    self.host.compile_s += time.perf_counter() - t
    loggers = {id(lg): lg for lg in self.loggers if lg is not None}.values()
    for note in self.sched.notes if loggers else ():  # once a program, not per agent config
      next(iter(loggers)).note(note)
    for lg in loggers:
      lg.start(self.sched, self.host.step)

  def _check_groups(self, checkpointer) -> None:
    """A one-line ValueError where the newest checkpoint whose host dict reads groups the
    agent configs into agents otherwise than this version does (its state has another
    structure)."""
    from snac_jax.checkpoint import DamagedCheckpoint
    from snac_jax.trainer import layout

    for step in sorted(checkpointer.manager.all_steps(), reverse=True):  # as restore_intact
      try:
        host = checkpointer.read_host(step)
        written = HostState.from_dict(host, checkpointer.directory / str(step)).groups
        break
      except DamagedCheckpoint:
        continue
    else:
      return  # none readable: `restore_intact` names them
    if written is None:
      written = [list(g) for g in layout(self.agent_configs, 1, padded=()).groups]
    now = [list(g) for g in self.places.groups]
    if written != now:
      raise ValueError(
        f"this checkpoint's program trains its agent configs as the agents {written}, these "
        f"settings as {now}: its config.json was changed after the checkpoint was written, "
        "or a version before 2026-12-18 (when other critic counts and depths joined one "
        "agent) wrote it and must resume it"
      )

  @property
  def active(self) -> list[int]:
    """Indices of the runs still reported (all but those dropped for NaN)."""
    return [i for i in range(self.runs) if i not in self.host.dropped]

  @property
  def elapsed(self) -> float:
    """Wall-clock seconds of the run over every session, this one included."""
    return self.host.wall_s + time.perf_counter() - self.start_time

  def save(self) -> None:
    """Checkpoints the current step (once: an interrupt right after a save adds none) and
    hands each logger that takes them (`policies(step, policies)`) its seeds' policies."""
    if self.checkpointer is not None and self.checkpointer.latest_step() != self.host.step:
      host = dataclasses.replace(self.host, wall_s=self.elapsed)
      self.checkpointer.save(self.host.step, (self.state, self.last), dataclasses.asdict(host))
    takers = [g for g, lg in enumerate(self.loggers) if hasattr(lg, "policies")]
    if takers or jax.process_count() > 1:  # gathering them is collective: every process
      everyone = self.policies()
      for g in takers:
        self.loggers[g].policies(self.host.step, everyone[g])

  def policies(self) -> list[list[policy.Policy]]:
    """Per agent config, per seed: the policy of that run now (dropped seeds included)."""
    agents = [(a.actor, a.hyper, a.steps) for a in self.state.agents]
    agents = multihost_utils.process_allgather(agents, tiled=True)  # every process's runs
    out = []
    for g, config in enumerate(self.agent_configs):
      k = next(k for k, group in enumerate(self.places.groups) if g in group)
      params = agents[k][0].params
      obs_size = params["layer0"]["kernel"].shape[-2]
      action_size = params["mean"]["kernel"].shape[-1]
      seeds = []
      for s, i in enumerate(self.places.runs[g]):
        row = self.places.group_runs[k].index(i)
        actor, hyper, steps = jax.tree.map(lambda x, row=row: jnp.asarray(x[row]), agents[k])
        state = _ActorOnly(actor, hyper, steps)
        info = dict(
          env=self.config.env,
          episode_length=self.config.episode_length,
          fast_solver=self.config.fast_solver,
          seed=self.config.seed + s,
          step=self.host.step,
          eval_episodes=self.config.eval_episodes,
        )
        seeds.append(policy.from_agent_state(state, config, obs_size, action_size, **info))
      out.append(seeds)
    return out

  def advance(self, until: int | None = None) -> None:
    """Trains to step `until` (default: the configured steps), chunk by chunk.

    Raises:
      NonFiniteError: a seed went NaN/Inf under `nan_policy="stop"`.
      Interrupted: SIGINT or SIGTERM; the step reached is checkpointed (with a checkpointer).
    """
    until, received, previous = self.sched.steps if until is None else until, [], {}

    def handler(signum, frame):
      del frame
      received.append(signum)
      signal.signal(signum, previous[signum])  # a second one is not deferred

    if threading.current_thread() is threading.main_thread():  # signals reach only it
      previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
      while self.host.step < until:
        self._chunk()
        if received:
          self.save()
          raise Interrupted(received[0], self.host.step)
    finally:
      for s, h in previous.items():
        signal.signal(s, h)

  def _chunk(self) -> None:
    host, sched = self.host, self.sched
    step = host.step + sched.chunk_steps
    at = lambda every: step % every == 0 or step == sched.steps
    t = time.perf_counter()
    args = (jnp.asarray(host.step, jnp.int32), jnp.asarray(at(sched.log_every)))
    state, last, out = self.chunk(self.state, self.last, *args)
    out = jax.device_get(out)
    host.train_s += time.perf_counter() - t
    self.state, self.last = None, None  # donated; a non-finite stop leaves only checkpoints
    self._check_finite(out["finite"], step)
    self.state, self.last, host.step = state, last, step
    host.episode_sum = (np.asarray(host.episode_sum) + out["return_sum"]).tolist()
    host.episode_count = (np.asarray(host.episode_count) + out["count"]).tolist()
    per_run, updates = {}, [{} for _ in self.agent_configs]  # per_run: one entry per run
    if at(sched.log_every):
      if out["learned"]:
        whole = multihost_utils.process_allgather(last, tiled=True)  # every process's runs
        updates = config_updates(whole, self.places, self.agent_configs)
      count = np.asarray(host.episode_count, np.float64)
      if count[self.active].min() > 0:
        per_run["train/episode_return"] = np.asarray(host.episode_sum) / np.maximum(count, 1)
        host.episode_sum, host.episode_count = [0.0] * self.runs, [0] * self.runs
    if at(sched.eval_every):
      t = time.perf_counter()
      evaluation = jax.device_get(self.evaluate(self.state, jnp.asarray(step, jnp.int32)))
      host.eval_s += time.perf_counter() - t
      host.final_return = [shortest(r) for r in np.asarray(evaluation["eval/return"])]
      per_run |= evaluation
    for g, logger in enumerate(self.loggers):
      seeds = self.places.runs[g]
      metrics = updates[g] | {k: np.asarray(v)[list(seeds)] for k, v in per_run.items()}
      if logger is not None and metrics:
        logger.log(step, metrics, [seeds.index(i) for i in self.active if i in seeds])
    if (sched.checkpoint_every and step % sched.checkpoint_every == 0) or step == sched.steps:
      self.save()

  def _check_finite(self, finite: dict, step: int) -> None:
    """Stops (or drops the seed) when any quantity of an active run is not finite."""
    for i, bad in non_finite(finite, self.active).items():
      g = config_of(self.places, i)
      index = self.places.runs[g].index(i)
      who = "" if len(self.agent_configs) == 1 else f"agent config {g}, "
      message = (
        f"{who}seed {self.config.seed + index} (index {index}) became non-finite "
        f"by step {step}: {', '.join(bad[:4])}{' ...' if len(bad) > 4 else ''}"
      )
      if self.config.nan_policy == "stop":
        kept = None if self.checkpointer is None else self.checkpointer.latest_step()
        where = (
          "no checkpoint was written yet" if kept is None else f"last good checkpoint: step {kept}"
        )
        raise NonFiniteError(f"{message}; {where}")
      self.host.dropped.append(i)
      if self.loggers[g] is not None:
        self.loggers[g].note(f"{message}; seed dropped")
    if any(not set(runs) & set(self.active) for runs in self.places.runs):
      raise NonFiniteError(
        f"every seed of an agent config was dropped for non-finite values by step {step}"
      )

  def summaries(self) -> list[dict]:
    """Per agent config: see `summaries` (the module function)."""
    return summaries(self.host, self.places, self.config, self.elapsed)

  def summary(self) -> dict:
    """The summary of a run of one agent config (see `summaries`)."""
    if len(self.agent_configs) != 1:
      raise ValueError("this run trains several agent configs: use summaries()")
    return self.summaries()[0]

  def finish(self) -> list[dict]:
    """Hands each logger its config's summary; returns `summaries()`."""
    out = self.summaries()
    for logger, summary in zip(self.loggers, out):
      if logger is not None:
        logger.finish(summary)
    return out


def train(
  agent_config: AgentConfig | Sequence[AgentConfig],
  config: TrainConfig,
  logger=None,
  checkpointer=None,
  resume: bool = False,
) -> dict | list[dict]:
  """Runs `config.seeds` seeds of each agent config to `config.steps`, in one program.

  Args:
    agent_config: the agent, e.g. `preset("snac")`, or a sequence of them.
    config: the run.
    logger: optional sink for metrics (see `Run`), e.g. `snac_jax.logging.RunLogger`;
      one per agent config when there are several.
    checkpointer: optional `checkpoint.Checkpointer`.
    resume: continue from the checkpointer's latest checkpoint.

  Returns:
    Summary dict (a list of them, one per agent config, for a sequence): final
    evaluation return per seed, mean, std, timings, throughput.
  """
  run = Run(agent_config, config, logger, checkpointer, resume)
  run.advance()
  summaries = run.finish()
  return summaries[0] if isinstance(agent_config, AgentConfig) else summaries
