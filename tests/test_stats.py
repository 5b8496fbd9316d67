"""results.py and stats.py on hand-built runs: loading, sample selection, and every statistic
against SciPy called directly on the same arrays."""

import json
import pathlib
import re
import warnings

import numpy as np
import pytest
from helpers import make_run, write_run  # noqa: E402
from scipy import stats as sps

from snac_jax import results, stats

# Seeds 0 and 1 reach the end; seed 2 was dropped after step 200. Seed 1 has no evaluation
# at step 200, so that step is not an evaluation step of the run; step 100 precedes learning.
LINES = [
  {"step": 100, "seed": 0, "train/episode_return": 1.0, "eval/return": 10.0},
  {"step": 100, "seed": 1, "train/episode_return": 2.0, "eval/return": 20.0},
  {"step": 100, "seed": 2, "train/episode_return": 3.0, "eval/return": 30.0},
  {"step": 200, "seed": 0, "loss/critic": 0.5, "grad/actor/layer0/norm": 1.5, "eval/return": 11.0},
  {"step": 200, "seed": 1, "loss/critic": 0.7, "grad/actor/layer0/norm": 1.7},
  {"step": 200, "seed": 2, "loss/critic": 0.9, "grad/actor/layer0/norm": 1.9, "eval/return": 31.0},
  {"step": 300, "seed": 1, "loss/critic": 0.6, "eval/return": 22.0, "eval/return_std": 1.0},
  {"step": 300, "seed": 0, "loss/critic": 0.4, "eval/return": 12.0, "eval/return_std": 2.0},
]


def test_a_repeated_line_of_a_seed_and_step_is_named(tmp_path):
  # A line appended twice (or a whole file): the last would silently win.
  write_run(tmp_path / "sac", LINES + [LINES[6] | {"eval/return": 999.0}])
  with pytest.raises(ValueError) as info:
    results.load_run(tmp_path / "sac")
  assert str(info.value) == (
    f"{tmp_path / 'sac' / 'metrics.jsonl'} line 9 repeats step 300 of seed 1 (line 7): a run "
    f"writes one line per seed and step"
  )


def test_load_run_arrays(tmp_path):
  write_run(tmp_path / "sac", LINES, tail='{"step": 400, "seed": 0, "eval/ret')
  run = results.load_run(tmp_path / "sac")
  assert (run.algo, run.env, run.path) == ("sac", "hopper", tmp_path / "sac")
  assert run.seeds.tolist() == [0, 1] and run.dropped == (2,)
  assert run.eval_steps.tolist() == [100, 300]
  np.testing.assert_array_equal(run.eval_return, [[10, 12], [20, 22]])
  assert run.log_steps.tolist() == [100, 200, 300]
  assert sorted(run.metrics) == ["grad/actor/layer0/norm", "loss/critic", "train/episode_return"]
  np.testing.assert_array_equal(
    run.metrics["loss/critic"], [[np.nan, 0.5, 0.4], [np.nan, 0.7, 0.6]]
  )
  np.testing.assert_array_equal(
    run.metrics["grad/actor/layer0/norm"], [[np.nan, 1.5, np.nan], [np.nan, 1.7, np.nan]]
  )
  # The unterminated last line (a write in progress) is left out, and said so.
  dropped = lambda seeds, step, kept: (
    f"{tmp_path / 'sac'}: seed {seeds} stopped before the last evaluation (step {step}), as a "
    f"seed dropped for a non-finite value does, and is left out: the statistics are over "
    f"the {kept} other seeds"
  )
  assert run.summary is None and run.notes == (
    f"{tmp_path / 'sac' / 'metrics.jsonl'} line 9 has no newline (a write in progress, or a "
    f"run killed mid-write): left out",
    f"{tmp_path / 'sac'} has no summary.json: the run has not finished",
    dropped("2", 300, 2),
    f"{tmp_path / 'sac'}: 1 evaluation step(s) where not every seed evaluated left out (200)",
  )
  (tmp_path / "sac" / "summary.json").write_text(json.dumps({"steps": 300}))
  with (tmp_path / "sac" / "metrics.jsonl").open("a") as f:
    f.write('urn": 13.0}\n')
  run = results.load_run(tmp_path / "sac")
  # A summary of step 300 beside metrics to 400: a run continued past its summary.
  assert run.summary == {"steps": 300} and run.notes == (
    f"{tmp_path / 'sac' / 'summary.json'} is of step 300 and metrics.jsonl goes on to 400: "
    f"the run was continued past its summary and has not finished",
    dropped("1, 2", "400", 1),
  )
  (tmp_path / "sac" / "summary.json").write_text(json.dumps({"steps": 400}))
  run = results.load_run(tmp_path / "sac")
  assert run.summary == {"steps": 400} and run.notes == (dropped("1, 2", "400", 1),)
  with (tmp_path / "sac" / "metrics.jsonl").open("a") as f:  # a logging point, no evaluation
    f.write('{"step": 500, "seed": 0, "loss/critic": 0.3}\n')
  assert results.load_run(tmp_path / "sac").notes == (
    f"{tmp_path / 'sac' / 'summary.json'} is of step 400 and metrics.jsonl goes on to 500: "
    f"the run was continued past its summary and has not finished",
    dropped("1, 2", "400", 1),
  )
  (tmp_path / "sac" / "metrics.jsonl").write_text(
    "".join(l for l in (tmp_path / "sac" / "metrics.jsonl").read_text().splitlines(True)[:-1])
  )
  # The completed line is seed 0's evaluation at step 400: only seed 0 reached the end.
  run = results.load_run(tmp_path / "sac")
  assert run.seeds.tolist() == [0] and run.eval_steps.tolist() == [100, 200, 300, 400]
  assert run.dropped == (1, 2) and run.notes == (dropped("1, 2", "400", 1),)


def test_a_finished_seed_without_its_last_evaluation_is_lost_lines_not_a_dropped_seed(tmp_path):
  # Seed 2 was dropped for a NaN (final return None); seed 1's line at step 300 was lost.
  summary = {"seeds": [0, 1, 2], "final_return": [12.0, 22.0, None], "steps": 300}
  write_run(tmp_path / "sac", LINES)
  (tmp_path / "sac" / "summary.json").write_text(json.dumps(summary))
  assert results.load_run(tmp_path / "sac").dropped == (2,)
  (tmp_path / "lost").mkdir()
  write_run(tmp_path / "lost" / "sac", [l for l in LINES if (l["step"], l["seed"]) != (300, 1)])
  (tmp_path / "lost" / "sac" / "summary.json").write_text(json.dumps(summary))
  with pytest.raises(ValueError) as e:
    results.load_run(tmp_path / "lost" / "sac")
  assert str(e.value) == (
    f"{tmp_path / 'lost' / 'sac' / 'metrics.jsonl'} has no evaluation of seed 1 at its last "
    "step 300, though summary.json gives that seed's final return: lines were lost"
  )
  # A summary of an earlier finish, before a resume to more steps, says nothing of now.
  summary["steps"] = 200
  (tmp_path / "lost" / "sac" / "summary.json").write_text(json.dumps(summary))
  assert results.load_run(tmp_path / "lost" / "sac").dropped == (1, 2)


def test_load_runs_expands_program_directories_in_config_order(tmp_path):
  program = tmp_path / "hopper_20260101-000000"
  write_run(program / "snac", LINES, algo="snac")
  write_run(program / "sac", LINES, algo="sac")
  (program / "config.json").write_text(
    json.dumps({"algos": ["snac", "sac"], "agents": [{}, {}], "train": {"env": "hopper"}})
  )
  write_run(tmp_path / "other", LINES, algo="snac_4")
  runs = results.load_runs([program, tmp_path / "other"])
  assert [r.algo for r in runs] == ["snac", "sac", "snac_4"]
  assert [r.path for r in runs] == [program / "snac", program / "sac", tmp_path / "other"]


