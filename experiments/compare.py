r"""Compare runs: statistics, the paper's Table 1 and figures from saved metrics.

  python experiments/compare.py runs/humanoid_20261213-101500 --out results/humanoid
  python experiments/compare.py runs/hopper_*/sac runs/hopper_*/snac --out results/hopper \
      --final-window 10 --samples pooled

Takes run directories and program directories (which stand for their algorithms' run
directories), of one or several tasks; the runs of one algorithm and task given apart
(seeds trained in several programs) are joined into one (`results.join_runs`). The runs
of a task are compared at the evaluation steps they all have, and only where their last
evaluation steps agree (else an error; with --allow-different-steps at their common steps,
said so in comparison.json and table.md).
Writes into --out: comparison.json (per task and algorithm the final returns, mean, std and
IQM, and the same over the last 10% of training; per algorithm against the reference Welch's
test on both, the spread tests on one value per seed (Brown-Forsythe, a permutation test)
beside the paper's Wilcoxon test paired by step, Welch's test at every evaluation step
corrected for their number, paired tests, the probability of improvement, Welch's test on
each seed's mean return up to --early-steps and the spread tests on those values (a claim
row where a claim says one algorithm starts steadier), Welch's test on each seed's mean
logged log std of its policy's Gaussian (and, beside it, of the squashed policy's entropy)
up to then where a claim says one policy is more concentrated early, each claim's verdict,
the primary tests' also Holm-adjusted over all of them, each with the samples it used, and
each claim tested on the paper's own final returns with its power at 5 and 10 seeds; with
--study, the paper's claims of smaller gradients too, by Welch's test on each seed's
gradient size, and of falling ones, by the t-test of each seed's rank correlation with the
step, a family of their own; a verdict whose test was chosen after its data were seen is
marked exploratory, `studies.LOOKS`), table.md (the runs compared, Table 1's layout where
each task has one pair, else a row per pair, then both final-performance definitions, the
claims, the gradient claims, the step-by-step comparison and the paper's own numbers),
curves.json (per-seed evaluation curves) and PNG figures (returns.png,
curve_tests_<task>.png, gradients_mean_<task>.png, gradients_norm_<task>.png,
sigma_<task>.png and, for a sweep, sweep_<field>_<task>.png).
"""

import argparse
import functools
import json
import math
import pathlib
import sys

import numpy as np

from snac_jax import cli, plots, results, stats, studies
from snac_jax.presets import setting, split_settings

EXIT_ERROR = 2
TAIL_FRACTION = 0.1  # final performance also over the evaluations of the last 10% of training
# Early performance: Section 5.2.2's "early part of the training (500k steps)", the one
# window the paper names (of its 3M steps; half of our 1M-step runs).
EARLY_STEPS = 500_000
POWER_SEEDS = (5, 10)  # the paper's seeds, and issue 23's for Table 1


def parse(argv):
  p = cli.Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
  p.add_argument(
    "runs",
    nargs="+",
    metavar="RUN_DIR",
    help="run directories, or program directories (all their algorithms)",
  )
  p.add_argument("--out", required=True, metavar="DIR", help="directory for the outputs")
  p.add_argument(
    "--final-window",
    type=cli.positive_int,
    default=1,
    metavar="K",
    help="final performance from each seed's last K evaluations (default 1)",
  )
  p.add_argument(
    "--samples",
    choices=stats.SELECTIONS,
    default="per_seed",
    help="per_seed: one value per seed, the mean of its last K evaluations; "
    "pooled: each of those evaluations a value, S*K per algorithm "
    "(default per_seed)",
  )
  p.add_argument(
    "--reference",
    metavar="ALGO",
    help="the algorithm every other one is tested against (default sac if a "
    "task has it, else the task's first run); a preset's name that no run has as it is "
    "(sac, in a sweep of sac[actor_lr=...]) tests each run against that preset's run of its "
    "own settings, as the default does",
  )
  p.add_argument(
    "--study",
    choices=studies.STUDIES,
    help="test the claims the paper makes in this study (snac_jax.studies), each pair in "
    "the paper's direction, on the tasks it says it of (e.g. table3: snac_one's return "
    "lower than sac's and snac's, its spread larger, but for none against sac on "
    "walker2d); without it every algorithm is tested against --reference, "
    "claiming a higher return and less spread",
  )
  p.add_argument(
    "--early-steps",
    type=cli.positive_int,
    default=EARLY_STEPS,
    metavar="N",
    help="the early part of training, tested where a claim says one algorithm learns faster "
    "or spreads less early (each seed's mean return over its evaluations at steps <= N) or "
    "that its policy is more concentrated early (each seed's mean logged policy/log_std up "
    f"to N); default {EARLY_STEPS:,}: Section 5.2.2's 'early part of the training', the one "
    "window the paper names",
  )
  p.add_argument(
    "--allow-different-steps",
    action="store_true",
    help="compare runs of one task whose last evaluation steps differ, at the steps they "
    "all have (said so in comparison.json and table.md); without it they are an error",
  )
  return p.parse_args(argv)


def by_task(runs: list[results.RunData]) -> dict[str, list[results.RunData]]:
  """Runs grouped by task, in order of first appearance, one per algorithm: the runs of
  an algorithm and task given apart (their seeds trained in several programs) joined
  (`results.join_runs`)."""
  groups = {}
  for run in runs:
    groups.setdefault(run.env, {}).setdefault(run.algo, []).append(run)
  return {
    task: [results.join_runs(same) for same in algos.values()] for task, algos in groups.items()
  }


def reference_run(task: str, runs: list[results.RunData], name: str | None) -> results.RunData:
  """The run the others of `task` are tested against: `name`, else sac, else the first; a
  preset's name without settings names its first run of a sweep (sac: sac[actor_lr=1e-3])."""
  algos = [r.algo for r in runs]
  presets = [split_settings(a)[0] for a in algos]
  name = name or ("sac" if "sac" in presets else algos[0])
  if name in algos:
    return runs[algos.index(name)]
  if name in presets:
    return runs[presets.index(name)]
  raise ValueError(f"--reference {name}: {task} has no {name} run (it has {', '.join(algos)})")


def _settings(algo: str) -> tuple[str, dict]:
  """A run name's preset and its per-run settings as values (1e-3 and 0.001 are one)."""
  base, written = split_settings(algo)
  values = {}
  for k, v in written.items():
    try:
      values[k] = setting(k, v)
    except ValueError:  # a field this version does not take per run: as written
      values[k] = v
  return base, values


def counterpart(run: results.RunData, runs: list[results.RunData], base: results.RunData):
  """The run `run` is tested against in a sweep: of the reference's preset, the one whose
  per-run settings `run` shares, the most of them where several do (snac[lipschitz=2,
  actor_lr=1e-3] against sac[actor_lr=1e-3], not sac); else `base`."""
  preset, own = _settings(run.algo)
  reference = _settings(base.algo)[0]
  if preset == reference:
    return base
  shared = {}
  for r in runs:
    name, theirs = _settings(r.algo)
    if name == reference and all(k in own and own[k] == v for k, v in theirs.items()):
      shared.setdefault(len(theirs), []).append(r)
  best = shared.get(max(shared, default=-1), [])
  return best[0] if len(best) == 1 else base


def pairs_of(
  task: str, runs: list[results.RunData], reference: str | None, claims: tuple
) -> list[tuple[results.RunData, results.RunData, studies.Claim]]:
  """The pairs of `task` to test, first against second, each with its claim: a study's
  `claims`, else every run against the reference run (`reference_run`) claiming a higher
  return and less spread; where no run is named as the reference (none, or a preset's
  name), each run of a sweep against the reference preset's run of its settings
  (`counterpart`). A one-line ValueError for a claim's algorithm without a run."""
  if not claims:
    base = reference_run(task, runs, reference)
    named = reference is not None and reference in [r.algo for r in runs]
    return [
      (r, other, studies.Claim(r.algo, other.algo, +1, -1, ""))
      for r in runs
      if r is not base
      for other in [base if named else counterpart(r, runs, base)]
    ]
  by_algo = {r.algo: r for r in runs}
  for algo in dict.fromkeys(a for c in claims for a in (c.first, c.second)):
    if algo not in by_algo:
      raise ValueError(
        f"--study: {task} has no {algo} run (it has {', '.join(by_algo)}); the study's "
        f"claims need every one of its algorithms"
      )
  return [(by_algo[c.first], by_algo[c.second], c) for c in claims]


