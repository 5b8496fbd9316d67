"""experiments/paper.py: each study end to end at a tiny budget, resume, and bad input."""

import json
import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "experiments"))
import paper  # noqa: E402
from helpers import TINY_SHARED, as_flags, checkout_env  # noqa: E402

from snac_jax import cli, studies  # noqa: E402
from snac_jax.presets import preset  # noqa: E402

# The settings of helpers.TINY, so the session's compilation cache serves the programs
# that other tests compile too.
TINY = ["--tasks", "inverted_pendulum", *as_flags(steps=400, **TINY_SHARED), "--no-progress"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
  """The directory of a tiny run of a study, trained once per module. In this process one
  after another: on two CPU cores, the four at once as subprocesses took 573 s, not 323 s."""
  dirs = {}

  def get(study):
    if study not in dirs:
      out = tmp_path_factory.mktemp(study)
      assert paper.main([study, *TINY, "--out", str(out)]) == 0
      (dirs[study],) = out.iterdir()
    return dirs[study]

  return get


def contents(directory):
  return sorted(p.name for p in directory.iterdir())


@pytest.fixture
def compare_calls(monkeypatch):
  """The argv of every call paper.py makes to compare.main (which still runs)."""
  calls, real = [], paper.compare.main
  monkeypatch.setattr(paper.compare, "main", lambda argv: calls.append(argv) or real(argv))
  return calls


# The paper's studies: algorithms (in its tables' order) and tasks.
PAPER_STUDIES = {
  "table1": (["snac", "sac"], ["hopper", "walker2d", "halfcheetah", "ant", "humanoid"]),
  "table2": (
    ["sac", "snac", "snac_2[-1]", "snac_2[-2]", "snac_2[-3]", "snac_2[-3,-2]"],
    ["humanoid", "walker2d"],
  ),
  "table3": (["sac", "snac", "snac_one"], ["walker2d", "humanoid"]),
  "depth": (["sac", "snac", "snac_2[-3,-2]", "snac_4"], ["humanoid"]),
}
# Tables 2 and 3 and the depth study in one program per task, compared apart.
PARTS = {"paper": ("table2", "table3", "depth")}
PAPER_STUDIES["paper"] = (
  ["sac", "snac", "snac_2[-1]", "snac_2[-2]", "snac_2[-3]", "snac_2[-3,-2]", "snac_one", "snac_4"],
  ["humanoid", "walker2d"],
)
# Beyond the paper: the Lipschitz constant and the relaxed variants (issue 25).
OTHER_STUDIES = {
  "lipschitz": (
    ["sac"]
    + [f"snac[lipschitz={c}]" for c in ("0.5", "1", "2", "4")]
    + ["snac_actor", "snac_critic"],
    ["humanoid"],
  ),
}


def test_the_studies_and_defaults_are_the_papers():
  assert {name: (list(s.algos), list(s.tasks)) for name, s in studies.STUDIES.items()} == (
    PAPER_STUDIES | OTHER_STUDIES
  )
  defaults = studies.settings({})
  assert {
    k: defaults[k]
    for k in (
      "steps",
      "seeds",
      "num_envs",
      "eval_every",
      "log_every",
      "eval_episodes",
      "utd",
      "batch_size",
    )
  } == dict(
    steps=3_000_000,
    seeds=5,
    num_envs=1,
    eval_every=1000,
    log_every=1000,
    eval_episodes=10,
    utd=1,
    batch_size=256,
  )
  assert defaults["agent"] == dict.fromkeys(cli.AGENT_FLAGS)  # each preset's own settings


# Tables 2 and 3 and the depth study train end to end as the parts of "paper"; alone, each
# is planned and compared below without training.
TRAINED = [s for s in PAPER_STUDIES | OTHER_STUDIES if s not in PARTS["paper"]]


@pytest.mark.slow
@pytest.mark.parametrize("study", TRAINED)
def test_study_trains_its_algorithms_side_by_side_then_compares(study, trained):
  directory = trained(study)
  algos = (PAPER_STUDIES | OTHER_STUDIES)[study][0]
  assert directory.name.startswith(f"{study}_")
  assert contents(directory) == ["comparison", "inverted_pendulum", "study.json"]
  record = json.loads((directory / "study.json").read_text())
  assert record["study"] == study and record["algos"] == algos
  assert record["tasks"] == ["inverted_pendulum"]
  assert record["flags"]["steps"] == 400 and record["flags"]["width"] == 16
  assert "no_progress" not in record["flags"] and "brax_solver" not in record["flags"]
  program = directory / "inverted_pendulum"
  assert contents(program) == sorted([".lock", "checkpoints", "config.json", *algos])
  assert json.loads((program / "config.json").read_text())["algos"] == algos
  for algo in algos:
    config = json.loads((program / algo / "config.json").read_text())
    assert config["agent"] == preset(algo, width=16).to_dict()
    assert config["train"]["env"] == "inverted_pendulum" and config["train"]["seeds"] == 2
    lines = [json.loads(l) for l in (program / algo / "metrics.jsonl").read_text().splitlines()]
    assert [(l["step"], l["seed"]) for l in lines if "eval/return" in l] == [
      (200, 0),
      (200, 1),
      (400, 0),
      (400, 1),
    ]
    assert {l["step"] for l in lines if "loss/critic" in l} == {200, 400}
    # Its own layers and critics only, though it trains in one agent with other configs.
    agent, names = preset(algo), {k for l in lines for k in l}
    layers = lambda net: {k.split("/")[2] for k in names if k.startswith(f"grad/{net}/")}
    hidden = [f"layer{i}" for i in range(agent.hidden_layers + 1)]
    assert layers("actor") == {*hidden, "mean", "log_std"}, algo
    assert layers("critic0") == {*hidden, f"layer{agent.hidden_layers + 1}"}, algo
    assert bool(layers("critic1")) == (agent.n_critics == 2), algo
  for part in PARTS.get(study, [""]):
    comparison = json.loads((directory / "comparison" / part / "comparison.json").read_text())
    compared = comparison["tasks"]["inverted_pendulum"]["algorithms"]
    assert sorted(compared) == sorted(PAPER_STUDIES[part][0] if part else algos)
    # The pairs are the study's claims, else every algorithm against sac.
    claims = studies.claims_on("inverted_pendulum", studies.STUDIES[part or study].claims)
    pairs = [f"{c.first} vs {c.second}" for c in claims] or [f"{a} vs sac" for a in algos[1:]]
    assert comparison["study"] == (part or study)
    assert list(comparison["tasks"]["inverted_pendulum"]["comparisons"]) == pairs


@pytest.mark.parametrize("study", PARTS["paper"])
def test_a_part_of_the_paper_study_alone_is_one_program_of_its_algorithms(
  study, monkeypatch, tmp_path
):
  programs, compared = [], []
  monkeypatch.setattr(cli, "train_program", lambda program, **k: programs.append(program) or 0)
  monkeypatch.setattr(paper.compare, "main", lambda argv: compared.append(argv) or 0)
  assert paper.main([study, *TINY, "--out", str(tmp_path)]) == 0
  (directory,) = tmp_path.iterdir()
  algos = PAPER_STUDIES[study][0]
  assert json.loads((directory / "study.json").read_text())["algos"] == algos
  (program,) = programs
  assert program.dir == directory / "inverted_pendulum" and list(program.algos) == algos
  assert list(program.agents) == [preset(a, width=16) for a in algos]
  assert (program.train.env, program.train.steps, program.train.seeds) == (
    "inverted_pendulum",
    400,
    2,
  )
  assert compared == [[str(program.dir), "--study", study, "--out", str(directory / "comparison")]]


def test_pad_depths_is_a_study_flag_that_its_programs_and_a_resume_keep(monkeypatch, tmp_path):
  programs = []
  monkeypatch.setattr(cli, "train_program", lambda program, **k: programs.append(program) or 0)
  monkeypatch.setattr(paper.compare, "main", lambda argv: 0)
  for given in ([], ["--pad-depths"]):
    assert paper.main(["depth", *TINY, *given, "--out", str(tmp_path / str(len(given)))]) == 0
  assert [p.train.pad_depths for p in programs] == [False, True]
  (directory,) = (tmp_path / "1").iterdir()
  assert json.loads((directory / "study.json").read_text())["flags"]["pad_depths"] is True
  assert paper.main(["--resume", str(directory), "--no-progress"]) == 0
  assert programs[-1].train.pad_depths is True


@pytest.mark.parametrize("older", [False, True])
def test_a_study_resumes_its_unstarted_tasks_padded_as_its_started_ones(
  older, monkeypatch, tmp_path
):
  # A version before pad_depths was recorded padded depths: its study.json lacks the flag,
  # its programs' config.json the field (they read as padded). This version's lack the flag
  # too, but their programs record pad_depths false.
  def start(program, **kwargs):  # the first task starts, then the study is interrupted
    program.dir.mkdir(parents=True)
    config = program.config()
    if older:
      del config["train"]["pad_depths"]
    (program.dir / "config.json").write_text(json.dumps(config))
    return 130

  monkeypatch.setattr(cli, "train_program", start)
  tasks = ["--tasks", "inverted_pendulum,inverted_double_pendulum"]
  assert paper.main(["depth", *tasks, *TINY[2:], "--out", str(tmp_path)]) == 130
  (directory,) = tmp_path.iterdir()
  assert "pad_depths" not in json.loads((directory / "study.json").read_text())["flags"]
  programs = []
  monkeypatch.setattr(cli, "train_program", lambda program, **k: programs.append(program) or 0)
  monkeypatch.setattr(paper.compare, "main", lambda argv: 0)
  assert paper.main(["--resume", str(directory), "--no-progress"]) == 0
  assert [p.train.pad_depths for p in programs] == [older, older]
  code = paper.main(["--resume", str(directory), "--pad-depths", "--no-progress"])
  assert code == (0 if older else 2)


@pytest.mark.slow
def test_resume_of_a_finished_study_only_compares_again(
  trained, compare_calls, monkeypatch, capsys, tmp_path
):
  directory = shutil.copytree(trained("table1"), tmp_path / "study")  # the fixture stays
  compare_calls.clear()  # the training above may have run in this test
  program = directory / "inverted_pendulum"
  metrics = {a: (program / a / "metrics.jsonl").read_text() for a in ("sac", "snac")}
  (directory / "comparison" / "table.md").unlink()
  monkeypatch.setattr(cli, "train_program", lambda *a, **k: pytest.fail("trained"))
  assert paper.main(["--resume", str(directory), "--no-progress"]) == 0
  assert "inverted_pendulum: finished at step 400; skipped" in capsys.readouterr().err
  assert compare_calls == [
    [str(program), "--study", "table1", "--out", str(directory / "comparison")]
  ]
  assert (directory / "comparison" / "table.md").is_file()
  assert contents(program / "checkpoints") == ["400"]
  assert {a: (program / a / "metrics.jsonl").read_text() for a in metrics} == metrics


def metrics_steps(run_dir):
  lines = [json.loads(l) for l in (run_dir / "metrics.jsonl").read_text().splitlines()]
  return [l["step"] for l in lines if "eval/return" in l]


@pytest.mark.slow
def test_resume_continues_a_started_program_to_more_steps(
  trained, compare_calls, monkeypatch, tmp_path
):
  # How a program continues from its checkpoint is cli's (tested there); here, that it does,
  # and that study.json takes the new --steps only once a program has (after its restore).
  directory = shutil.copytree(trained("table1"), tmp_path / "study")
  record = (directory / "study.json").read_bytes()
  monkeypatch.setattr(cli, "train_program", lambda p, **k: 1)  # its restore failed
  assert paper.main(["--resume", str(directory), "--steps", "600", "--no-progress"]) == 1
  assert (directory / "study.json").read_bytes() == record
  continued = []

  def train_program(program, configured, **kwargs):
    continued.append(program)
    configured()  # as cli.train_program calls it, once config.json holds the new steps
    return 0

  monkeypatch.setattr(cli, "train_program", train_program)
  assert paper.main(["--resume", str(directory), "--steps", "600", "--no-progress"]) == 0
  (program,) = continued
  assert program.dir == directory / "inverted_pendulum" and program.algos == ("snac", "sac")
  assert (program.train.steps, program.train.seeds, program.agents[0].width) == (600, 2, 16)
  assert json.loads((directory / "study.json").read_text())["flags"]["steps"] == 600
  assert len(compare_calls) == 1


@pytest.mark.slow
def test_resume_starts_the_tasks_not_started(compare_calls, monkeypatch, tmp_path):
  train_program = cli.train_program
  monkeypatch.setattr(cli, "train_program", lambda p, **k: 130)  # as if interrupted
  assert paper.main(["table1", *TINY, "--out", str(tmp_path)]) == 130
  (directory,) = tmp_path.iterdir()
  monkeypatch.setattr(cli, "train_program", train_program)
  assert paper.main(["--resume", str(directory), "--no-progress"]) == 0
  for algo in ("snac", "sac"):
    assert metrics_steps(directory / "inverted_pendulum" / algo) == [200, 200, 400, 400]
  assert len(compare_calls) == 1


@pytest.mark.parametrize(
  "flags, message",
  [
    (
      ["--seeds", "3"],
      "--seeds 3 conflicts with the study's 2; a resumed study may change "
      "only --steps, --checkpoint-every, --keep, --nan-policy",
    ),
    (["--width", "32"], "--width 32 conflicts with the study's 16"),
    (["--tasks", "hopper"], "--tasks hopper conflicts with the study's inverted_pendulum"),
    (["table3"], "study table3 conflicts with"),
    (["--out", "elsewhere"], "--out cannot be combined with --resume"),
  ],
)
@pytest.mark.slow
def test_resume_with_a_conflicting_flag_is_refused(flags, message, trained, monkeypatch, capsys):
  directory = trained("table1")
  before = (directory / "study.json").read_text()
  monkeypatch.setattr(cli, "train_program", lambda *a, **k: pytest.fail("trained"))
  assert paper.main(["--resume", str(directory), *flags]) == 2
  (error,) = [l for l in capsys.readouterr().err.splitlines() if l.startswith("error:")]
  assert message in error, error
  assert (directory / "study.json").read_text() == before


def test_resume_takes_the_layer_lists_it_was_started_with(monkeypatch, tmp_path):
  monkeypatch.setattr(cli, "train_program", lambda p, **k: 130)  # as if interrupted
  flags = ["--actor-sn-layers=-2", "--critic-sn-layers=-3,-2"]
  assert paper.main(["table3", *TINY, "--width", "16", *flags, "--out", str(tmp_path)]) == 130
  (directory,) = tmp_path.iterdir()
  programs = []
  monkeypatch.setattr(cli, "train_program", lambda p, **k: programs.append(p) or 0)
  monkeypatch.setattr(paper.compare, "main", lambda argv: 0)
  assert paper.main(["--resume", str(directory), *flags]) == 0
  (program,) = programs
  assert [a.actor_sn_layers for a in program.agents] == [(-2,)] * 3


def test_the_papers_protocol_on_a_cpu_says_what_it_costs(monkeypatch, tmp_path, capsys):
  monkeypatch.setattr(cli, "train_program", lambda p, **k: 130)  # nothing trains
  assert paper.main(["table1", "--tasks", "inverted_pendulum", "--out", str(tmp_path)]) == 130
  err = capsys.readouterr().err
  assert "note: the defaults are sized for a GPU: here they train inverted_pendulum on the " in err
  assert "10 runs x 3,000,000 steps" in err


def test_a_study_record_of_an_unknown_study_is_named(tmp_path, capsys):
  (tmp_path / "study.json").write_text(
    json.dumps({"study": "tableX", "algos": ["sac"], "tasks": ["hopper"], "flags": {}})
  )
  assert paper.main(["--resume", str(tmp_path)]) == 2
  assert capsys.readouterr().err == (
    f"error: {tmp_path / 'study.json'} names the study 'tableX', which this version does not "
    f"have ({', '.join(studies.STUDIES)})\n"
  )


@pytest.mark.parametrize(
  "edit, message",
  [
    ({"algos": ["sac", "snac"]}, "gives the algos ['sac', 'snac'], where table3 trains"),
    ({"tasks": "inverted_pendulum"}, "gives the tasks 'inverted_pendulum', not a list of"),
    ({"tasks": ["pong"]}, "study.json: unknown task 'pong'"),
    ({"flags": {"checkpoint_every": "x"}}, "gives checkpoint_every as 'x', not what --checkpoint-"),
    ({"flags": {"steps": True}}, "gives steps as True, not what --steps takes"),
    ({"flags": {"colour": 1}}, "gives the flag 'colour', which a study does not take"),
  ],
)
def test_a_hand_edited_study_record_is_named_in_one_line(
  edit, message, monkeypatch, tmp_path, capsys
):
  monkeypatch.setattr(cli, "train_program", lambda p, **k: 130)  # as if interrupted
  assert paper.main(["table3", *TINY, "--out", str(tmp_path)]) == 130
  (directory,) = tmp_path.iterdir()
  path = directory / "study.json"
  path.write_text(json.dumps(json.loads(path.read_text()) | edit))
  capsys.readouterr()
  monkeypatch.setattr(cli, "train_program", lambda *a, **k: pytest.fail("trained"))
  assert paper.main(["--resume", str(directory)]) == 2
  (line,) = capsys.readouterr().err.splitlines()
  assert line.startswith(f"error: {path}") and message in line, line


def test_a_started_program_without_its_config_is_named(monkeypatch, tmp_path, capsys):
  monkeypatch.setattr(cli, "train_program", lambda p, **k: 130)  # as if interrupted
  assert paper.main(["table3", *TINY, "--out", str(tmp_path)]) == 130
  (directory,) = tmp_path.iterdir()
  (directory / "inverted_pendulum" / "sac").mkdir(parents=True)  # its config.json lost
  capsys.readouterr()
  monkeypatch.setattr(cli, "train_program", lambda *a, **k: pytest.fail("trained"))
  assert paper.main(["--resume", str(directory)]) == 2
  assert capsys.readouterr().err == (
    f"error: {directory / 'inverted_pendulum'} holds a started program without its "
    "config.json: put the file back to resume\n"
  )


def test_resume_takes_an_agent_flag_equal_to_every_configs_own(monkeypatch, tmp_path, capsys):
  monkeypatch.setattr(cli, "train_program", lambda p, **k: 130)  # as if interrupted
  tiny = [f for f in TINY if f not in ("--width", "16")]  # each preset's width: 256
  assert paper.main(["table3", *tiny, "--out", str(tmp_path)]) == 130
  (directory,) = tmp_path.iterdir()
  monkeypatch.setattr(paper.compare, "main", lambda argv: 0)
  assert paper.main(["--resume", str(directory), "--width", "256", "--lipschitz", "1"]) == 130
  assert json.loads((directory / "study.json").read_text())["flags"].get("width") is None
  capsys.readouterr()
  assert paper.main(["--resume", str(directory), "--width", "32"]) == 2
  assert "--width 32 conflicts with the study's presets' own (256)" in capsys.readouterr().err


def test_training_failure_stops_the_study_and_says_how_to_resume(
  tmp_path, compare_calls, monkeypatch, capsys
):
  started = []
  monkeypatch.setattr(cli, "train_program", lambda p, **k: started.append(p) or 3)
  code = paper.main(
    [
      "table1",
      *TINY,
      "--tasks",
      "inverted_pendulum,inverted_double_pendulum",
      "--out",
      str(tmp_path),
    ]
  )
  assert code == 3 and len(started) == 1 and not compare_calls
  (directory,) = tmp_path.iterdir()
  assert contents(directory) == ["study.json"]
  assert (
    f"table1 stopped at inverted_pendulum (exit status 3); continue with "
    f"python experiments/paper.py --resume {directory}"
  ) in capsys.readouterr().err


@pytest.mark.parametrize(
  "flags, message",
  [
    (["table9"], "unknown study 'table9'; valid: table1, table2, table3, depth, paper, lipschitz"),
    ([], "name a study (table1, table2, table3, depth, paper, lipschitz) or --resume STUDY_DIR"),
    (["table1", "--tasks", "inverted_pendulum,pong"], "unknown task 'pong'; valid: hopper"),
    (["table1", "--seeds", "0"], "--seeds must be a positive integer, got 0"),
    (
      ["table2", "--tasks", "inverted_pendulum", "--buffer-size", "16"],
      "inverted_pendulum: --buffer-size (16) is smaller than --batch-size (256)",
    ),
  ],
)
def test_bad_input_is_one_line_and_creates_nothing(flags, message, tmp_path, monkeypatch, capsys):
  monkeypatch.setattr(cli, "train_program", lambda *a, **k: pytest.fail("trained"))
  assert paper.main([*flags, "--out", str(tmp_path / "out")]) == 2
  (error,) = [l for l in capsys.readouterr().err.splitlines() if l.startswith("error:")]
  assert message in error, error
  assert not (tmp_path / "out").exists()


def test_resume_of_a_directory_that_is_not_a_study(tmp_path, capsys):
  assert paper.main(["--resume", str(tmp_path)]) == 2
  assert capsys.readouterr().err.strip() == (
    f"error: {tmp_path} is not a study directory (no study.json)"
  )
  assert not any(tmp_path.iterdir())


def test_resume_of_a_binary_study_record_names_it(tmp_path, capsys):
  (tmp_path / "study.json").write_bytes(b"\xff\xfe")
  assert paper.main(["--resume", str(tmp_path)]) == 2
  assert capsys.readouterr().err == (
    f"error: {tmp_path / 'study.json'} is not a snac_jax study record\n"
  )


def test_resume_of_a_path_that_does_not_exist(tmp_path, capsys):
  assert paper.main(["--resume", str(tmp_path / "gone")]) == 2
  assert capsys.readouterr().err == f"error: {tmp_path / 'gone'} does not exist\n"


def test_out_that_cannot_be_created_is_one_line():
  proc = subprocess.run(
    [sys.executable, str(ROOT / "experiments" / "paper.py"), "table1", "--out", "/proc/x"],
    capture_output=True,
    text=True,
    timeout=60,
    env=checkout_env(),
  )
  assert proc.returncode == 2 and proc.stderr == (
    "error: --out /proc/x: cannot create directories in /proc (No such file or directory)\n"
  ), proc.stderr
  assert not pathlib.Path("/proc/x").exists()


def test_the_command_line_script_reports_a_bad_study(tmp_path):
  proc = subprocess.run(
    [sys.executable, str(ROOT / "experiments" / "paper.py"), "tabel1", "--out", str(tmp_path)],
    capture_output=True,
    text=True,
    timeout=60,
    env=checkout_env(),
  )
  assert proc.returncode == 2
  errors = [l for l in proc.stderr.splitlines() if l.startswith("error:")]
  assert errors == [
    "error: unknown study 'tabel1'; valid: table1, table2, table3, depth, paper, lipschitz"
  ]
  assert not any(tmp_path.iterdir())


def test_paper_numbers_tests_the_claims_on_the_papers_table_alone(monkeypatch, capsys):
  monkeypatch.setattr(cli, "train_program", lambda *a, **k: pytest.fail("trained"))
  assert paper.main(["table3", "--tasks", "walker2d", "--paper-numbers"]) == 0
  out = capsys.readouterr().out
  # walker2d's Table 3: snac against sac (spread only, Section 5.1), snac_one against
  # sac (return only, Table 3's row) and against snac (return and spread).
  assert "Of 4 claims, on the final returns the paper reports: 4 confirmed, 0 opposite" in out
  rows = [line.split(" | ")[1] for line in out.splitlines() if line.startswith("| walker2d")]
  assert rows == [
    "snac spreads less across seeds than sac",
    "snac_one's final return is lower than sac's",
    "snac_one's final return is lower than snac's",
    "snac_one spreads more across seeds than snac",
  ]
  # The paper study: its parts' claims, a claim two parts share once.
  assert paper.main(["paper", "--tasks", "humanoid", "--paper-numbers"]) == 0
  rows = [l.split(" | ")[1] for l in capsys.readouterr().out.splitlines() if l.startswith("| h")]
  assert len(rows) == len(set(rows)) and rows[:2] == [
    "snac's final return is higher than sac's",
    "snac spreads less across seeds than sac",
  ]
  assert paper.main(["lipschitz", "--paper-numbers"]) == 0
  assert "lipschitz: the paper reports no final returns" in capsys.readouterr().out
  assert paper.main(["tabel3", "--paper-numbers"]) == 2
  assert capsys.readouterr().err.startswith("error: unknown study 'tabel3'; valid: table1")
  assert paper.main(["table1", "--paper-numbers", "--seeds", "3", "--steps", "10"]) == 2
  assert capsys.readouterr().err == (
    "error: --paper-numbers takes a study and --tasks only, not --steps, --seeds: it trains "
    "nothing\n"
  )


@pytest.mark.parametrize("study", ["table1", "paper"])
def test_the_results_readme_gives_the_papers_numbers_as_the_command_prints_them(study, capsys):
  assert paper.main([study, "--paper-numbers"]) == 0
  printed = capsys.readouterr().out.splitlines()
  readme = (ROOT / "experiments" / "results" / "README.md").read_text()
  block = "\n".join(printed[2 : printed.index("", 4)])  # the tally, then the table
  assert f"`paper.py {study} --paper-numbers`" in readme and block in readme
