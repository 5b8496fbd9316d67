"""benchmarks/throughput.py --quick runs every part end to end (it asserts no speed).

Its trainer program is the tests' tiny sac+snac run (tests/helpers.py), so the compilation
cache serves one of the two.
"""

import dataclasses
import importlib.util
import json
import math
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import TINY_FLAGS

import snac_jax as sj

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))  # as when a script runs: its folder's modules


def _script(name: str):
  spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
  module = importlib.util.module_from_spec(spec)
  spec.loader.exec_module(module)
  return module


def _throughput():
  return _script("throughput")


@pytest.mark.slow
def test_throughput_quick_runs_every_part(tmp_path):
  throughput = _throughput()
  summary = throughput.main(["--quick", "--out", str(tmp_path)])
  saved = json.loads((tmp_path / "throughput.json").read_text())
  assert saved["results"].keys() == {"update", "stages", "ours", "brax"}
  assert {(r["algo"], r["runs"], r["metrics"]) for r in saved["results"]["update"]} == {
    (algo, 2, metrics) for algo in ("sac", "snac", "sac+snac") for metrics in (True, False)
  }
  positive = lambda x: isinstance(x, float) and math.isfinite(x) and x > 0
  assert all(positive(r["us_per_step"]) and r["compile_s"] > 0 for r in saved["results"]["update"])
  assert all(positive(r["us_per_step"]) for r in saved["results"]["stages"])
  assert [
    r["fast_solver"] for r in saved["results"]["stages"] if r.get("task") == "inverted_pendulum"
  ] == [True]
  (ours,) = saved["results"]["ours"]
  assert ours["agents"] == ["sac", "snac"] and ours["seeds_per_agent"] == 2 and ours["finite"]
  assert positive(ours["steps_per_s_per_run"]) and ours["runs"] == 4
  # The figures of a row are one measurement: total = per run x runs, and the iteration
  # time is num_envs steps at the per-run rate.
  assert ours["steps_per_s_total"] == pytest.approx(4 * ours["steps_per_s_per_run"])
  assert ours["us_per_iteration"] == pytest.approx(
    1e6 * ours["num_envs"] / ours["steps_per_s_per_run"]
  )
  (brax,) = saved["results"]["brax"]
  assert positive(brax["steps_per_s_per_run"]) and positive(brax["time_to_first_update_s"])
  assert brax["num_envs"] == ours["num_envs"]
  assert len(saved["ratios"]) == 1 and summary["ratios"] == saved["ratios"]
  for part in ("update", "stages", "ours", "brax"):
    assert json.loads((tmp_path / f"{part}.json").read_text())["results"].keys() == {part}


@pytest.mark.slow
def test_stage_filter_keeps_only_the_named_rows(tmp_path):
  _throughput().main(
    ["--quick", "--part", "stages", "--stage", "replay", "--stage", "act", "--out", str(tmp_path)]
  )
  rows = json.loads((tmp_path / "stages.json").read_text())["results"]["stages"]
  assert [r["label"].split()[0] for r in rows] == ["replay", "act"]
  with pytest.raises(ValueError, match="matches no stage row"):
    _throughput().main(
      ["--quick", "--part", "stages", "--stage", "no such stage", "--out", str(tmp_path)]
    )


def test_kernels_are_counted_only_after_every_program_is_timed(monkeypatch):
  # A profiler session before a timing could slow the rows timed after it, and so the
  # ratios between rows: every program is timed first, then each traced once.
  throughput, calls = _throughput(), []
  timed = lambda program, *args, repeat=3: calls.append("time") or 1e-3
  monkeypatch.setattr(throughput, "median_time", timed)
  monkeypatch.setattr(throughput, "device_trace", lambda fn: calls.append("trace") or ([1] * 20, 0))
  stage = lambda n: throughput.Stage(
    {"label": f"s{n}", "runs": n, "num_envs": 1}, lambda c: (c, c.sum()), lambda: (jnp.ones(n),)
  )
  settings = dataclasses.replace(throughput.QUICK, count_kernels=True)
  rows = list(throughput.measure([stage(1), stage(2), stage(3)], settings))
  assert calls == ["time"] * 3 + ["trace"] * 3
  assert [r["kernels_per_step"] for r in rows] == [2.0] * 3  # 20 events over 10 iterations
  assert [r["label"] for r in rows] == ["s1", "s2", "s3"]