@pytest.mark.parametrize(
  "case, message",
  [
    ("empty", "is not a run directory (no config.json"),
    ("program", "program/sac does not exist"),  # a program directory without its run
    ("no_metrics", "is not a run directory (no metrics.jsonl)"),
    ("no_eval", "has no evaluation"),
    ("config_garbage", "config.json is not JSON (line 1: Expecting property name"),
    ("config_fields", 'config.json is not a run\'s config (no "algo" and train.env'),
    ("config_names", 'config.json is not a run\'s config (no "algo" and train.env, or not names)'),
    ("metrics_garbage", "metrics.jsonl line 3 is not JSON (Expecting value): 'garbage'"),
    ("metrics_fields", "metrics.jsonl line 2 is not a metrics line (no integer step and seed)"),
    ("metrics_value", "metrics.jsonl line 3 is not a metrics line (eval/return is 'x', not a"),
    ("summary_garbage", "summary.json is not JSON (line 1: Expecting value)"),
    ("summary_fields", "summary.json is not a run's summary (not a JSON object)"),
  ],
)
def test_load_run_rejects_what_is_not_a_run(tmp_path, case, message):
  path = tmp_path / case
  if case == "empty":
    path.mkdir()
  elif case == "program":
    path.mkdir()
    (path / "config.json").write_text(json.dumps({"algos": ["sac"], "train": {"env": "x"}}))
  elif case == "no_metrics":
    write_run(path, [])
    (path / "metrics.jsonl").unlink()
  elif case == "no_eval":
    write_run(path, [l for l in LINES if "eval/return" not in l])
  else:
    write_run(path, LINES)
    file, text = {
      "config_garbage": ("config.json", '{algo: "sac"}'),
      "config_fields": ("config.json", '{"algo": "sac", "train": []}'),
      "config_names": ("config.json", '{"algo": ["sac"], "train": {"env": 5}}'),
      "metrics_garbage": ("metrics.jsonl", "".join(f"{json.dumps(LINES[0])}\n" * 2) + "garbage\n"),
      "metrics_fields": ("metrics.jsonl", f'{json.dumps(LINES[0])}\n{{"step": "100"}}\n'),
      "metrics_value": (
        "metrics.jsonl",
        "".join(f"{json.dumps(l)}\n" for l in LINES[:2] + [LINES[2] | {"eval/return": "x"}]),
      ),
      "summary_garbage": ("summary.json", "\x00\xff"),
      "summary_fields": ("summary.json", "[1, 2]"),
    }[case]
    (path / file).write_text(text)
  with pytest.raises(ValueError) as e:
    results.load_runs([path])
  assert message in str(e.value) and str(path) in str(e.value) and "\n" not in str(e.value)


def test_load_runs_says_a_missing_path_does_not_exist(tmp_path):
  with pytest.raises(ValueError, match=f"^{tmp_path / 'gone'} does not exist$"):
    results.load_runs([tmp_path / "gone"])


RETURNS_A = [[1.0, 2.0, 4.0, 8.0], [3.0, 1.0, 5.0, 9.0], [2.0, 6.0, 3.0, 13.0]]
RETURNS_B = [[0.0, 1.0, 2.0, 3.0], [5.0, 7.0, 1.0, 1.0], [4.0, 2.0, 2.0, 5.0]]


@pytest.mark.parametrize(
  "window, samples, expected",
  [
    (1, "per_seed", [8.0, 9.0, 13.0]),
    (2, "per_seed", [6.0, 7.0, 8.0]),
    (2, "pooled", [[4.0, 8.0], [5.0, 9.0], [3.0, 13.0]]),
  ],
)
def test_final_performance_sample_selection(window, samples, expected):
  run = make_run(RETURNS_A)
  out = stats.final_performance(run, window, samples)
  assert out["returns"] == expected and out["seeds"] == [0, 1, 2]
  flat = np.ravel(expected)
  assert out["mean"] == pytest.approx(flat.mean()) and out["n"] == flat.size
  assert out["std"] == pytest.approx(np.sqrt(np.mean((flat - flat.mean()) ** 2)))  # ddof 0
  s = out["samples"]
  assert (s["selection"], s["window"], s["n"], s["seeds"]) == (
    samples,
    window,
    flat.size,
    [0, 1, 2],
  )
  assert s["steps"] == ([4000] if window == 1 else [3000, 4000])
  assert f"{flat.size} values" in s["description"]
  assert ("pooled" in s["description"]) == (samples == "pooled")


def test_bad_selection_is_a_value_error():
  run = make_run(RETURNS_A)
  with pytest.raises(ValueError, match="has 4, so the window must be 1 to 4"):
    stats.final_performance(run, window=5)
  with pytest.raises(ValueError, match="samples must be one of per_seed, pooled"):
    stats.welch(run, run, samples="all")
  for window in (1.5, True, "2"):  # 1.5 was a NumPy slicing error, True the last evaluation
    with pytest.raises(TypeError, match=f"^window must be an integer, got {window!r}$"):
      stats.welch(run, run, window=window)


@pytest.mark.parametrize("window, samples", [(1, "per_seed"), (3, "per_seed"), (2, "pooled")])
def test_welch_is_scipy_on_the_selected_samples(window, samples):
  a, b = make_run(RETURNS_A), make_run(RETURNS_B, algo="snac")
  x, y = np.array(RETURNS_A)[:, -window:], np.array(RETURNS_B)[:, -window:]
  x, y = (x.ravel(), y.ravel()) if samples == "pooled" else (x.mean(1), y.mean(1))
  expected = sps.ttest_ind(x, y, equal_var=False)
  out = stats.welch(a, b, window, samples)
  assert out["statistic"] == pytest.approx(expected.statistic) and out["statistic"] > 0
  assert out["pvalue"] == pytest.approx(expected.pvalue)
  assert out["df"] == pytest.approx(expected.df)
  assert stats.welch(b, a, window, samples)["statistic"] == pytest.approx(-out["statistic"])
  assert not out["samples"]["paired"] and "unpaired" in out["samples"]["description"]
  assert [r["n"] for r in out["samples"]["runs"]] == [x.size, y.size]


def test_wilcoxon_spread_pairs_by_common_step():
  # a evaluates at 1000..6000, b at 2000, 4000, 6000, 8000: common steps 2000, 4000, 6000.
  a = make_run([[0, 1, 0, 5, 0, 2], [0, 3, 0, 1, 0, 8]], steps=[1000, 2000, 3000, 4000, 5000, 6000])
  b = make_run([[1, 1, 1, 7], [2, 5, 4, 0]], steps=[2000, 4000, 6000, 8000], algo="snac")
  spread_a = np.std([[1, 5, 2], [3, 1, 8]], axis=0)  # [1, 2, 3]
  spread_b = np.std([[1, 1, 1], [2, 5, 4]], axis=0)  # [0.5, 2, 1.5]
  expected = sps.wilcoxon(spread_a, spread_b)
  out = stats.wilcoxon_spread(a, b)
  assert (out["statistic"], out["pvalue"]) == pytest.approx((expected.statistic, expected.pvalue))
  assert out["mean_std"] == pytest.approx([2.0, 4 / 3])
  assert out["rank_difference"] == 3.0  # differences 0.5, 0 (dropped), 1.5: ranks 1 and 2
  s = out["samples"]
  assert s["paired"] and s["paired_by"] == "step" and s["n"] == 3
  assert s["steps"] == [2000, 4000, 6000] and "3 common evaluation steps" in s["description"]