def selection_text(window: int, samples: str, early: int = EARLY_STEPS) -> dict:
  """The sample selection of every test, in words (comparison.json's top-level samples)."""
  if window == 1:
    final = "each seed's last evaluation, one value per seed"
  elif samples == "per_seed":
    final = f"the mean of each seed's last {window} evaluations, one value per seed"
  else:
    final = f"each of every seed's last {window} evaluations, pooled: seeds x {window} values"
  per_seed = (
    "each seed's last evaluation"
    if window == 1
    else f"the mean of each seed's last {window} evaluations"
  )
  tail = (
    f"the mean of each seed's evaluations in the last {TAIL_FRACTION:.0%} of training, at "
    f"steps t with {1 - TAIL_FRACTION:g} T < t <= T for T the run's last evaluation step, "
    f"one value per seed"
  )
  return {
    "selection": samples,
    "final_window": window,
    "final": f"final performance (returns, mean, std ddof 0, IQM): {final}",
    "tail": f"tail (returns, mean, std ddof 0): {tail}",
    "tail_fraction": TAIL_FRACTION,
    "welch": f"Welch's t-test, two-sided, unpaired, on final performance ({final}); "
    f"statistic > 0 when the first algorithm of the pair has the higher mean",
    "welch_tail": f"Welch's t-test, two-sided, unpaired, on {tail}",
    "early_steps": early,
    "welch_early": f"Welch's t-test, two-sided, unpaired, on early performance: the mean of "
    f"each seed's evaluations at steps t <= {early:,} (the paper's 'early part of the "
    f"training (500k steps)' by default; a run that ends sooner: all of it), one value per "
    f"seed; statistic > 0 when the first learns faster",
    "early_spread": f"the spread tests (below) on early performance (steps t <= {early:,}), "
    f"one value per seed, for every pair; a claim row where a claim says one algorithm "
    f"starts steadier (the spread across seeds of their early returns; how much one seed's "
    f"curve jumps is not tested)",
    "welch_policy": f"where a claim says one policy is more concentrated early (else null): "
    f"Welch's t-test, two-sided, unpaired, on each seed's mean over its logged steps "
    f"t <= {early:,} (after warm-up: one update's batch of replay states each) of "
    f"`policy/log_std`, the mean log std of the policy's Gaussian before tanh (primary), "
    f"and of `entropy`, the squashed policy's entropy estimate (beside it: the tanh's "
    f"Jacobian lowers it for wide Gaussians too), one value per seed; statistic > 0 when "
    f"the first's is the higher",
    "spread": f"Brown-Forsythe test (the primary one) and a permutation test of the variance "
    f"ratio, two-sided, unpaired, on {per_seed} (final) and on {tail} (tail); "
    f"less_spread names the algorithm of the smaller variance (ddof 1); table.md's "
    f"'spreads less (per seed)' and Brown-Forsythe's direction, the one of the smaller mean "
    f"absolute deviation from the median (the two measures can disagree)",
    "wilcoxon": "Wilcoxon signed-rank test, two-sided, on the standard deviation (ddof 0) "
    "across seeds of each algorithm at each evaluation step both have, "
    "paired by step (the paper's test; successive evaluations of a seed are "
    "correlated, so its p-value is too small); statistic min(W+, W-), unsigned "
    "(rank_difference, W+ - W-, is positive where the first spreads more; its verdict's "
    "direction; mean_std gives each algorithm's mean spread)",
    "curves": "Welch's t-test, two-sided, at each evaluation step both have, on the seeds' "
    "returns there; p-values adjusted for the number of steps by Holm and by "
    "Benjamini-Hochberg",
    "paired": f"paired t-test and Wilcoxon signed-rank test, two-sided, on {per_seed} "
    f"(one value per seed whatever --samples), paired by seed number",
    "probability_of_improvement": f"P(first > second) over final performance ({final}), "
    f"Mann-Whitney U / (n m)",
    "bootstrap": "95% percentile confidence intervals from scipy.stats.bootstrap "
    "resampling seeds (all of a seed's values together), fixed rng seed",
    "verdicts": "confirmed: p < 0.05 in the claim's direction; not confirmed: p >= 0.05 or "
    "no p-value; opposite: p < 0.05 the other way",
  }


def _found(
  pair: dict, values: list | None, higher: bool, what: str, signed: float | None = None
) -> str | None:
  """'snac spreads less (mean std: snac 812.0, sac 851.0)': the algorithm of the pair that
  `values` (first's, second's) favour, or where given the sign of `signed` (a test's own
  direction, positive for the first higher or spreading more: then `what` and `values` are
  shown beside it); None without values."""
  if values is None:
    return None
  first, second = pair["first"], pair["second"]
  given = f"{what}: {first} {values[0]:.1f}, {second} {values[1]:.1f}"
  difference = values[0] - values[1] if signed is None else signed
  if difference == 0:
    return f"neither ({given})"
  winner = first if (difference > 0) == higher else second
  return f"{winner} {'higher' if higher else 'spreads less'} ({given})"


def _spread_found(pair: dict, bf: dict) -> str | None:
  """Which of the pair spreads less by a Brown-Forsythe test's mean absolute deviations."""
  return _found(pair, bf["mean_abs_deviation"], False, "mean abs. deviation from median")


def _wilcoxon_found(pair: dict, w: dict) -> str | None:
  """Which of the pair spreads less by the paper's Wilcoxon test: the sign of W+ - W-."""
  return _found(pair, w["mean_std"], False, "by W+ - W-; mean std", w["rank_difference"])


def _direction(signed: float | None, sign: int) -> str | None:
  """'as claimed' where `signed` has the claim's `sign`, 'the other way' where it has the
  other, None without a direction (0 or no value), whatever the p-value."""
  if not signed:
    return None
  return "as claimed" if signed * sign > 0 else "the other way"


def claim_words(first: str, second: str, returns: int, spread: int) -> tuple[str, str]:
  """The return claim and the spread claim of a pair, in words (either unused where its
  sign is 0)."""
  return (
    f"{first}'s final return is {'higher' if returns > 0 else 'lower'} than {second}'s",
    f"{first} spreads {'less' if spread < 0 else 'more'} across seeds than {second}",
  )


def early_words(first: str, second: str, early: int, steps: int) -> str:
  """The early-learning claim of a pair, in words, with the last step its test used."""
  return (
    f"{first} learns {'faster' if early > 0 else 'slower'} than {second} (mean return "
    f"over the first {steps:,} steps)"
  )


# A policy's concentration, logged per update (`snac_jax.agents.sac`): the primary measure
# first, the Gaussian's own spread before tanh; the squashed policy's entropy beside it
# (its log-density has the tanh's Jacobian, so it falls for wide Gaussians too).
POLICY_METRICS = {
  "policy/log_std": "mean log std of the Gaussian (before tanh)",
  "entropy": "mean entropy of the squashed policy",
}


def policy_words(first: str, second: str, sign: int, steps: int) -> str:
  """The claim of a more (or less) concentrated policy early, in words, with the last step
  used."""
  return (
    f"{first}'s policy is {'more' if sign < 0 else 'less'} concentrated than {second}'s "
    f"early (over the first {steps:,} steps)"
  )


def early_policy(a: results.RunData, b: results.RunData, steps: int) -> dict:
  """Per metric of `POLICY_METRICS`, `stats.welch_early_metric` up to `steps`; where a run
  logs none (or a seed has no value by then), not tested, with a note saying why; a note
  where either run tunes α towards a target entropy."""
  tuned = [r.algo for r in (a, b) if r.config.get("agent", {}).get("autotune_alpha")]
  out = {}
  for metric in POLICY_METRICS:
    try:
      t = stats.welch_early_metric(a, b, metric, steps)
    except ValueError as e:  # stats.TooFewValues is one
      t = {"statistic": None, "pvalue": None, "note": f"not tested: {e}", "mean": None}
    if tuned:
      tuning = f"{' and '.join(tuned)} tune{'s' * (len(tuned) == 1)} α towards a target entropy"
      t["note"] = "; ".join(filter(None, (t["note"], tuning)))
    out[metric] = t
  return out