def test_ratios_pair_rows_of_the_same_num_envs():
  results = {
    "ours": [
      {"num_envs": 1, "runs": 10, "steps_per_s_total": 2000.0, "steps_per_s_per_run": 200.0},
      {"num_envs": 16, "runs": 10, "steps_per_s_total": 9000.0, "steps_per_s_per_run": 900.0},
    ],
    "brax": [{"num_envs": 1, "steps_per_s_per_run": 100.0}],
  }
  (ratio,) = _throughput().ratios(results)  # no Brax row with 16 environments
  assert ratio == {
    "num_envs": 1,
    "runs": 10,
    "ours_total": 2000.0,
    "brax_total_derived": 100.0,
    "speedup": 20.0,
    "per_run_ratio": 2.0,
  }


def test_profile_counts_device_time_once_where_kernels_overlap():
  throughput = _throughput()
  trace = {
    "traceEvents": [
      {"ph": "M", "pid": 1, "name": "process_name", "args": {"name": "/device:GPU:0"}},
      {"ph": "M", "pid": 2, "name": "process_name", "args": {"name": "/host:CPU"}},
      {"ph": "X", "pid": 1, "tid": 1, "ts": 0.0, "dur": 10.0, "name": "gemm"},
      {"ph": "X", "pid": 1, "tid": 2, "ts": 5.0, "dur": 10.0, "name": "fusion"},  # overlaps
      {"ph": "X", "pid": 1, "tid": 1, "ts": 30.0, "dur": 5.0, "name": "fusion"},
      {"ph": "X", "pid": 2, "tid": 1, "ts": 0.0, "dur": 100.0, "name": "host work"},
    ]
  }
  events = throughput._device_events(trace)
  assert sorted(e["name"] for e in events) == ["fusion", "fusion", "gemm"]
  assert throughput.busy_us(events) == 20.0  # [0, 15] and [30, 35]


def _looped(first: int, second: int) -> str:
  """The optimised HLO (this machine's) of two scans of `first` and `second` trips, then a
  switch whose branches do none, one and two products."""
  import jax
  import jax.numpy as jnp

  def f(x, w, i):
    x = jax.lax.scan(lambda x, _: (jnp.tanh(x @ w), None), x, None, length=first)[0]
    x = jax.lax.scan(lambda x, _: (jnp.sin(x @ w), None), x, None, length=second)[0]
    one = lambda x: jnp.tanh(x @ w)
    return jax.lax.switch(i, [lambda x: x, one, lambda x: one(one(x))], x)

  x = jnp.ones((8, 8))
  return jax.jit(f).lower(x, x, 1).compile().as_text()


def test_kernel_census_counts_each_loop_body_once_per_trip():
  kernels = _script("kernels")
  entry, comps = kernels.parse(_looped(3, 5))
  loops = comps[entry].loops
  assert [loop.trip for loop in loops] == [3, 5]
  (branches,) = comps[entry].conditionals
  pick = lambda i: lambda names: names[i]
  counts = [sum(kernels.total(comps, entry, pick(i)).values()) for i in range(3)]
  assert counts[0] < counts[1] < counts[2]  # each product adds kernels
  assert sum(kernels.total(comps, entry).values()) == counts[2]  # default: the largest branch
  per_trip = [
    sum((kernels.total(comps, loop.body) + kernels.total(comps, loop.condition)).values())
    for loop in loops
  ]
  assert all(n > 0 for n in per_trip)
  # Twice the trips add exactly each loop's per-trip kernels once more per added trip.
  entry2, comps2 = kernels.parse(_looped(6, 10))
  doubled = sum(kernels.total(comps2, entry2, pick(1)).values())
  assert doubled - counts[1] == 3 * per_trip[0] + 5 * per_trip[1]
  with pytest.raises(ValueError, match="not an HLO module"):
    kernels.parse("hello")