def test_wilcoxon_spread_uses_ddof_0():
  # With two seeds, the ddof-0 std is half their distance (ddof 1 would give 0.71 of it).
  a = make_run([[0, 0, 0, 0, 0], [2, 4, 6, 8, 10]])
  b = make_run([[0, 0, 0, 0, 0], [1, 1, 1, 1, 1]], algo="snac")
  out = stats.wilcoxon_spread(a, b)
  assert out["mean_std"] == pytest.approx([3.0, 0.5])  # np.std(ddof=0): half the range
  expected = sps.wilcoxon([1, 2, 3, 4, 5], [0.5] * 5)
  assert (out["statistic"], out["pvalue"]) == pytest.approx((expected.statistic, expected.pvalue))


def test_wilcoxon_spread_direction_is_the_ranks_not_the_mean():
  # Spreads of a minus b: +1, +1, +1, -10. The mean says a spreads less, the ranks (W+ = 6,
  # W- = 4, as SciPy ranks them) that it spreads more.
  a = make_run([[0, 0, 0, 0], [2, 2, 2, 0]], algo="snac")
  b = make_run([[0, 0, 0, 0], [0, 0, 0, 20]])
  out = stats.wilcoxon_spread(a, b)
  assert out["rank_difference"] == 2.0 and out["statistic"] == 4.0
  assert out["mean_std"][0] < out["mean_std"][1]


def test_spread_tests_need_two_seeds_in_each_run():
  # One seed left (the others dropped for NaN): its std is 0 at every step, not a spread.
  a = make_run([[1, 5, 2, 7, 3, 9]], algo="snac")
  b = make_run([[0, 1, 0, 5, 0, 2], [0, 3, 0, 1, 0, 8]])
  w = stats.wilcoxon_spread(a, b)
  assert (w["statistic"], w["pvalue"], w["mean_std"], w["rank_difference"]) == (None,) * 4
  assert w["note"] == "not tested: a test of spread needs 2 or more seeds in each run"
  bf = (s := stats.seed_spread(a, b))["brown_forsythe"]
  assert (bf["difference"], bf["mean_abs_deviation"], s["note"]) == (None, None, w["note"])


def test_runs_sharing_no_evaluation_step_are_a_value_error():
  a = make_run(RETURNS_A, steps=[1000, 2000, 3000, 4000])
  b = make_run(RETURNS_B, steps=[1500, 2500, 3500, 4500], algo="snac")
  with pytest.raises(ValueError, match="share no evaluation step") as e:
    stats.wilcoxon_spread(a, b)
  assert "\n" not in str(e.value)


@pytest.mark.parametrize(
  "test", [stats.welch, stats.wilcoxon_spread, stats.paired, stats.probability_of_improvement]
)
def test_runs_of_different_tasks_are_a_value_error(test):
  a, b = make_run(RETURNS_A, env="hopper"), make_run(RETURNS_B, env="ant", algo="snac")
  with pytest.raises(
    ValueError,
    match=r"\(hopper\) and .* \(ant\) are runs of different "
    r"tasks",
  ) as e:
    test(a, b)
  assert "\n" not in str(e.value)


def test_paired_tests_are_scipy_paired_by_seed():
  rng = np.random.default_rng(1)
  ra, rb = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
  a = make_run(ra, seeds=[3, 4, 5, 6, 7])
  b = make_run(rb, seeds=[3, 4, 5, 6, 7], algo="snac")
  out = stats.paired(a, b, window=2)
  x, y = ra[:, -2:].mean(1), rb[:, -2:].mean(1)
  t, w = sps.ttest_rel(x, y), sps.wilcoxon(x, y)
  assert (out["ttest_rel"]["statistic"], out["ttest_rel"]["pvalue"]) == pytest.approx(
    (t.statistic, t.pvalue)
  )
  assert (out["wilcoxon"]["statistic"], out["wilcoxon"]["pvalue"]) == pytest.approx(
    (w.statistic, w.pvalue)
  )
  assert out["min_pvalue"] == 0.0625 and "0.0625" in out["note"] and "5 seeds" in out["note"]
  assert out["samples"]["paired"] and "paired by seed" in out["samples"]["description"]
  assert [r["n"] for r in out["samples"]["runs"]] == [5, 5]


def test_paired_min_pvalue_is_reached_with_all_pairs_one_way():
  # Ten distinct positive differences: the exact two-sided test gives its minimum, 2 / 2**10.
  a = make_run([[2.0 * i + 10] for i in range(10)])
  b = make_run([[float(i)] for i in range(10)], algo="snac")
  out = stats.paired(a, b)
  assert out["min_pvalue"] == 2 / 2**10
  assert out["wilcoxon"]["pvalue"] == pytest.approx(out["min_pvalue"])
  assert out["ttest_rel"]["statistic"] > 0


def test_paired_needs_the_same_seeds():
  a = make_run(RETURNS_A, seeds=[0, 1, 2])
  b = make_run(RETURNS_B, seeds=[0, 1, 3], algo="snac")
  with pytest.raises(ValueError, match=r"paired tests need the same seeds: .* has \[0, 1, 2\]"):
    stats.paired(a, b)


def test_iqm_and_its_ci_are_scipy_on_the_seeds():
  values = [[1.0], [2.0], [3.0], [4.0], [100.0], [5.0], [6.0], [7.0]]
  out = stats.iqm(make_run(values), seed=7, n_resamples=999)
  x = np.ravel(values)
  assert out["iqm"] == pytest.approx(sps.trim_mean(x, 0.25)) and out["iqm"] == 4.5
  expected = sps.bootstrap(
    (x,),
    lambda v, axis: sps.trim_mean(v, 0.25, axis=axis),
    n_resamples=999,
    method="percentile",
    rng=np.random.default_rng(7),
  ).confidence_interval
  assert out["ci"] == pytest.approx([expected.low, expected.high])
  assert out["confidence"] == 0.95 and "percentile" in out["bootstrap"]
  assert out["samples"]["n"] == 8


def test_pooled_bootstrap_resamples_whole_seeds():
  # Two seeds, each with three equal evaluations: resampling seeds gives IQMs of 1, 3 or 5
  # (a quarter each at the ends), so the 95% interval is [1, 5] exactly.
  out = stats.iqm(make_run([[1.0, 1.0, 1.0], [5.0, 5.0, 5.0]]), window=3, samples="pooled")
  assert out["iqm"] == 3.0 and out["ci"] == [1.0, 5.0] and out["samples"]["n"] == 6


def test_one_seed_has_no_bootstrap_ci():
  out = stats.iqm(make_run([[1.0, 2.0]]))
  assert out["ci"] is None and "2 or more seeds" in out["bootstrap"]


def test_probability_of_improvement_is_mann_whitney_over_nm():
  x, y = [3.0, 4.0, 5.0], [1.0, 2.0, 4.0, 6.0]
  a, b = make_run([[v] for v in x]), make_run([[v] for v in y], algo="snac")
  out = stats.probability_of_improvement(a, b, n_resamples=999, seed=3)
  # Pairs x > y: 3 > 1, 2; 4 > 1, 2 (and a tie with 4: one half); 5 > 1, 2, 4.
  assert out["probability"] == pytest.approx(7.5 / 12)
  u = sps.mannwhitneyu(x, y).statistic
  assert out["probability"] == pytest.approx(u / 12)

  def poi(u, v, axis):
    return sps.mannwhitneyu(u, v, axis=axis).statistic / (len(x) * len(y))

  expected = sps.bootstrap(
    (np.array(x), np.array(y)),
    poi,
    n_resamples=999,
    method="percentile",
    rng=np.random.default_rng(3),
  )
  assert out["ci"] == pytest.approx(
    [expected.confidence_interval.low, expected.confidence_interval.high]
  )
  assert not out["samples"]["paired"]