def steady_words(first: str, second: str, spread: int, steps: int) -> str:
  """The claim of a steadier (or less steady) start, in words, with the last step used."""
  return (
    f"{first} spreads {'less' if spread < 0 else 'more'} across seeds than {second} early "
    f"(mean return over the first {steps:,} steps)"
  )


def claim_row(
  claim, test, result, signed, sign, found, samples, seeds, steps, note, primary=False, why=None
) -> dict:
  """A claim row of `claims` and `gradient_claims` (their docstrings name its keys): the test's
  `result` (its statistic and p-value) with the value `signed` whose sign gives the
  direction found, against the claim's `sign`; `steps` the values' evaluation (or logged)
  steps (None where not tested)."""
  return {
    "claim": claim,
    "test": test,
    "primary": primary,
    "samples": samples,
    "seeds": seeds,
    "steps": None if steps is None else _span_text(steps),
    "statistic": result["statistic"],
    "pvalue": result["pvalue"],
    "signed": signed,
    "expected_sign": sign,
    "found": found,
    "direction": _direction(signed, sign),
    "verdict": stats.verdict(result["pvalue"], signed, sign),
    "note": note,
    "exploratory": why,
  }


def claims(pair: dict) -> list[dict]:
  """The claims of a pair, first against second, in its claim's directions
  (`pair["claim"]`: returns +1 higher, -1 lower; spread -1 less, +1 more; early +1 faster,
  -1 slower; early_spread -1 less, +1 more; policy_std -1 more concentrated, +1 less;
  0 none), under every test made.

  Each row: claim, test, samples, seeds (each algorithm's count), steps (the evaluation
  steps, or for a policy the logged ones, in words), statistic, pvalue, signed (the value
  whose sign gives the direction found), expected_sign (the claim's), found (that
  direction in words), direction ("as claimed", "the other way", or None without one,
  whatever the p-value), verdict, note, exploratory (why the test was chosen after a look
  at its data, `pair["looks"]`, or None) and primary (the one test per claim whose verdict
  is the claim's: on one value per seed of final performance, the final window's, or the
  last 10%'s where the final values are pooled; the others are reported beside it;
  `study_holm` adds their correction for number). Final return: Welch's t. Early learning:
  Welch's t on each seed's mean return up to `compare`'s early_steps (the only test, so
  primary); its spread (a steadier start): Brown-Forsythe (primary) and the permutation
  test on those values; a more concentrated policy early: Welch's t on each seed's mean
  logged `policy/log_std` up to early_steps (primary), and on its mean `entropy` beside
  it.
  Spread across seeds: Brown-Forsythe (signed by the difference of mean absolute
  deviations from the median) and the permutation test (by the log variance ratio) on one
  value per seed, then the paper's Wilcoxon test paired by step (by W+ - W-).
  """
  first, second = pair["first"], pair["second"]
  returns, spread_sign = pair["claim"]["returns"], pair["claim"]["spread"]
  higher, less = claim_words(first, second, returns, spread_sign)
  rows = []
  row = lambda *args: rows.append(claim_row(*args))
  steps = lambda t: t["samples"]["runs"][0]["steps"]
  # The final window is the last 10% of training: the tail's test is the final one, unless
  # the final values are pooled evaluations (then both are given, the per-seed one beside).
  one = steps(pair["welch"]) == steps(pair["welch_tail"])
  per_seed = all(r["n"] == len(r["seeds"]) for r in pair["welch"]["samples"]["runs"])
  both = "the final window is the last 10% of training: one test for both"
  note_of = lambda note, same: "; ".join(n for n in (note, both if same else None) if n) or None
  welch_one = one and per_seed

  def common(t):
    """A test's samples, each run's seed count and the steps of its values."""
    runs = t["samples"]["runs"]
    return t["samples"]["description"], [len(r["seeds"]) for r in runs], runs[0]["steps"]

  def welch_row(claim, t, sign, what, note, primary, why=None, test="Welch's t-test"):
    found = _found(pair, t["mean"], True, what)
    row(claim, test, t, t["statistic"], sign, found, *common(t), note, primary, why)

  def spread_rows(claim, spread, sign, note, primary, why=None):
    """Brown-Forsythe's row (`primary` or not), then the permutation test's beside it;
    `note` gives each row's note from its test's."""
    bf, perm, var = spread["brown_forsythe"], spread["permutation"], spread["variance"]
    tested = (bf, bf["difference"], sign, _spread_found(pair, bf), *common(spread))
    row(claim, "Brown-Forsythe", *tested, note(bf["note"]), primary, why)
    std = None if var is None else [math.sqrt(v) for v in var]
    std = _found(pair, std, False, "std (ddof 1)")
    tested = (perm, perm["statistic"], sign, std, *common(spread))
    row(claim, "permutation, variance ratio", *tested, note(perm["note"]), False, why)

  for t in (pair["welch"],) + (() if welch_one else (pair["welch_tail"],)) if returns else ():
    primary = t is (pair["welch"] if per_seed else pair["welch_tail"])
    welch_row(higher, t, returns, "mean", note_of(t["note"], welch_one), primary)
  if early := pair["claim"]["early"]:
    claim = early_words(
      first, second, early, pair["welch_early"]["samples"]["runs"][0]["steps"][-1]
    )
    t = pair["welch_early"]
    welch_row(claim, t, early, "mean early return", t["note"], True, pair["looks"]["early"])
  if concentrated := pair["claim"]["policy_std"]:
    looks = (pair["looks"]["early"], pair["looks"]["policy"])
    tests = pair["welch_policy"]
    tested = [t for t in tests.values() if "samples" in t]
    last = steps(tested[0] if tested else pair["welch_early"])[-1]
    claim = policy_words(first, second, concentrated, last)
    for (metric, what), t in zip(POLICY_METRICS.items(), tests.values()):
      test, primary = f"Welch's t-test, {metric}", metric == "policy/log_std"
      if "samples" not in t:  # not tested: a run logs no such metric
        row(claim, test, t, None, concentrated, None, None, [], None, t["note"], primary)
        continue
      why = "; ".join(filter(None, looks)) or None
      welch_row(claim, t, concentrated, what, t["note"], primary, why, test)
  if steady := pair["claim"]["early_spread"]:
    spread = pair["spread"]["early"]
    claim = steady_words(first, second, steady, steps(spread)[-1])
    looks = (pair["looks"]["early"], pair["looks"]["early_spread"])
    spread_rows(claim, spread, steady, lambda n: n, True, "; ".join(filter(None, looks)) or None)
  if not spread_sign:
    return rows
  for spread in [pair["spread"]["final"]] + ([] if one else [pair["spread"]["tail"]]):
    note = lambda n: note_of(n, one)
    spread_rows(less, spread, spread_sign, note, spread is pair["spread"]["final"])
  w = pair["wilcoxon"]
  row(
    less,
    "the paper's Wilcoxon, paired by step (anti-conservative)",
    w,
    w["rank_difference"],
    spread_sign,
    _wilcoxon_found(pair, w),
    w["samples"]["description"],
    [len(w["samples"]["seeds"][k]) for k in ("first", "second")],
    w["samples"]["steps"],
    w["note"],
  )
  return rows


def gradient_layers(run: results.RunData, network: str, metric: str) -> list[str]:
  """The layers of `network` ("actor", or "critic": critic0's) whose `metric` gradients
  `run` logs, in the order logged."""
  net = "critic0" if network == "critic" else network
  keys = [k.split("/") for k in run.metrics]
  return [k[2] for k in keys if k[:2] == ["grad", net] and k[3:] == [metric]]