@pytest.mark.parametrize(
  "flags, message",
  [
    (["--update-algos", "sac+snac@10,snac_4@5", "--spec", "absent.txtpb"], "--spec: absent.txtpb"),
    (["--update-algos", "sac+snac@3"], "--update-algos: 'sac+snac@3': 3 runs do not split"),
    (["--settings", "brax,newton9"], "--settings: 'newton9' is not one of brax, fast, "),
  ],
)
def test_kernel_census_flags_are_checked_before_it_compiles(flags, message, tmp_path, capsys):
  kernels = _script("kernels")
  with pytest.raises(SystemExit) as exit:
    kernels.main(["--part", "update", *flags, "--out", str(tmp_path)])
  assert exit.value.code == 2 and message in capsys.readouterr().err


def _sac_run(path: pathlib.Path, env: str, finals: list[float]) -> None:
  """A program directory of one sac run with two evaluations per seed, the last `finals`."""
  (path / "sac").mkdir(parents=True)
  (path / "config.json").write_text(json.dumps({"algos": ["sac"]}))
  path /= "sac"
  (path / "config.json").write_text(json.dumps({"algo": "sac", "train": {"env": env}}))
  lines = [
    {"step": step, "seed": seed, "eval/return": value if step == 2000 else 0.0}
    for step in (1000, 2000)
    for seed, value in enumerate(finals)
  ]
  (path / "metrics.jsonl").write_text("".join(json.dumps(l) + "\n" for l in lines))


def test_solver_returns_agree_only_within_the_seeds_spread(tmp_path):
  solver_returns = _script("solver_returns")
  finals = {  # hopper: means 100 apart, stds 163 and 82; walker2d: 600 apart, stds 82
    "hopper": {"brax": [800.0, 1000.0, 1200.0], "fast": [1000.0, 1100.0, 1200.0]},
    "walker2d": {"brax": [500.0, 600.0, 700.0], "fast": [1100.0, 1200.0, 1300.0]},
  }
  for task, solvers in finals.items():
    for solver, values in solvers.items():
      _sac_run(tmp_path / "solver" / f"{task}-{solver}" / f"{task}_1", task, values)
  out = solver_returns.main([str(tmp_path), "--out", str(tmp_path / "solver.json")])
  assert json.loads((tmp_path / "solver.json").read_text()) == out
  hopper, walker = out["hopper"], out["walker2d"]
  assert hopper["brax"]["returns"] == finals["hopper"]["brax"] and hopper["steps"] == [2000, 2000]
  assert hopper["agree"] and hopper["difference"] == pytest.approx(100.0)
  assert hopper["spread"] == pytest.approx(163.299, abs=1e-3)  # brax's, ddof 0
  assert not walker["agree"] and walker["difference"] == pytest.approx(600.0)
  assert walker["welch"]["statistic"] > 0 and walker["welch"]["pvalue"] < 0.01


@pytest.mark.slow
def test_one_agent_starts_equal_and_stays_within_rounding(tmp_path):
  out = _script("one_agent").main(["--quick", "--out", str(tmp_path)])
  assert json.loads((tmp_path / "one_agent.json").read_text())["rows"] == out["rows"]
  rows = {(r["updates"], r["algo"]): r for r in out["rows"]}
  assert set(rows) == {(n, a) for n in (0, 1, 10, 100) for a in ("sac", "snac")}
  for algo in ("sac", "snac"):
    start = rows[0, algo]["state"]
    assert start["leaves"] > 20 and start["equal"] == start["leaves"], start
    assert rows[1, algo]["metrics"]["leaves"] >= 20
  assert rows[1, "snac"]["compared"] == "the whole state"
  assert rows[1, "sac"]["compared"].startswith("parameters")
  # At these sizes the two stay within rounding for 100 updates (~1e-6 of each scale).
  for row in out["rows"]:
    parts = ("state", "metrics") if row["updates"] else ("state",)  # metrics after updates
    assert all(row[part]["max_scaled_diff"] < 1e-3 for part in parts), row