def test_tail_window_is_the_evaluations_after_nine_tenths_of_training():
  # 1M steps evaluated every 10k: steps in (900k, 1M], the last 10 evaluations.
  run = make_run(np.zeros((2, 100)), steps=np.arange(1, 101) * 10_000)
  assert stats.tail_window(run) == 10
  assert run.eval_steps[-stats.tail_window(run) :].tolist() == list(
    range(910_000, 1_000_001, 10_000)
  )
  # 200k at 20k spacing: only step 200k is after 180k; a fraction of 1 takes every evaluation.
  sparse = make_run(np.zeros((2, 10)), steps=np.arange(1, 11) * 20_000)
  assert stats.tail_window(sparse) == 1 and stats.tail_window(sparse, 1.0) == 10
  with pytest.raises(ValueError, match=r"fraction must be a number in \(0, 1\]"):
    stats.tail_window(run, 0.0)


def test_holm_is_the_step_down_adjustment():
  p = np.array([0.04, 0.001, 0.03, 0.2, 0.01])
  # Sorted 0.001, 0.01, 0.03, 0.04, 0.2 times 5, 4, 3, 2, 1 = 0.005, 0.04, 0.09, 0.08, 0.2,
  # then the running maximum: 0.005, 0.04, 0.09, 0.09, 0.2.
  np.testing.assert_allclose(stats.holm(p), [0.09, 0.005, 0.09, 0.2, 0.04])
  assert stats.holm([0.5, 0.9]).tolist() == [1.0, 1.0]


def curve_returns(seed=2):
  """Two runs of 6 seeds over 8 evaluation steps; b falls behind a after step 4000."""
  rng = np.random.default_rng(seed)
  a = rng.normal(100.0, 5.0, size=(6, 8))
  b = rng.normal(100.0, 5.0, size=(6, 8)) - np.array([0, 0, 0, 0, 30, 40, 50, 60])
  return a, b


def test_curve_tests_are_scipy_welch_per_step_corrected_for_the_steps():
  ra, rb = curve_returns()
  out = stats.curve_tests(make_run(ra, algo="snac"), make_run(rb))
  expected = sps.ttest_ind(ra, rb, axis=0, equal_var=False)
  assert out["steps"] == [1000 * i for i in range(1, 9)] and out["m"] == 8
  np.testing.assert_allclose(out["statistic"], expected.statistic)
  np.testing.assert_allclose(out["pvalue"], expected.pvalue)
  np.testing.assert_allclose(out["difference"], ra.mean(0) - rb.mean(0))
  np.testing.assert_allclose(out["bh"], sps.false_discovery_control(expected.pvalue))
  np.testing.assert_allclose(out["holm"], stats.holm(expected.pvalue))
  assert out["significant"]["holm"] == [5000, 6000, 7000, 8000]
  assert set(out["significant"]["holm"]) <= set(out["significant"]["bh"])
  assert out["untested"] == [] and not out["samples"]["paired"]
  assert "8 common evaluation steps" in out["samples"]["description"]


def test_curve_tests_leave_steps_of_equal_seeds_out_of_the_correction():
  ra, rb = curve_returns()
  ra[:, 0] = rb[:, 0] = 7.0  # both constant at step 1000: Welch is undefined there
  with warnings.catch_warnings():
    warnings.simplefilter("error")
    out = stats.curve_tests(make_run(ra, algo="snac"), make_run(rb))
  p = sps.ttest_ind(ra[:, 1:], rb[:, 1:], axis=0, equal_var=False).pvalue
  assert out["pvalue"][0] is None and out["holm"][0] is None and out["bh"][0] is None
  assert out["m"] == 7 and out["untested"][0]["step"] == 1000
  assert "variance 0" in out["untested"][0]["note"]
  np.testing.assert_allclose(out["holm"][1:], stats.holm(p))
  np.testing.assert_allclose(out["bh"][1:], sps.false_discovery_control(p))


def test_curve_tests_note_a_step_where_one_sample_is_constant():
  ra, rb = curve_returns()
  ra[:, 2] = 7.0  # snac constant at step 3000 only: tested, with the note
  with warnings.catch_warnings():
    warnings.simplefilter("error")
    out = stats.curve_tests(make_run(ra, algo="snac"), make_run(rb))
  assert out["pvalue"][2] is not None and out["m"] == 8 and not out["untested"]
  ((noted),) = out["noted"]
  assert noted["step"] == 3000 and "variance 0" in noted["note"] and "snac" in noted["note"]


def test_a_spread_test_not_run_has_its_own_note():
  # Every seed 1 from its run's median: Brown-Forsythe is undefined, the permutation test not.
  out = stats.seed_spread(make_run([[0.0], [2.0]], algo="snac"), make_run([[5.0], [7.0]]))
  bf, perm = out["brown_forsythe"], out["permutation"]
  assert bf["pvalue"] is None and "equally far from the median" in bf["note"]
  # 2 seeds against 2: 6 permutations, so the permutation test's p cannot go below 2/6.
  floor = "with 2 seeds against 2 there are 6 permutations, so p cannot go below 0.33"
  assert perm["pvalue"] is not None and perm["note"] == floor
  assert out["note"] == f"{floor}; {bf['note']}"
  five = stats.seed_spread(
    make_run(np.arange(5.0)[:, None], algo="snac"),
    make_run(np.ones((5, 1)) * [[1], [2], [4], [8], [16]]),
  )
  assert five["permutation"]["permutations"] == 252 and five["permutation"]["note"] is None


def test_brown_forsythe_is_not_run_on_two_seeds_whose_distances_differ_by_rounding():
  # Two values are always equally far from their median; rounding left these a few ulps
  # apart, and levene divided by that (F ~ 1e28, p < 0.001, a spurious verdict).
  x, y = np.array([[1234.5678], [987.65432]]), np.array([[1111.1], [2222.3]])
  assert np.ptp(np.abs(x - np.median(x))) > 0  # the exact check missed it
  out = stats.seed_spread(make_run(x, algo="snac"), make_run(y))
  assert out["brown_forsythe"]["pvalue"] is None
  assert "equally far from the median" in out["brown_forsythe"]["note"]
  assert out["permutation"]["pvalue"] is not None
  # One run of three spread values keeps the test defined.
  z = np.array([[1.0], [2.5], [7.0]])
  assert stats.seed_spread(make_run(z, algo="snac"), make_run(y))["brown_forsythe"]["pvalue"]


def test_paired_with_one_seed_says_it_needs_two():
  out = stats.paired(make_run([[1.0, 2.0]]), make_run([[1.0, 5.0]], algo="snac"))
  for test in ("ttest_rel", "wilcoxon"):
    assert out[test]["pvalue"] is None
    assert out[test]["note"] == "not tested: a paired test needs 2 or more seeds"


SPREAD_A = [[0.0, 5010.0], [0.0, 4990.0], [0.0, 5100.0], [0.0, 4900.0], [0.0, 5050.0]]
SPREAD_B = [[0.0, 5200.0], [0.0, 203.0], [0.0, 4700.0], [0.0, 3000.0], [0.0, 5300.0]]


@pytest.mark.parametrize("window", [1, 2])
def test_seed_spread_is_brown_forsythe_and_a_permutation_test_from_scipy(window):
  a, b = make_run(SPREAD_A, algo="snac"), make_run(SPREAD_B)
  out = stats.seed_spread(a, b, window, seed=4)
  x, y = np.array(SPREAD_A)[:, -window:].mean(1), np.array(SPREAD_B)[:, -window:].mean(1)
  bf = sps.levene(x, y, center="median")
  assert out["primary"] == "brown_forsythe"
  assert (out["brown_forsythe"]["statistic"], out["brown_forsythe"]["pvalue"]) == pytest.approx(
    (bf.statistic, bf.pvalue)
  )
  mad = [np.mean(np.abs(v - np.median(v))) for v in (x, y)]
  assert out["brown_forsythe"]["mean_abs_deviation"] == pytest.approx(mad)
  assert out["brown_forsythe"]["difference"] == pytest.approx(mad[0] - mad[1])
  assert mad[0] < mad[1]

  def log_ratio(u, v, axis):
    return np.log(np.var(u, axis=axis, ddof=1) / np.var(v, axis=axis, ddof=1))

  perm = sps.permutation_test(
    (x - np.median(x), y - np.median(y)),
    log_ratio,
    permutation_type="independent",
    n_resamples=9999,
    rng=np.random.default_rng(4),
  )
  assert (out["permutation"]["statistic"], out["permutation"]["pvalue"]) == pytest.approx(
    (perm.statistic, perm.pvalue)
  )
  assert out["permutation"]["permutations"] == 252  # every split of 10 seeds into 5 and 5
  assert out["variance_ratio"] == pytest.approx(np.var(x, ddof=1) / np.var(y, ddof=1))
  assert out["less_spread"] == "snac" and out["note"] is None
  assert [r["n"] for r in out["samples"]["runs"]] == [5, 5]
  assert not out["samples"]["paired"]


