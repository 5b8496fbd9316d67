"""experiments/compare.py on a tiny real program (sac and snac), plots.py's panels, and bad
inputs failing before anything is written."""

import dataclasses
import json
import math
import os
import pathlib
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest
from scipy import stats as sps

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "experiments"))
import compare  # noqa: E402
import run  # noqa: E402
from helpers import SOLVER, TINY_SHARED, as_flags, make_run, write_run  # noqa: E402

from snac_jax import ENV_NAMES, plots, results, stats, studies  # noqa: E402

TASK = "inverted_pendulum"
FIGURES = [
  "returns.png",
  f"curve_tests_{TASK}.png",
  f"gradients_mean_{TASK}.png",
  f"gradients_norm_{TASK}.png",
  f"sigma_{TASK}.png",
]


@pytest.fixture(scope="module")
def program(tmp_path_factory):
  """A tiny program of sac and snac, 2 seeds, evaluations at steps 200 and 400."""
  out = tmp_path_factory.mktemp("runs")
  code = run.main(
    ["--env", TASK, "--algo", "sac,snac", *as_flags(steps=400, **TINY_SHARED), "--no-progress"]
    + ["--out", str(out)]
  )
  assert code == 0
  (path,) = out.iterdir()
  return path


def metric_lines(run_dir: pathlib.Path) -> list[dict]:
  return [json.loads(l) for l in (run_dir / "metrics.jsonl").read_text().splitlines()]


def finite_or_none(x: float):
  return x if math.isfinite(x) else None


def copy_run(
  src: pathlib.Path,
  dst: pathlib.Path,
  env: str | None = None,
  shift: int = 0,
  drop: tuple[int, int] | None = None,
) -> pathlib.Path:
  """A copy of run directory `src`: of another task, with its steps shifted, or with seed
  drop[0] dropped (no lines from step drop[1] on, no final return in summary.json, as the
  trainer leaves a seed it drops for a NaN)."""
  shutil.copytree(src, dst, ignore=shutil.ignore_patterns("tb"))
  config = json.loads((dst / "config.json").read_text())
  config["train"]["env"] = env or config["train"]["env"]
  (dst / "config.json").write_text(json.dumps(config))
  lines = [
    l | {"step": l["step"] + shift}
    for l in metric_lines(src)
    if drop is None or (l["seed"], l["step"] >= drop[1]) != (drop[0], True)
  ]
  (dst / "metrics.jsonl").write_text("".join(json.dumps(l) + "\n" for l in lines))
  if drop is not None and (dst / "summary.json").exists():
    summary = json.loads((dst / "summary.json").read_text())
    summary["final_return"][summary["seeds"].index(drop[0])] = None
    (dst / "summary.json").write_text(json.dumps(summary))
  return dst


@pytest.mark.slow
def test_compare_writes_every_output(program, tmp_path):
  out = tmp_path / "cmp"
  assert compare.main([str(program), "--out", str(out)]) == 0
  assert sorted(p.name for p in out.iterdir()) == sorted(
    ["comparison.json", "table.md", "curves.json", *FIGURES]
  )
  for name in FIGURES:
    data = (out / name).read_bytes()
    assert data.startswith(b"\x89PNG") and len(data) < 400_000, name

  lines = {a: metric_lines(program / a) for a in ("sac", "snac")}
  evals = {
    a: np.array(
      [
        [l["eval/return"] for l in lines[a] if l["seed"] == s and "eval/return" in l]
        for s in (0, 1)
      ]
    )
    for a in lines
  }  # (seed, step)
  c = json.loads((out / "comparison.json").read_text())
  assert c["samples"]["selection"] == "per_seed" and c["samples"]["final_window"] == 1
  t = c["tasks"][TASK]
  assert t["reference"] == "sac" and list(t["algorithms"]) == ["sac", "snac"]
  for algo, a in t["algorithms"].items():
    final = evals[algo][:, -1]
    assert a["returns"] == final.tolist() and a["seeds"] == [0, 1]
    assert a["mean"] == pytest.approx(final.mean()) and a["std"] == pytest.approx(final.std())
    assert a["iqm"]["iqm"] == pytest.approx(sps.trim_mean(final, 0.25))
    assert a["samples"]["steps"] == [400] and a["samples"]["n"] == 2
  pair = t["comparisons"]["snac vs sac"]
  assert (pair["first"], pair["second"]) == ("snac", "sac")
  welch = sps.ttest_ind(evals["snac"][:, -1], evals["sac"][:, -1], equal_var=False)
  assert pair["welch"]["statistic"] == pytest.approx(finite_or_none(welch.statistic))
  assert pair["welch"]["pvalue"] == pytest.approx(finite_or_none(welch.pvalue))
  spread = sps.wilcoxon(evals["snac"].std(axis=0), evals["sac"].std(axis=0))
  assert pair["wilcoxon"]["statistic"] == pytest.approx(finite_or_none(spread.statistic))
  assert pair["wilcoxon"]["pvalue"] == pytest.approx(finite_or_none(spread.pvalue))
  assert pair["wilcoxon"]["samples"]["steps"] == [200, 400]
  for test in ("welch", "wilcoxon"):
    assert pair[test]["samples"]["description"]
  assert pair["paired"]["min_pvalue"] == 0.5 and "2 seeds" in pair["paired"]["note"]
  assert 0 <= pair["probability_of_improvement"]["probability"] <= 1

  # One panel per layer that the metrics hold, in the figure and in comparison.json.
  last = lines["snac"][-1]
  for stat in ("mean", "norm"):
    layers = {
      tuple(k.split("/")[1:3]) for k in last if k.startswith("grad/") and k.endswith(f"/{stat}")
    }
    panels = c["figures"][f"gradients_{stat}_{TASK}.png"]
    assert len(panels) == len(layers) == 10
    assert {tuple(p.split()[:2]) for p in panels} == layers
  sigmas = {tuple(k.split("/")[1:3]) for k in last if k.startswith("sigma/")}
  assert {tuple(p.split()[:2]) for p in c["figures"][f"sigma_{TASK}.png"]} == sigmas
  assert len(c["figures"][f"sigma_{TASK}.png"]) == 3 and c["figures"]["returns.png"] == [TASK]

  text = (out / "table.md").read_text()
  assert text.startswith("# Comparison\n\n## Runs\n\n| task | algorithm | seeds | steps |")
  runs = dict(zip(c["tasks"][TASK]["algorithms"], text.splitlines()[6:8]))
  settings = run_settings(program / "snac")
  assert runs["snac"] == (
    f"| {TASK} | snac | 2 | {settings['steps']:,} | {settings['num_envs']} | every "
    f"{settings['eval_every']:,} steps, {settings['eval_episodes']} episodes | {program / 'snac'} |"
  )
  table = table_lines(out / "table.md")
  assert table[0] == (
    "| task | sac | snac | seeds | final step | Welch t (snac vs sac) | p-value | "
    "Brown-Forsythe F (snac vs sac) | p-value | spreads less (per seed) | "
    "Wilcoxon by step, anti-conservative (snac vs sac) | p-value | Wilcoxon steps | spreads less "
    "(by step) |"
  )
  row = table[2].split(" | ")
  assert (
    row[0] == f"| {TASK}"
    and row[1] == f"{evals['sac'][:, -1].mean():.1f} ± {evals['sac'][:, -1].std():.1f}"
  )
  text = "\n".join(table)
  assert "Welch: " in text and "Wilcoxon: " in text and "paired by step" in text

  curves = json.loads((out / "curves.json").read_text())
  for algo in ("sac", "snac"):
    assert curves[TASK][algo]["steps"] == [200, 400] and curves[TASK][algo]["seeds"] == [0, 1]
    assert curves[TASK][algo]["eval_return"] == evals[algo].tolist()


@pytest.mark.slow
def test_compare_pooled_window_and_reference(program, tmp_path):
  out = tmp_path / "cmp"
  code = compare.main(
    [
      str(program / "sac"),
      str(program / "snac"),
      "--out",
      str(out),
      "--final-window",
      "2",
      "--samples",
      "pooled",
      "--reference",
      "snac",
    ]
  )
  assert code == 0
  c = json.loads((out / "comparison.json").read_text())
  assert c["samples"]["selection"] == "pooled" and c["samples"]["final_window"] == 2
  t = c["tasks"][TASK]
  assert t["reference"] == "snac" and list(t["comparisons"]) == ["sac vs snac"]
  sac = [
    [l["eval/return"] for l in metric_lines(program / "sac") if l["seed"] == s] for s in (0, 1)
  ]
  assert t["algorithms"]["sac"]["returns"] == sac and t["algorithms"]["sac"]["n"] == 4
  assert t["algorithms"]["sac"]["std"] == pytest.approx(np.std(sac))
  pair = t["comparisons"]["sac vs snac"]
  assert [r["n"] for r in pair["welch"]["samples"]["runs"]] == [4, 4]
  assert "pooled" in pair["welch"]["samples"]["description"]
  # The paired tests pair one value per seed (the mean of its last 2 evaluations).
  assert [r["n"] for r in pair["paired"]["samples"]["runs"]] == [2, 2]
  assert "| Welch t (sac vs snac) |" in (out / "table.md").read_text()


@pytest.mark.slow
def test_runs_of_two_tasks_are_compared_within_their_task(program, tmp_path):
  hopper = copy_run(program / "snac", tmp_path / "hopper_snac", env="hopper")
  out = tmp_path / "cmp"
  assert compare.main([str(program), str(hopper), "--out", str(out)]) == 0
  c = json.loads((out / "comparison.json").read_text())
  assert list(c["tasks"]) == [TASK, "hopper"]
  assert c["tasks"]["hopper"]["comparisons"] == {}
  assert c["figures"]["returns.png"] == [TASK, "hopper"]
  assert (out / "gradients_norm_hopper.png").is_file()
  table = table_lines(out / "table.md")
  assert table[3].startswith("| hopper | – |") and table[3].endswith(
    " | – / 2 | 400" + " | –" * 9 + " |"
  )


@pytest.mark.slow
def _sac_cell(task: dict) -> str:
  sac = task["algorithms"]["sac"]
  return f"{sac['mean']:.1f} ± {sac['std']:.1f}"


def test_a_dropped_seed_leaves_the_paired_tests_out(program, tmp_path):
  snac = copy_run(program / "snac", tmp_path / "snac", drop=(1, 400))
  out = tmp_path / "cmp"
  assert compare.main([str(program / "sac"), str(snac), "--out", str(out)]) == 0
  c = json.loads((out / "comparison.json").read_text())
  t = c["tasks"][TASK]
  assert t["algorithms"]["snac"]["seeds"] == [0] and t["algorithms"]["snac"]["dropped_seeds"] == [1]
  assert t["algorithms"]["snac"]["iqm"]["ci"] is None
  pair = t["comparisons"]["snac vs sac"]
  assert pair["paired"] == {
    "skipped": "paired tests need the same seeds: snac has [0], sac has [0, 1]"
  }
  assert pair["welch"]["samples"]["runs"][0]["n"] == 1
  table = (out / "table.md").read_text()
  assert "paired tests not run" in table
  assert f"- {TASK}, snac: {snac}: seed 1 stopped before the last evaluation (step " in table
  snac_final = t["algorithms"]["snac"]["mean"]
  assert f"| {TASK} | {_sac_cell(t)} | {snac_final:.1f} (one value: no spread) |" in table


def test_layer_figures_have_one_panel_per_logged_layer():
  # One critic with two hidden layers (critic0 layer0..layer3) and an actor whose heads are
  # normalised: 4 + 5 gradient panels, 2 sigma panels.
  names = [f"grad/critic0/layer{i}/norm" for i in range(4)] + [
    f"grad/actor/{l}/norm" for l in ("layer0", "layer1", "layer2", "mean", "log_std")
  ]
  steps = np.array([1000, 2000, 3000])
  metrics = {n: np.arange(6.0).reshape(2, 3) for n in names}
  metrics |= {"sigma/actor/mean": np.ones((2, 3)), "sigma/actor/log_std": np.ones((2, 3))}
  metrics["grad/critic0/layer0/norm"][:, 0] = np.nan  # before learning: drawn from step 2000
  r = make_run(np.ones((2, 3)), steps, algo="snac_one", env="ant", metrics=metrics)
  fig = plots.gradient_dynamics([r], "norm")
  assert [ax.get_title() for ax in fig.axes] == [
    "critic0 layer0 (input)",
    "critic0 layer1 (hidden -3)",
    "critic0 layer2 (hidden -2)",
    "critic0 layer3 (output)",
    "actor layer0 (input)",
    "actor layer1 (hidden -3)",
    "actor layer2 (hidden -2)",
    "actor mean (mean head)",
    "actor log_std (log_std head)",
  ]
  assert fig.axes[0].lines[0].get_xdata().tolist() == [2000, 3000]
  assert [ax.get_title() for ax in plots.sigma_curves([r]).axes] == [
    "actor mean (mean head)",
    "actor log_std (log_std head)",
  ]
  with pytest.raises(ValueError, match="no grad/.../mean metrics"):
    plots.gradient_dynamics([r], "mean")


def layered_run(algo: str, hidden: int, seeds: int = 2, value: float = 1.0) -> results.RunData:
  """A run of `hidden` hidden layers that logged every layer's gradient norm at 3 steps."""
  critic = [f"grad/critic{c}/layer{i}/norm" for c in (0, 1) for i in range(hidden + 2)]
  actor = [f"grad/actor/{l}/norm" for l in [f"layer{i}" for i in range(hidden + 1)]]
  actor += ["grad/actor/mean/norm", "grad/actor/log_std/norm"]
  run = make_run(np.ones((seeds, 3)), algo=algo, env="humanoid")
  metrics = {n: np.full((seeds, 3), value) for n in critic + actor}
  return results.RunData(
    **vars(run) | {"config": {"agent": {"hidden_layers": hidden}}, "metrics": metrics}
  )