def gradient_test(a: results.RunData, b: results.RunData, g: studies.Gradient) -> dict:
  """The gradient claim `g` of a against b tested layer by layer (`stats.welch_gradients`;
  a's alone for a decline, `stats.gradient_decline`) over its layers (`g.layers`, else every
  layer of the network that both log, or a logs for a decline): layers and tests, one per
  layer; where one of them logs none of those, no tests and a note saying so, or that a
  seed logs too few values (a short run)."""
  alone = g.measure == "decline"  # of a alone (`stats.gradient_decline`)
  runs = (a,) if alone else (a, b)
  logged = [gradient_layers(r, g.network, g.metric) for r in runs]
  layers = list(g.layers) or [layer for layer in logged[0] if layer in logged[-1]]
  lacking = [r.algo for r, have in zip(runs, logged) if not layers or set(layers) - set(have)]
  if lacking:
    what = f"{g.metric} gradients of the {g.network}'s {', '.join(layers) or 'layers'}"
    return {
      "layers": layers,
      "tests": [],
      "note": f"not tested: {' and '.join(lacking)} log{'s' * (len(lacking) == 1)} no {what}",
    }
  try:
    if alone:
      tests = [stats.gradient_decline(a, g.metric, g.network, x) for x in layers]
    else:
      tests = [stats.welch_gradients(a, b, g.metric, g.network, x, g.measure) for x in layers]
  except stats.TooFewValues as e:
    return {"layers": layers, "tests": [], "note": f"not tested: {e}"}
  return {"layers": layers, "tests": tests, "note": None}


def gradient_words(first: str, second: str, g: dict) -> str:
  """A gradient claim in words: 'snac's actor gradients have a smaller norm than sac's,
  in every layer', or '... norms fluctuate less, step to step, ...', or of first alone,
  'snac's actor gradient norms decrease as training progresses, in every layer'."""
  size = "norm" if g["metric"] == "norm" else "mean magnitude"
  if g["measure"] == "decline":
    return (
      f"{first}'s {g['network']} gradient {size}s decrease as training progresses, in every layer"
    )
  if g["measure"] == "fluctuation":
    return (
      f"{first}'s {g['network']} gradient {size}s fluctuate "
      f"{'less' if g['sign'] < 0 else 'more'}, step to step, than {second}'s, in every layer"
    )
  return (
    f"{first}'s {g['network']} gradients have a {'smaller' if g['sign'] < 0 else 'larger'} "
    f"{size} than {second}'s, in every layer"
  )


def gradient_claims(pair: dict, tested: list[dict]) -> list[dict]:
  """The gradient claims of a pair (`pair["claim"]["gradients"]`), each tested by
  `gradient_test` (`tested`, in their order): rows of `claims`' keys, and the claim's
  source and each run's values (the per-seed values tested). Each claim's primary row is
  the intersection-union test of its layers: the test of the layer least in the claim's
  direction (the largest one-sided p-value in that direction), confirmed only where every
  layer's is; beside it one row per layer (Welch's test on one value per seed,
  `stats.welch_gradients`; for a decline of first's alone, the t-test of each seed's rank
  correlation with the step, `stats.gradient_decline`). Their own family, apart from
  `claims`'."""
  first, second = pair["first"], pair["second"]
  rows = []

  def row(test, t, primary, found, note):
    runs = t["samples"]["runs"] if t else []
    samples = t["samples"]["description"] if t else None
    seeds, steps = [len(r["seeds"]) for r in runs], runs[0]["steps"] if runs else None
    t = t or {"statistic": None, "pvalue": None}
    args = (claim, test, t, t["statistic"], sign, found, samples, seeds, steps, note, primary)
    rows.append(claim_row(*args, why) | {"values": t.get("values"), "source": g["source"]})

  def found(t, what):
    if "described" in t:  # a decline, of first alone
      return f"{what}: {t['described']}"
    a, b = t["mean"]
    return f"{what}: {first} {a:.3g}, {second} {b:.3g} (geometric mean over seeds)"

  def lead(t):
    """Which way one layer went: 'trends down' or 'up' (a decline), or which run is smaller."""
    if "described" in t:
      return "no trend" if t["mean_rho"] == 0 else f"trends {'down' if t['mean_rho'] < 0 else 'up'}"
    return f"{first if t['mean'][0] < t['mean'][1] else second} smaller"

  def one_sided(t):
    """The test's one-sided p-value in the claim's direction."""
    return (
      t["pvalue"] / 2 if _direction(t["statistic"], sign) == "as claimed" else 1 - t["pvalue"] / 2
    )

  for g, result in zip(pair["claim"]["gradients"], tested):
    claim, sign, tests = gradient_words(first, second, g), g["sign"], result["tests"]
    decline = g["measure"] == "decline"
    why, layers = pair["looks"]["decline" if decline else "gradients"], result["layers"]
    finite = lambda t: t["statistic"] is not None and math.isfinite(t["statistic"])
    tested = [i for i, t in enumerate(tests) if finite(t) and t["pvalue"] is not None]
    untested = [i for i in range(len(tests)) if i not in tested]
    k = max(tested, key=lambda i: one_sided(tests[i])) if tested else None
    # One layer significantly the other way refutes "every layer", whatever the others.
    refuted = k is not None and (
      stats.verdict(tests[k]["pvalue"], tests[k]["statistic"], sign) == "opposite"
    )
    weakest, note, summary = None, result["note"], None
    if untested and not refuted:
      t = tests[untested[0]]
      said = t["note"] if (t["note"] or "").startswith("not tested") else None
      note = f"{said or 'not tested: no finite statistic'} ({layers[untested[0]]})"
    elif k is not None:
      weakest, note = tests[k], tests[k]["note"]
      ways = sum(_direction(tests[i]["statistic"], sign) == "as claimed" for i in tested)
      left = f" ({len(untested)} not tested)" if untested else ""
      summary = found(
        weakest, f"{ways} of {len(layers)} layers the way claimed{left}; the weakest, {layers[k]}"
      )
    test = "t-test of rank correlations" if decline else "Welch's t-test"
    row(f"{test} per layer, the weakest of {len(layers)}", weakest, True, summary, note)
    for layer, t in zip(layers, tests):
      on = "" if decline else ", on logs"
      row(f"{test}{on}, {layer}", t, False, found(t, lead(t)), t["note"])
  return rows


def paired_or_note(a: results.RunData, b: results.RunData, window: int) -> dict:
  """The paired tests, or why they were not run (different seed numbers)."""
  if a.seeds.tolist() != b.seeds.tolist():
    return {
      "skipped": f"paired tests need the same seeds: {a.algo} has {a.seeds.tolist()}, "
      f"{b.algo} has {b.seeds.tolist()}"
    }
  return stats.paired(a, b, window)


def common_steps(
  task: str, runs: list[results.RunData], base: results.RunData, allow_different: bool
) -> tuple[list[results.RunData], dict]:
  """The runs of `task` at the evaluation steps they all have, and those steps.

  A one-line ValueError where they share no evaluation step or, unless `allow_different`,
  where a run's last evaluation step is not the reference's (`base`).
  """
  steps = functools.reduce(np.intersect1d, [r.eval_steps for r in runs])
  if steps.size == 0:
    raise ValueError(
      f"the runs of {task} share no evaluation step: {', '.join(str(r.path) for r in runs)}"
    )
  ends = {r.algo: int(r.eval_steps[-1]) for r in runs}
  note = None
  if len(set(ends.values())) > 1:
    other = next(r for r in runs if ends[r.algo] != ends[base.algo])
    if not allow_different:
      raise ValueError(
        f"{other.path} ends at step {ends[other.algo]} and {base.path} at step "
        f"{ends[base.algo]}: runs of one task are compared at one final step "
        f"(--allow-different-steps compares them at their common steps, up to "
        f"{steps[-1]})"
      )
    note = (
      f"runs of different lengths ({', '.join(f'{a} ends at step {t}' for a, t in ends.items())}) "
      f"compared at their {steps.size} common evaluation steps, up to step {steps[-1]} "
      f"(--allow-different-steps)"
    )
  info = {
    "n": int(steps.size),
    "first": int(steps[0]),
    "last": int(steps[-1]),
    "last_of_each_run": ends,
    "note": note,
  }
  return [results.at_steps(r, steps) for r in runs], info