def test_early_spread_tests_the_seeds_early_means_as_seed_spread_tests_final_ones():
  # Steps 1000-3000; up to 2000 the early part: SPREAD_A's seeds agree there, SPREAD_B's
  # scatter; the last evaluation says the opposite, and must not count.
  a = make_run(np.array(SPREAD_A)[:, [1, 1, 0]], algo="snac_4")
  b = make_run(np.array(SPREAD_B)[:, [1, 1, 0]] + np.arange(5.0)[:, None] * [[0, 0, 900]])
  out = stats.early_spread(a, b, 2000, seed=4)
  x, y = np.array(SPREAD_A)[:, 1], np.array(SPREAD_B)[:, 1]
  bf = sps.levene(x, y, center="median")
  assert (out["brown_forsythe"]["statistic"], out["brown_forsythe"]["pvalue"]) == pytest.approx(
    (bf.statistic, bf.pvalue)
  )
  assert out["less_spread"] == "snac_4" and out["brown_forsythe"]["difference"] < 0
  assert out["variance_ratio"] == pytest.approx(np.var(x, ddof=1) / np.var(y, ddof=1))
  final = stats.seed_spread(make_run(np.c_[x, x], algo="snac_4"), make_run(np.c_[y, y]), seed=4)
  assert out["permutation"] == final["permutation"]
  runs = out["samples"]["runs"]
  assert [r["steps"] for r in runs] == [[1000, 2000]] * 2 and out["note"] is None
  assert out["samples"]["description"].startswith("snac_4 and sac each: the mean of the first 2")
  # A run that ends before the early part's end: all of it is early, and the note says so.
  late = stats.early_spread(a, b, 5000)
  ends = "the run ends at step 3,000, before 5,000: all of it is early"
  assert late["note"] == late["brown_forsythe"]["note"] == ends
  assert late["permutation"]["note"] == ends


def test_early_metric_is_each_seeds_mean_of_its_logged_values_up_to_the_step():
  # Logged at 1000-4000; nothing at 1000 (before learning starts), an inf at 2000 of seed 1.
  entropy = np.array([[np.nan, -2.0, -4.0, 9.0], [np.nan, np.inf, -6.0, 9.0]])
  run = make_run(np.zeros((2, 4)), algo="snac_4", metrics={"entropy": entropy})
  out = stats.early_metric(run, "entropy", 3000)
  assert out["values"] == [-3.0, -6.0] and out["mean"] == -4.5 and out["note"] is None
  assert out["samples"]["steps"] == [2000, 3000]
  other = make_run(np.zeros((2, 4)), metrics={"entropy": entropy[::-1] + 10})
  t = stats.welch_early_metric(run, other, "entropy", 3000)
  reference = sps.ttest_ind([-3.0, -6.0], [4.0, 7.0], equal_var=False)
  assert (t["statistic"], t["pvalue"]) == pytest.approx((reference.statistic, reference.pvalue))
  assert t["samples"]["description"].startswith("snac_4 and sac each: the mean of its entropy")
  assert stats.early_metric(run, "entropy", 9000)["note"] == (
    "the run ends at step 4,000, before 9,000: all of it is early"
  )
  with pytest.raises(stats.TooFewValues, match="seed 0 has no finite value of entropy by step"):
    stats.early_metric(run, "entropy", 1000)
  with pytest.raises(ValueError, match="logs no alpha"):
    stats.early_metric(run, "alpha", 3000)


@pytest.mark.parametrize(
  "verdict_args, expected",
  [
    ((0.01, 2.0, 1), "confirmed"),
    ((0.01, -2.0, -1), "confirmed"),
    ((0.01, 2.0, -1), "opposite"),
    ((0.049, -0.5, 1), "opposite"),
    ((0.05, 2.0, 1), "not confirmed"),
    ((0.47, -1.0, -1), "not confirmed"),
    ((None, None, 1), "not confirmed"),
  ],
)
def test_verdict_words(verdict_args, expected):
  assert stats.verdict(*verdict_args) == expected
  assert expected in stats.VERDICTS


def test_equal_seeds_give_no_p_value_and_no_scipy_warning():
  same = make_run(np.full((5, 3), 50.0), algo="snac")
  other = make_run(np.full((5, 3), 50.0))
  spread = make_run(np.arange(15.0).reshape(5, 3), algo="td3")
  with warnings.catch_warnings():
    warnings.simplefilter("error")
    both = stats.welch(same, other)
    one = stats.welch(same, spread)
    spread_both = stats.seed_spread(same, other)
    spread_one = stats.seed_spread(same, spread)
    wilcoxon = stats.wilcoxon_spread(same, other)
    pair = stats.paired(same, other)
  assert both["pvalue"] is None and both["statistic"] is None
  assert both["note"] == "not tested: variance 0 (all values equal) in snac and sac"
  with pytest.warns(RuntimeWarning, match="Precision loss"):  # SciPy itself, called directly
    expected = sps.ttest_ind([50.0] * 5, [2, 5, 8, 11, 14.0], equal_var=False)
  assert one["pvalue"] == pytest.approx(expected.pvalue)
  assert one["note"] == "variance 0 (all values equal) in snac"
  assert spread_both["brown_forsythe"]["pvalue"] is None
  assert spread_both["permutation"]["pvalue"] is None and "variance 0" in spread_both["note"]
  assert spread_one["permutation"]["pvalue"] is None and spread_one["less_spread"] == "snac"
  bf = sps.levene([50.0] * 5, [2, 5, 8, 11, 14.0], center="median")
  assert spread_one["brown_forsythe"]["pvalue"] == pytest.approx(bf.pvalue)
  assert wilcoxon["pvalue"] is None and "equal at every step" in wilcoxon["note"]
  assert pair["ttest_rel"]["pvalue"] is None and pair["wilcoxon"]["pvalue"] is None


@pytest.mark.parametrize(
  "fields, message",
  [
    (dict(eval_return=np.zeros((3, 2))), r"eval_return has shape \(3, 2\), expected \(2, 2\)"),
    (dict(seeds=np.arange(2)[None]), r"seeds must be 1-D, got shape \(1, 2\)"),
    (dict(metrics={"alpha": np.zeros((2, 1))}), r"metrics\['alpha'\] has shape \(2, 1\), expect"),
  ],
)
def test_run_data_of_mismatched_shapes_is_a_value_error(fields, message):
  # welch took 3 rows for 2 seeds and gave a p-value
  run = make_run([[1.0, 2.0], [3.0, 4.0]])
  with pytest.raises(ValueError, match=f"^RunData.{message}"):
    results.RunData(**vars(run) | fields)


@pytest.mark.parametrize(
  "test",
  [
    stats.welch,
    stats.paired,
    stats.seed_spread,  # its permutation test gave p = 0.0
    stats.wilcoxon_spread,
    stats.curve_tests,
    stats.probability_of_improvement,
    lambda a, b: stats.iqm(a),
  ],
)
def test_a_nan_return_is_a_value_error_naming_seed_and_step(test):
  a, b = (
    make_run([[1.0, 2.0], [3.0, np.nan], [2.0, 5.0]]),
    make_run([[1.0, 2.0], [3.0, 4.0], [2.0, 6.0]]),
  )
  with pytest.raises(
    ValueError, match="^/runs/hopper/sac: seed 1 has evaluation return nan at step 2000"
  ):
    test(a, b)