@pytest.mark.parametrize(
  "algos", [("sac", "snac"), ("td3", "sn_td3"), ("snac_one", "snac"), ("snac_2[-1]", "snac_4")]
)
def test_stacked_critics_lever_updates_as_the_agents_do(algos, monkeypatch):
  """The lever's one pass of targets and critics gives the two passes' states and metrics
  after several updates, for one agent of two configs vmapped over their runs."""
  from snac_jax.agents import common, make_agent
  from snac_jax.types import Transition

  throughput = _throughput()
  agent = make_agent([sj.preset(a, width=16) for a in algos], 5, 2)
  states = jax.vmap(agent.init)(jax.random.split(jax.random.key(0), 2), jnp.arange(2))
  k = jax.random.split(jax.random.key(1), 5)
  batch = Transition(
    obs=jax.random.normal(k[0], (2, 32, 5)),
    action=jax.random.uniform(k[1], (2, 32, 2), minval=-1, maxval=1),
    reward=jax.random.normal(k[2], (2, 32)),
    done=(jax.random.uniform(k[3], (2, 32)) < 0.2).astype(jnp.float32),
    next_obs=jax.random.normal(k[4], (2, 32, 5)),
  )

  def train(step):
    monkeypatch.setattr(common, "critic_step", step)
    update, out = jax.jit(jax.vmap(agent.update)), states
    for _ in range(4):
      out, metrics = update(out, batch)
    return jax.random.key_data(out.key), out.replace(key=None), metrics

  traced = []  # the lever's run must trace the lever, not reuse the first run's program

  def stacked(*args):
    traced.append(True)
    return throughput.stacked_critic_step(*args)

  ours, lever = train(common.critic_step), train(stacked)
  assert traced and len(jax.tree.leaves(ours)) > 30
  assert not np.allclose(
    ours[1].critic.params["layer0"]["kernel"], states.critic.params["layer0"]["kernel"]
  )
  for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(lever), strict=True):
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_faults_trains_the_tests_tiny_program():
  # Its run is TINY_FLAGS' (any --steps and checkpointing): the tests' cache serves it.
  from snac_jax import cli

  free = ("steps", "checkpoint_every", "no_progress")
  theirs, ours = vars(cli.parse(_script("faults").FLAGS)), vars(cli.parse(TINY_FLAGS))
  assert {k: v for k, v in theirs.items() if k not in free} == {
    k: v for k, v in ours.items() if k not in free
  }


@pytest.mark.slow
def test_faults_quick_resumes_each_killed_run_to_the_uninterrupted_numbers(tmp_path):
  # The run is the tests' TINY program (any --steps), so the session's cache serves it.
  faults = _script("faults")
  summary = faults.main(["--quick", "--out", str(tmp_path)])
  assert summary["result"] == (
    "1 of 1 resumed runs equal the uninterrupted run bitwise, metrics.jsonl one line per seed "
    "per point"
  )
  assert json.loads((tmp_path / "faults.json").read_text())["passed"] == 1
  kills = [k for t in summary["trials"] for k in t["kills"]]
  assert len(kills) == summary["kills"] >= 1 and all(k["moment"] for k in kills)
  # The comparison sees a difference in the last bit of one value.
  lines, final = faults.outcome(tmp_path / "reference")
  changed = [dict(l) for l in lines]
  changed[-1]["eval/return"] = math.nextafter(changed[-1]["eval/return"], math.inf)
  assert faults.same((json.loads(json.dumps(lines)), final), (lines, final))  # a copy
  assert not faults.same((changed, final), (lines, final))
  assert not faults.one_line_each(lines[:-1]) and faults.one_line_each(lines)


@pytest.mark.parametrize(
  "name",
  [
    "checkpoint",
    "faults",
    "kernels",
    "one_agent",
    "sharding",
    "solver_fidelity",
    "solver_returns",
    "throughput",
  ],
)
def test_a_bad_flag_of_a_benchmark_is_one_line(name, capsys):
  with pytest.raises(SystemExit) as info:
    _script(name).main(["--no-such-flag"])
  assert info.value.code == 2
  (line,) = capsys.readouterr().err.splitlines()  # no usage block
  assert line.startswith("error: "), line