def compare(
  runs: list[results.RunData],
  window: int = 1,
  samples: str = "per_seed",
  reference: str | None = None,
  allow_different_steps: bool = False,
  study: str | None = None,
  early_steps: int = EARLY_STEPS,
) -> dict:
  """Everything comparison.json holds but the figures; one-line ValueError on bad input.

  The runs of a task are compared at the evaluation steps they all have; their last
  evaluation steps must agree unless `allow_different_steps`. The pairs are `study`'s
  claims (`pairs_of`), else every run against the reference.
  """
  claims_of = () if study is None else studies.STUDIES[study].claims
  if claims_of and reference is not None:
    raise ValueError(
      f"--reference cannot be combined with --study {study}: the study's claims name each pair"
    )
  tasks = by_task(runs)
  if all(len(task_runs) == 1 for task_runs in tasks.values()):
    each = "; ".join(f"{task}: {r.algo}" for task, (r,) in tasks.items())
    raise ValueError(
      f"nothing to compare: every task has one run ({each}); a comparison needs two "
      f"algorithms on one task"
    )
  out = {"samples": selection_text(window, samples, early_steps), "study": study, "tasks": {}}
  for task, task_runs in tasks.items():
    base = reference_run(task, task_runs, None if claims_of else reference)
    task_runs, steps = common_steps(task, task_runs, base, allow_different_steps)
    if window > steps["n"]:
      raise ValueError(
        f"--final-window {window}: the runs of {task} share {steps['n']} evaluation steps, "
        f"so it must be 1 to {steps['n']}"
      )
    algorithms = {
      r.algo: {
        "path": str(r.path),
        "parts": list(map(str, r.parts)),
        "settings": {k: r.config.get("train", {}).get(k) for k in _SETTINGS},
        "dropped_seeds": list(r.dropped),
        "notes": list(r.notes),
        **stats.final_performance(r, window, samples),
        "iqm": stats.iqm(r, window, samples),
        "tail": stats.final_performance(r, stats.tail_window(r, TAIL_FRACTION)),
        "paper": paper_return(task, r.algo),
      }
      for r in task_runs
    }
    pairs = {}
    task_claims = studies.claims_on(task, claims_of)
    for r, base_, claim in pairs_of(task, task_runs, reference, task_claims):
      k = stats.tail_window(r, TAIL_FRACTION)  # the same for both: they share their steps
      pair = {
        "first": r.algo,
        "second": base_.algo,
        "claim": {
          "returns": claim.returns,
          "spread": claim.spread,
          "early": claim.early,
          "early_spread": claim.early_spread,
          "policy_std": claim.policy_std,
          "source": claim.source,
          "gradients": [g._asdict() for g in claim.gradients],
        },
        "welch": stats.welch(r, base_, window, samples),
        "welch_tail": stats.welch(r, base_, k),
        "welch_early": stats.welch_early(r, base_, early_steps),
        # where claimed alone: TD3's policies have no spread
        "welch_policy": early_policy(r, base_, early_steps) if claim.policy_std else None,
        "looks": {
          k: studies.looked_at(k, [r, base_])
          for k in ("early", "early_spread", "policy", "gradients")
        }
        | {"decline": studies.looked_at("decline", [r])},  # a claim of r's alone
        "spread": {
          "final": stats.seed_spread(r, base_, window),
          "tail": stats.seed_spread(r, base_, k),
          "early": stats.early_spread(r, base_, early_steps),
        },
        "wilcoxon": stats.wilcoxon_spread(r, base_),
        "curves": stats.curve_tests(r, base_),
        "paired": paired_or_note(r, base_, window),
        "probability_of_improvement": stats.probability_of_improvement(r, base_, window, samples),
      }
      paper = paper_claims(task, r.algo, base_.algo, claim.returns, claim.spread)
      pairs[f"{r.algo} vs {base_.algo}"] = pair | {
        "claims": claims(pair),
        "gradient_claims": gradient_claims(
          pair, [gradient_test(r, base_, g) for g in claim.gradients]
        ),
        "paper": paper,
      }
    out["tasks"][task] = {
      "reference": None if claims_of else base.algo,
      "evaluation_steps": steps,
      "algorithms": algorithms,
      "comparisons": pairs,
    }
  study_holm(out)
  return out


def paper_return(task: str, algo: str) -> dict | None:
  """The final return the paper reports for `algo` on `task` (`studies.PAPER_RETURNS`), or
  None where it reports none."""
  if (task, algo) not in studies.PAPER_RETURNS:
    return None
  mean, std, table = studies.PAPER_RETURNS[task, algo]
  seeds, steps = studies.PAPER["seeds"], studies.PAPER["steps"]
  return {"mean": mean, "std": std, "table": table, "steps": steps, "seeds": seeds}


def paper_claims(task: str, first: str, second: str, returns: int, spread: int) -> list[dict]:
  """A pair's claims tested on the paper's own final returns (`paper_return`: mean ± std
  over its 5 seeds, its std read as ddof 0 like ours): Welch's test for the return claim,
  the F-test of the variance ratio for the spread claim (`stats.*_from_summary`); none
  where the paper reports no return of one of the two on `task`. Each row: claim, test,
  first and second (the paper's mean ± std), statistic, pvalue, signed, expected_sign,
  direction, verdict and power (per seed count of `POWER_SEEDS`, the chance our primary
  test, Welch's or Brown-Forsythe's, confirms the claim on that many seeds per algorithm,
  were the paper's means and stds the truth and returns normal). Whether the paper's
  table itself supports each claim, at 3M steps on Gym's tasks, beside our runs' verdicts,
  and what seeds could confirm it."""
  a, b = paper_return(task, first), paper_return(task, second)
  if a is None or b is None:
    return []
  x, y = ((p["mean"], p["std"], p["seeds"]) for p in (a, b))
  higher, less = claim_words(first, second, returns, spread)
  rows = []
  for claim, sign, test, power, signed in (
    (higher, returns, stats.welch_from_summary, stats.welch_power, "statistic"),
    (less, spread, stats.variance_ratio_from_summary, stats.brown_forsythe_power, "log_ratio"),
  ):
    if sign:
      result = test(x, y, ddof=0)
      rows.append(
        {
          "claim": claim,
          "test": result["test"],
          "first": f"{a['mean']} ± {a['std']} ({a['table']})",
          "second": f"{b['mean']} ± {b['std']} ({b['table']})",
          "statistic": result["statistic"],
          "pvalue": result["pvalue"],
          "signed": result[signed],
          "expected_sign": sign,
          "direction": _direction(result[signed], sign),
          "verdict": stats.verdict(result["pvalue"], result[signed], sign),
          "power": {str(n): power(x, y, n, sign, ddof=0) for n in POWER_SEEDS},
        }
      )
  return rows


# The families of claims, each corrected for number apart: the tables' claims of final and
# early return and spread (`claims`), and the figures' of gradient size (`gradient_claims`).
FAMILIES = ("claims", "gradient_claims")


def primary_claims(comparison: dict, family: str = "claims") -> list[dict]:
  """Every task's and pair's primary claim rows of `family` (of `FAMILIES`), in order."""
  return [
    r
    for t in comparison["tasks"].values()
    for c in t["comparisons"].values()
    for r in c[family]
    if r["primary"]
  ]


def study_holm(comparison: dict) -> None:
  """Adds `holm` to every primary claim row with a p-value: its p-value adjusted by Holm's
  method over all of its family's (every task's and pair's: the family of the comparison's
  claims of that kind, `FAMILIES`), their number m, and the verdict at the adjusted
  p-value. Beside the claim's own verdict, which the paper's tests, made one claim at a
  time, correspond to."""
  for family in FAMILIES:
    rows = [r for r in primary_claims(comparison, family) if r["pvalue"] is not None]
    rows = [r for r in rows if math.isfinite(r["pvalue"])]
    for r, p in zip(rows, stats.holm([r["pvalue"] for r in rows]) if rows else []):
      verdict = stats.verdict(float(p), r["signed"], r["expected_sign"])
      r["holm"] = {"pvalue": float(p), "m": len(rows), "verdict": verdict}


def curves(runs: list[results.RunData]) -> dict:
  """Per task and algorithm the per-seed evaluation curves (curves.json)."""
  out = {}
  for run in runs:
    out.setdefault(run.env, {})[run.algo] = {
      "path": str(run.path),
      "steps": run.eval_steps.tolist(),
      "seeds": run.seeds.tolist(),
      "eval_return": run.eval_return.tolist(),
    }
  return out