@pytest.mark.parametrize("alpha", [5, 0, -0.1, "0.05", True])
def test_a_significance_level_outside_0_1_is_a_value_error(alpha):
  # alpha=5 confirmed any claim with p < 5
  run = make_run(RETURNS_A)
  for test in (
    lambda: stats.verdict(0.01, 1.0, 1, alpha),
    lambda: stats.curve_tests(run, run, alpha),
  ):
    with pytest.raises(ValueError, match=f"^alpha must be a number in \\(0, 1\\), got {alpha!r}$"):
      test()


@pytest.mark.parametrize(
  "keywords, message",
  [
    ({"n_resamples": 0}, "n_resamples must be a positive integer, got 0"),
    ({"n_resamples": 99.5}, "n_resamples must be a positive integer, got 99.5"),
    ({"seed": -1}, "seed must be a non-negative integer, got -1"),
    ({"seed": "0"}, "seed must be a non-negative integer, got '0'"),
  ],
)
def test_bad_resampling_is_a_one_line_value_error(keywords, message):
  # n_resamples=0 was SciPy's own multi-line error; seed=-1 NumPy's
  a, b = make_run(RETURNS_A), make_run(RETURNS_B, algo="snac")
  for test in (
    lambda: stats.seed_spread(a, b, **keywords),
    lambda: stats.iqm(a, **keywords),
    lambda: stats.probability_of_improvement(a, b, **keywords),
  ):
    with pytest.raises(ValueError, match=f"^{re.escape(message)}$"):
      test()


@pytest.mark.parametrize("fraction", [1.5, "0.1", True, float("nan")])
def test_a_tail_fraction_outside_0_1_is_a_value_error(fraction):
  with pytest.raises(ValueError, match=r"^fraction must be a number in \(0, 1\], got "):
    stats.tail_window(make_run(RETURNS_A), fraction)


@pytest.mark.parametrize("name", ["config.json", "metrics.jsonl"])
def test_an_unreadable_run_file_is_a_one_line_value_error(name, tmp_path, monkeypatch):
  """A file the user may not read (as root any file is readable, so the refusal is made)."""
  write_run(tmp_path / "sac", LINES)
  read_text = pathlib.Path.read_text

  def refuse(self, *args, **kwargs):
    if self.name == name:
      raise PermissionError(13, "Permission denied")
    return read_text(self, *args, **kwargs)

  monkeypatch.setattr(pathlib.Path, "read_text", refuse)
  with pytest.raises(
    ValueError, match=f"^{re.escape(str(tmp_path / 'sac' / name))} cannot be read"
  ):
    results.load_run(tmp_path / "sac")


def welch_by_hand(first, second):
  """Welch's t and two-sided p from (mean, std ddof 1, n): the textbook formulas."""
  (m1, s1, n1), (m2, s2, n2) = first, second
  v1, v2 = s1**2 / n1, s2**2 / n2
  t = (m1 - m2) / np.sqrt(v1 + v2)
  df = (v1 + v2) ** 2 / (v1**2 / (n1 - 1) + v2**2 / (n2 - 1))
  return t, 2 * sps.t.sf(abs(t), df)


def f_test_by_hand(first, second):
  """The two-sided F-test of two variances through the incomplete beta function."""
  from scipy.special import betainc

  (_, s1, n1), (_, s2, n2) = first, second
  d1, d2, f = n1 - 1, n2 - 1, (s1 / s2) ** 2
  cdf = betainc(d1 / 2, d2 / 2, d1 * f / (d1 * f + d2))
  return f, min(1.0, 2 * min(cdf, 1 - cdf))


@pytest.mark.parametrize(
  "first, second",
  [
    ((7765.1, 256.42, 5), (5701.4, 1286.0, 5)),  # the paper's humanoid snac, sac
    ((3260.2, 46.5, 5), (2980.6, 546.1, 5)),  # hopper: a std twelve times the other
    ((10.0, 3.0, 4), (12.0, 1.0, 7)),  # unequal n, the second spreading less
  ],
)
def test_tests_from_reported_means_and_stds_are_the_textbook_formulas(first, second):
  w, f = stats.welch_from_summary(first, second), stats.variance_ratio_from_summary(first, second)
  np.testing.assert_allclose([w["statistic"], w["pvalue"]], welch_by_hand(first, second))
  np.testing.assert_allclose([f["statistic"], f["pvalue"]], f_test_by_hand(first, second))
  assert np.sign(f["log_ratio"]) == np.sign(first[1] - second[1])
  back = stats.variance_ratio_from_summary(second, first)  # two-sided: the same p reversed
  assert back["pvalue"] == pytest.approx(f["pvalue"]) and back["log_ratio"] == -f["log_ratio"]
  # Stds of ddof 0 are those of ddof 1 times sqrt((n - 1) / n): the same test of ddof 1.
  as_1 = [(m, s * np.sqrt(n / (n - 1)), n) for m, s, n in (first, second)]
  w0 = stats.welch_from_summary(first, second, ddof=0)
  np.testing.assert_allclose([w0["statistic"], w0["pvalue"]], welch_by_hand(*as_1))
  f0 = stats.variance_ratio_from_summary(first, second, ddof=0)
  np.testing.assert_allclose([f0["statistic"], f0["pvalue"]], f_test_by_hand(*as_1))


def test_samples_with_their_ddof_0_stds_give_scipys_welch_test_and_their_variance_ratio():
  rng = np.random.default_rng(0)
  x, y = rng.normal(size=6), 3.0 * rng.normal(size=9)
  summary = lambda v: (v.mean(), v.std(), v.size)  # NumPy's std: ddof 0
  r = stats.welch_from_summary(summary(x), summary(y), ddof=0)
  want = sps.ttest_ind(x, y, equal_var=False)
  np.testing.assert_allclose([r["statistic"], r["pvalue"]], [want.statistic, want.pvalue])
  f = stats.variance_ratio_from_summary(summary(x), summary(y), ddof=0)
  ratio = np.var(x, ddof=1) / np.var(y, ddof=1)
  assert f["statistic"] == pytest.approx(ratio)
  assert f["pvalue"] == pytest.approx(2 * sps.f.cdf(ratio, 5, 8))  # x spreads less


@pytest.mark.parametrize(
  "first, message",
  [
    ((1.0, 0.0, 5), "first must be a reported (mean, std, n) with a positive std and n >= 2"),
    ((1.0, 2.0, 1), "n >= 2, got (1.0, 2.0, 1)"),
    ((float("nan"), 2.0, 5), "first must be"),
    ((1.0, 2.0, 5.0), "first must be"),
  ],
)
def test_a_bad_reported_summary_is_a_one_line_value_error(first, message):
  for test in (stats.welch_from_summary, stats.variance_ratio_from_summary):
    with pytest.raises(ValueError, match=re.escape(message)):
      test(first, (1.0, 1.0, 5))
    with pytest.raises(ValueError, match=re.escape("ddof must be 0 or 1, got 2")):
      test((1.0, 1.0, 5), (1.0, 1.0, 5), ddof=2)