@pytest.mark.parametrize(
  "name, argv, message",
  [
    ("faults", ["--n", "-3"], "error: argument --n: must be a positive integer, got '-3'"),
    (
      "faults",
      ["--quick", "--n", "5"],
      "error: --quick is 1 trial: it cannot be combined with --n",
    ),
    ("throughput", ["--update-runs", "10,0"], "error: argument --update-runs: must be comma-sep"),
    ("throughput", ["--ours", "16xabc"], "error: --ours must be comma-separated ENVSxRUNS"),
    ("throughput", ["--brax-envs", "x"], "error: argument --brax-envs: must be comma-separated"),
    ("throughput", ["--update-algos", "sac@0"], "error: --update-algos: 'sac@0': runs after '@'"),
    (
      "throughput",
      ["--update-algos", "sac+snac@5"],
      "error: --update-algos: 'sac+snac@5': 5 runs do not split evenly over its 2 presets",
    ),
    (
      "throughput",
      ["--update-runs", "1,5", "--update-algos", "sac,sac+snac"],
      "error: --update-algos: 'sac+snac': 1 or 5 runs do not split evenly over its 2 presets",
    ),
    ("checkpoint", ["--algo", "foo"], "error: unknown preset 'foo'"),
    ("checkpoint", ["--env", "pong"], "error: unknown env 'pong'"),
    ("checkpoint", ["--seeds", "0"], "error: argument --seeds: must be a positive integer"),
    ("solver_fidelity", ["--env", "pong"], "error: argument --env: invalid choice: 'pong'"),
    (
      "solver_fidelity",
      ["--env", "hopper", "--only", "brax,newton9"],
      "error: --only: settings are brax, fast, ",
    ),
    ("solver_fidelity", ["--env", "hopper", "--only", "fast"], "error: --only: settings are"),
    ("solver_fidelity", ["--env", "hopper", "--steps", "5"], "error: --steps must be at least 6"),
    (
      "solver_fidelity",
      ["--env", "hopper", "--policy", "/nonexistent/seed0.msgpack"],
      "error: --policy: /nonexistent/seed0.msgpack does not exist",
    ),
  ],
)
def test_a_bad_value_of_a_benchmark_is_one_line_before_anything_is_written(
  name, argv, message, tmp_path, capsys
):
  with pytest.raises(SystemExit) as info:
    _script(name).main([*argv, "--out", str(tmp_path / "out")])
  assert info.value.code == 2
  (line,) = capsys.readouterr().err.splitlines()
  assert line.startswith(message), line
  assert not any(tmp_path.iterdir())


def test_solver_fidelity_puts_brax_settings_at_no_distance_and_another_at_some(tmp_path):
  argv = ["--env", "inverted_double_pendulum", "--only", "brax,fast,newton2-ls4-euler"]
  argv += ["--envs", "4", "--steps", "20", "--horizon", "3", "--out", str(tmp_path)]
  out = _script("solver_fidelity").main(argv)
  assert json.loads((tmp_path / "solver_fidelity_inverted_double_pendulum.json").read_text()) == out
  assert out["samples"] == 2 and [r["setting"] for r in out["rows"]] == argv[3].split(",")
  brax, fast, _ = out["rows"]
  gaps = ("one_step_velocity_gap", "one_step_reward_gap", "horizon_return_gap")
  assert all(brax[g] == 0 for g in gaps) and brax["states_stepped_otherwise"] == 0
  assert brax["largest_state_gap"] == 0 < fast["largest_state_gap"]
  assert fast["one_step_velocity_gap"] > 0 and fast["options"]["opt.iterations"] == 1
  assert 0 < fast["states_stepped_otherwise"] <= 2 * 4
  assert {"jax", "mujoco", "mujoco-mjx"} <= out["versions"].keys()
  assert all(
    math.isfinite(r[g]) and r[g] >= 0 and r["ms_per_step"] > 0 for r in out["rows"] for g in gaps
  )
  assert out["actions"] == "uniform random"


def _untrained_policy(tmp_path, env_name: str):
  from brax import envs as brax_envs

  import snac_jax as sj

  env = brax_envs.get_environment(env_name, backend="mjx")
  cfg = sj.preset("sac", width=16)
  agent = sj.make_agent(cfg, obs_size=env.observation_size, action_size=env.action_size)
  policy = sj.policy.from_agent_state(
    agent.init(jax.random.key(0)),
    cfg,
    env.observation_size,
    env.action_size,
    env=env_name,
    seed=3,
    step=0,
  )
  return sj.policy.save(policy, tmp_path / "seed3.msgpack")