def figures(runs: list[results.RunData], comparison: dict) -> dict:
  """File name -> figure: the learning curves and, per task, the step-by-step comparison,
  the layer figures it has data for (with runs of several depths also the first and last
  layers alone, as the paper's Figure 6) and the final return against each swept setting."""
  out = {"returns.png": plots.learning_curves(runs)}
  for task, task_runs in by_task(runs).items():
    pairs = comparison["tasks"][task]["comparisons"]
    if pairs:
      out[f"curve_tests_{task}.png"] = plots.curve_tests(
        task, {name: c["curves"] for name, c in pairs.items()}
      )
    for stat in ("mean", "norm"):
      if plots.layer_metrics(task_runs, "grad", stat):
        out[f"gradients_{stat}_{task}.png"] = plots.gradient_dynamics(task_runs, stat)
        if len(plots.depths(task_runs)) > 1:  # the depth study's Figure 6
          figure = plots.gradient_dynamics(task_runs, stat, ends=True)
          out[f"gradients_{stat}_ends_{task}.png"] = figure
    if plots.layer_metrics(task_runs, "sigma"):
      out[f"sigma_{task}.png"] = plots.sigma_curves(task_runs)
    for field in plots.swept_fields(task_runs):
      out[f"sweep_{field}_{task}.png"] = plots.sweep(task_runs, field)
  return out


def _num(x, p: bool = False) -> str:
  """A table cell: 'n/a' for a missing value, '< 0.001' for a small p-value."""
  if x is None or not math.isfinite(x):
    return "n/a"
  if p:
    return "< 0.001" if x < 0.001 else f"{x:.3f}"
  return f"{x:.2f}"


def _mean_std(final: dict) -> str:
  """'4797.0 ± 862.4', or '203.0 (one value: no spread)' of a sample of one value."""
  if final["n"] < 2:
    return f"{final['mean']:.1f} (one value: no spread)"
  return f"{final['mean']:.1f} ± {final['std']:.1f}"


def _pair_cells(c: dict) -> list[str]:
  """A pair's test cells of table.md: Welch, Brown-Forsythe, the paper's Wilcoxon."""
  w, bf = c["wilcoxon"], c["spread"]["final"]["brown_forsythe"]
  return [
    _num(c["welch"]["statistic"]),
    _num(c["welch"]["pvalue"], p=True),
    _num(bf["statistic"]),
    _num(bf["pvalue"], p=True),
    _spread_found(c, bf) or "–",
    _num(w["statistic"]),
    _num(w["pvalue"], p=True),
    _span_text(w["samples"]["steps"]),
    _wilcoxon_found(c, w) or "–",
  ]


_TESTS = [
  "Welch t",
  "p-value",
  "Brown-Forsythe F",
  "p-value",
  "spreads less (per seed)",
  "Wilcoxon by step, anti-conservative",
  "p-value",
  "Wilcoxon steps",
  "spreads less (by step)",
]


_SETTINGS = ("steps", "num_envs", "eval_every", "eval_episodes")  # each run's, in table.md


def runs_header(comparison: dict) -> list[str]:
  """table.md's title (the study, if any) and the runs compared, with their settings."""
  study = comparison["study"]
  title = f"# {study}: {studies.STUDIES[study].about}" if study else "# Comparison"
  n = lambda x: "–" if x is None else f"{x:,}"
  rows = [
    [
      task,
      algo,
      str(len(a["seeds"])),
      n(a["settings"]["steps"]),
      n(a["settings"]["num_envs"]),
      "–"
      if a["settings"]["eval_every"] is None
      else f"every {n(a['settings']['eval_every'])} steps, {n(a['settings']['eval_episodes'])} "
      "episodes",
      " + ".join(a["parts"]) + " (joined)" if a["parts"] else a["path"],
    ]
    for task, t in comparison["tasks"].items()
    for algo, a in t["algorithms"].items()
  ]
  cells = ["task", "algorithm", "seeds", "steps", "environments per seed", "evaluation", "run"]
  return [title, "", "## Runs", "", *_rows(cells, rows), "", "## Final return and spread", ""]


def table(comparison: dict) -> str:
  """table.md: the paper's Table 1 layout (a row per task) where every task has one pair,
  else a row per pair; then the samples each test used."""
  tasks = comparison["tasks"]
  algos = list(dict.fromkeys(a for t in tasks.values() for a in t["algorithms"]))
  pairs = list(dict.fromkeys(p for t in tasks.values() for p in t["comparisons"]))
  if len(pairs) == 1:
    (pair,) = pairs
    header = ["task", *algos, "seeds", "final step"]
    named = ("Welch t", "Brown-Forsythe F", "Wilcoxon by step, anti-conservative")
    header += [f"{name} ({pair})" if name in named else name for name in _TESTS]
    rows = [header, ["---"] * len(header)]
    for task, t in tasks.items():
      first = next(iter(t["algorithms"].values()))
      rows.append(
        [
          task,
          *("–" if a is None else _mean_std(a) for a in map(t["algorithms"].get, algos)),
          " / ".join(str(len(a["seeds"])) if a else "–" for a in map(t["algorithms"].get, algos)),
          _span_text(first["samples"]["steps"]),
          *(_pair_cells(t["comparisons"][pair]) if pair in t["comparisons"] else ["–"] * 9),
        ]
      )
    seeds = "each algorithm's, in the order of its column"
  else:  # a sweep, a study of several pairs: one row each, the two algorithms beside it
    header = ["task", "pair", "first", "second", "seeds", "final step", *_TESTS]
    rows = [header, ["---"] * len(header)]
    for task, t in tasks.items():
      steps = _span_text(next(iter(t["algorithms"].values()))["samples"]["steps"])
      for pair, c in t["comparisons"].items():
        a, b = t["algorithms"][c["first"]], t["algorithms"][c["second"]]
        seeds_ab = f"{len(a['seeds'])} / {len(b['seeds'])}"
        rows.append([task, pair, _mean_std(a), _mean_std(b), seeds_ab, steps, *_pair_cells(c)])
      if not t["comparisons"]:  # a task of one run: its row, with nothing to test
        ((algo, a),) = t["algorithms"].items()
        rows.append([task, f"{algo} alone", _mean_std(a), "–", str(len(a["seeds"])), steps])
        rows[-1] += ["–"] * len(_TESTS)
    seeds = "the first's and the second's"
  lines = runs_header(comparison) + ["| " + " | ".join(r) + " |" for r in rows]
  s = comparison["samples"]
  lines += [
    "",
    f"mean ± std: {s['final']} (the IQM is in comparison.json only).",
    f"seeds: {seeds}; final step: the evaluation steps of final performance (common to "
    "the task's runs).",
    f"Welch: {s['welch']}.",
    f"Brown-Forsythe and spreads less (per seed): {s['spread']}; here the final values, "
    "the primary test of the spread claim.",
    f"Wilcoxon: {s['wilcoxon']}. Wilcoxon steps: the steps it pairs (count); spreads less "
    "(by step): by the sign of W+ - W-, with the mean over those steps of the std across "
    "seeds beside it.",
  ]
  for task, t in tasks.items():
    for pair, c in t["comparisons"].items():
      lines += [
        f"- {task}, {pair}: Welch on {c['welch']['samples']['description']}; "
        f"Wilcoxon on {c['wilcoxon']['samples']['description']}; "
        f"{paired_text(c['paired'])}."
      ]
    lines += [f"- {task}, {algo}: {n}." for algo, a in t["algorithms"].items() for n in a["notes"]]
    if t["evaluation_steps"]["note"]:
      lines += [f"- {task}: {t['evaluation_steps']['note']}."]
  entries = [
    (
      task,
      r,
      next(
        (c["verdict"] for c in pair["claims"] if c["primary"] and c["claim"] == r["claim"]), None
      ),
    )
    for task, t in tasks.items()
    for pair in t["comparisons"].values()
    for r in pair["paper"]
  ]
  lines += final_table(comparison) + claims_table(comparison) + paper_table(entries)
  return "\n".join(lines) + "\n"


def _rows(header: list[str], rows: list[list[str]]) -> list[str]:
  """A markdown table."""
  return ["| " + " | ".join(r) + " |" for r in [header, ["---"] * len(header), *rows]]


def _steps(steps: list[int]) -> str:
  """'3 (200000-400000)': how many steps, and the first and last."""
  return f"{len(steps)}" + (f" ({steps[0]}-{steps[-1]})" if steps else "")