def test_runs_of_several_depths_share_a_panel_per_place_not_per_layer_name():
  # The depth study: sac (1 hidden layer), snac_2 (2), snac_4 (4); the paper's Figure 6 draws
  # each network's first and last layers.
  runs = [layered_run("sac", 1, value=1.0), layered_run("snac_2[-3,-2]", 2, value=2.0)]
  runs.append(layered_run("snac_4", 4, seeds=1, value=4.0))
  assert plots.depths(runs) == {1, 2, 4}
  fig = plots.gradient_dynamics(runs, "norm")
  titles = [ax.get_title() for ax in fig.axes]
  assert titles[:6] == [
    "critic0 layer0 (input)",
    "critic0 layer1 (hidden -5)",
    "critic0 layer2 (hidden -4)",
    "critic0 hidden -3\nlayer1 of snac_2[-3,-2]\nlayer3 of snac_4",
    "critic0 hidden -2\nlayer1 of sac; layer2 of snac_2[-3,-2]\nlayer4 of snac_4",
    "critic0 output\nlayer2 of sac; layer3 of snac_2[-3,-2]\nlayer5 of snac_4",
  ]
  assert len(fig.axes) == 6 + 6 + 7  # two critics; the actor: input, 4 hidden, 2 heads
  output = fig.axes[5]  # each algorithm's own output layer, at its own value
  assert [line.get_ydata()[0] for line in output.lines] == [1.0, 2.0, 4.0]
  assert [line.get_label() for line in output.lines] == [
    "sac (2 seeds)",
    "snac_2[-3,-2] (2 seeds)",
    "snac_4 (1 seed)",
  ]
  # Algorithms of one layer share its name; each title line fits its panel.
  two = plots.gradient_dynamics([layered_run("sac", 1), layered_run("snac", 1), runs[1]], "norm")
  assert (
    two.axes[2].get_title() == "critic0 hidden -2\nlayer1 of sac, snac\nlayer2 of snac_2[-3,-2]"
  )
  assert all(len(line) <= 40 for ax in fig.axes for line in ax.get_title().split("\n")[1:])
  ends = plots.gradient_dynamics(runs, "norm", ends=True)
  assert [ax.get_title().split("\n")[0] for ax in ends.axes] == [
    "critic0 layer0 (input)",
    "critic0 output",
    "critic1 layer0 (input)",
    "critic1 output",
    "actor layer0 (input)",
    "actor mean (mean head)",
    "actor log_std (log_std head)",
  ]
  assert plots.depths(runs[:1]) == {1}


def test_a_preset_keeps_its_colour_whatever_the_order_or_company():
  colour = lambda runs, algo: next(
    line.get_color()
    for line in plots.learning_curves(runs).axes[0].lines
    if line.get_label().startswith(algo + " ")
  )
  sac, snac = layered_run("sac", 1), layered_run("snac", 1)
  deep = layered_run("snac_2[-3,-2]", 2)
  assert colour([snac, sac], "sac") == colour([sac, snac], "sac") == "C0"
  assert colour([sac, snac, deep], "snac_2[-3,-2]") == colour([deep, sac], "snac_2[-3,-2]")
  # two algorithms of one colour (td3 is sac's): the second takes a free one
  td3 = layered_run("td3", 1)
  assert colour([sac, td3], "sac") == "C0" and colour([sac, td3], "td3") not in ("C0", None)


def test_curve_tests_legend_only_the_markers_drawn():
  rng = np.random.default_rng(0)
  run = lambda algo, shift: make_run(rng.normal(size=(5, 20)) + shift, algo=algo, env="ant")
  sac = run("sac", 0.0)
  for shift, markers in ((0.0, False), (100.0, True)):
    fig = plots.curve_tests("ant", {"snac vs sac": stats.curve_tests(run("snac", shift), sac)})
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert ("p < 0.05 after Holm" in labels) == markers, labels
    assert "difference of means" in labels and "Welch p" in labels