def test_early_performance_is_each_seeds_mean_up_to_the_step_and_welch_is_scipys():
  rng = np.random.default_rng(7)
  steps = np.arange(1, 21) * 50_000  # 1M steps: 500k is the 10th evaluation
  a = make_run(rng.normal(size=(4, 20)), steps, algo="snac")
  b = make_run(rng.normal(size=(3, 20)) + 1.0, steps)
  early = stats.early_performance(a, 500_000)
  np.testing.assert_allclose(early["returns"], a.eval_return[:, :10].mean(axis=1))
  assert early["samples"]["steps"] == steps[:10].tolist()
  assert early["samples"]["description"] == (
    "snac: the mean of the first 10 evaluations (steps 50000-500000) of each of 4 seeds: 4 values"
  )
  w = stats.welch_early(a, b, 500_000)
  want = sps.ttest_ind(
    a.eval_return[:, :10].mean(1), b.eval_return[:, :10].mean(1), equal_var=False
  )
  np.testing.assert_allclose([w["statistic"], w["pvalue"]], [want.statistic, want.pvalue])
  assert early["note"] is None and w["note"] is None
  # A run that ends sooner is early all through; one before its first evaluation, that one.
  late = stats.early_performance(a, 10**7)
  np.testing.assert_allclose(late["returns"], a.eval_return.mean(1))
  assert late["note"] == "the run ends at step 1,000,000, before 10,000,000: all of it is early"
  first = stats.early_performance(a, 1)
  assert first["samples"]["steps"] == [50_000]
  assert first["note"] == "no evaluation by step 1: its first one, at 50,000, stands in"
  assert stats.welch_early(a, b, 10**7)["note"] == late["note"]  # said once for both
  for bad in (0, 2.5, True):
    with pytest.raises(ValueError, match="early part of training must be a positive step count"):
      stats.early_performance(a, bad)


@pytest.mark.parametrize(
  "first, note",
  [
    (np.ones((1, 4)), "not tested: Welch's test needs 2 or more values in each sample"),
    (np.full((3, 4), 7.0), "not tested: variance 0 (all values equal) in snac and sac"),
  ],
)
def test_an_early_test_it_cannot_make_says_why(first, note):
  steps = np.arange(1, 5) * 1000
  a = make_run(first, steps, algo="snac")
  b = make_run(np.full((3, 4), 7.0), steps)
  with warnings.catch_warnings():
    warnings.simplefilter("error")  # no SciPy warning escapes
    w = stats.welch_early(a, b, 2000)
  assert w["pvalue"] is None and w["note"] == note
  assert stats.verdict(w["pvalue"], w["statistic"], +1) == "not confirmed"
  bad = make_run(np.array([[1.0, np.nan, 3.0, 4.0]] * 2), steps)
  with pytest.raises(ValueError, match="seed 0 has evaluation return nan at step 2000"):
    stats.welch_early(bad, b, 2000)


@pytest.mark.parametrize(
  "first, second, n, sign",
  [
    ((7765.1, 256.42, 5), (5701.4, 1286.0, 5), 5, +1),  # humanoid's return claim
    ((6716.6, 225.41, 5), (4911.7, 1638.6, 5), 10, +1),  # ant's, at Table 1's 10 seeds
    ((10.0, 1.0, 5), (10.5, 1.0, 5), 8, -1),  # a small effect, the first lower
  ],
)
def test_power_is_the_share_of_simulated_normal_samples_that_confirm(first, second, n, sign):
  # Monte Carlo with SciPy's own tests on normal samples of the reported means and stds.
  rng = np.random.default_rng(9)
  trials = 4000
  x = rng.normal(first[0], first[1], size=(trials, n))
  y = rng.normal(second[0], second[1], size=(trials, n))
  t = sps.ttest_ind(x, y, axis=1, equal_var=False)
  confirmed = np.mean((t.pvalue < 0.05) & (np.sign(t.statistic) == sign))
  power = stats.welch_power(first, second, n, sign)
  assert power == pytest.approx(confirmed, abs=4 * np.sqrt(power * (1 - power) / trials) + 0.01)
  bf = [sps.levene(u, v, center="median") for u, v in zip(x, y)]
  mad = lambda v: np.mean(np.abs(v - np.median(v)))
  less = np.mean([r.pvalue < 0.05 and mad(u) < mad(v) for r, u, v in zip(bf, x, y)])
  power = stats.brown_forsythe_power(first, second, n, -1)
  assert power == pytest.approx(less, abs=4 * np.sqrt(power * (1 - power) / trials) + 0.01)
  both = stats.welch_power(first, second, n, +1) + stats.welch_power(first, second, n, -1)
  assert stats.welch_power(first, second, n) == pytest.approx(both)
  with pytest.raises(ValueError, match="n must be an integer of 2 or more, got 1"):
    stats.welch_power(first, second, 1)
  with pytest.raises(ValueError, match="sign must be"):
    stats.brown_forsythe_power(first, second, n, 2)
  with pytest.raises(ValueError, match="trials must be a positive integer, got 0"):
    stats.brown_forsythe_power(first, second, n, trials=0)


def test_gradient_size_is_the_log_of_each_seeds_average_over_the_steps_both_runs_logged():
  # Two seeds, three logged steps, the first before learning starts (NaN); a critic's
  # layer pools every critic's.
  nan = np.nan
  rows = lambda *rows: np.array(rows, dtype=float)
  metrics = {
    "grad/actor/layer0/norm": rows([nan, 1.0, 3.0], [nan, 4.0, 4.0]),
    "grad/actor/layer0/mean": rows([nan, -1.0, 3.0], [nan, 2.0, -2.0]),
    "grad/critic0/layer0/norm": rows([nan, 2.0, 2.0], [nan, 2.0, 2.0]),
    "grad/critic1/layer0/norm": rows([nan, 8.0, 8.0], [nan, 2.0, 2.0]),
  }
  run = make_run(np.zeros((2, 3)), seeds=[3, 4], algo="snac", metrics=metrics)
  size = stats.gradient_size(run, "norm", "actor", "layer0")
  np.testing.assert_allclose(size["values"], np.log([2.0, 4.0]))
  assert size["geometric_mean"] == pytest.approx(np.sqrt(8.0))
  assert size["samples"]["steps"] == [2000, 3000] and size["seeds"] == [3, 4]
  assert size["samples"]["description"] == (
    "snac: the log of each seed's average of the norm of the gradient of the actor's layer0 "
    "over its logged steps (steps 2000-3000), each of 2 seeds: 2 values"
  )
  # The mean's magnitude, step by step (|-1| and |3|), not the mean over steps (1).
  mean = stats.gradient_size(run, "mean", "actor", "layer0")
  np.testing.assert_allclose(mean["values"], np.log([2.0, 2.0]))
  critic = stats.gradient_size(run, "norm", "critic", "layer0")
  np.testing.assert_allclose(critic["values"], [np.log(2 * 8) / 2, np.log(2.0)])
  assert "critic's layer0 (the mean over 2 critics)" in critic["samples"]["what"]
  last = stats.gradient_size(run, "norm", "actor", "layer0", steps=np.array([3000]))
  np.testing.assert_allclose(last["values"], np.log([3.0, 4.0]))
  assert last["samples"]["steps"] == [3000]
  with pytest.raises(ValueError, match=r"^/runs/hopper/snac logs no grad/actor/mean/norm: "):
    stats.gradient_size(run, "norm", "actor", "mean")
  with pytest.raises(ValueError, match="logs no grad/critic/layer0/mean"):
    stats.gradient_size(make_run(np.zeros((2, 3))), "mean", "critic", "layer0")
  with pytest.raises(ValueError, match="metric must be one of norm, mean, got 'max'"):
    stats.gradient_size(run, "max", "actor", "layer0")
  lost = metrics | {"grad/actor/layer0/norm": rows([nan, nan, nan], [nan, 1.0, 3.0])}
  with pytest.raises(ValueError, match="seed 3 has no finite grad/actor/layer0/norm"):
    stats.gradient_size(
      make_run(np.zeros((2, 3)), seeds=[3, 4], metrics=lost), "norm", "actor", "layer0"
    )
  # Welch's test on those values, at the steps both runs logged: negative where the
  # first's gradients are the smaller. The other run logs a 4th step, left out.
  more = {k: np.column_stack([v * 4, [1e6, 1e6]]) for k, v in metrics.items()}
  other = make_run(np.zeros((2, 4)), seeds=[3, 4], metrics=more)
  w = stats.welch_gradients(run, other, "norm", "actor", "layer0")
  want = sps.ttest_ind(size["values"], np.array(size["values"]) + np.log(4), equal_var=False)
  assert w["statistic"] == pytest.approx(want.statistic) and w["statistic"] < 0
  assert w["mean"] == pytest.approx([size["geometric_mean"], 4 * size["geometric_mean"]])
  assert [r["steps"] for r in w["samples"]["runs"]] == [[2000, 3000]] * 2