def final_table(comparison: dict) -> list[str]:
  """table.md's final performance both ways, each algorithm, with its evaluation steps."""
  s = comparison["samples"]
  rows = []
  for task, t in comparison["tasks"].items():
    for algo, a in t["algorithms"].items():
      rows.append(
        [
          task,
          algo,
          _mean_std(a),
          _span_text(a["samples"]["steps"]),
          _mean_std(a["tail"]),
          _span_text(a["tail"]["samples"]["steps"]),
          "–"
          if a.get("paper") is None
          else f"{a['paper']['mean']} ± {a['paper']['std']} ({a['paper']['table']})",
        ]
      )
  header = [
    "task",
    "algorithm",
    "final",
    "steps",
    "last 10% of training",
    "steps",
    "the paper (3M steps)",
  ]
  return [
    "",
    "## Final performance, two definitions",
    "",
    *_rows(header, rows),
    "",
    f"final: {s['final']}. last 10%: {s['tail']}. The paper: the final return it reports "
    "(mean ± std over 5 seeds at 3M steps, on Gym's -v2 tasks, whose humanoid observes 376 "
    "numbers to Brax's 244: comparable in kind, not to the digit).",
  ]


def _parenthesis(row: dict) -> str:
  """' (exploratory; the note)' after a claim row's verdict, what of it there is."""
  said = [w for w in ("exploratory" if row["exploratory"] else None, row["note"]) if w]
  return f" ({'; '.join(said)})" if said else ""


def _span_text(steps: list[int]) -> str:
  """'1000000' or '910000-1000000 (10)'."""
  return str(steps[0]) if len(steps) == 1 else f"{steps[0]}-{steps[-1]} ({len(steps)})"


_CLAIM_HEADER = [
  "task",
  "claim",
  "test",
  "samples",
  "seeds",
  "steps",
  "statistic",
  "p-value",
  "found",
  "verdict",
  "Holm over the primary tests",
]


def _claim_cells(task: str, r: dict) -> list[str]:
  """A claim row of `claims` or `gradient_claims` as the cells of `_CLAIM_HEADER`."""
  return [
    task,
    r["claim"],
    r["test"] + (" (primary)" if r["primary"] else ""),
    r["samples"] or "–",
    " vs ".join(map(str, r["seeds"])) or "–",
    r["steps"] or "–",
    _num(r["statistic"]),
    _num(r["pvalue"], p=True),
    (r["found"] or "–") + (f" ({r['direction']})" if r.get("direction") else ""),
    f"**{r['verdict']}**" + _parenthesis(r),
    _holm_cell(r),
  ]


def _holm_cell(r: dict) -> str:
  """'0.011: confirmed (exploratory)'; '–' without a Holm-adjusted p-value."""
  if "holm" not in r:
    return "–"
  mark = " (exploratory)" if r["exploratory"] else ""
  return f"{_num(r['holm']['pvalue'], p=True)}: {r['holm']['verdict']}{mark}"


def _looks(comparison: dict, family: str) -> list[str]:
  """The footnote of the exploratory verdicts of `family`, why each is; none without one."""
  looks = {}
  for task, t in comparison["tasks"].items():
    for c in t["comparisons"].values():
      for r in c[family]:
        if r["exploratory"]:
          looks.setdefault((task, r["exploratory"]), {})[r["claim"]] = None
  if not looks:
    return []
  return [
    "",
    "Exploratory verdicts (the test was chosen after its data were seen; the runs of other "
    "seeds, compared alone, give the confirmatory test):",
    *(f"- {task}, {'; '.join(claims)}: {why}." for (task, why), claims in looks.items()),
  ]


def gradients_table(comparison: dict) -> list[str]:
  """table.md's gradient claims (Figures 1, 2 and 6) with their verdicts; none without
  one."""
  tasks = comparison["tasks"].items()
  rows = [
    _claim_cells(task, r)
    for task, t in tasks
    for c in t["comparisons"].values()
    for r in c["gradient_claims"]
  ]
  if not rows:
    return []
  sources = dict.fromkeys(
    r["source"] for _, t in tasks for c in t["comparisons"].values() for r in c["gradient_claims"]
  )
  return [
    "",
    "## Gradient claims",
    "",
    tally(comparison, "gradient_claims"),
    "",
    *_rows(_CLAIM_HEADER, rows),
    "",
    "The claims, in the paper's words:",
    *(f"- {words}." for words in sources),
    *_looks(comparison, "gradient_claims"),
    "",
    "A claim holds of every layer: its primary test (the weakest of its layers, "
    "intersection-union) is the test of the layer least the way claimed, and confirms "
    "the claim only where every layer's test does; each layer's test is beside it. A "
    "seed's value in a layer: the log of its average, over the logged steps both runs "
    "have after learning starts, of the gradient norm, or of the magnitude of the mean "
    "gradient (how far the mean swings from 0, step by step; not the mean averaged over "
    "time first); for 'fluctuate less', the log of the std of the change of its log norm "
    "from one logged step to the next (how much it jumps for its size: smaller norms "
    "vary less by scale alone, and a slow trend hardly counts); a critic's "
    "layer: the mean of those logs over the critics. Two runs' values: Welch's test. For "
    "'decrease as training progresses', of one run: each seed's Spearman rank correlation "
    "of its log norm (a critic's layer: the mean of the critics' logs) with the step, over "
    "its logged steps after learning starts, by the one-sample t-test against 0 (a trend "
    "over the whole run, with no window to choose; found gives the first and last tenth's "
    "norms beside it, which a rise early in training can leave the other way). A claim of "
    "every layer is opposite where one layer goes significantly the other way, whatever "
    "the others do (found counts the layers the way claimed). found: the "
    "geometric means over seeds. Not tested apart: Figure 1's 'less variability' of the "
    "mean gradients (they swing about 0, so their spread across seeds or steps is their "
    "magnitude, tested above). Not tested: the paper's 'bounded' (no finite run can show "
    "it) and the critics' 'statistically indistinguishable' gradients across depths (a "
    "claim of no difference, which a test of difference cannot confirm). Holm over the "
    "primary tests: over "
    f"{_primary_count(comparison, 'gradient_claims')} of these claims, a family apart from "
    "the claims above.",
  ]


def claims_table(comparison: dict) -> list[str]:
  """table.md's claims with their verdicts, then the curves compared step by step."""
  rows, curve_rows = [], []
  for task, t in comparison["tasks"].items():
    for pair, c in t["comparisons"].items():
      rows += [_claim_cells(task, r) for r in c["claims"]]
      k = c["curves"]
      diff = dict(zip(k["steps"], k["difference"]))
      cells = []
      for method in ("holm", "bh"):
        found = k["significant"][method]
        cells += [
          _steps([t for t in found if diff[t] > 0]),
          _steps([t for t in found if diff[t] < 0]),
        ]
      tested = f"{k['m']} of {len(k['steps'])}"
      if k["untested"]:
        why = "; ".join(dict.fromkeys(u["note"] for u in k["untested"]))  # "not tested: ..."
        tested += f" ({len(k['untested'])} {why})"
      curve_rows.append([task, pair, tested, *cells])
  curve_header = [
    "task",
    "pair",
    "steps tested",
    "first higher (Holm)",
    "first lower (Holm)",
    "first higher (BH)",
    "first lower (BH)",
  ]
  s = comparison["samples"]
  sources = {}
  for task, t in comparison["tasks"].items():
    for pair, c in t["comparisons"].items():
      if c["claim"]["source"]:
        sources.setdefault((pair, c["claim"]["source"]), []).append(task)
  sources = [f"- {pair} ({', '.join(on)}): {words}." for (pair, words), on in sources.items()]
  if sources:
    sources = ["", f"The claims of {comparison['study']}, in the paper's words:", *sources]
  sources += _looks(comparison, "claims")
  return [
    "",
    "## Claims",
    "",
    tally(comparison),
    "",
    *_rows(_CLAIM_HEADER, rows),
    *sources,
    "",
    f"Verdicts: {s['verdicts']}. (primary): the test whose verdict is the claim's, on one "
    f"value per seed of final performance (of early performance for a claim of learning "
    f"faster, {s['welch_early']}; for a claim of a steadier start, Brown-Forsythe on the "
    f"same values; for a more concentrated policy early, Welch's test on each seed's mean "
    f"logged log std of its Gaussian up to the same step); the others are reported beside "
    f"it. seeds: first vs second; steps: the evaluation (or, for a policy, logged) steps of "
    f"the values (count). Brown-Forsythe's statistic is its F (unsigned; found gives the "
    f"direction: each algorithm's mean absolute deviation from its median), the "
    f"permutation test's log(var(first) / var(second)), Wilcoxon's min(W+, W-) (its "
    f"direction from W+ - W-; found: each algorithm's mean std across seeds over the steps). "
    f"Holm over the primary tests: the primary p-value adjusted by Holm's method over "
    f"{_primary_count(comparison)} (every claim of return, spread, early learning, a "
    f"steadier start and a concentrated policy of this comparison with a p-value: claims "
    f"of what the runs do; the gradient claims, of their gradients, are a family apart), "
    f"and the verdict at it; the verdict column tests each "
    f"claim alone (the paper names no correction for number).",
    *gradients_table(comparison),
    "",
    "## Learning curves compared at each evaluation step",
    "",
    *_rows(curve_header, curve_rows),
    "",
    f"{s['curves']}; the steps where the adjusted p < 0.05, by the sign of the difference "
    f"of means (count, first-last step).",
  ]