@pytest.mark.parametrize("last, label", [(20_000, "20k"), (1_000_000, "1M")])
def test_step_axes_have_few_short_tick_labels_and_titles_fit(last, label):
  # Plain labels in narrow panels ran together ("1000012500150001750020000").
  steps = np.arange(1, 101) * (last // 100)
  names = [f"grad/critic0/layer{i}/norm" for i in range(4)] + ["sigma/critic0/layer1"]
  runs = [
    make_run(
      np.random.default_rng(i).normal(size=(3, 100)),
      steps,
      algo=algo,
      env="ant",
      metrics={n: np.ones((3, 100)) for n in names},
    )
    for i, algo in enumerate(("sac", "snac"))
  ]
  figs = [
    plots.learning_curves(runs),
    plots.gradient_dynamics(runs, "norm"),
    plots.sigma_curves(runs),
    plots.curve_tests("ant", {"snac vs sac": stats.curve_tests(runs[1], runs[0])}),
  ]
  for fig in figs:
    fig.canvas.draw()
    (title,) = fig.texts  # the suptitle, wrapped (sigma's ran off both edges of one column)
    box = title.get_window_extent()
    assert 0 <= box.x0 and box.x1 <= fig.bbox.x1, title.get_text()
    for ax in fig.axes:
      low, high = ax.get_xlim()
      ticks = [t for t in ax.get_xticklabels() if low <= t.get_position()[0] <= high]
      labels = [t.get_text() for t in ticks]
      assert 2 <= len(labels) <= 8 and all(len(l) <= 5 for l in labels), labels
      assert label in labels, labels
      boxes = [t.get_window_extent() for t in ticks]
      assert all(a.x1 < b.x0 for a, b in zip(boxes, boxes[1:])), labels  # none overlap


def run_compare_expecting_error(capsys, out: pathlib.Path, *argv) -> str:
  """compare.main's one-line error; it exits 2 and writes nothing."""
  assert compare.main([*map(str, argv), "--out", str(out)]) == 2
  err = capsys.readouterr().err
  assert err.startswith("error: ") and err.count("\n") == 1, err
  assert not out.exists()
  return err


@pytest.mark.slow
def test_bad_inputs_fail_before_writing(program, tmp_path, capsys):
  out = tmp_path / "cmp"
  (tmp_path / "empty").mkdir()
  err = run_compare_expecting_error(capsys, out, program, tmp_path / "empty")
  assert f"{tmp_path / 'empty'} is not a run directory" in err
  shifted = copy_run(program / "snac", tmp_path / "shifted", shift=100)
  err = run_compare_expecting_error(capsys, out, program / "sac", shifted)
  assert "share no evaluation step" in err
  err = run_compare_expecting_error(capsys, out, program, program / "sac")
  sac = program / "sac"
  assert (
    err == f"error: {sac} and {sac} both have seeds 0, 1 (sac on {TASK}): give each seed once\n"
  )
  err = run_compare_expecting_error(capsys, out, program, "--reference", "td3")
  assert "--reference td3: inverted_pendulum has no td3 run" in err
  err = run_compare_expecting_error(capsys, out, program, "--final-window", "3")
  assert err == (
    f"error: --final-window 3: the runs of {TASK} share 2 evaluation steps, so it must be 1 to 2\n"
  )
  with pytest.raises(SystemExit) as exit_:
    compare.main([str(program), "--final-window", "0", "--out", str(out)])
  assert exit_.value.code == 2 and not out.exists()
  assert capsys.readouterr().err.endswith(
    "error: argument --final-window: must be a positive integer, got '0'\n"
  )


def test_unwritable_out_fails_in_one_line_before_loading(tmp_path, capsys):
  # The run directory does not exist either: --out is checked before any run is loaded.
  missing = tmp_path / "no_such_run"
  proc = subprocess.run(
    [sys.executable, str(ROOT / "experiments" / "compare.py"), str(missing), "--out", "/proc/x"],
    capture_output=True,
    text=True,
    env=os.environ | {"PYTHONPATH": str(ROOT)},
    timeout=300,
  )
  assert proc.returncode == 2 and proc.stdout == ""
  assert proc.stderr.startswith("error: --out /proc/x: cannot create directories in /proc") and (
    proc.stderr.count("\n") == 1
  ), proc.stderr
  assert not pathlib.Path("/proc/x").exists() and list(tmp_path.iterdir()) == []
  (tmp_path / "file").write_text("")
  err = run_compare_expecting_error(capsys, tmp_path / "file" / "cmp", missing)
  assert f"--out: {tmp_path / 'file'} is a file" in err
  assert list(tmp_path.iterdir()) == [tmp_path / "file"]


# Synthetic runs with known answers: 6 seeds, 50 evaluations 1000 steps apart, so the last
# 10% of training is steps 46000-50000 (5 evaluations). snac is tight and higher from step
# 30000; sac spreads widely, and one of its seeds collapses at the last evaluation.
STEPS = np.arange(1, 51) * 1000


def table_lines(path: pathlib.Path) -> list[str]:
  """table.md's lines from its first table of results on (after the runs it compares)."""
  lines = path.read_text().splitlines()
  return lines[lines.index("## Final return and spread") + 2 :]


def run_settings(run_dir: pathlib.Path) -> dict:
  """A run's training settings (config.json's train)."""
  return json.loads((run_dir / "config.json").read_text())["train"]


def synthetic_returns():
  rng = np.random.default_rng(5)
  sac = rng.normal(1000.0, 300.0, size=(6, 50))
  snac = rng.normal(1000.0, 30.0, size=(6, 50)) + np.where(STEPS >= 30000, 2000.0, 0.0)
  sac[2, -1] = 50.0
  return {"snac": snac, "sac": sac}


# The default environments per seed and warm-up, which the looked-at humanoid run had.
DEFAULT_TRAIN = {"num_envs": 16, "warmup": 10_000}


def write_synthetic(
  root: pathlib.Path,
  returns: dict,
  every: int = 1,
  env: str = "hopper",
  first_seed: int = 0,
  train: dict = DEFAULT_TRAIN,
) -> list[pathlib.Path]:
  """One run directory per algorithm of `returns` (seed x step, from the first of STEPS;
  seed numbers from `first_seed`), evaluations only, on `env` with `train`'s settings;
  the last algorithm keeps every `every`-th evaluation."""
  paths = []
  for algo, r in returns.items():
    keep = slice(every - 1, None, every) if algo == list(returns)[-1] else slice(None)
    lines = [
      {"step": int(t), "seed": first_seed + s, "eval/return": float(r[s, j])}
      for j, t in list(enumerate(STEPS[: r.shape[1]]))[keep]
      for s in range(r.shape[0])
    ]
    write_run(root / algo, lines, algo=algo, env=env, train=train)
    paths.append(root / algo)
  return paths


def holm_reference(p):
  """Holm's adjusted p-values by the definition, one at a time."""
  order = sorted(range(len(p)), key=lambda i: p[i])
  out, running = [0.0] * len(p), 0.0
  for rank, i in enumerate(order):
    running = max(running, min(1.0, (len(p) - rank) * p[i]))
    out[i] = running
  return out


def test_damaged_metrics_name_the_file_and_line_and_a_line_in_progress_is_noted(tmp_path, capsys):
  paths = write_synthetic(tmp_path, synthetic_returns())
  metrics = paths[0] / "metrics.jsonl"
  with metrics.open("a") as f:
    f.write('{"step": 51000, "seed": 0, "eval/ret')  # a run killed mid-write
  out = tmp_path / "cmp"
  assert compare.main([*map(str, paths), "--out", str(out)]) == 0
  c = json.loads((out / "comparison.json").read_text())["tasks"]["hopper"]["algorithms"]
  note = f"{metrics} line 301 has no newline (a write in progress, or a run killed mid-write)"
  assert c["snac"]["notes"][0].startswith(note) and c["sac"]["notes"] == [
    f"{paths[1]} has no summary.json: the run has not finished"
  ]
  assert f"- hopper, snac: {note}: left out." in (out / "table.md").read_text()
  capsys.readouterr()
  shutil.rmtree(out)
  with metrics.open("a") as f:
    f.write('urn": 1.0}\n{oops\n')
  err = run_compare_expecting_error(capsys, out, *paths)
  assert f"error: {metrics} line 302 is not JSON (Expecting property name" in err


def test_compare_both_final_definitions_curves_and_spread_are_scipy(tmp_path):
  returns = synthetic_returns()
  out = tmp_path / "cmp"
  assert compare.main([*map(str, write_synthetic(tmp_path, returns)), "--out", str(out)]) == 0
  c = json.loads((out / "comparison.json").read_text())
  t = c["tasks"]["hopper"]
  last = {a: r[:, -1] for a, r in returns.items()}
  tail = {a: r[:, -5:].mean(axis=1) for a, r in returns.items()}
  for algo in returns:
    a = t["algorithms"][algo]
    assert a["returns"] == pytest.approx(last[algo]) and a["samples"]["steps"] == [50000]
    assert a["tail"]["returns"] == pytest.approx(tail[algo])
    assert a["tail"]["samples"]["steps"] == [46000, 47000, 48000, 49000, 50000]
    assert a["tail"]["std"] == pytest.approx(np.std(tail[algo]))
  pair = t["comparisons"]["snac vs sac"]
  for key, x in (("welch", last), ("welch_tail", tail)):
    expected = sps.ttest_ind(x["snac"], x["sac"], equal_var=False)
    assert (pair[key]["statistic"], pair[key]["pvalue"]) == pytest.approx(
      (expected.statistic, expected.pvalue)
    )
  for key, x in (("final", last), ("tail", tail)):
    spread = pair["spread"][key]
    bf = sps.levene(x["snac"], x["sac"], center="median")
    assert spread["brown_forsythe"]["pvalue"] == pytest.approx(bf.pvalue)
    perm = sps.permutation_test(
      [v - np.median(v) for v in (x["snac"], x["sac"])],
      lambda u, v, axis: np.log(np.var(u, axis=axis, ddof=1) / np.var(v, axis=axis, ddof=1)),
      permutation_type="independent",
      n_resamples=9999,
      rng=np.random.default_rng(0),
    )
    assert spread["permutation"]["pvalue"] == pytest.approx(perm.pvalue)
    assert spread["less_spread"] == "snac"

  curves = pair["curves"]
  p = sps.ttest_ind(returns["snac"], returns["sac"], axis=0, equal_var=False).pvalue
  assert curves["steps"] == STEPS.tolist() and curves["pvalue"] == pytest.approx(p)
  assert curves["holm"] == pytest.approx(holm_reference(p))
  assert curves["bh"] == pytest.approx(sps.false_discovery_control(p, method="bh"))
  assert curves["difference"] == pytest.approx(returns["snac"].mean(0) - returns["sac"].mean(0))
  holm_steps = [int(s) for s, q in zip(STEPS, holm_reference(p)) if q < 0.05]
  assert curves["significant"]["holm"] == holm_steps and min(holm_steps) >= 30000

  verdicts = {
    (r["claim"].split()[1], r["test"], r["samples"]): r["verdict"] for r in pair["claims"]
  }
  assert len(pair["claims"]) == 7
  assert all(v == "confirmed" for (kind, test, _), v in verdicts.items() if kind == "final")
  bf_rows = [r for r in pair["claims"] if r["test"].startswith("Brown-Forsythe")]
  assert [r["verdict"] for r in bf_rows] == ["confirmed", "confirmed"]
  # one primary test per claim: each seed's last evaluation, not the last 10% or the steps
  assert [(r["test"], r["steps"]) for r in pair["claims"] if r["primary"]] == [
    ("Welch's t-test", "50000"),
    ("Brown-Forsythe", "50000"),
  ]
  assert [r["pvalue"] for r in bf_rows] == pytest.approx(
    [sps.levene(x["snac"], x["sac"], center="median").pvalue for x in (last, tail)]
  )

  assert c["figures"]["curve_tests_hopper.png"] == [
    "snac vs sac: difference of means",
    "snac vs sac: p-values (50 steps tested)",
  ]
  assert (out / "curve_tests_hopper.png").read_bytes().startswith(b"\x89PNG")
  table = (out / "table.md").read_text()
  assert "## Final performance, two definitions" in table and "46000-50000 (5)" in table
  assert "| hopper | snac's final return is higher than sac's | Welch's t-test (primary) |" in table
  assert "| hopper | snac's final return is higher than sac's | Welch's t-test |" in table
  assert f"| hopper | snac vs sac | 50 of 50 | {len(holm_steps)} ({holm_steps[0]}-" in table
  # Table 1 and the claims give the seeds, the steps and which algorithm spreads less.
  std = {a: r.std(axis=0).mean() for a, r in returns.items()}
  final_bf = sps.levene(last["snac"], last["sac"], center="median")
  mad = lambda x: {a: np.mean(np.abs(v - np.median(v))) for a, v in x.items()}
  assert table_lines(out / "table.md")[2].endswith(
    f"| 6 / 6 | 50000 | {pair['welch']['statistic']:.2f} | < 0.001 | "
    f"{final_bf.statistic:.2f} | {final_bf.pvalue:.3f} | snac spreads less (mean abs. "
    f"deviation from median: snac {mad(last)['snac']:.1f}, sac {mad(last)['sac']:.1f}) | "
    f"0.00 | < 0.001 | 1000-50000 (50) | snac spreads less (by W+ - W-; mean std: snac "
    f"{std['snac']:.1f}, sac {std['sac']:.1f}) |"
  )
  bf = sps.levene(tail["snac"], tail["sac"], center="median")
  assert (
    f"| 6 vs 6 | 46000-50000 (5) | {bf.statistic:.2f} | {bf.pvalue:.3f} | snac spreads less "
    f"(mean abs. deviation from median: snac {mad(tail)['snac']:.1f}, sac "
    f"{mad(tail)['sac']:.1f}) (as claimed) | **confirmed** |"
  ) in table
  assert [r["found"].split(" (")[0] for r in pair["claims"]] == ["snac higher"] * 2 + [
    "snac spreads less"
  ] * 5


def test_a_last_10_percent_of_one_evaluation_is_one_test_not_two_equal_rows(tmp_path):
  returns = {a: r[:, :5] for a, r in synthetic_returns().items()}  # 5 evaluations: tail 1
  out = tmp_path / "cmp"
  assert compare.main([*map(str, write_synthetic(tmp_path, returns)), "--out", str(out)]) == 0
  pair = json.loads((out / "comparison.json").read_text())["tasks"]["hopper"]["comparisons"]
  claims = pair["snac vs sac"]["claims"]
  assert [r["test"] for r in claims] == [
    "Welch's t-test",
    "Brown-Forsythe",
    "permutation, variance ratio",
    "the paper's Wilcoxon, paired by step (anti-conservative)",
  ]
  both = "the final window is the last 10% of training: one test for both"
  assert [both in (r["note"] or "") for r in claims] == [True, True, True, False]
  table = (out / "table.md").read_text()
  assert (
    table.count("| hopper | snac's final return is higher than sac's | Welch's t-test (primary) |")
    == 1
  )


def test_the_wilcoxon_rows_direction_is_its_tests_not_the_mean_std(tmp_path):
  # snac's spread is smaller at 29 of 30 steps and huge at one: its mean std is larger.
  spread = np.full(30, 10.0)
  spread[-1] = 5000.0
  returns = {"snac": np.stack([1000 + spread, 1000 - spread]), "sac": np.full((2, 30), 1000.0)}
  returns["sac"] += np.array([[11.0], [-11.0]])
  out = tmp_path / "cmp"
  assert compare.main([*map(str, write_synthetic(tmp_path, returns)), "--out", str(out)]) == 0
  pair = json.loads((out / "comparison.json").read_text())["tasks"]["hopper"]["comparisons"]
  w = pair["snac vs sac"]["wilcoxon"]
  assert w["rank_difference"] < 0 < w["mean_std"][0] - w["mean_std"][1]
  row = next(r for r in pair["snac vs sac"]["claims"] if r["test"].startswith("the paper's"))
  assert row["found"].startswith("snac spreads less (by W+ - W-; mean std: snac 176.3")
  assert row["verdict"] == "confirmed"
  assert (
    "| snac spreads less (by W+ - W-; mean std: snac 176.3, sac 11.0) |"
    in table_lines(out / "table.md")[2]
  )


def test_pooled_final_values_keep_the_per_seed_welch_beside_them(tmp_path):
  # 50 evaluations: the last 10% is the last 5, the final window too, but pooled.
  out = tmp_path / "cmp"
  paths = [*map(str, write_synthetic(tmp_path, synthetic_returns()))]
  assert (
    compare.main([*paths, "--out", str(out), "--final-window", "5", "--samples", "pooled"]) == 0
  )
  pair = json.loads((out / "comparison.json").read_text())["tasks"]["hopper"]["comparisons"]
  claims = pair["snac vs sac"]["claims"]
  welch = [r for r in claims if r["test"] == "Welch's t-test"]
  assert [r["seeds"] for r in welch] == [[6, 6], [6, 6]]
  assert "pooled: 30 values" in welch[0]["samples"] and "6 seeds: 6 values" in welch[1]["samples"]
  assert (
    "paired tests on snac and sac each: the mean of the last 5 evaluations (steps "
    "46000-50000) of each of 6 seeds: 6 values; paired by seed: t-test p = "
  ) in (out / "table.md").read_text()
  both = "the final window is the last 10% of training: one test for both"
  assert [both in (r["note"] or "") for r in welch] == [False, False]
  assert [r["test"] for r in claims].count("Brown-Forsythe") == 1
  # one primary test per claim, on one value per seed: the per-seed Welch, not the pooled
  assert [(r["test"], r["primary"]) for r in claims if r["primary"]] == [
    ("Welch's t-test", True),
    ("Brown-Forsythe", True),
  ] and welch[1]["primary"]


def test_reversed_reference_reads_opposite(tmp_path):
  out = tmp_path / "cmp"
  paths = write_synthetic(tmp_path, synthetic_returns())
  assert compare.main([*map(str, paths), "--out", str(out), "--reference", "snac"]) == 0
  pair = json.loads((out / "comparison.json").read_text())["tasks"]["hopper"]["comparisons"]
  claims = pair["sac vs snac"]["claims"]
  assert claims[0]["claim"] == "sac's final return is higher than snac's"
  assert [r["verdict"] for r in claims if r["test"] == "Welch's t-test"] == ["opposite"] * 2
  assert "**opposite**" in (out / "table.md").read_text()


def test_a_studys_claims_are_tested_in_the_papers_direction(tmp_path, capsys):
  # Table 3: snac_one lower than sac and snac, and spreading more; snac above sac.
  r = synthetic_returns()
  one = np.random.default_rng(6).normal(-1000.0, 400.0, size=(6, 50))
  paths = write_synthetic(tmp_path, {"sac": r["sac"], "snac": r["snac"], "snac_one": one})
  out = tmp_path / "cmp"
  assert compare.main([*map(str, paths), "--study", "table3", "--out", str(out)]) == 0
  c = json.loads((out / "comparison.json").read_text())
  t = c["tasks"]["hopper"]
  assert c["study"] == "table3" and t["reference"] is None
  assert list(t["comparisons"]) == ["snac vs sac", "snac_one vs sac", "snac_one vs snac"]
  for name in ("snac_one vs sac", "snac_one vs snac"):
    pair = t["comparisons"][name]
    assert pair["claim"]["returns"] == -1 and pair["claim"]["spread"] == +1
    welch = [row for row in pair["claims"] if row["test"] == "Welch's t-test"]
    assert welch[0]["claim"] == f"snac_one's final return is lower than {pair['second']}'s"
    assert [row["verdict"] for row in welch] == ["confirmed"] * 2
    assert pair["welch"]["statistic"] < 0
  spread = [r for r in t["comparisons"]["snac_one vs snac"]["claims"] if "spreads" in r["claim"]]
  assert spread[0]["claim"] == "snac_one spreads more across seeds than snac"
  assert [r["verdict"] for r in spread if r["test"].startswith("Brown")][0] == "confirmed"
  assert "opposite" not in {r["verdict"] for r in spread}
  table = (out / "table.md").read_text()
  assert table.startswith("# table3: Table 3: SNAC with one critic (over-estimation bias)\n")
  assert "- snac_one vs sac (hopper): Table 3: SNAC_One performs worse than SNAC and" in table
  # The same runs against sac by default claim a higher return: there it is opposite.
  assert compare.main([*map(str, paths), "--out", str(tmp_path / "default")]) == 0
  pair = json.loads((tmp_path / "default" / "comparison.json").read_text())
  pair = pair["tasks"]["hopper"]["comparisons"]["snac_one vs sac"]
  assert [row["verdict"] for row in pair["claims"][:2]] == ["opposite"] * 2
  # A claim without its run, or a reference beside the claims, fails before writing.
  capsys.readouterr()
  bad = tmp_path / "bad"
  assert compare.main([*map(str, paths[:2]), "--study", "table3", "--out", str(bad)]) == 2
  assert capsys.readouterr().err == (
    "error: --study: hopper has no snac_one run (it has sac, snac); the study's claims need "
    "every one of its algorithms\n"
  )
  args = [*map(str, paths), "--study", "table3", "--reference", "snac", "--out", str(bad)]
  assert compare.main(args) == 2 and "--reference cannot be combined" in capsys.readouterr().err
  assert not bad.exists()


def test_studies_claims_name_their_algorithms_with_a_direction():
  for name, study in studies.STUDIES.items():
    pairs = [(c.first, c.second, c.tasks) for c in study.claims]
    assert len(set(pairs)) == len(pairs), name
    for c in study.claims:
      assert {c.first, c.second} <= set(study.algos) and c.first != c.second, name
      signs = {c.returns, c.spread, c.early, c.early_spread}
      assert signs <= {1, -1, 0} and signs != {0}, name
      assert c.source and set(c.tasks) <= set(ENV_NAMES), name
    for task in study.tasks:
      on = studies.claims_on(task, study.claims)
      assert len({(c.first, c.second) for c in on}) == len(on), (name, task)
    assert bool(study.claims) != bool(study.parts) or name == "lipschitz", name


def test_the_papers_exceptions_are_claimed_on_their_tasks_only():
  # Section 5.1: no return claim on walker2d, no spread claim on halfcheetah; Table 3's
  # walker2d row gives snac_one less spread than sac.
  direction = lambda study, task, pair: {
    (c.first, c.second): (c.returns, c.spread)
    for c in studies.claims_on(task, studies.STUDIES[study].claims)
  }[pair]
  for task, claimed in {
    "hopper": (1, -1),
    "walker2d": (0, -1),
    "halfcheetah": (1, 0),
    "ant": (1, -1),
    "humanoid": (1, -1),
    "inverted_pendulum": (1, -1),
  }.items():
    assert direction("table1", task, ("snac", "sac")) == claimed, task
  for study in ("table2", "table3", "depth"):
    assert direction(study, "humanoid", ("snac", "sac")) == (1, -1)
  assert direction("table2", "walker2d", ("snac", "sac")) == (0, -1)
  assert direction("table3", "walker2d", ("snac_one", "sac")) == (-1, 0)
  assert direction("table3", "walker2d", ("snac_one", "snac")) == (-1, 1)
  assert direction("table3", "humanoid", ("snac_one", "sac")) == (-1, 1)


def test_a_claim_said_of_one_task_is_tested_there(tmp_path):
  r = synthetic_returns()
  one = np.random.default_rng(6).normal(-1000.0, 400.0, size=(6, 50))
  returns = {"sac": r["sac"], "snac": r["snac"], "snac_one": one}
  paths = write_synthetic(tmp_path, returns, env="walker2d")
  out = tmp_path / "cmp"
  assert compare.main([*map(str, paths), "--study", "table3", "--out", str(out)]) == 0
  pairs = json.loads((out / "comparison.json").read_text())["tasks"]["walker2d"]["comparisons"]
  assert list(pairs) == ["snac vs sac", "snac_one vs sac", "snac_one vs snac"]
  tested = lambda pair: {row["claim"].split(" ")[1] for row in pairs[pair]["claims"]}
  assert tested("snac vs sac") == {"spreads"}  # no return claim on walker2d
  assert tested("snac_one vs sac") == {"final"}  # no spread claim against sac there
  assert tested("snac_one vs snac") == {"final", "spreads"}
  assert "welch" in pairs["snac vs sac"] and pairs["snac vs sac"]["claim"]["returns"] == 0
  table = (out / "table.md").read_text()
  assert "- snac vs sac (walker2d): Section 5.1: SNAC traded off marginal performance" in table


def test_seeds_all_equal_give_no_p_value_and_no_warning(tmp_path):
  # Every seed of both runs returns the task's cap at every evaluation: variance 0.
  returns = {a: np.full((3, 50), 1000.0) for a in ("snac", "sac")}
  out = tmp_path / "cmp"
  with warnings.catch_warnings():
    warnings.simplefilter("error")
    assert compare.main([*map(str, write_synthetic(tmp_path, returns)), "--out", str(out)]) == 0
  pair = json.loads((out / "comparison.json").read_text())["tasks"]["hopper"]["comparisons"]
  pair = pair["snac vs sac"]
  assert pair["welch"]["pvalue"] is None and "variance 0" in pair["welch"]["note"]
  assert pair["curves"]["m"] == 0 and len(pair["curves"]["untested"]) == 50
  assert pair["spread"]["tail"]["brown_forsythe"]["pvalue"] is None
  assert pair["wilcoxon"]["pvalue"] is None
  assert {r["verdict"] for r in pair["claims"]} == {"not confirmed"}
  assert all(r["pvalue"] is None and r["note"] for r in pair["claims"])
  assert "| **not confirmed** (not tested: variance 0" in (out / "table.md").read_text()


def test_a_run_of_one_seed_has_no_spread_tested(tmp_path):
  returns = synthetic_returns()
  out = tmp_path / "cmp"
  paths = write_synthetic(tmp_path, {"snac": returns["snac"][:1], "sac": returns["sac"]})
  assert compare.main([*map(str, paths), "--out", str(out)]) == 0
  pair = json.loads((out / "comparison.json").read_text())["tasks"]["hopper"]["comparisons"]
  spread = [r for r in pair["snac vs sac"]["claims"] if "spreads less" in r["claim"]]
  assert len(spread) == 5 and all(
    (r["pvalue"], r["found"], r["verdict"]) == (None, None, "not confirmed")
    and r["note"] == "not tested: a test of spread needs 2 or more seeds in each run"
    for r in spread
  )


TIES = {
  # Each run's seeds tie at every step, the runs apart: every test of spread, the paired
  # t-test and every step's Welch test are undefined; the signed-rank test is not.
  "seeds tie": (
    {"snac": np.tile(STEPS / 10.0, (3, 1)), "sac": np.tile(STEPS / 20.0, (3, 1))},
    [
      "**not confirmed** (not tested: variance 0 (all values equal) in snac and sac)",
      "t-test p = n/a (not tested: the differences are all equal), signed-rank p = 0.250",
      "| 0 of 50 (50 not tested: variance 0 (all values equal) in snac and sac) |",
    ],
  ),
  # snac at the cap on every seed, sac spread: the tests run, saying which sample is constant.
  "one run at the cap": (
    {"snac": np.full((3, 50), 1000.0), "sac": np.random.default_rng(0).normal(500, 50, (3, 50))},
    ["**confirmed** (variance 0 (all values equal) in snac)"],
  ),
}


@pytest.mark.parametrize("case", TIES)
def test_tied_seeds_raise_no_warning_and_are_stated(tmp_path, case):
  returns, stated = TIES[case]
  out = tmp_path / "cmp"
  with warnings.catch_warnings():
    warnings.simplefilter("error")  # SciPy's precision-loss and divide warnings included
    assert compare.main([*map(str, write_synthetic(tmp_path, returns)), "--out", str(out)]) == 0
  table = (out / "table.md").read_text()
  for text in stated:
    assert text in table


def test_runs_are_compared_at_their_common_evaluation_steps(tmp_path):
  # sac evaluated every 2000 steps: both are compared at steps 2000-50000, and their last 10%
  # of training is steps 46000, 48000 and 50000 for both.
  out = tmp_path / "cmp"
  returns = synthetic_returns()
  paths = write_synthetic(tmp_path, returns, every=2)
  assert compare.main([*map(str, paths), "--out", str(out)]) == 0
  c = json.loads((out / "comparison.json").read_text())["tasks"]["hopper"]
  assert c["evaluation_steps"] == {
    "n": 25,
    "first": 2000,
    "last": 50000,
    "last_of_each_run": {"snac": 50000, "sac": 50000},
    "note": None,
  }
  for algo in ("snac", "sac"):
    assert c["algorithms"][algo]["tail"]["samples"]["steps"] == [46000, 48000, 50000]
  pair = c["comparisons"]["snac vs sac"]
  tail = {a: r[:, [45, 47, 49]].mean(axis=1) for a, r in returns.items()}
  expected = sps.ttest_ind(tail["snac"], tail["sac"], equal_var=False)
  assert pair["welch_tail"]["pvalue"] == pytest.approx(expected.pvalue)
  assert pair["curves"]["steps"] == list(range(2000, 50001, 2000))
  assert pair["wilcoxon"]["samples"]["steps"] == pair["curves"]["steps"]


def test_runs_of_different_lengths_need_the_flag(tmp_path, capsys):
  # sac trained 20000 steps, snac 50000.
  returns = synthetic_returns()
  returns["sac"] = returns["sac"][:, :20]
  paths = write_synthetic(tmp_path, returns)
  out = tmp_path / "cmp"
  err = run_compare_expecting_error(capsys, out, *paths)
  assert err == (
    f"error: {paths[0]} ends at step 50000 and {paths[1]} at step 20000: runs of one task "
    f"are compared at one final step (--allow-different-steps compares them at their "
    f"common steps, up to 20000)\n"
  )
  assert compare.main([*map(str, paths), "--out", str(out), "--allow-different-steps"]) == 0
  c = json.loads((out / "comparison.json").read_text())["tasks"]["hopper"]
  note = (
    "runs of different lengths (snac ends at step 50000, sac ends at step 20000) compared "
    "at their 20 common evaluation steps, up to step 20000 (--allow-different-steps)"
  )
  assert c["evaluation_steps"]["note"] == note
  assert c["algorithms"]["snac"]["returns"] == pytest.approx(returns["snac"][:, 19])
  assert c["comparisons"]["snac vs sac"]["curves"]["steps"] == list(range(1000, 20001, 1000))
  assert f"- hopper: {note}." in (out / "table.md").read_text()


def test_nothing_comparable_is_an_error(tmp_path, capsys):
  returns = synthetic_returns()
  snac = write_synthetic(tmp_path / "a", {"snac": returns["snac"]})[0]
  (tmp_path / "b").mkdir()
  write_run(tmp_path / "b" / "sac", [{"step": 1000, "seed": 0, "eval/return": 1.0}], env="ant")
  err = run_compare_expecting_error(capsys, tmp_path / "cmp", snac, tmp_path / "b" / "sac")
  assert err == (
    "error: nothing to compare: every task has one run (hopper: snac; ant: sac); a "
    "comparison needs two algorithms on one task\n"
  )


def test_a_sweep_gets_a_row_per_combination_and_a_figure_of_its_values(tmp_path):
  rng = np.random.default_rng(0)
  returns = {"sac": rng.normal(500.0, 50.0, size=(3, 10))}
  for c in ("0.5", "1", "2"):
    returns[f"snac[lipschitz={c}]"] = rng.normal(1000.0 * float(c), 10.0, size=(3, 10))
  paths = write_synthetic(tmp_path / "runs", returns)
  assert compare.main([*map(str, paths), "--out", str(tmp_path / "out")]) == 0
  comparison = json.loads((tmp_path / "out" / "comparison.json").read_text())
  assert sorted(comparison["tasks"]["hopper"]["algorithms"]) == sorted(returns)
  table = (tmp_path / "out" / "table.md").read_text()
  assert all(f"| {name} |" in table for name in returns)  # a row per combination
  runs = results.load_runs(paths)
  assert plots.swept_fields(runs) == ["lipschitz"]
  fig = plots.sweep(runs, "lipschitz")
  (bars,) = fig.axes[0].containers  # one preset swept: snac, at three values
  line = bars.lines[0]
  np.testing.assert_allclose(line.get_xdata(), [0.5, 1.0, 2.0])
  finals = [returns[f"snac[lipschitz={c}]"][:, -1].mean() for c in ("0.5", "1", "2")]
  np.testing.assert_allclose(line.get_ydata(), finals)
  assert (tmp_path / "out" / "sweep_lipschitz_hopper.png").is_file()
  assert fig.axes[0].get_xscale() == "linear"  # 0.5 to 2
  rates = [
    make_run(np.ones((2, 3)), algo=f"snac[actor_lr={lr}]") for lr in ("1e-4", "3e-4", "1e-3")
  ]
  assert plots.sweep(rates, "actor_lr").axes[0].get_xscale() == "log"


def test_a_mixed_sweep_tests_each_run_against_the_reference_of_its_settings(tmp_path):
  # --algo sac,snac[lipschitz=2] --sweep actor_lr=3e-4,1e-3: snac at 1e-3 against sac at
  # 1e-3, not against the first sac; --reference sac names the preset of the sweep.
  rng = np.random.default_rng(1)
  names = [
    f"{p}[{s}actor_lr={lr}]"
    for p, s in (("sac", ""), ("snac", "lipschitz=2,"))
    for lr in ("3e-4", "1e-3")
  ]
  paths = write_synthetic(
    tmp_path / "runs", {n: rng.normal(500.0, 50.0, size=(3, 10)) for n in names}
  )
  for extra in ([], ["--reference", "sac"]):
    out = tmp_path / f"out{len(extra)}"
    assert compare.main([*map(str, paths), "--out", str(out), *extra]) == 0
    t = json.loads((out / "comparison.json").read_text())["tasks"]["hopper"]
    assert t["reference"] == "sac[actor_lr=3e-4]"
    assert list(t["comparisons"]) == [
      "sac[actor_lr=1e-3] vs sac[actor_lr=3e-4]",
      "snac[lipschitz=2,actor_lr=3e-4] vs sac[actor_lr=3e-4]",
      "snac[lipschitz=2,actor_lr=1e-3] vs sac[actor_lr=1e-3]",
    ]
  # Holm over the comparison's primary tests: 3 pairs, a return and a spread claim each.
  primary = [r for c in t["comparisons"].values() for r in c["claims"] if r["primary"]]
  assert len(primary) == 6 and all(r["holm"]["m"] == 6 for r in primary)
  adjusted = stats.holm([r["pvalue"] for r in primary])
  np.testing.assert_allclose([r["holm"]["pvalue"] for r in primary], adjusted)
  assert all(
    "holm" not in r for c in t["comparisons"].values() for r in c["claims"] if not r["primary"]
  )
  # Several pairs: table.md gives a row to each, not a column block to each.
  lines = table_lines(out / "table.md")
  assert lines[0].startswith("| task | pair | first | second | seeds | final step | Welch t |")
  rows = lines[2:5]
  assert [r.split(" | ")[1] for r in rows] == list(t["comparisons"])
  assert all(len(r.split(" | ")) == len(lines[0].split(" | ")) for r in rows)


def test_study_holm_gives_the_verdict_at_the_adjusted_p_value():
  # Two claims confirmed one at a time (p 0.03, 0.04) are not confirmed together (0.06).
  row = lambda p, primary=True: {"primary": primary, "pvalue": p, "signed": 1.0, "expected_sign": 1}
  rows = [row(0.03), row(0.04), row(0.001, primary=False), row(None)]
  # The gradient claims are a family apart: their p-values leave the others' unchanged.
  gradients = [row(0.01), row(0.02), row(0.04)]
  pair = {"claims": rows, "gradient_claims": gradients}
  comparison = {"tasks": {"hopper": {"comparisons": {"a vs b": pair}}}}
  compare.study_holm(comparison)
  assert [r.get("holm") for r in rows] == [
    {"pvalue": pytest.approx(0.06), "m": 2, "verdict": "not confirmed"},
    {"pvalue": pytest.approx(0.06), "m": 2, "verdict": "not confirmed"},
    None,
    None,
  ]
  assert [r["holm"]["pvalue"] for r in gradients] == pytest.approx([0.03, 0.04, 0.04])
  assert [r["holm"]["m"] for r in gradients] == [3, 3, 3]


@pytest.mark.parametrize(
  "algos, reference, want",
  [
    # the counterpart with the most settings in common, values compared (1e-3 is 0.001)
    (
      ["sac", "sac[actor_lr=0.001]", "snac[actor_lr=1e-3]"],
      None,
      [("sac[actor_lr=0.001]", "sac"), ("snac[actor_lr=1e-3]", "sac[actor_lr=0.001]")],
    ),
    # a run named as the reference is every run's
    (
      ["sac[actor_lr=3e-4]", "sac[actor_lr=1e-3]", "snac[actor_lr=3e-4]"],
      "sac[actor_lr=1e-3]",
      [
        ("sac[actor_lr=3e-4]", "sac[actor_lr=1e-3]"),
        ("snac[actor_lr=3e-4]", "sac[actor_lr=1e-3]"),
      ],
    ),
    # no run of the reference preset shares the settings: the reference run
    (
      ["sac", "snac[lipschitz=1]", "snac[lipschitz=2]"],
      None,
      [("snac[lipschitz=1]", "sac"), ("snac[lipschitz=2]", "sac")],
    ),
  ],
)
def test_sweep_pairs(algos, reference, want):
  runs = [make_run(np.ones((2, 3)), algo=a) for a in algos]
  pairs = compare.pairs_of("hopper", runs, reference, ())
  assert [(a.algo, b.algo) for a, b, _ in pairs] == want


def test_a_task_of_one_run_keeps_its_row_where_rows_are_pairs(tmp_path):
  rng = np.random.default_rng(2)
  hopper = write_synthetic(
    tmp_path / "h", {a: rng.normal(size=(3, 10)) for a in ("sac", "snac", "snac_one")}
  )
  ant = write_synthetic(tmp_path / "a", {"sac": rng.normal(size=(3, 10))}, env="ant")
  assert compare.main([*map(str, hopper + ant), "--out", str(tmp_path / "out")]) == 0
  lines = table_lines(tmp_path / "out" / "table.md")
  assert lines[0].startswith("| task | pair |")
  assert [l.split(" | ")[:2] for l in lines[2:5]] == [
    ["| hopper", "snac vs sac"],
    ["| hopper", "snac_one vs sac"],
    ["| ant", "sac alone"],
  ]


def test_a_legend_of_six_algorithms_fits_its_figure():
  # Table 2's six: one row of entries was wider than the figure, cutting sac and
  # snac_2[-3,-2] off at its edges.
  names = ["sac", "snac", "snac_2[-1]", "snac_2[-2]", "snac_2[-3]", "snac_2[-3,-2]"]
  fig = plots.learning_curves([make_run(np.ones((3, 4)), algo=a) for a in names])
  fig.canvas.draw()
  (legend,) = fig.legends
  box = legend.get_window_extent()
  assert len(legend.get_texts()) == 6 and 0 <= box.x0 and box.x1 <= fig.bbox.x1


def test_the_papers_returns_stand_beside_ours_and_the_claims_are_tallied(tmp_path):
  rng = np.random.default_rng(3)
  returns = {a: rng.normal(1000.0, 100.0, size=(3, 10)) for a in ("sac", "snac", "snac[tau=0.01]")}
  paths = write_synthetic(tmp_path / "runs", returns, env="humanoid")
  assert compare.main([*map(str, paths), "--out", str(tmp_path / "out")]) == 0
  t = json.loads((tmp_path / "out" / "comparison.json").read_text())["tasks"]["humanoid"]
  assert t["algorithms"]["snac"]["paper"] == {
    "mean": 7765.1,
    "std": 256.42,
    "table": "Tables 1-3",
    "steps": 3_000_000,
    "seeds": 5,
  }
  assert t["algorithms"]["snac[tau=0.01]"]["paper"] is None  # the paper ran no such run
  table = (tmp_path / "out" / "table.md").read_text()
  assert "| humanoid | sac | " in table and "| 5701.4 ± 1286.0 (Tables 1-3) |" in table
  primary = [r for c in t["comparisons"].values() for r in c["claims"] if r["primary"]]
  verdicts = [r["verdict"] for r in primary]
  way = sum(
    v == "not confirmed" and r["direction"] == "as claimed" for v, r in zip(verdicts, primary)
  )
  assert (
    f"Of 4 claims, each by its primary test: {verdicts.count('confirmed')} confirmed, "
    f"{verdicts.count('opposite')} opposite, {verdicts.count('not confirmed')} not confirmed "
    f"({way} of them found the way claimed, not significantly)"
  ) in table


def test_curve_tests_of_many_pairs_are_rows_of_three():
  # Table 2's nine pairs were one strip 40 inches wide.
  rng = np.random.default_rng(4)
  runs = [make_run(rng.normal(size=(3, 6)), algo=f"a{i}") for i in range(5)]
  tests = {f"a{i} vs a0": stats.curve_tests(runs[i], runs[0]) for i in range(1, 5)}
  fig = plots.curve_tests("ant", tests)
  assert len(fig.axes) == 8 and fig.get_figwidth() == pytest.approx(3 * 4.5)
  rows = [ax.get_subplotspec().rowspan.start for ax in fig.axes]
  cols = [ax.get_subplotspec().colspan.start for ax in fig.axes]
  assert rows == [0, 1, 0, 1, 0, 1, 2, 3] and cols == [0, 0, 1, 1, 2, 2, 0, 0]
  assert fig.axes[0].get_ylabel() == "return, first - second"


def test_each_claim_is_also_tested_on_the_papers_own_final_returns(tmp_path):
  # Table 3 on humanoid: the paper's snac_one against sac is not significant, against snac
  # it is; on inverted_pendulum the paper reports nothing, so nothing is tested.
  r = synthetic_returns()
  one = np.random.default_rng(6).normal(-1000.0, 400.0, size=(6, 50))
  returns = {"sac": r["sac"], "snac": r["snac"], "snac_one": one}
  paths = write_synthetic(tmp_path / "h", returns, env="humanoid")
  out = tmp_path / "cmp"
  assert compare.main([*map(str, paths), "--study", "table3", "--out", str(out)]) == 0
  pairs = json.loads((out / "comparison.json").read_text())["tasks"]["humanoid"]["comparisons"]
  paper = {name: p["paper"] for name, p in pairs.items()}
  assert [r["claim"] for r in paper["snac_one vs snac"]] == [
    "snac_one's final return is lower than snac's",
    "snac_one spreads more across seeds than snac",
  ]
  one_ = (4524.8, 1312.2)  # the paper's Table 3
  for name, other in (
    ("snac_one vs snac", (7765.1, 256.42)),
    ("snac_one vs sac", (5701.4, 1286.0)),
  ):
    returns_row, spread_row = paper[name]
    t = (one_[0] - other[0]) / math.hypot(one_[1], other[1]) * math.sqrt(4)  # ddof 0
    assert returns_row["statistic"] == pytest.approx(t)
    assert spread_row["statistic"] == pytest.approx((one_[1] / other[1]) ** 2)
    x, y = (*one_, 5), (*other, 5)
    assert returns_row["power"] == {
      str(n): stats.welch_power(x, y, n, -1, ddof=0) for n in compare.POWER_SEEDS
    }
    assert spread_row["power"]["10"] == stats.brown_forsythe_power(x, y, 10, +1, ddof=0)
  verdicts = lambda name: [(r["direction"], r["verdict"]) for r in paper[name]]
  assert verdicts("snac vs sac") == [("as claimed", "confirmed")] * 2
  assert verdicts("snac_one vs snac") == [("as claimed", "confirmed")] * 2
  assert verdicts("snac_one vs sac") == [("as claimed", "not confirmed")] * 2
  table = (out / "table.md").read_text()
  assert (
    "Of 6 claims, on the final returns the paper reports: 4 confirmed, 0 opposite, 2 not" in table
  )
  row = "| humanoid | snac_one spreads more across seeds than snac | F-test, variance ratio |"
  ours = next(
    r for r in pairs["snac_one vs snac"]["claims"] if r["primary"] and "spreads" in r["claim"]
  )
  assert row in table and table.split(row)[1].split("\n")[0].endswith(f"| {ours['verdict']} |")
  path = write_synthetic(
    tmp_path / "p", {"sac": r["sac"], "snac": r["snac"]}, env="inverted_pendulum"
  )
  assert compare.main([*map(str, path), "--out", str(tmp_path / "none")]) == 0
  none = json.loads((tmp_path / "none" / "comparison.json").read_text())["tasks"]
  assert none["inverted_pendulum"]["comparisons"]["snac vs sac"]["paper"] == []
  assert "own numbers" not in (tmp_path / "none" / "table.md").read_text()


def test_a_claim_of_faster_learning_is_tested_on_the_early_returns(tmp_path, capsys):
  # Section 5.1 claims sample efficiency on humanoid, not on hopper; snac of
  # synthetic_returns pulls ahead from step 30000.
  r = synthetic_returns()
  for env in ("humanoid", "hopper"):
    paths = write_synthetic(tmp_path / env, r, env=env)
    out = tmp_path / f"{env}_cmp"
    args = [*map(str, paths), "--study", "table1", "--early-steps", "20000", "--out", str(out)]
    assert compare.main(args) == 0
    pair = json.loads((out / "comparison.json").read_text())["tasks"][env]["comparisons"]
    pair = pair["snac vs sac"]
    early = [row for row in pair["claims"] if "learns" in row["claim"]]
    if env == "hopper":
      assert early == [] and pair["claim"]["early"] == 0
      continue
    (row,) = early
    assert row["claim"] == "snac learns faster than sac (mean return over the first 20,000 steps)"
    assert row["primary"] and row["steps"] == "1000-20000 (20)" and row["seeds"] == [6, 6]
    want = sps.ttest_ind(r["snac"][:, :20].mean(1), r["sac"][:, :20].mean(1), equal_var=False)
    assert row["statistic"] == pytest.approx(want.statistic)
    assert row["verdict"] == stats.verdict(want.pvalue, want.statistic, +1)
    # By 40000 snac has led for 11 evaluations by 2000: confirmed.
    args[args.index("20000")] = "40000"
    assert compare.main(args[:-1] + [str(out) + "40"]) == 0
    pairs = json.loads(pathlib.Path(str(out) + "40", "comparison.json").read_text())
    (row,) = [
      r
      for r in pairs["tasks"][env]["comparisons"]["snac vs sac"]["claims"]
      if "learns" in r["claim"]
    ]
    assert row["verdict"] == "confirmed" and row["direction"] == "as claimed"
    # Seeds 0-5 hold humanoid's seeds 0-4 that the window was chosen after: exploratory,
    # in the row, the verdict's cell, its footnote and the tally.
    assert row["exploratory"] == next(k.why for k in studies.LOOKS if k.test == "early")
    table = pathlib.Path(str(out) + "40", "table.md").read_text()
    assert "| **confirmed** (exploratory) |" in table
    assert f"- humanoid, {row['claim']}: {row['exploratory']}." in table
    assert "Exploratory (the test chosen after a look): 1 confirmed, 0 opposite, 0 not" in table
    assert all(
      r["exploratory"] is None
      for r in pairs["tasks"][env]["comparisons"]["snac vs sac"]["claims"]
      if r is not row
    )
  # Seeds 6-11 are unseen, and so are seeds 0-5 at one environment per seed (other
  # environment keys and warm-up data): the same test, not exploratory.
  for name, seed, train in (("later", 6, DEFAULT_TRAIN), ("one", 0, {"num_envs": 1})):
    later = write_synthetic(tmp_path / name, r, env="humanoid", first_seed=seed, train=train)
    args = [*map(str, later), "--study", "table1", "--early-steps", "40000", "--out"]
    assert compare.main([*args, str(tmp_path / f"{name}_cmp")]) == 0
    table = (tmp_path / f"{name}_cmp" / "table.md").read_text()
    assert "| **confirmed** |" in table and "exploratory" not in table
  # The default window, the paper's 500k, holds every step of these 50k-step runs.
  ant = write_synthetic(tmp_path / "ant", r, env="ant")
  assert compare.main([*map(str, ant), "--study", "table1", "--out", str(tmp_path / "a")]) == 0
  c = json.loads((tmp_path / "a" / "comparison.json").read_text())
  assert c["samples"]["early_steps"] == 500_000
  early = c["tasks"]["ant"]["comparisons"]["snac vs sac"]["welch_early"]
  assert early["samples"]["runs"][0]["steps"] == STEPS.tolist()
  capsys.readouterr()
  bad = tmp_path / "bad"
  with pytest.raises(SystemExit) as exit_:
    compare.main([*map(str, paths), "--early-steps", "0", "--out", str(bad)])
  assert exit_.value.code == 2 and not bad.exists()
  assert capsys.readouterr().err.endswith(
    "error: argument --early-steps: must be a positive integer, got '0'\n"
  )


def test_a_claim_of_slower_learning_reads_the_other_way(tmp_path):
  # The depth study: snac_2[-3,-2] is claimed to learn slower than snac_4 (SNAC_4's early
  # lead); here snac_4 leads early and the run ends before the default 500k window.
  rng = np.random.default_rng(8)
  early_lead = np.where(STEPS <= 25_000, 1500.0, 0.0)
  returns = {
    "sac": rng.normal(1000.0, 50.0, size=(5, 50)),
    "snac": rng.normal(1000.0, 50.0, size=(5, 50)),
    "snac_2[-3,-2]": rng.normal(1000.0, 50.0, size=(5, 50)),
    "snac_4": rng.normal(1000.0, 50.0, size=(5, 50)) + early_lead,
  }
  paths = write_synthetic(tmp_path, returns, env="humanoid")
  args = [*map(str, paths), "--study", "depth", "--early-steps", "25000"]
  assert compare.main([*args, "--out", str(tmp_path / "cmp")]) == 0
  pairs = json.loads((tmp_path / "cmp" / "comparison.json").read_text())["tasks"]["humanoid"]
  pairs = pairs["comparisons"]
  rows = {
    name: next(r for r in p["claims"] if "learns" in r["claim"])
    for name, p in pairs.items()
    if p["claim"]["early"]
  }
  assert set(rows) == {"snac vs sac", "snac_2[-3,-2] vs snac_4", "snac_4 vs snac"}
  slower = rows["snac_2[-3,-2] vs snac_4"]
  assert slower["claim"] == (
    "snac_2[-3,-2] learns slower than snac_4 (mean return over the first 25,000 steps)"
  )
  assert slower["expected_sign"] == -1 and slower["statistic"] < 0
  assert (slower["direction"], slower["verdict"]) == ("as claimed", "confirmed")
  assert rows["snac_4 vs snac"]["verdict"] == "confirmed"
  # At the default window the runs end first: the claim names the steps used, with a note.
  assert compare.main([*args[:-2], "--out", str(tmp_path / "d")]) == 0
  pairs = json.loads((tmp_path / "d" / "comparison.json").read_text())["tasks"]["humanoid"]
  row = next(r for r in pairs["comparisons"]["snac_4 vs snac"]["claims"] if "learns" in r["claim"])
  assert row["claim"] == "snac_4 learns faster than snac (mean return over the first 50,000 steps)"
  assert row["note"] == "the run ends at step 50,000, before 500,000: all of it is early"


def test_snac_4s_steadier_start_is_tested_on_the_spread_of_early_returns(tmp_path):
  # Section 5.2.2: SNAC_4 is "more ... stable than the other two implementations during
  # the early part of the training". Here snac and snac_2's seeds scatter early, snac_4's
  # agree; from 25k on every seed of every algorithm returns alike.
  rng = np.random.default_rng(9)
  early = (STEPS <= 25_000)[None]
  scatter = np.array([[-1200.0], [-600.0], [0.0], [600.0], [1200.0]]) * early

  def compared(root, scales, early=25_000):
    returns = {a: rng.normal(1000.0, 50.0, size=(5, 50)) + scatter * k for a, k in scales.items()}
    paths = write_synthetic(root, returns, env="humanoid")
    args = [*map(str, paths), "--study", "depth"] + ["--early-steps", str(early)] * bool(early)
    assert compare.main([*args, "--out", str(root / "cmp")]) == 0
    comparison = json.loads((root / "cmp" / "comparison.json").read_text())
    pairs = comparison["tasks"]["humanoid"]["comparisons"]
    rows = {
      n: [r for r in p["claims"] if "early (mean return" in r["claim"]] for n, p in pairs.items()
    }
    return pairs, {n: r for n, r in rows.items() if r}

  scales = {"sac": 1, "snac": 1, "snac_2[-3,-2]": 1, "snac_4": 0.02}
  pairs, rows = compared(tmp_path / "a", scales)
  assert set(rows) == {"snac_2[-3,-2] vs snac_4", "snac_4 vs snac"}
  steadier, wilder = rows["snac_4 vs snac"], rows["snac_2[-3,-2] vs snac_4"]
  assert [r["test"] for r in steadier] == ["Brown-Forsythe", "permutation, variance ratio"]
  assert steadier[0]["claim"] == (
    "snac_4 spreads less across seeds than snac early (mean return over the first 25,000 steps)"
  )
  assert wilder[0]["claim"].startswith("snac_2[-3,-2] spreads more across seeds than snac_4 early")
  for r in (*steadier, *wilder):
    assert (r["direction"], r["verdict"]) == ("as claimed", "confirmed"), r
    assert r["seeds"] == [5, 5] and r["steps"] == "1000-25000 (25)"
  # The Brown-Forsythe rows are primary, in the claims' Holm family; the permutation beside.
  assert [r["primary"] for r in steadier] == [True, False] and "holm" in steadier[0]
  spread = pairs["snac_4 vs snac"]["spread"]["early"]
  assert spread["samples"]["runs"][0]["steps"] == STEPS[STEPS <= 25_000].tolist()
  assert spread["less_spread"] == "snac_4"
  # snac's seeds 0-4 at 16 environments were seen (`studies.LOOKS`): the window was chosen
  # after a look, and so was this test; snac_2[-3,-2] against snac_4 shares no seen data.
  why = steadier[0]["exploratory"]
  assert "window (500k steps)" in why and "early curves had been plotted" in why
  assert wilder[0]["exploratory"] is None and steadier[1]["exploratory"] == why
  # Where snac_4 is the one that scatters early, its claim reads the other way.
  _, rows = compared(tmp_path / "b", {"sac": 1, "snac": 0.02, "snac_2[-3,-2]": 0.02, "snac_4": 1})
  for r in rows["snac_4 vs snac"] + rows["snac_2[-3,-2] vs snac_4"]:
    assert (r["direction"], r["verdict"]) == ("the other way", "opposite"), r
  # At the default window the runs end first: each row says all of them is early.
  _, rows = compared(tmp_path / "c", scales, early=None)
  ends = "the run ends at step 50,000, before 500,000: all of it is early"
  assert [r["note"] for r in rows["snac_4 vs snac"]] == [ends, ends]


def test_snac_4s_concentrated_policy_is_tested_on_its_gaussians_early_spread(tmp_path):
  # Section 5.2.2: SNAC_4's "Gaussian policy becomes too concentrated too early in the
  # training". Each seed logs its Gaussian's log std and its policy's entropy from 2,000
  # steps on (none before learning starts): snac_4's both lower up to 25k, alike after.
  rng = np.random.default_rng(10)
  algos = ("sac", "snac", "snac_2[-3,-2]", "snac_4")

  def compared(root, low, logs=algos, tuned=()):
    paths = []
    for algo in algos:
      lines = []
      for s, t in ((s, t) for s in range(5) for t in STEPS):
        line = {"step": int(t), "seed": s, "eval/return": float(rng.normal(1000.0, 50.0))}
        if t > 1000 and algo in logs:
          drop = 1.0 if algo == low and t <= 25_000 else 0.0
          line["policy/log_std"] = float(rng.normal(-1.0 - drop, 0.2))
          line["entropy"] = float(rng.normal(-5.0 - 3 * drop, 0.5))
        lines.append(line)
      agent = {"autotune_alpha": algo in tuned}
      write_run(root / algo, lines, algo=algo, env="humanoid", train=DEFAULT_TRAIN, agent=agent)
      paths.append(root / algo)
    args = [*map(str, paths), "--study", "depth", "--early-steps", "25000"]
    assert compare.main([*args, "--out", str(root / "cmp")]) == 0
    comparison = json.loads((root / "cmp" / "comparison.json").read_text())
    pairs = comparison["tasks"]["humanoid"]["comparisons"]
    rows = {n: [r for r in p["claims"] if "concentrated" in r["claim"]] for n, p in pairs.items()}
    return pairs, {n: r for n, r in rows.items() if r}

  pairs, rows = compared(tmp_path / "a", "snac_4")
  assert set(rows) == {"snac_2[-3,-2] vs snac_4", "snac_4 vs snac"}
  lower, higher = rows["snac_4 vs snac"], rows["snac_2[-3,-2] vs snac_4"]
  assert [r["test"] for r in lower] == [
    "Welch's t-test, policy/log_std",
    "Welch's t-test, entropy",
  ]
  assert [r["primary"] for r in lower] == [True, False] and "holm" in lower[0]
  assert lower[0]["claim"] == (
    "snac_4's policy is more concentrated than snac's early (over the first 25,000 steps)"
  )
  assert higher[0]["claim"].startswith("snac_2[-3,-2]'s policy is less concentrated than")
  for r in (*lower, *higher):
    assert (r["direction"], r["verdict"]) == ("as claimed", "confirmed"), r
    assert r["steps"] == "2000-25000 (24)" and r["note"] is None
  assert lower[0]["samples"].startswith(
    "snac_4 and snac each: the mean of its policy/log_std over 24 logged steps (steps 2000-"
  )
  # In the claims' Holm family: every primary row of the comparison with a p-value.
  primary = [r for p in pairs.values() for r in p["claims"] if r["primary"]]
  assert lower[0]["holm"]["m"] == sum(r["pvalue"] is not None for r in primary)
  # snac's seeds 0-4 at 16 environments were seen: the early window's look; the other pair
  # shares no seen data.
  assert "window (500k steps)" in lower[0]["exploratory"] and higher[0]["exploratory"] is None
  # Not claimed of sac and snac: not computed, so TD3's runs (no policy std) compare too.
  assert pairs["snac vs sac"]["welch_policy"] is None
  # snac's Gaussian the narrower early: the other way.
  _, rows = compared(tmp_path / "b", "snac")
  assert [r["verdict"] for r in rows["snac_4 vs snac"]] == ["opposite"] * 2
  # A run that logs neither: not tested, and not counted as an exploratory verdict.
  _, rows = compared(tmp_path / "c", "snac_4", logs=("sac", "snac_2[-3,-2]", "snac_4"))
  for r in rows["snac_4 vs snac"]:
    assert (r["verdict"], r["pvalue"], r["exploratory"]) == ("not confirmed", None, None)
    assert r["note"].startswith("not tested: ") and r["note"].endswith(
      "snac logs no " + (r["test"].split(", ")[1])
    )
  # Where α is tuned towards a target entropy, each row says so.
  _, rows = compared(tmp_path / "d", "snac_4", tuned=("snac_4",))
  assert [r["note"] for r in rows["snac_4 vs snac"]] == [
    "snac_4 tunes α towards a target entropy"
  ] * 2


def write_gradients(root, sizes: dict, env="humanoid", first_seed=0, layers=None) -> list:
  """Runs of one evaluation and gradient metrics: `sizes` algo -> (seeds, 4), each seed's
  actor norm, actor mean magnitude, critic norm and critic mean magnitude (every layer
  alike; the mean's sign alternating), at 3 logged steps, the first before learning
  starts (no gradients); `layers` network -> its layers."""
  layers = {"actor": ["layer0", "layer1", "mean", "log_std"]} | (layers or {})
  paths = []
  for algo, size in sizes.items():
    lines = []
    for s, (actor, actor_mean, critic, critic_mean) in enumerate(size):
      for step, wobble in ((1000, None), (2000, 0.9), (3000, 1.1)):
        line = {"step": step, "seed": first_seed + s, "loss/critic": 1.0}
        for net, norm, mean in [
          ("actor", actor, actor_mean),
          ("critic0", critic, critic_mean),
          ("critic1", critic, critic_mean),
        ]:
          for layer in layers.get(net[:6], ["layer0", "layer1", "layer2"]):
            if wobble is not None:
              line[f"grad/{net}/{layer}/norm"] = norm * wobble
              line[f"grad/{net}/{layer}/mean"] = mean * wobble * (-1) ** (step // 1000)
        lines.append(line)
      lines[-1]["eval/return"] = 100.0 + s
    write_run(root / algo, lines, algo=algo, env=env, train=DEFAULT_TRAIN)
    paths.append(root / algo)
  return paths


def test_the_papers_gradient_claims_are_tested_in_every_layer_as_a_family_of_their_own(
  tmp_path,
):
  # Figures 1 and 2 (humanoid): snac's gradients smaller than sac's in norm and mean
  # magnitude, actor and critics. Here snac's actor norms are a third of sac's, its
  # actor mean magnitudes as large, its critics' norms larger, their mean magnitudes half.
  rng = np.random.default_rng(3)
  scale = lambda *means: np.column_stack([rng.normal(m, m / 10, 5) for m in means])
  sizes = {"snac": scale(1.0, 0.01, 300.0, 0.05), "sac": scale(3.0, 0.01, 100.0, 0.1)}
  for first_seed in (5, 0):
    out = tmp_path / f"cmp{first_seed}"
    paths = write_gradients(tmp_path / str(first_seed), sizes, first_seed=first_seed)
    assert compare.main([*map(str, paths), "--study", "table1", "--out", str(out)]) == 0
    pair = json.loads((out / "comparison.json").read_text())["tasks"]["humanoid"]
    gradient_rows = pair["comparisons"]["snac vs sac"]["gradient_claims"]
    rows = {r["claim"]: r for r in gradient_rows if r["primary"]}
    fluctuate = [
      f"snac's {net} gradient norms fluctuate less, step to step, than sac's, in every layer"
      for net in ("actor", "critic")
    ]
    decline = [
      f"snac's {net} gradient norms decrease as training progresses, in every layer"
      for net in ("actor", "critic")
    ]
    assert (
      list(rows)
      == [
        f"snac's {net} gradients have a smaller {size} than sac's, in every layer"
        for size in ("norm", "mean magnitude")
        for net in ("actor", "critic")
      ]
      + fluctuate
      + decline
    )
    # Two logged steps are too few to fluctuate, or to rank: not tested, said so.
    for claim, net in zip(fluctuate + decline, ("actor", "critic0") * 2):
      row = rows.pop(claim)
      assert row["pvalue"] is None and row["verdict"] == "not confirmed"
      assert row["note"] == (
        f"not tested: {paths[0]}: seed {first_seed} has fewer than 3 finite values of "
        f"grad/{net}/layer0/norm"
      )
    # Each seed's value is the log of its average over the logged steps (the wobble
    # averages out): the log of its scale, in every layer alike.
    want = {}
    for i, name in enumerate(("actor norm", "actor mean", "critic norm", "critic mean")):
      want[name] = sps.ttest_ind(
        np.log(sizes["snac"][:, i]), np.log(sizes["sac"][:, i]), equal_var=False
      )
    for claim, name, verdict in (
      ("actor gradients have a smaller norm", "actor norm", "confirmed"),
      ("actor gradients have a smaller mean magnitude", "actor mean", "not confirmed"),
      ("critic gradients have a smaller norm", "critic norm", "opposite"),
      ("critic gradients have a smaller mean magnitude", "critic mean", "confirmed"),
    ):
      row = rows[f"snac's {claim} than sac's, in every layer"]
      assert row["statistic"] == pytest.approx(want[name].statistic), claim
      assert row["pvalue"] == pytest.approx(want[name].pvalue) and row["verdict"] == verdict
      layers = [r for r in gradient_rows if r["claim"] == row["claim"] and not r["primary"]]
      assert len(layers) == (4 if name.startswith("actor") else 3)
      assert [r["statistic"] for r in layers] == pytest.approx([want[name].statistic] * len(layers))
    actor = rows["snac's actor gradients have a smaller norm than sac's, in every layer"]
    assert actor["steps"] == "2000-3000 (2)" and actor["seeds"] == [5, 5]
    geometric = np.exp(np.log(sizes["snac"][:, 0]).mean())
    assert actor["found"].startswith(
      f"4 of 4 layers the way claimed; the weakest, layer0: snac {geometric:.3g}, sac"
    )
    critic = rows["snac's critic gradients have a smaller norm than sac's, in every layer"]
    assert "layer0 (the mean over 2 critics)" in critic["samples"]
    # Holm over these four alone; the return claims' family keeps its own m.
    assert {r["holm"]["m"] for r in rows.values()} == {4}  # the 4 with p-values
    returns = [r for r in pair["comparisons"]["snac vs sac"]["claims"] if "holm" in r]
    assert {r["holm"]["m"] for r in returns} == {len(returns)}
    table = (out / "table.md").read_text()
    gradients = table.split("## Gradient claims")[1].split("## Learning")[0]
    assert "Of 8 claims, each by its primary test: 2 confirmed, 1 opposite, 5 not" in gradients
    # Seeds 0-4 are those looked at before the claims were tested: exploratory.
    looked = [r["exploratory"] for r in rows.values()]  # the 4 tested
    if first_seed == 5:
      assert looked == [None] * 4 and "exploratory" not in gradients
    else:
      assert looked == [next(k.why for k in studies.LOOKS if k.test == "gradients")] * 4
      assert "| **confirmed** (exploratory) | < 0.001: confirmed (exploratory) |" in gradients
      assert "Exploratory (the test chosen after a look): 2 confirmed, 1 opposite" in gradients
  # One layer the other way is enough to leave "every layer" unconfirmed: the weakest.
  one = write_gradients(tmp_path / "one", sizes, first_seed=5)
  lines = [json.loads(l) for l in (one[0] / "metrics.jsonl").read_text().splitlines()]
  for l in lines:
    if "grad/actor/layer1/norm" in l:
      l["grad/actor/layer1/norm"] *= 10
  (one[0] / "metrics.jsonl").write_text("".join(json.dumps(l) + "\n" for l in lines))
  assert compare.main([*map(str, one), "--study", "table1", "--out", str(tmp_path / "o")]) == 0
  pair = json.loads((tmp_path / "o" / "comparison.json").read_text())["tasks"]["humanoid"]
  (row,) = [
    r
    for r in pair["comparisons"]["snac vs sac"]["gradient_claims"]
    if r["primary"] and "actor gradients have a smaller norm" in r["claim"]
  ]
  assert row["verdict"] == "opposite" and row["found"].startswith(
    "3 of 4 layers the way claimed; the weakest, layer1"
  )


def test_section_4s_falling_norms_are_tested_on_snac_alone_in_every_layer(tmp_path):
  # Section 4: snac's norms "decrease as training progresses", in every layer. Here the
  # actor's fall by about 3x in every layer, noisily; the critics' input layer rises. Sac's
  # rise everywhere and count for nothing.
  rng = np.random.default_rng(5)
  fall = {"snac": 1 / 3, "sac": 3.0}
  layers = {
    "actor": ["layer0", "layer1", "mean", "log_std"],
    "critic": ["layer0", "layer1", "layer2"],
  }
  paths = []
  for algo in ("snac", "sac"):
    lines = []
    for seed in range(5):
      change = fall[algo] * rng.lognormal(0, 0.2)
      for step in range(1000, 21_000, 1000):
        line = {"step": step, "seed": seed, "loss/critic": 1.0}
        if step > 1000:  # learning starts after the first logged step
          for net in ("actor", "critic0", "critic1"):
            for layer in layers[net[:6]]:
              now = change ** ((step - 2000) / 18_000) * rng.lognormal(0, 0.3)
              rises = net != "actor" and layer == "layer0"
              line[f"grad/{net}/{layer}/norm"] = 1 / now if rises else now
        lines.append(line)
      lines[-1]["eval/return"] = 100.0 + seed
    write_run(tmp_path / algo, lines, algo=algo, env="humanoid", train=DEFAULT_TRAIN)
    paths.append(tmp_path / algo)
  out = tmp_path / "cmp"
  assert compare.main([*map(str, paths), "--study", "table1", "--out", str(out)]) == 0
  pair = json.loads((out / "comparison.json").read_text())["tasks"]["humanoid"]
  rows = [
    r
    for r in pair["comparisons"]["snac vs sac"]["gradient_claims"]
    if "decrease as training progresses" in r["claim"]
  ]
  (actor, *actor_layers), (critic, *critic_layers) = rows[:5], rows[5:]
  assert actor["claim"] == (
    "snac's actor gradient norms decrease as training progresses, in every layer"
  )
  assert actor["verdict"] == "confirmed" and actor["seeds"] == [5]
  assert actor["test"] == "t-test of rank correlations per layer, the weakest of 4"
  assert actor["found"].startswith("4 of 4 layers the way claimed; the weakest, ")
  assert [r["test"] for r in actor_layers] == [
    f"t-test of rank correlations, {layer}" for layer in sorted(layers["actor"])
  ]
  assert all(r["found"].startswith("trends down: rho -") for r in actor_layers)
  # The critics' input layer rises in every seed: the weakest, and opposite.
  assert critic["verdict"] == "opposite"
  assert critic["found"].startswith("2 of 3 layers the way claimed; the weakest, layer0: rho +")
  assert critic_layers[0]["found"].startswith("trends up: rho +")
  # Each layer's test: scipy's one-sample t-test of each seed's Spearman correlation of
  # its log norm (a critic's: the mean of the critics' logs) with the step, after learning
  # starts; the first and last tenth's geometric means beside it.
  metrics = [json.loads(x) for x in (paths[0] / "metrics.jsonl").read_text().splitlines()]
  learning = [l for l in metrics if "grad/critic0/layer1/norm" in l]
  rho, ends = [], []
  for seed in range(5):
    mine = [l for l in learning if l["seed"] == seed]
    norms = np.array([[l[f"grad/critic{c}/layer1/norm"] for c in (0, 1)] for l in mine])
    rho.append(sps.spearmanr([l["step"] for l in mine], np.log(norms).mean(axis=1)).statistic)
    # 19 steps of learning: a tenth is 2 steps; per critic the log of their average.
    ends.append([np.log(norms[part].mean(axis=0)).mean() for part in (slice(2), slice(-2, None))])
  first, last = np.exp(np.mean(ends, axis=0))
  (hidden,) = [r for r in critic_layers if r["test"].endswith(", layer1")]
  want = sps.ttest_1samp(rho, 0.0)
  assert hidden["statistic"] == pytest.approx(want.statistic) and hidden["statistic"] < 0
  assert hidden["pvalue"] == pytest.approx(want.pvalue)
  assert hidden["values"] == [pytest.approx(rho)]
  assert hidden["samples"] == (
    "snac: each seed's Spearman rank correlation of the log norm of the gradient of the "
    "critic's layer1 (the mean over 2 critics) with the step, over its logged steps after "
    "learning starts (steps 2000-20000), each of 5 seeds: 5 values"
  )
  ends = f"the norm {first:.3g} over the first tenth of those steps, {last:.3g} over the last"
  assert ends in hidden["found"]


def test_one_layer_significantly_the_other_way_refutes_every_layer_though_another_is_untested():
  g = studies.Gradient("norm", "actor", -1, "a source")
  samples = {"runs": [{"seeds": [0, 1], "steps": [1000]}] * 2, "description": "d"}
  layer = lambda statistic, pvalue, note=None: {
    "statistic": statistic,
    "pvalue": pvalue,
    "note": note,
    "mean": [1.0, 2.0],
    "values": None,
    "samples": samples,
  }
  pair = {
    "first": "snac",
    "second": "sac",
    "claim": {"gradients": [g._asdict()]},
    "looks": {"gradients": None, "decline": None},
  }
  untested = layer(None, None, "not tested: variance 0 (all values equal) in snac")
  # The weakest of the tested layers is the one most the other way: opposite.
  tests = [layer(-9.0, 0.001), untested, layer(4.0, 0.01)]
  row = compare.gradient_claims(pair, [{"layers": ["a", "b", "c"], "tests": tests, "note": None}])[
    0
  ]
  assert row["verdict"] == "opposite" and row["statistic"] == 4.0
  assert row["found"].startswith("1 of 3 layers the way claimed (1 not tested); the weakest, c")
  # Without one, an untested layer leaves the claim untested, said so.
  tests = [layer(-9.0, 0.001), untested, layer(1.0, 0.4)]
  row = compare.gradient_claims(pair, [{"layers": ["a", "b", "c"], "tests": tests, "note": None}])[
    0
  ]
  assert row["verdict"] == "not confirmed" and row["pvalue"] is None
  assert row["note"] == "not tested: variance 0 (all values equal) in snac (b)"
  # An infinite statistic is not a test; its note gets the words "not tested".
  tests = [layer(-9.0, 0.001), layer(float("-inf"), 0.0, "variance 0 in snac and sac")]
  row = compare.gradient_claims(pair, [{"layers": ["a", "b"], "tests": tests, "note": None}])[0]
  assert row["note"] == "not tested: no finite statistic (b)"
  # The weakest by its one-sided p-value, not by t: Welch's degrees of freedom differ.
  tests = [layer(-3.0, 0.04), layer(-3.5, 0.045)]
  row = compare.gradient_claims(pair, [{"layers": ["a", "b"], "tests": tests, "note": None}])[0]
  assert row["statistic"] == -3.5 and row["verdict"] == "confirmed"


def test_the_depth_studys_policy_gradient_claim_uses_the_layers_every_depth_has(tmp_path):
  # Figure 6: snac_4's policy gradients smaller than snac's and snac_2[-3,-2]'s, over the
  # actor's input and output layers; runs that log no gradients are not tested.
  deep = ["layer0", "layer1", "layer2", "layer3", "layer4", "mean", "log_std"]
  base = np.array([1.0, 0.01, 100.0, 0.1]) * (1 + np.arange(3)[:, None] / 10)
  sizes = {"sac": base, "snac": base, "snac_2[-3,-2]": base * 2, "snac_4": base / 2}
  root = tmp_path / "runs"
  paths = write_gradients(root, {a: sizes[a] for a in ("sac", "snac", "snac_2[-3,-2]")})
  paths += write_gradients(tmp_path / "deep", {"snac_4": sizes["snac_4"]}, layers={"actor": deep})
  assert compare.main([*map(str, paths), "--study", "depth", "--out", str(tmp_path / "c")]) == 0
  pairs = json.loads((tmp_path / "c" / "comparison.json").read_text())["tasks"]["humanoid"]
  pairs = pairs["comparisons"]
  row, *layers = pairs["snac_4 vs snac"]["gradient_claims"]
  assert row["claim"] == (
    "snac_4's actor gradients have a smaller mean magnitude than snac's, in every layer"
  )
  assert [r["test"] for r in layers] == [
    f"Welch's t-test, on logs, {layer}" for layer in ("layer0", "mean", "log_std")
  ]
  logs = {a: np.log(sizes[a][:, 1]) for a in ("snac_4", "snac")}
  want = sps.ttest_ind(logs["snac_4"], logs["snac"], equal_var=False)
  assert row["statistic"] == pytest.approx(want.statistic) and row["verdict"] == "confirmed"
  row, *_ = pairs["snac_2[-3,-2] vs snac_4"]["gradient_claims"]
  assert row["claim"].endswith("have a larger mean magnitude than snac_4's, in every layer")
  assert (row["direction"], row["verdict"]) == ("as claimed", "confirmed")
  # Runs of evaluations alone: each claim's row says it was not tested, and why.
  paths = write_synthetic(tmp_path / "bare", synthetic_returns(), env="humanoid", first_seed=5)
  assert compare.main([*map(str, paths), "--study", "table1", "--out", str(tmp_path / "b")]) == 0
  pair = json.loads((tmp_path / "b" / "comparison.json").read_text())["tasks"]["humanoid"]
  rows = pair["comparisons"]["snac vs sac"]["gradient_claims"]
  primary = [r for r in rows if r["primary"]]
  assert [r["verdict"] for r in primary] == ["not confirmed"] * 8
  assert rows[0]["note"] == "not tested: snac and sac log no norm gradients of the actor's layers"
  assert primary[-1]["note"] == "not tested: snac logs no norm gradients of the critic's layers"
  cells = "| – | – | – | n/a | n/a | – | **not confirmed** (not tested: snac and sac log no norm"
  assert cells in (tmp_path / "b" / "table.md").read_text()


def test_a_part_of_an_older_version_joins_where_what_it_lacks_is_known(tmp_path, capsys):
  # Humanoid seeds 0-4 of 2026-12-14 (an agent config without the later fields, no solver
  # record, no policy/log_std) and seeds 5-9 of today's version.
  old = {"algo": "sac", "hidden_layers": 1, "sn_layers": [-2], "width": 256, "tau": 0.005}
  new = results.AgentConfig.from_dict(old).to_dict()
  rng = np.random.default_rng(3)

  def part(root, env, first_seed, agent, recorded, extra, steps=STEPS):
    lines = [
      {"step": int(t), "seed": first_seed + s, "eval/return": float(rng.normal(1000, 50))}
      | ({"loss/critic": 1.0, **extra} if t % 2000 == 0 else {})
      for t in steps
      for s in range(5)
    ]
    path = root / env / "snac"
    train = DEFAULT_TRAIN | ({"devices": None, "pad_depths": False} if recorded else {})
    write_run(
      path, lines, "snac", env, train=train, agent=agent, solver=SOLVER if recorded else None
    )
    return path

  for env in ("walker2d", "humanoid"):
    parts = [
      part(tmp_path / "old", env, 0, old, False, {}),
      part(tmp_path / "new", env, 5, new, True, {"policy/log_std": -1.0}),
    ]
    runs = [results.load_run(p) for p in parts]
    if env == "walker2d":  # its solver settings changed between versions: not known
      with pytest.raises(ValueError, match="records no solver settings .* walker2d's changed"):
        results.join_runs(runs)
      continue
    joined = results.join_runs(runs)
    assert joined.seeds.tolist() == list(range(10)) and list(joined.metrics) == ["loss/critic"]
    assert joined.notes[-2:] == (
      "solver settings unrecorded for seeds 0-4 (a version before they were recorded): "
      "humanoid steps with Brax's own in every version",
      "metrics not logged by every part, left out: policy/log_std",
    )
  # An agent setting that differs is still refused, and so are recorded solver settings
  # that differ, naming the two parts that recorded them.
  other = part(tmp_path / "tau", "humanoid", 10, new | {"tau": 0.01}, True, {})
  with pytest.raises(ValueError, match=r"differ in agent.tau \(0.005 against 0.01\)"):
    results.join_runs([results.load_run(p) for p in (parts[1], other)])
  moved = part(tmp_path / "solver", "humanoid", 15, new, True, {"policy/log_std": -1.0})
  config = json.loads((moved / "config.json").read_text())
  config["solver"] = SOLVER | {"iterations": 4}
  (moved / "config.json").write_text(json.dumps(config))
  with pytest.raises(ValueError, match=f"^{parts[1]} and {moved} .* differ in solver"):
    results.join_runs([results.load_run(p) for p in (parts[0], parts[1], moved)])
  # --brax-solver changes nothing on humanoid (not a FAST_SOLVER_ENVS task): such a part
  # joins one trained without it, their recorded solver settings equal.
  brax = part(tmp_path / "brax", "humanoid", 25, new, True, {"policy/log_std": -1.0})
  config = json.loads((brax / "config.json").read_text())
  config["train"]["fast_solver"] = False
  (brax / "config.json").write_text(json.dumps(config))
  assert results.join_runs([results.load_run(p) for p in (parts[1], brax)]).seeds.size == 10
  # An older part cut short is named beside the part it is compared with, first or not.
  short = part(tmp_path / "short", "humanoid", 20, old, False, {}, STEPS[:30])
  for order in ((short, parts[1]), (parts[1], short)):
    with pytest.raises(ValueError, match=f"^{parts[1]} and {short} .* eval_steps \\(50 "):
      results.join_runs([results.load_run(p) for p in order])


def test_the_agent_fields_a_joined_older_part_may_lack_keep_their_defaults():
  # join_runs reads a field an older part's agent config lacks at its default, so a field
  # joins this table only with the default that the versions before it behaved as (the
  # Lipschitz constant and schedule, per-network layer lists and the TD3 noises were added
  # so). A change here must say how older runs read.
  assert results.AgentConfig().to_dict() == {
    "algo": "sac",
    "hidden_layers": 1,
    "width": 256,
    "sn_layers": [],
    "actor_sn_layers": None,
    "critic_sn_layers": None,
    "lipschitz": 1.0,
    "lipschitz_final": None,
    "lipschitz_schedule": "constant",
    "lipschitz_steps": 1_000_000,
    "sn_power_steps": 1,
    "n_critics": 2,
    "autotune_alpha": False,
    "actor_lr": 3e-4,
    "critic_lr": 3e-4,
    "alpha_lr": 3e-4,
    "gamma": 0.99,
    "tau": 0.005,
    "init_alpha": 0.2,
    "target_entropy": None,
    "log_std_min": -20.0,
    "log_std_max": 2.0,
    "policy_noise": 0.2,
    "noise_clip": 0.5,
    "policy_delay": 2,
    "exploration_noise": 0.1,
  }


def test_a_joined_run_names_the_part_each_seed_came_from(tmp_path):
  a = make_run(np.zeros((2, 3)), seeds=[0, 1])
  b = dataclasses.replace(make_run(np.zeros((2, 3)), seeds=[2, 3]), path=tmp_path / "b")
  joined = results.join_runs([b, a])
  assert joined.seeds.tolist() == [0, 1, 2, 3]
  assert [joined.origin(s) for s in range(4)] == [a.path, a.path, b.path, b.path]
  assert a.origin(1) == a.path
  with pytest.raises(ValueError, match=r"reports no seed 7 \(its seeds: 0-3\)$"):
    joined.origin(7)
  with pytest.raises(ValueError, match="RunData.origins has 1 paths for 2 seeds"):
    dataclasses.replace(a, origins=(a.path,))


def test_seeds_trained_in_two_programs_are_compared_as_one_run(tmp_path, capsys):
  # Table 1 at 10 seeds: seeds 0-4 in one program, 5-9 in another (--seed 5).
  rng = np.random.default_rng(11)
  returns = [
    {a: rng.normal(m, 100.0, size=(5, 50)) for a, m in (("snac", 1100.0), ("sac", 1000.0))}
    for _ in range(2)
  ]
  paths = [
    p
    for k, r in enumerate(returns)
    for p in write_synthetic(tmp_path / f"part{k}", r, env="walker2d", first_seed=5 * k)
  ]
  out = tmp_path / "cmp"
  # Given in any order: the later seeds first.
  assert (
    compare.main([*map(str, paths[2:] + paths[:2]), "--study", "table1", "--out", str(out)]) == 0
  )
  comparison = json.loads((out / "comparison.json").read_text())
  task = comparison["tasks"]["walker2d"]
  snac = task["algorithms"]["snac"]
  assert snac["seeds"] == list(range(10))
  parts = [str(tmp_path / f"part{k}" / "snac") for k in (1, 0)]
  assert snac["parts"] == parts
  assert (
    snac["notes"][-1] == f"joined: seeds 5-9 from {parts[0]}; seeds 0-4 from {parts[1]}: 10 seeds"
  )
  assert f"| {parts[0]} + {parts[1]} (joined) |" in (out / "table.md").read_text()
  final = {a: np.concatenate([r[a][:, -1] for r in returns]) for a in ("snac", "sac")}
  np.testing.assert_allclose(snac["returns"], final["snac"])
  (pair,) = task["comparisons"].values()
  spread = pair["spread"]["final"]["brown_forsythe"]
  want = sps.levene(final["snac"], final["sac"], center="median")
  assert spread["statistic"] == pytest.approx(want.statistic)
  want = sps.ttest_rel(final["snac"], final["sac"])
  assert pair["paired"]["ttest_rel"]["statistic"] == pytest.approx(want.statistic)
  # The curves and the learning-curve figure are the joined runs': one line of 10 seeds.
  curves = json.loads((out / "curves.json").read_text())["walker2d"]["snac"]
  assert curves["seeds"] == list(range(10))
  assert comparison["figures"]["returns.png"] == ["walker2d"]
  # Seeds given twice (one dropped in its run included), runs of other settings or other
  # steps: one-line errors, nothing written.
  err = run_compare_expecting_error(capsys, tmp_path / "x", *paths, paths[0])
  assert err == (
    f"error: {paths[0]} and {paths[0]} both have seeds 0-4 (snac on walker2d): give each "
    "seed once\n"
  )
  lines = [json.loads(l) for l in (paths[0] / "metrics.jsonl").read_text().splitlines()]
  dropped = tmp_path / "dropped" / "snac"
  write_run(
    dropped,
    [l for l in lines if l["seed"] != 3 or l["step"] < 20_000],
    "snac",
    "walker2d",
    train=DEFAULT_TRAIN,
  )
  again = write_synthetic(
    tmp_path / "again", {"snac": returns[0]["snac"][3:4]}, env="walker2d", first_seed=3
  )
  err = run_compare_expecting_error(capsys, tmp_path / "x", dropped, again[0], *paths[1:])
  assert f"error: {again[0]} and {dropped} both have seed 3 (snac on walker2d)" in err
  other = write_synthetic(
    tmp_path / "other", returns[0], env="walker2d", first_seed=10, train={"num_envs": 1}
  )
  err = run_compare_expecting_error(capsys, tmp_path / "x", *paths[:2], other[0])
  assert err == (
    f"error: {paths[0]} and {other[0]} (snac on walker2d) differ in train.num_envs (16 "
    "against 1), train.warmup (10000 against absent): only seeds of one setting join\n"
  )
  short = write_synthetic(
    tmp_path / "short", {"snac": returns[0]["snac"][:, :40]}, env="walker2d", first_seed=10
  )
  err = run_compare_expecting_error(capsys, tmp_path / "x", *paths[:2], short[0])
  assert (
    "(snac on walker2d) have different eval_steps (50 ending at 50,000 against 40 ending at 40,000)"
    in err
  )
  # What a resumed run may change but its steps (nan_policy, devices, checkpoints) joins.
  resumed = write_synthetic(
    tmp_path / "resumed",
    returns[1],
    env="walker2d",
    first_seed=5,
    train=DEFAULT_TRAIN | {"devices": 1, "nan_policy": "stop", "keep": 1},
  )
  assert compare.main([*map(str, paths[:2] + resumed), "--out", str(tmp_path / "r")]) == 0
  # An error about one seed names the part it came from.
  broken = returns[1]["snac"].copy()
  broken[2, 7] = np.nan
  nan = write_synthetic(tmp_path / "nan", {"snac": broken}, env="walker2d", first_seed=5)
  err = run_compare_expecting_error(capsys, tmp_path / "x", paths[0], nan[0], paths[1], resumed[1])
  assert err.startswith(f"error: {nan[0]}: seed 7 has evaluation return nan at step 8000;")
  # Parts trained by other code or libraries join, and the notes and table.md say so.
  for path, code in zip((paths[0], resumed[0]), ("629ada2be453", "1f0c3e9a7d22")):
    versions = {"code": code, "jax": "0.11.2", "flax": "0.12.10"}
    (path / "summary.json").write_text(json.dumps({"versions": versions}))
  assert compare.main([*map(str, paths[:2] + resumed), "--out", str(tmp_path / "v")]) == 0
  snac = json.loads((tmp_path / "v" / "comparison.json").read_text())["tasks"]["walker2d"]
  (note,) = [n for n in snac["algorithms"]["snac"]["notes"] if "versions" in n]
  assert note == (
    "joined parts trained by different versions: code 629ada2be453 (seeds 0-4) against "
    "1f0c3e9a7d22 (seeds 5-9)"
  )
  assert f"- walker2d, snac: {note}." in (tmp_path / "v" / "table.md").read_text()
  (paths[1] / "summary.json").write_text(json.dumps({"versions": {"jax": "0.10.2"}}))
  assert compare.main([*map(str, paths[:2] + resumed), "--out", str(tmp_path / "w")]) == 0
  sac = json.loads((tmp_path / "w" / "comparison.json").read_text())["tasks"]["walker2d"]
  assert sac["algorithms"]["sac"]["notes"][-1] == (
    "joined parts trained by different versions: unrecorded for seeds 5-9"
  )
  # A value of another type (a damaged summary) is shown as written; a library recorded as
  # not installed, or not recorded at all, says which.
  versions = {"code": "629ada2be453", "jax": ["0.11.2"], "flax": None}
  (paths[0] / "summary.json").write_text(json.dumps({"versions": versions}))
  assert compare.main([*map(str, paths[:2] + resumed), "--out", str(tmp_path / "d")]) == 0
  snac = json.loads((tmp_path / "d" / "comparison.json").read_text())["tasks"]["walker2d"]
  assert snac["algorithms"]["snac"]["notes"][-1] == (
    "joined parts trained by different versions: code 629ada2be453 (seeds 0-4) against "
    '1f0c3e9a7d22 (seeds 5-9); jax ["0.11.2"] (seeds 0-4) against 0.11.2 (seeds 5-9); flax '
    "not installed (seeds 0-4) against 0.12.10 (seeds 5-9)"
  )