def test_gradient_fluctuation_is_the_std_of_the_log_norms_step_to_step_change():
  # Seed 3 doubles and halves (log changes +-log 2); seed 4 doubles twice, then stays
  # (log 2, log 2, 0): the same fluctuation at any scale, a steady trend none.
  nan = np.nan
  norms = np.array([[nan, 1.0, 2.0, 1.0, 2.0], [nan, 10.0, 20.0, 40.0, 40.0]])
  run = make_run(np.zeros((2, 5)), seeds=[3, 4], metrics={"grad/actor/mean/norm": norms})
  jumps = stats.gradient_size(run, "norm", "actor", "mean", measure="fluctuation")
  a = np.log(2.0)
  np.testing.assert_allclose(jumps["values"], np.log([a * 2 * np.sqrt(2) / 3, a * np.sqrt(2) / 3]))
  assert (
    "fluctuation (std of the step-to-step change of the log) of the norm"
    in (jumps["samples"]["what"])
  )
  short = make_run(np.zeros((1, 3)), metrics={"grad/actor/mean/norm": norms[:1, :3]})
  with pytest.raises(stats.TooFewValues, match="seed 0 has fewer than 3 finite values of"):
    stats.gradient_size(short, "norm", "actor", "mean", measure="fluctuation")
  with pytest.raises(ValueError, match="measure must be one of average, fluctuation, got 'cv'"):
    stats.gradient_size(run, "norm", "actor", "mean", measure="cv")


def test_gradient_decline_is_the_t_test_of_each_seeds_rank_correlation_with_the_step():
  # 3 seeds, a step before learning starts, then 20 logged steps; a critic's layer pools
  # its critics' logs step by step (one critic 4x the other: the same ranks).
  rng = np.random.default_rng(0)
  steps = 21
  norms = np.full((3, steps), np.nan)
  norms[:, 1:] = np.exp(
    -np.linspace(0, 2, 20) * [[1.0], [0.5], [0.2]] + rng.normal(0, 0.3, (3, 20))
  )
  metrics = {
    "grad/actor/layer0/norm": norms,
    "grad/critic0/layer0/norm": norms,
    "grad/critic1/layer0/norm": norms * 4,
  }
  run = make_run(np.zeros((3, steps)), seeds=[0, 1, 2], algo="snac", metrics=metrics)
  d = stats.gradient_decline(run, "norm", "actor", "layer0")
  at = np.arange(2, 22) * 1000
  rho = [sps.spearmanr(at, np.log(norms[s, 1:])).statistic for s in range(3)]
  want = sps.ttest_1samp(rho, 0.0)
  assert d["rho"] == pytest.approx(rho) and d["mean_rho"] == pytest.approx(np.mean(rho))
  assert d["statistic"] == pytest.approx(want.statistic) and d["statistic"] < 0
  assert d["pvalue"] == pytest.approx(want.pvalue) and d["df"] == 2 and d["note"] is None
  # The first and last tenth (2 of the 20 steps) beside it: geometric means over seeds.
  ends = [
    np.exp(np.log(norms[:, part].mean(axis=1)).mean()) for part in (slice(1, 3), slice(-2, None))
  ]
  assert d["ends"] == pytest.approx(ends)
  assert d["described"] == (
    f"rho {np.mean(rho):+.2f} (mean over seeds); the norm {ends[0]:.3g} over the first "
    f"tenth of those steps, {ends[1]:.3g} over the last (geometric means over seeds)"
  )
  assert d["samples"]["runs"][0]["steps"] == at.tolist()
  assert d["samples"]["description"] == (
    "snac: each seed's Spearman rank correlation of the log norm of the gradient of the "
    "actor's layer0 with the step, over its logged steps after learning starts (steps "
    "2000-21000), each of 3 seeds: 3 values"
  )
  c = stats.gradient_decline(run, "norm", "critic", "layer0")
  assert (
    c["rho"] == pytest.approx(rho) and "(the mean over 2 critics)" in c["samples"]["description"]
  )
  # An infinite value is left out like a missing one, not ranked.
  broken = norms.copy()
  broken[0, 5] = np.inf
  inf = make_run(np.zeros((3, steps)), seeds=[0, 1, 2], metrics={"grad/actor/layer0/norm": broken})
  keep = np.arange(1, steps) != 5
  assert stats.gradient_decline(inf, "norm", "actor", "layer0")["rho"][0] == pytest.approx(
    sps.spearmanr(at[keep], np.log(norms[0, 1:][keep])).statistic
  )
  # One seed, or every seed ranking alike: no test, said so.
  one = make_run(np.zeros((1, steps)), metrics={"grad/actor/layer0/norm": norms[:1]})
  d = stats.gradient_decline(one, "norm", "actor", "layer0")
  assert d["pvalue"] is None and d["note"] == "not tested: the test needs 2 or more seeds"
  alike = np.tile(norms[:1], (3, 1))
  same = make_run(np.zeros((3, steps)), seeds=[0, 1, 2], metrics={"grad/actor/layer0/norm": alike})
  assert stats.gradient_decline(same, "norm", "actor", "layer0")["note"].startswith(
    "not tested: every seed's rho is -"
  )
  # Correlations equal to rounding are alike too; too few steps: not tested at all.
  # (every seed falls steadily, over 20, 10 and 5 steps: scipy's rho is -1, then -1 plus
  # a unit of rounding twice).
  steady = np.full((3, steps), np.nan)
  steady[:, 1:] = np.exp(-np.linspace(0, 2, 20))
  steady[1, 11:], steady[2, 6:] = np.nan, np.nan
  nudged = make_run(
    np.zeros((3, steps)), seeds=[0, 1, 2], metrics={"grad/actor/layer0/norm": steady}
  )
  d = stats.gradient_decline(nudged, "norm", "actor", "layer0")
  assert d["pvalue"] is None and d["note"] == "not tested: every seed's rho is -1"
  short = make_run(np.zeros((3, 3)), metrics={"grad/actor/layer0/norm": norms[:, :3]})
  with pytest.raises(stats.TooFewValues, match="seed 0 has fewer than 3 finite values of grad/"):
    stats.gradient_decline(short, "norm", "actor", "layer0")
  # A seed whose norm does not change has no trend: rho 0, not a reason to skip the test.
  flat = norms.copy()
  flat[2, 1:] = 1.0
  flat = make_run(np.zeros((3, steps)), seeds=[0, 1, 2], metrics={"grad/actor/layer0/norm": flat})
  d = stats.gradient_decline(flat, "norm", "actor", "layer0")
  assert d["rho"] == pytest.approx(rho[:2] + [0.0])
  assert d["statistic"] == pytest.approx(sps.ttest_1samp(rho[:2] + [0.0], 0.0).statistic)
  # A tenth with no value of a seed: its end is n/a, the test stands.
  early = norms.copy()
  early[0, 1:3] = np.nan
  gap = make_run(np.zeros((3, steps)), seeds=[0, 1, 2], metrics={"grad/actor/layer0/norm": early})
  d = stats.gradient_decline(gap, "norm", "actor", "layer0")
  assert (
    d["pvalue"] is not None
    and np.isnan(d["ends"][0])
    and "the norm n/a over the first" in d["described"]
  )