def study_paper_claims(study: str, tasks: tuple[str, ...]) -> list[tuple[str, dict, None]]:
  """`paper_table`'s entries of a study's claims on `tasks`, task by task (a study of
  parts: each part's, a claim of two parts once), tested on the paper's own final returns
  alone: no run needed."""
  parts = studies.STUDIES[study].parts or (study,)
  entries = {
    (task, row["claim"]): (task, row, None)
    for task in tasks
    for part in parts
    if task in studies.STUDIES[part].tasks
    for c in studies.claims_on(task, studies.STUDIES[part].claims)
    for row in paper_claims(task, c.first, c.second, c.returns, c.spread)
  }
  return list(entries.values())


def paper_table(entries: list[tuple[str, dict, str | None]]) -> list[str]:
  """table.md's section of the paper's own numbers: each (task, `paper_claims` row, our
  primary test's verdict of the claim or None) a row, with a tally; our column only where
  some entry has one."""
  if not entries:
    return []
  ours = any(v is not None for _, _, v in entries)
  header = ["task", "claim", "test", "first", "second", "statistic", "p-value", "found"]
  header += ["verdict on the paper's numbers"]
  header += [f"power at {' / '.join(map(str, POWER_SEEDS))} seeds"]
  header += ["our primary verdict"] if ours else []
  rows = [
    [
      task,
      r["claim"],
      "Welch's t" if r["test"].startswith("Welch") else "F-test, variance ratio",
      r["first"],
      r["second"],
      f"{r['statistic']:.3g}",
      _num(r["pvalue"], p=True),
      r["direction"],
      f"**{r['verdict']}**",
      " / ".join(f"{r['power'][str(n)]:.2f}" for n in POWER_SEEDS),
    ]
    + ([v or "–"] if ours else [])
    for task, r, v in entries
  ]
  verdicts = _counts([r["verdict"] for _, r, _ in entries])
  return [
    "",
    "## The paper's own numbers, tested alike",
    "",
    f"Of {len(entries)} claims, on the final returns the paper reports: {verdicts}.",
    "",
    *_rows(header, rows),
    "",
    "first, second: the paper's final return, mean ± std over its 5 seeds at 3M steps on "
    "Gym's -v2 tasks (its table), its std read as ddof 0, like ours (as ddof 1, each t "
    "would be √(5/4) = 1.12 times larger). Welch's t: `scipy.stats.ttest_ind_from_stats`, "
    "two-sided; F-test: the ratio of the two variances on (4, 4) degrees of freedom, "
    "two-sided and assuming normal returns (a reported std allows no other spread test; "
    "the paper tested spread with its Wilcoxon test, over the learning curve as we read "
    "it, which its tables cannot give). found: the direction of the difference (of means; "
    "of variances, log F). Whether the paper's own table supports each claim at 0.05, "
    "each alone. power: the chance that the same test confirms the claim with "
    f"{' or '.join(map(str, POWER_SEEDS))} seeds per algorithm, were the paper's means and "
    "stds the truth and returns normal, by the test that gives our runs' verdict: Welch's t "
    "for a return (`stats.welch_power`), Brown-Forsythe for spread (`stats."
    "brown_forsythe_power`, 20,000 simulated pairs of samples; it has much less power than "
    "the F-test at 5 seeds): what a run of ours of that many seeds can be expected to show, "
    "at the paper's effect.",
  ]


def tally(comparison: dict, family: str = "claims") -> str:
  """'Of 6 claims, each by its primary test: 1 confirmed, 0 opposite, 5 not confirmed (3 of
  them found the way claimed, not significantly); at the Holm-adjusted p-values: ...
  Exploratory ...: 1 confirmed, ...', over the claims of `family`; the last sentence only
  where a claim is exploratory."""
  primary = primary_claims(comparison, family)
  way = sum(r["verdict"] == "not confirmed" and r["direction"] == "as claimed" for r in primary)
  holm = [r["holm"]["verdict"] if "holm" in r else "not confirmed" for r in primary]
  own = _counts([r["verdict"] for r in primary])
  looked = [r["verdict"] for r in primary if r["exploratory"]]
  looked = f" Exploratory (the test chosen after a look): {_counts(looked)}." if looked else ""
  return (
    f"Of {len(primary)} claims, each by its primary test: {own}"
    f" ({way} of them found the way claimed, not significantly); at the Holm-adjusted "
    f"p-values: {_counts(holm)}.{looked}"
  )


def _counts(verdicts: list[str]) -> str:
  """'1 confirmed, 0 opposite, 5 not confirmed'."""
  n = {v: verdicts.count(v) for v in stats.VERDICTS}
  return f"{n['confirmed']} confirmed, {n['opposite']} opposite, {n['not confirmed']} not confirmed"


def _primary_count(comparison: dict, family: str = "claims") -> str:
  """'the 2 primary tests': how many the Holm column's family holds."""
  m = sum("holm" in r for r in primary_claims(comparison, family))
  return f"the {m} primary test{'s' if m != 1 else ''}"


def paired_text(paired: dict) -> str:
  """The paired tests of a comparison in one clause."""
  if "skipped" in paired:
    return f"paired tests not run ({paired['skipped']})"
  t, w = (
    f"p = {_num(r['pvalue'], p=True)}" + (f" ({r['note']})" if r["note"] else "")
    for r in (paired["ttest_rel"], paired["wilcoxon"])
  )
  return (
    f"paired tests on {paired['samples']['description']}: t-test {t}, signed-rank {w} "
    f"({paired['note']})"
  )


def _finite(obj):
  """`obj` with NaN and infinities as None (JSON has no NaN)."""
  if isinstance(obj, float):
    return obj if math.isfinite(obj) else None
  if isinstance(obj, dict):
    return {k: _finite(v) for k, v in obj.items()}
  if isinstance(obj, list):
    return [_finite(v) for v in obj]
  return obj


def write_json(path: pathlib.Path, data: dict) -> None:
  path.write_text(json.dumps(_finite(data), indent=2, allow_nan=False) + "\n")


def main(argv=None) -> int:
  """`experiments/compare.py`: compare the runs given and write the outputs into --out."""
  args = parse(argv)
  out = pathlib.Path(args.out)
  try:
    cli.creatable(out)  # before any run is loaded
    cli.not_results(out)
    runs = [r for rs in by_task(results.load_runs(args.runs)).values() for r in rs]
    comparison = compare(
      runs,
      args.final_window,
      args.samples,
      args.reference,
      args.allow_different_steps,
      args.study,
      args.early_steps,
    )
    figs = figures(runs, comparison)
  except ValueError as e:
    print(f"error: {e}", file=sys.stderr)
    return EXIT_ERROR
  comparison["figures"] = {name: [ax.get_title() for ax in fig.axes] for name, fig in figs.items()}
  out.mkdir(parents=True, exist_ok=True)
  write_json(out / "comparison.json", comparison)
  write_json(out / "curves.json", curves(runs))
  (out / "table.md").write_text(table(comparison))
  for name, fig in figs.items():
    plots.save(fig, out / name)
  print(table(comparison), end="")
  print(f"-> {out}: comparison.json, table.md, curves.json, {', '.join(figs)}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
