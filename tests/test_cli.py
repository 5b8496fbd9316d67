"""experiments/run.py: a tiny run's output files, and bad flags failing fast."""

import importlib
import json
import pathlib
import shutil
import subprocess
import sys

import jax
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "experiments"))
import run  # noqa: E402
from helpers import TINY_FLAGS, checkout_env, run_here  # noqa: E402

from snac_jax import cli, envs, replay, versions  # noqa: E402
from snac_jax.logging import write_json  # noqa: E402


@pytest.mark.slow
def test_tiny_run_writes_parseable_outputs_per_algorithm(tmp_path, capsys):
  # The snac run is the program of test_trainer's and test_checkpoint's TINY runs, so the
  # session's compilation cache serves it.
  code = run.main(
    [
      *TINY_FLAGS,
      "--algo",
      "snac,sac",
      "--steps",
      "400",
      "--checkpoint-every",
      "200",
      "--out",
      str(tmp_path),
      "--no-progress",
    ]
  )
  assert code == 0
  err = capsys.readouterr().err
  (program,) = tmp_path.iterdir()  # one program: inverted_pendulum_<date-time>
  assert program.name.startswith("inverted_pendulum_")
  names = sorted(p.name for p in program.iterdir())
  assert names == [".lock", "checkpoints", "config.json", "sac", "snac"]
  assert sorted(p.name for p in (program / "checkpoints").iterdir()) == ["200", "400"]
  saved = json.loads((program / "config.json").read_text())
  assert saved["algos"] == ["snac", "sac"] and saved["train"]["steps"] == 400
  assert [a["sn_layers"] for a in saved["agents"]] == [[-2], []]
  assert saved["solver"] == envs.solver_settings("inverted_pendulum")  # what it stepped with
  assert saved["solver"]["iterations"] == envs.make_env("inverted_pendulum").env.sys.opt.iterations
  dirs = [program / "snac", program / "sac"]
  for d in dirs:
    config = json.loads((d / "config.json").read_text())
    assert config["train"]["steps"] == 400 and config["train"]["seeds"] == 2
    assert config["agent"]["width"] == 16 and config["agent"]["autotune_alpha"] is False
    lines = [json.loads(l) for l in (d / "metrics.jsonl").read_text().splitlines()]
    assert [(l["step"], l["seed"]) for l in lines if "eval/return" in l] == [
      (200, 0),
      (200, 1),
      (400, 0),
      (400, 1),
    ]
    last = lines[-1]
    for key in (
      "eval/return",
      "eval/return_std",
      "loss/critic",
      "loss/actor",
      "alpha",
      "grad/actor/layer0/mean",
      "grad/actor/log_std/norm",
      "grad/critic0/layer2/norm",
      "grad/critic1/layer0/mean",
    ):
      assert key in last, key
    sigmas = {k for k in last if k.startswith("sigma/")}
    if config["algo"] == "sac":
      assert not sigmas
    else:
      assert sigmas == {f"sigma/{n}/layer1" for n in ("actor", "critic0", "critic1")}
    summary = json.loads((d / "summary.json").read_text())
    assert len(summary["final_return"]) == 2 and summary["steps"] == 400
    final = np.asarray(summary["final_return"])
    assert summary["return_mean"] == pytest.approx(final.mean())
    assert summary["return_std"] == pytest.approx(final.std())  # ddof 0
    assert summary["wall_clock_s"] > summary["compile_s"] > 0
    assert f"\ncompiled in {summary['compile_s']:.1f} s (summary.json's compile_s); " in err
    assert summary["train_s"] > 0 and summary["eval_s"] > 0
    # Throughput counts every run of the program: 2 algorithms x 2 seeds.
    assert summary["env_steps_per_s_total"] == pytest.approx(
      4 * summary["env_steps_per_s_per_seed"]
    )
    assert summary["env_steps_per_s_per_seed"] == pytest.approx(
      400 / (summary["train_s"] + summary["eval_s"])
    )
    assert summary["final_return"] == [l["eval/return"] for l in lines[-2:]]
    # What trained it: this package's source digest and the libraries' versions.
    assert summary["versions"]["code"] == versions.code_digest()
    assert summary["versions"]["jax"] == jax.__version__
    assert len(list((d / "tb").glob("seed*/events.out.tfevents.*"))) == 2
  # Side by side in one program: the two algorithms' metrics differ, their seeds' keys not.
  last = [json.loads((d / "metrics.jsonl").read_text().splitlines()[-1]) for d in dirs]
  assert last[0]["loss/critic"] != last[1]["loss/critic"]
  # Each seed's policy file, reloaded in a fresh process, plays the trainer's last
  # evaluation again (its 2 episodes, as the file says): the same returns to float rounding.
  script = (
    "import json, sys, snac_jax as sj\n"
    "from snac_jax import policy\n"
    "returns = [policy.evaluate(sj.load_policy(p))['eval/return'] for p in sys.argv[1:]]\n"
    "print(json.dumps(returns))"
  )
  for d in dirs:
    files = sorted((d / "policy").iterdir())
    assert [f.name for f in files] == ["seed0.msgpack", "seed1.msgpack"]
    assert all(f.stat().st_size < 100_000 for f in files)
    done = subprocess.run(
      [sys.executable, "-c", script, *map(str, files)], capture_output=True, text=True, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr
    replayed = json.loads(done.stdout.splitlines()[-1])
    summary = json.loads((d / "summary.json").read_text())
    np.testing.assert_allclose(replayed, summary["final_return"], rtol=1e-5, atol=1e-4)

  code = run.main(["--resume", str(program), "--no-progress"])  # finished: nothing to do
  assert code == 0
  assert sorted(p.name for p in (program / "checkpoints").iterdir()) == ["200", "400"]


def test_default_intervals_need_no_rounding():
  from snac_jax.config import TrainConfig, schedule

  for num_envs, log_every, eval_every in ((1, 1000, 1000), (16, 2000, 10_000), (4, 1000, 10_000)):
    flags = cli.derived(cli.DEFAULTS | {"num_envs": num_envs})
    assert (flags["log_every"], flags["eval_every"]) == (log_every, eval_every)
    config = TrainConfig(**{k: flags[k] for k in cli.TRAIN_FLAGS})
    assert not schedule(config).notes, num_envs


@pytest.mark.parametrize(
  "flags, message",
  [
    (["--env", "pong"], "unknown env 'pong'; valid: hopper"),
    (["--seeds", "0"], "error: --seeds must be a positive integer"),
    (["--steps", "-1"], "error: --steps must be a positive integer"),
    (["--num-envs", "0"], "error: --num-envs must be a positive integer"),
    (["--width", "0"], "error: --width must be a positive integer"),
    (["--lipschitz-final", "2"], "--lipschitz-final 2.0 needs --lipschitz-schedule linear or"),
    (["--lipschitz-schedule", "cosine"], "--lipschitz-schedule cosine needs --lipschitz-final"),
    (["--algo", "snac_9[-12]"], "outside the network"),
    (["--algo", "td9"], "unknown preset 'td9'"),
    (["--algo", "sac,sac"], "--algo must name distinct presets"),
    (["--algo", ""], "error: --algo '' names no preset"),
    (["--algo", ","], "error: --algo ',' names no preset"),
    (["--buffer-size", "16", "--batch-size", "32"], "--buffer-size (16) is smaller than --batch"),
    (["--devices", "2"], "error: --devices is 2, but JAX sees 1 here; --devices 1 work here"),
    (["--devices", "0"], "error: --devices must be a positive integer"),
    (["--seed", "9223372036854775808"], "error: --seed must be an integer from 0 to 4294967291"),
    (["--seed", "-1"], "error: --seed must be an integer from 0 to 4294967291, got -1"),
    (["--lipschitz", "inf"], "error: --lipschitz must be a finite number, got inf"),
    (["--lipschitz-final", "nan"], "error: --lipschitz-final must be a finite number or None"),
    (
      ["--distributed", "--num-processes", "2", "--process-id", "5"],
      "error: --process-id 5 is not below --num-processes 2 (ids count from 0)",
    ),
    (["--distributed", "--num-processes", "0"], "error: --num-processes must be a positive"),
    (["--distributed", "--process-id", "-1"], "error: --process-id must be a non-negative"),
    (["--distributed", "--coordinator", "nonsense"], "error: --coordinator must be HOST:PORT"),
    (
      ["--distributed", "--coordinator", "host:99999"],
      "(a port from 1 to 65535), got 'host:99999'",
    ),
  ],
)
def test_bad_flags_exit_fast_with_one_line(flags, message, tmp_path, monkeypatch, capsys):
  code, err = refused(flags, tmp_path, monkeypatch, capsys)
  assert code != 0
  errors = [l for l in err.splitlines() if l.startswith("error:")]
  assert len(errors) == 1 and message in errors[0], err
  assert not any(tmp_path.iterdir())


def test_python_m_snac_jax_is_the_training_command():
  done = subprocess.run(
    [sys.executable, "-m", "snac_jax", "--env", "nope"],
    capture_output=True,
    text=True,
    env=checkout_env(),
  )
  assert done.returncode == 2 and done.stderr.startswith("error: unknown env 'nope'"), done.stderr


@pytest.mark.parametrize(
  "script, argv, message",
  [
    ("run", ["--steps", "abc"], "argument --steps: invalid int value: 'abc'"),
    ("run", ["--critic-sn-layers=a,b"], "argument --critic-sn-layers: layer indices such as"),
    ("run", ["--colour", "red"], "unrecognized arguments: --colour red"),
    ("paper", ["table1", "--seeds", "x"], "argument --seeds: invalid int value: 'x'"),
    ("compare", ["runs/x"], "the following arguments are required: --out"),
  ],
)
def test_argparse_errors_are_one_line(script, argv, message, capsys):
  parse = cli.parse if script == "run" else importlib.import_module(script).parse
  with pytest.raises(SystemExit) as stop:
    parse(argv)
  (line,) = capsys.readouterr().err.splitlines()
  assert stop.value.code == 2 and line.startswith("error: ") and message in line, line
  with pytest.raises(SystemExit) as stop:
    parse(["--help"])
  assert stop.value.code == 0 and capsys.readouterr().out.startswith("usage: ")


def refused(flags, tmp_path, monkeypatch, capsys) -> tuple[int, str]:
  """run.py's main on `flags` with --out `tmp_path` (in this process; the subprocess tests
  below run the script): its exit status and stderr, stopped before training."""
  return run_here([*flags, "--out", str(tmp_path)], monkeypatch, capsys)


def test_a_damaged_saved_config_is_named_on_resume(tmp_path, monkeypatch, capsys):
  monkeypatch.setattr(cli, "train_program", lambda *a, **k: pytest.fail("it went on to train"))
  program = cli.make_program(tmp_path / "p", ["snac"], {"env": "inverted_pendulum"})
  config, path = program.config(), program.dir / "config.json"
  train, (agent,) = config["train"], config["agents"]
  program.dir.mkdir()
  for saved, message in [
    (b"\xff\xfe{", " is not a snac_jax program config"),
    (config | {"train": train | {"steps": -5}}, ": steps must be a positive integer, got -5"),
    (config | {"train": train | {"num_envs": 0}}, ": num_envs must be a positive integer, got 0"),
    (config | {"agents": [agent | {"width": -1}]}, ": width must be a positive integer, got -1"),
    (config | {"algos": "snac"}, " is not a snac_jax program config"),  # not split in letters
    (config | {"agents": []}, " is not a snac_jax program config"),
  ]:
    path.write_bytes(saved if isinstance(saved, bytes) else json.dumps(saved).encode())
    assert run.main(["--resume", str(program.dir)]) == 2
    assert capsys.readouterr().err == f"error: {path}{message}\n"
    assert [p.name for p in program.dir.iterdir()] == ["config.json"]


def test_an_unreadable_saved_config_is_named_on_resume(tmp_path, monkeypatch, capsys):
  monkeypatch.setattr(cli, "train_program", lambda *a, **k: pytest.fail("it went on to train"))
  program = cli.make_program(tmp_path / "p", ["snac"], {"env": "inverted_pendulum"})
  program.dir.mkdir()
  write_json(program.dir / "config.json", program.config())

  def refuse(self, *args, **kwargs):  # as root every file is readable: refuse it here
    raise PermissionError(13, "Permission denied")

  monkeypatch.setattr(pathlib.Path, "read_text", refuse)
  assert run.main(["--resume", str(program.dir)]) == 2
  path = program.dir / "config.json"
  assert capsys.readouterr().err == f"error: {path} cannot be read (Permission denied)\n"


def test_out_naming_a_file_is_one_line(tmp_path):
  (tmp_path / "file").write_text("")
  proc = subprocess.run(
    [sys.executable, str(ROOT / "experiments" / "run.py"), "--out", str(tmp_path / "file")],
    capture_output=True,
    text=True,
    timeout=60,
    env=checkout_env(),
  )
  assert proc.returncode == 2 and proc.stderr.strip().splitlines()[-1] == (
    f"error: --out: {tmp_path / 'file'} is a file, not a directory"
  ), proc.stderr


def test_out_that_cannot_be_created_is_one_line_before_compiling():
  proc = subprocess.run(
    [sys.executable, str(ROOT / "experiments" / "run.py"), "--out", "/proc/x"],
    capture_output=True,
    text=True,
    timeout=60,
    env=checkout_env(),
  )
  assert proc.returncode == 2 and proc.stderr == (
    "error: --out /proc/x: cannot create directories in /proc (No such file or directory)\n"
  ), proc.stderr
  assert not pathlib.Path("/proc/x").exists()  # and it did not say "compiling" (above)


def test_plain_command_on_a_cpu_says_what_it_costs_and_points_to_the_example(
  tmp_path, monkeypatch, capsys
):
  monkeypatch.setattr(cli, "train_program", lambda *a, **k: 0)
  assert run.main(["--out", str(tmp_path)]) == 0
  (note,) = capsys.readouterr().err.splitlines()
  # humanoid's 244 observations and 17 actions; 16 environments, episodes of 1000 steps
  need = 10 * replay.nbytes(1_000_000, 244, 17, 16, 1000) / 1e9
  assert note.startswith(
    "note: the defaults are sized for a GPU: here they train humanoid on the CPU, 10 runs x "
    f"1,000,000 steps with {need:.1f} GB of replay buffers (of "
  ), note
  assert note.endswith(f"a CPU example (README.md): {cli.CPU_EXAMPLE}")
  assert " ".join(cli.CPU_EXAMPLE.split()) in " ".join(
    (ROOT / "README.md").read_text().replace("\\\n", " ").split()
  )
  assert not any(tmp_path.iterdir())


def test_agent_flags_set_every_preset(tmp_path):
  args = cli.parse(
    [
      "--algo",
      "snac,td3",
      "--lipschitz",
      "2",
      "--lipschitz-final",
      "1",
      "--lipschitz-schedule",
      "cosine",
      "--lipschitz-steps",
      "500",
      "--actor-sn-layers=",
      "--critic-sn-layers=-3,-2",
      "--env",
      "inverted_pendulum",
      "--width",
      "8",
    ]
  )
  agent = {k: getattr(args, k) for k in cli.AGENT_FLAGS}
  program = cli.make_program(
    tmp_path / "p", cli.split_algos(args.algo), {"env": "inverted_pendulum"}, agent=agent
  )
  for config in program.agents:
    assert (config.lipschitz, config.lipschitz_final, config.lipschitz_schedule) == (
      2.0,
      1.0,
      "cosine",
    )
    assert (config.lipschitz_steps, config.width) == (500, 8)
    assert (config.actor_sn_layers, config.critic_sn_layers) == ((), (-3, -2))
  assert [c.algo for c in program.agents] == ["sac", "td3"] and not (tmp_path / "p").exists()
  with pytest.raises(ValueError, match="critic_sn_layers index -5 is outside the network"):
    cli.make_program(
      tmp_path / "q", ["snac"], {"env": "inverted_pendulum"}, agent={"critic_sn_layers": (-5,)}
    )
  with pytest.raises(SystemExit):
    cli.parse(["--actor-sn-layers", "top"])


def test_pad_depths_is_a_flag_saved_with_the_program_and_older_programs_padded(tmp_path):
  flags = {"env": "inverted_pendulum", "buffer_size": 1000, "seeds": 1}
  assert cli.parse([]).pad_depths is None and cli.parse(["--pad-depths"]).pad_depths is True
  for given, padded in (({}, False), ({"pad_depths": True}, True)):
    program = cli.make_program(tmp_path / str(padded), ["sac", "snac_4"], flags | given)
    assert program.train.pad_depths is padded
    program.dir.mkdir()
    write_json(program.dir / "config.json", program.config())
    assert cli.load_program(program.dir).train.pad_depths is padded
  # A program written before the field (from 2026-12-18, when depths joined one agent).
  config = json.loads((program.dir / "config.json").read_text())
  del config["train"]["pad_depths"]
  write_json(program.dir / "config.json", config)
  assert cli.load_program(program.dir).train.pad_depths is True


def test_a_sweep_of_fields_out_of_alphabetical_order_resumes_with_its_flags(tmp_path):
  # config.json's keys come back sorted; the grid keeps the order it was given in, which
  # its run names hold, so a resume that repeats --algo and --sweep is the same program.
  grid = cli.parse_sweep(["lipschitz=0.5,2", "actor_lr=1e-3,3e-4"])
  flags = {"env": "inverted_pendulum", "buffer_size": 1000, "seeds": 1}
  program = cli.make_program(tmp_path / "p", ["snac", "sn_td3[-1]"], flags, sweep=grid)
  program.dir.mkdir()
  write_json(program.dir / "config.json", program.config())
  loaded = cli.load_program(program.dir)
  assert list(loaded.sweep) == ["lipschitz", "actor_lr"] and loaded.algos == program.algos
  resumed = cli.resumed_program(program.dir, {}, ["snac", "sn_td3[-1]"], sweep=grid)
  assert resumed.algos == program.algos


def test_an_out_that_holds_results_is_refused_before_anything_is_written(tmp_path, capsys):
  import compare
  import paper

  program, run_dir, study = tmp_path / "program", tmp_path / "run", tmp_path / "study"
  (program / "checkpoints").mkdir(parents=True)
  run_dir.mkdir()
  (run_dir / "metrics.jsonl").write_text("")
  study.mkdir()
  (study / "study.json").write_text("{}")
  started = tmp_path / "started"  # killed before its checkpoints/ was made
  started.mkdir()
  (started / "config.json").write_text(json.dumps({"algos": ["snac"]}))
  other = tmp_path / "other"  # a config.json of something else is not a program
  other.mkdir()
  (other / "config.json").write_text("[1, 2]")
  before = sorted(tmp_path.rglob("*"))
  mix = "what is written there would mix with it; give another"
  for main, argv, message in [
    (
      run.main,
      [*TINY_FLAGS, "--out", str(program)],
      "a program's directory (it holds checkpoints)",
    ),
    (compare.main, [str(run_dir), str(run_dir), "--out", str(run_dir)], "a run's directory"),
    (paper.main, ["table1", "--out", str(study)], "a study's directory (it holds study.json)"),
    (
      run.main,
      [*TINY_FLAGS, "--out", str(started)],
      "a program's directory (it holds config.json)",
    ),
  ]:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --out {argv[-1]} is {message}") and mix in err, err
    assert len(err.strip().splitlines()) == 1, err
  assert sorted(tmp_path.rglob("*")) == before
  cli.not_results(other)


def test_a_resume_takes_an_agent_flag_equal_to_what_the_configs_train_with(tmp_path):
  # snac's actor layers are left None: they are its sn_layers, (-2,).
  flags = {"env": "inverted_pendulum", "buffer_size": 1000, "seeds": 1}
  program = cli.make_program(tmp_path / "p", ["snac", "sac"], flags)
  program.dir.mkdir()
  write_json(program.dir / "config.json", program.config())
  assert program.agents[0].actor_sn_layers is None
  alone = tmp_path / "alone"
  shutil.copytree(program.dir, alone)
  write_json(
    alone / "config.json",
    program.config() | {"algos": ["snac"]} | {"agents": program.config()["agents"][:1]},
  )
  assert cli.resumed_program(alone, {}, agent={"actor_sn_layers": (-2,)}).algos == ("snac",)
  # The same layer counted from the input (3 linear layers: -2 is 1); 6 names no layer.
  assert cli.resumed_program(alone, {}, agent={"actor_sn_layers": (1,)}).algos == ("snac",)
  with pytest.raises(
    ValueError, match=r"^--actor-sn-layers \(6,\) conflicts with the program's \(-2,\)$"
  ):
    cli.resumed_program(alone, {}, agent={"actor_sn_layers": (6,)})
  with pytest.raises(ValueError, match=r"^--actor-sn-layers \(1, -2\) conflicts"):
    cli.resumed_program(alone, {}, agent={"actor_sn_layers": (1, -2)})  # one layer twice
  with pytest.raises(ValueError) as info:
    cli.resumed_program(program.dir, {}, agent={"actor_sn_layers": (-2,)})
  assert str(info.value) == "--actor-sn-layers (-2,) conflicts with the program's (), (-2,)"
  with pytest.raises(ValueError) as info:
    cli.resumed_program(program.dir, {}, ["sac", "snac"])
  assert str(info.value) == (
    "--algo sac,snac conflicts with the program's snac,sac (in another order; leave --algo out)"
  )
  with pytest.raises(ValueError) as info:
    cli.resumed_program(program.dir, {}, brax_solver=True)
  assert str(info.value) == (
    "--brax-solver conflicts with the program's fast_solver true (its config.json): a program "
    "keeps the solver flag it started with"
  )


@pytest.mark.slow
def test_a_sweep_trains_every_combination_in_one_program(tmp_path, capsys):
  flags = [*TINY_FLAGS, "--steps", "150", "--out", str(tmp_path), "--no-progress"]
  assert run.main([*flags, "--algo", "snac", "--sweep", "lipschitz=1,2"]) == 0
  err = capsys.readouterr().err
  rounded = "note: steps rounded up to 200 (a multiple of 200)"
  assert err.count(rounded) == 1, err  # once for the program, not once per combination
  (program,) = tmp_path.iterdir()
  names = ["snac[lipschitz=1]", "snac[lipschitz=2]"]
  assert sorted(p.name for p in program.iterdir()) == sorted(
    [".lock", "checkpoints", "config.json", *names]
  )
  saved = json.loads((program / "config.json").read_text())
  assert saved["sweep"] == {"lipschitz": ["1", "2"]} and saved["algos"] == names
  assert [a["lipschitz"] for a in saved["agents"]] == [1.0, 2.0]
  compiles = [l for l in err.splitlines() if l.startswith("compiling")]
  assert len(compiles) == 1 and "(4 runs, inverted_pendulum)" in compiles[0]  # one program
  # Each combination equals that preset trained alone (one algorithm, the same seeds).
  for name in names:
    alone = tmp_path / "alone" / name
    assert run.main([*flags[:-3], "--out", str(alone), "--no-progress", "--algo", name]) == 0
    (single,) = alone.iterdir()
    first = lambda d: [json.loads(l) for l in (d / "metrics.jsonl").read_text().splitlines()][:2]
    for a, b in zip(first(program / name), first(single / name)):
      assert a["step"] == b["step"] == 200 and a["seed"] == b["seed"]
      assert a["eval/return"] == pytest.approx(b["eval/return"], rel=1e-4)
      assert a["lipschitz"] == float(name[-2])
  assert run.main(["--resume", str(program), "--no-progress", "--sweep", "lipschitz=1,2"]) == 0
  assert run.main(["--resume", str(program), "--no-progress", "--sweep", "lipschitz=1,3"]) == 2
  assert "conflicts with the program's grid (--sweep lipschitz=1,2)" in capsys.readouterr().err


@pytest.mark.parametrize(
  "flags, message",
  [
    (["--sweep", "width=64,128"], "width is not per-run data: the width is every preset's"),
    (["--sweep", "lipschitz=1,x"], "lipschitz=x: lipschitz takes a finite number"),
    (["--sweep", "lipschitz=inf,1"], "--sweep lipschitz=inf: lipschitz takes a finite number"),
    (["--sweep", "lipschitz=1,1.0"], "--sweep lipschitz=1,1.0: the values must differ"),
    (["--sweep", "tau"], "--sweep 'tau': write FIELD=V1,V2,..."),
    (
      ["--sweep", "lipschitz=2", "--lipschitz", "2"],
      "--sweep lipschitz conflicts with --lipschitz",
    ),
    (["--sweep", "tau=0.1", "--sweep", "tau=0.2"], "--sweep tau is given twice"),
    (
      ["--algo", "snac[tau=0.1]", "--sweep", "tau=0.2"],
      "conflicts with snac[tau=0.1], which sets it",
    ),
    (["--algo", "snac[hidden_layers=2]"], "hidden_layers is not per-run data: the depth is"),
    # a value the grid or the name sets is named as written there, not as a flag
    (["--sweep", "lipschitz=0,1"], "error: snac[lipschitz=0]: lipschitz must be positive"),
    (["--algo", "snac[tau=0]"], "error: snac[tau=0]: tau must be in (0, 1]"),
    (
      ["--algo", "sac,snac", "--sweep", "lipschitz=1,2"],
      "error: sac[lipschitz=1]: sac normalises no layer, so it never reads lipschitz (--sweep "
      "sets its fields for every --algo preset; to sweep only some, drop --sweep and name "
      "each run in --algo: sac,snac[lipschitz=1],snac[lipschitz=2])",
    ),
    (  # every preset the grid does not fit is left as it is, one given with settings too
      ["--algo", "sac[actor_lr=1e-3],td3,snac", "--sweep", "lipschitz=1,2,4"],
      "lipschitz (--sweep sets its fields for every --algo preset; to sweep only some, drop "
      "--sweep and name each run in --algo: sac[actor_lr=1e-3],td3,snac[lipschitz=1],"
      "snac[lipschitz=2],...)",
    ),
    (["--sweep", "policy_delay=1,2"], "policy_delay=1 is never read here"),
    (["--sweep", "foo=1,2"], "per-run fields: lipschitz, lipschitz_final, lipschitz_schedule,"),
  ],
)
def test_bad_sweeps_exit_fast_with_one_line(flags, message, tmp_path, monkeypatch, capsys):
  code, err = refused(flags, tmp_path, monkeypatch, capsys)
  assert code == 2
  (line,) = err.strip().splitlines()
  assert line.startswith("error: ") and message in line, line
  assert not list(tmp_path.iterdir())