def test_solver_fidelity_with_a_policy_steps_the_states_it_visits(tmp_path):
  path = _untrained_policy(tmp_path, "inverted_double_pendulum")
  argv = ["--env", "inverted_double_pendulum", "--only", "brax,fast", "--envs", "4"]
  argv += ["--steps", "20", "--horizon", "3"]
  out = _script("solver_fidelity").main(
    [*argv, "--policy", str(path), "--out", str(tmp_path / "p")]
  )
  random = _script("solver_fidelity").main([*argv, "--out", str(tmp_path / "r")])
  assert out["actions"] == {
    "policy": str(path),
    "env": "inverted_double_pendulum",
    "seed": 3,
    "step": 0,
  }
  (brax, fast), (_, fast_random) = out["rows"], random["rows"]
  assert brax["states_stepped_otherwise"] == 0 and brax["largest_state_gap"] == 0
  assert fast["largest_state_gap"] > 0
  # other actions, so other states and gaps than the random actions' run
  assert fast["one_step_velocity_gap"] != fast_random["one_step_velocity_gap"]


def test_solver_fidelity_refuses_a_policy_of_another_task_before_sampling(
  tmp_path, capsys, monkeypatch
):
  path = _untrained_policy(tmp_path, "inverted_pendulum")
  script = _script("solver_fidelity")
  monkeypatch.setattr(script, "sample_states", lambda *a: 1 / 0)
  with pytest.raises(SystemExit) as info:
    script.main(["--env", "hopper", "--policy", str(path), "--out", str(tmp_path / "out")])
  assert info.value.code == 2
  (line,) = capsys.readouterr().err.splitlines()
  assert line.endswith(
    f"error: --policy: {path} is a policy of inverted_pendulum with 4 observations and 1 "
    "actions, not of hopper (11 and 3)"
  ), line
  assert not (tmp_path / "out").exists()


def test_solver_fidelity_acts_with_the_policy_as_the_trainer_collects(tmp_path):
  import snac_jax as sj

  script = _script("solver_fidelity")
  policy = sj.load_policy(_untrained_policy(tmp_path, "inverted_double_pendulum"))
  obs, key = jax.random.normal(jax.random.key(1), (5, policy.obs_size)), jax.random.key(2)
  acted = script.policy_actions(policy)(obs, key)
  sampled = jax.vmap(lambda o, k: policy.act(o, k, deterministic=False))(
    obs, jax.random.split(key, 5)
  )
  np.testing.assert_allclose(acted, sampled, rtol=1e-6, atol=1e-6)
  assert not np.allclose(acted, jax.vmap(policy.act)(obs), atol=1e-3)  # sampled, not the mean
  # the horizon acts on each step's own observations with the act it is given
  env, step = script.stepper("inverted_double_pendulum", {})
  state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), 2))
  seen = []
  record = lambda o, k: seen.append(o) or jnp.zeros((o.shape[0], env.action_size))
  script.horizon_return(step, state, 3, record, key)
  assert len(seen) == 3 and np.array_equal(seen[0], state.obs)
  assert not np.array_equal(seen[1], seen[0])


def test_solver_returns_without_runs_is_one_line_and_writes_nothing(tmp_path, capsys):
  solver_returns = _script("solver_returns")
  with pytest.raises(SystemExit) as info:
    solver_returns.main([str(tmp_path / "none"), "--out", str(tmp_path / "solver.json")])
  assert info.value.code == 2
  assert (
    capsys.readouterr().err
    == f"error: {tmp_path / 'none'} holds no solver/ directory (the returns step of run_gpu.sh)\n"
  )
  (tmp_path / "solver").mkdir()
  with pytest.raises(SystemExit):
    solver_returns.main([str(tmp_path), "--out", str(tmp_path / "solver.json")])
  assert "holds no task with a run of both settings" in capsys.readouterr().err
  assert not (tmp_path / "solver.json").exists()
