"""Statistics over runs (SciPy underneath); every result says which samples it used.

Final performance is taken from each seed's evaluations: by default its last evaluation;
with `window=K` the mean of its last K evaluations (one value per seed), or with
`samples="pooled"` every one of those K evaluations (S*K values); `tail_window` gives the K
of the last 10% of training. Seed s of every algorithm of one program shares its environment
keys and warm-up data with seed s of the others, so `paired` tests pair final performance by
seed number. Pairwise functions take two runs of one task; the t statistics are positive
when the first run's returns are higher, the permutation test's log variance ratio when it
spreads more, and the unsigned ones (Brown-Forsythe's F, the signed-rank W) come with the
values that give the direction. A sample of variance 0 (all its values equal) that a t-test
uses is stated in the result's note (in `curve_tests`, per step); a test it leaves undefined
has p-value None, and no SciPy warning escapes. A NaN or infinite return among the
evaluations used is a one-line ValueError naming the run, seed and step.

Early performance (`early_performance`, `welch_early`) is each seed's mean return over its
evaluations up to a step, for claims of learning faster (`early_spread`: of a steadier
start); gradient size (`gradient_size`, `welch_gradients`) each seed's average gradient
norm or mean magnitude over training, or its norm's step-to-step fluctuation, on the log
scale, for claims of smaller or less variable gradients; `gradient_decline` each seed's
rank correlation of a layer's gradients with the step, for a claim that they fall as
training progresses. The `*_from_summary` tests and the powers (`welch_power`,
`brown_forsythe_power`) take reported (mean, std, n) instead of runs: a paper's own
numbers, and what a run of a planned seed count can be expected to show were they the
truth.
"""

import contextlib
import math
import numbers
import warnings

import numpy as np
from scipy import stats

from snac_jax.results import RunData

SELECTIONS = ("per_seed", "pooled")
_CONFIDENCE = 0.95


def _span(steps) -> str:
  """'step 1000' or 'steps 600-1000'."""
  steps = list(steps)
  return f"step {steps[0]}" if len(steps) == 1 else f"steps {steps[0]}-{steps[-1]}"


def _count(value) -> bool:
  """An integer, not a bool."""
  return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _check_selection(run: RunData, window: int, samples: str) -> None:
  """A one-line ValueError for a window the run cannot fill or an unknown selection."""
  if samples not in SELECTIONS:
    raise ValueError(f"samples must be one of {', '.join(SELECTIONS)}, got {samples!r}")
  if not _count(window):
    raise TypeError(f"window must be an integer, got {window!r}")
  if not 1 <= window <= len(run.eval_steps):
    raise ValueError(
      f"a final window of {window} evaluations: {run.path} has {len(run.eval_steps)}, so the "
      f"window must be 1 to {len(run.eval_steps)}"
    )


def _finite(run: RunData, columns) -> np.ndarray:
  """`run.eval_return[:, columns]`; a one-line ValueError where one of them is NaN or inf."""
  values, steps = run.eval_return[:, columns], run.eval_steps[columns]
  if not np.isfinite(values).all():
    s, t = np.argwhere(~np.isfinite(values))[0]
    seed = run.seeds[s]
    raise ValueError(
      f"{run.origin(seed)}: seed {seed} has evaluation return {values[s, t]} at step "
      f"{steps[t]}; the statistics need finite returns"
    )
  return values


def _check_alpha(alpha) -> None:
  """A one-line ValueError for a significance level that is not a number in (0, 1)."""
  if not isinstance(alpha, numbers.Real) or isinstance(alpha, bool) or not 0 < alpha < 1:
    raise ValueError(f"alpha must be a number in (0, 1), got {alpha!r}")


def _check_resampling(seed, n_resamples, name: str = "n_resamples") -> None:
  """A one-line ValueError for a generator seed or a resample count (`name`) that cannot
  be used."""
  if not _count(seed) or seed < 0:
    raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
  if not _count(n_resamples) or n_resamples < 1:
    raise ValueError(f"{name} must be a positive integer, got {n_resamples!r}")


def _same_task(a: RunData, b: RunData) -> None:
  """A one-line ValueError for runs of different tasks."""
  if a.env != b.env:
    raise ValueError(
      f"{a.path} ({a.env}) and {b.path} ({b.env}) are runs of different "
      f"tasks; a pairwise test compares runs of one task"
    )


def final_values(run: RunData, window: int = 1, samples: str = "per_seed") -> np.ndarray:
  """The final-performance sample of a run, one row per seed.

  Args:
    run: the run.
    window: how many of each seed's last evaluations are used.
    samples: "per_seed" or "pooled".

  Returns:
    (S, 1) the mean of each seed's last `window` evaluations, or with "pooled" (S, window)
    the evaluations themselves.
  """
  _check_selection(run, window, samples)
  last = _finite(run, slice(-window, None))
  return last if samples == "pooled" else last.mean(axis=1, keepdims=True)


def tail_window(run: RunData, fraction: float = 0.1) -> int:
  """How many evaluations of `run` fall in the last `fraction` of its training.

  Those at steps t with (1 - fraction) T < t <= T, T the run's last evaluation step: for
  1M steps evaluated every 10,000, the 10 evaluations of steps 910,000-1,000,000.

  Args:
    run: the run.
    fraction: the share of training, in (0, 1].

  Returns:
    The window (at least 1, the last evaluation) for `final_values` and the tests.

  Example:
    >>> import pathlib
    >>> steps = np.arange(1, 101) * 10_000
    >>> run = RunData(pathlib.Path("r"), "sac", "ant", {}, np.arange(2), steps,
    ...               np.zeros((2, 100)), steps, {})
    >>> tail_window(run)
    10
  """
  real = isinstance(fraction, numbers.Real) and not isinstance(fraction, bool)
  if not real or not 0 < fraction <= 1:
    raise ValueError(f"fraction must be a number in (0, 1], got {fraction!r}")
  if not len(run.eval_steps):
    raise ValueError(f"{run.path} has no evaluations")
  last = run.eval_steps[-1]
  return int(np.sum(run.eval_steps > last - fraction * last))


def early_performance(run: RunData, steps: int) -> dict:
  """Early performance of one run: each seed's mean return over its evaluations at steps
  t <= `steps` (at least its first evaluation), the area under its early learning curve
  per evaluation.

  Args:
    run: the run.
    steps: the end of the early part of training, in environment steps (positive).

  Returns:
    A dict: returns (one value per seed), seeds, mean and std (ddof 0) over them, n,
    samples (steps, seeds, description) and note (None, or that the run ends before
    `steps` or has no evaluation by then).

  Example:
    >>> import pathlib
    >>> steps = np.arange(1, 13) * 250_000
    >>> run = RunData(pathlib.Path("r"), "sac", "ant", {}, np.arange(2), steps,
    ...               np.arange(24.0).reshape(2, 12), steps, {})
    >>> early_performance(run, 500_000)["returns"]
    [0.5, 12.5]
  """
  if not _count(steps) or steps < 1:
    raise ValueError(f"the early part of training must be a positive step count, got {steps!r}")
  if not len(run.eval_steps):
    raise ValueError(f"{run.path} has no evaluations")
  k = max(1, int(np.sum(run.eval_steps <= steps)))
  values = _finite(run, slice(0, k)).mean(axis=1)
  used, seeds = run.eval_steps[:k].tolist(), run.seeds.tolist()
  note = None
  if used[0] > steps:
    note = f"no evaluation by step {steps:,}: its first one, at {used[0]:,}, stands in"
  elif k == len(run.eval_steps) and used[-1] < steps:
    note = f"the run ends at step {used[-1]:,}, before {steps:,}: all of it is early"
  what = "evaluation" if k == 1 else f"{k} evaluations"
  what = f"the mean of the first {what} ({_span(used)}) of each of {len(seeds)} seeds"
  what += f": {len(seeds)} values"
  return _per_seed(run, "returns", values, used, what, note)


def _per_seed(run: RunData, key: str, values: np.ndarray, used: list, what: str, note) -> dict:
  """A per-seed sample of `run` (`values` under `key`, one per seed) with its mean, std
  (ddof 0), n, samples (the `used` steps, described by `what`) and note."""
  seeds = run.seeds.tolist()
  return {
    key: values.tolist(),
    "seeds": seeds,
    "mean": float(np.mean(values)),
    "std": float(np.std(values)),
    "n": values.size,
    "samples": {"steps": used, "seeds": seeds, "what": what, "description": f"{run.algo}: {what}"},
    "note": note,
  }


def welch_early(a: RunData, b: RunData, steps: int) -> dict:
  """Welch's two-sided t-test on early performance (`early_performance` up to `steps`),
  one value per seed, unpaired: the statistic is positive when `a` learns faster (the
  higher mean return early in training). Returns the keys of `welch`; the note also says
  where a run ends before `steps`."""
  _same_task(a, b)
  return _welch_of(a, b, early_performance(a, steps), early_performance(b, steps), "returns")


def _welch_of(a: RunData, b: RunData, x: dict, y: dict, key: str) -> dict:
  """Welch's test of two runs' per-seed samples (`x[key]` against `y[key]`, each with its
  mean, note and samples), with both runs' notes and samples."""
  welch = _welch(np.array(x[key]), np.array(y[key]), (a.algo, b.algo))
  notes = dict.fromkeys(n for n in (x["note"], y["note"], welch["note"]) if n)
  return {
    "test": "Welch's t-test (scipy.stats.ttest_ind, equal_var=False), two-sided",
    **welch,
    "note": "; ".join(notes) or None,
    "mean": [x["mean"], y["mean"]],
    "samples": _unpaired(a, b, [x["samples"], y["samples"]]),
  }


def _unpaired(a: RunData, b: RunData, runs: list[dict]) -> dict:
  """The samples of an unpaired two-run test: each run's (with its `what`) and both in
  words."""
  what = _both(a, b, runs[0]["what"], runs[1]["what"], runs)
  return {"paired": False, "runs": runs, "description": f"{what}; unpaired"}


class TooFewValues(ValueError):
  """A seed logs too few values of a metric for a measure (a short run): nothing to test."""


def early_metric(run: RunData, metric: str, steps: int) -> dict:
  """Each seed's mean of a logged training metric (`run.metrics[metric]`, e.g. `entropy`,
  the policy's entropy estimate on the sampled batch) over its logged steps t <= `steps`
  that have a finite value (the update metrics: those after learning starts), for a claim
  of what an algorithm does early in training.

  Returns:
    A dict: values (one per seed), seeds, mean and std (ddof 0) over them, n, samples
    (steps, seeds, description) and note (None, or that the run ends before `steps`). A
    one-line ValueError where the run logs no `metric`; `TooFewValues` where a seed has
    no value by `steps`.
  """
  if not _count(steps) or steps < 1:
    raise ValueError(f"the early part of training must be a positive step count, got {steps!r}")
  if metric not in run.metrics:
    raise ValueError(f"{run.path} logs no {metric}")
  logged = run.metrics[metric][:, run.log_steps <= steps]
  logged = np.where(np.isfinite(logged), logged, np.nan)
  for s, row in enumerate(logged):
    if np.isnan(row).all():
      where = f"{run.origin(run.seeds[s])}: seed {run.seeds[s]}"
      raise TooFewValues(f"{where} has no finite value of {metric} by step {steps:,}")
  used = run.log_steps[run.log_steps <= steps][~np.isnan(logged).all(axis=0)].tolist()
  values = np.nanmean(logged, axis=1)
  seeds = run.seeds.tolist()
  note = None
  if run.log_steps[-1] < steps:
    note = f"the run ends at step {run.log_steps[-1]:,}, before {steps:,}: all of it is early"
  what = (
    f"the mean of its {metric} over {len(used)} logged steps ({_span(used)}) of each of "
    f"{len(seeds)} seeds: {len(seeds)} values"
  )
  return _per_seed(run, "values", values, used, what, note)


def welch_early_metric(a: RunData, b: RunData, metric: str, steps: int) -> dict:
  """Welch's two-sided t-test on `early_metric` up to `steps`, one value per seed,
  unpaired: the statistic is positive when `a`'s mean is the higher. Returns the keys of
  `welch_early`; the errors of `early_metric`."""
  _same_task(a, b)
  x, y = early_metric(a, metric, steps), early_metric(b, metric, steps)
  return _welch_of(a, b, x, y, "values")


GRADIENT_METRICS = {"norm": "norm", "mean": "magnitude of the mean"}
# How a seed's logged values of a layer are summed up: their average, or their
# fluctuation, the std (ddof 0) of the change of their log from one logged step to the
# next: how much they jump for their size, a slow trend hardly counting.
GRADIENT_MEASURES = {
  "average": "average",
  "fluctuation": "fluctuation (std of the step-to-step change of the log)",
}


def _layer_logs(
  run: RunData, metric: str, network: str, layer: str, steps: np.ndarray | None = None
) -> tuple[list[str], np.ndarray, np.ndarray]:
  """The metric names of one layer (the actor's, or each critic's: critic0, critic1, ...),
  their absolute values (nets, seeds, steps) over the run's logged steps (those of `steps`
  alone, where given), NaN where not finite, and those steps; a one-line ValueError where
  the run logs no such metric."""
  if metric not in GRADIENT_METRICS:
    raise ValueError(f"metric must be one of {', '.join(GRADIENT_METRICS)}, got {metric!r}")
  nets = [network]
  if network == "critic":
    nets = sorted({k.split("/")[1] for k in run.metrics if k.startswith("grad/critic")})
  names = [f"grad/{net}/{layer}/{metric}" for net in nets or [network]]
  if missing := [n for n in names if n not in run.metrics]:
    raise ValueError(
      f"{run.path} logs no {missing[0]}: its gradients were not logged, or its networks "
      f"have other layers"
    )
  kept = np.ones(len(run.log_steps), bool) if steps is None else np.isin(run.log_steps, steps)
  logged = np.stack([np.abs(run.metrics[n][:, kept]) for n in names])
  return names, np.where(np.isfinite(logged), logged, np.nan), run.log_steps[kept]


def _where(network: str, layer: str, names: list[str]) -> str:
  """'actor's layer0', or 'critic's layer0 (the mean over 2 critics)'."""
  return f"{network}'s {layer}" + (
    f" (the mean over {len(names)} critics)" if len(names) > 1 else ""
  )


def gradient_size(
  run: RunData,
  metric: str,
  network: str,
  layer: str,
  steps: np.ndarray | None = None,
  measure: str = "average",
) -> dict:
  """Each seed's gradient size in one layer over training, for claims of smaller or less
  variable gradients (the paper's Figures 1, 2 and 6; `gradient_decline` uses it too): the
  log of the seed's `measure` (average, or fluctuation: `GRADIENT_MEASURES`), over its
  logged steps after learning starts (those of `steps` alone, where given), of
  `grad/<net>/<layer>/norm` (metric "norm") or of the absolute value of
  `grad/<net>/<layer>/mean` ("mean": how far the mean gradient swings from 0, step by
  step), for net `network` ("actor"), or the mean of those logs over every critic of the
  run ("critic": critic0, critic1, ...); non-finite values left out. The exponential of its
  mean over seeds is their geometric mean.

  Returns:
    A dict: values (one per seed, on the log scale), seeds, geometric_mean, n, and samples
    (steps, seeds, what, description). A one-line ValueError where the run logs no such
    metric; `TooFewValues`, one, where a seed has no finite value of one (fewer than 3 for
    the fluctuation).
  """
  if measure not in GRADIENT_MEASURES:
    raise ValueError(f"measure must be one of {', '.join(GRADIENT_MEASURES)}, got {measure!r}")
  names, logged, kept = _layer_logs(run, metric, network, layer, steps)
  counts = np.isfinite(logged).sum(axis=2)
  least = 3 if measure == "fluctuation" else 1
  if (counts < least).any():
    m, s = np.argwhere(counts < least)[0]
    few = "no finite" if least == 1 else f"fewer than {least} finite values of"
    raise TooFewValues(f"{run.origin(run.seeds[s])}: seed {run.seeds[s]} has {few} {names[m]}")
  if measure == "fluctuation":
    jumps = lambda x: np.std(np.diff(np.log(x[np.isfinite(x)])))
    size = np.array([[jumps(x) for x in net] for net in logged])
  else:
    size = np.nanmean(logged, axis=2)
  values = np.log(size).mean(axis=0)
  used = kept[np.isfinite(logged).any(axis=(0, 1))].tolist()
  seeds = run.seeds.tolist()
  what = (
    f"the log of each seed's {GRADIENT_MEASURES[measure]} of the {GRADIENT_METRICS[metric]} "
    f"of the gradient of the "
    f"{_where(network, layer, names)} over its logged steps ({_span(used)}), each of "
    f"{len(seeds)} seeds: {len(seeds)} values"
  )
  return {
    "values": values.tolist(),
    "seeds": seeds,
    "geometric_mean": float(np.exp(values.mean())),
    "n": values.size,
    "samples": {"steps": used, "seeds": seeds, "what": what, "description": f"{run.algo}: {what}"},
  }


def welch_gradients(
  a: RunData, b: RunData, metric: str, network: str, layer: str, measure: str = "average"
) -> dict:
  """Welch's two-sided t-test on one layer's gradient size (`gradient_size` by `measure`)
  over the logged steps both runs have, one value per seed, unpaired: the statistic is
  negative when `a`'s gradients are the smaller (or vary less). Returns the keys of
  `welch_early`, with the geometric means for `mean` and both runs' `values`."""
  _same_task(a, b)
  common = np.intersect1d(a.log_steps, b.log_steps)
  x, y = (gradient_size(r, metric, network, layer, common, measure) for r in (a, b))
  welch = _welch(np.array(x["values"]), np.array(y["values"]), (a.algo, b.algo))
  return {
    "test": "Welch's t-test (scipy.stats.ttest_ind, equal_var=False), two-sided, on logs",
    **welch,
    "mean": [x["geometric_mean"], y["geometric_mean"]],
    "values": [x["values"], y["values"]],
    "samples": _unpaired(a, b, [x["samples"], y["samples"]]),
  }


def gradient_decline(run: RunData, metric: str, network: str, layer: str) -> dict:
  """Whether one layer's gradients fall as training progresses, in one run (the paper's
  Section 4: the norms "decrease as training progresses"): each seed's Spearman rank
  correlation (`scipy.stats.spearmanr`) of the log of the layer's `metric` (a critic
  layer's: the mean of the critics' logs, step by step) with the step, over its logged
  steps after learning starts, and the one-sample t-test (`scipy.stats.ttest_1samp`,
  two-sided) of those correlations against 0: negative where they fall. A trend over the
  whole run, with no window to choose; the layer's geometric mean over the first and the
  last tenth of those steps are given beside it.

  Returns:
    A dict: test, statistic, pvalue, df, note (why not tested, or None), rho (per seed),
    mean_rho, ends (the first and last tenth's geometric means; NaN where a seed or critic
    has no value in one), values ([rho]), described (those in words) and samples (runs,
    description); a seed whose values do not change counts as rho 0. The one-line
    ValueErrors of `gradient_size`; `TooFewValues` where a seed has fewer than 3 such steps.
  """
  names, logged, kept = _layer_logs(run, metric, network, layer)
  logs = np.log(logged).mean(axis=0)  # (seeds, steps): NaN where a critic has none
  rho = []
  for s, row in enumerate(logs):
    ok = np.isfinite(row)
    where = f"{run.origin(run.seeds[s])}: seed {run.seeds[s]}"
    if ok.sum() < 3:
      raise TooFewValues(f"{where} has fewer than 3 finite values of {names[0]}")
    flat = np.ptp(row[ok]) == 0  # no trend: rho 0 (spearmanr's would be NaN)
    rho.append(0.0 if flat else float(stats.spearmanr(kept[ok], row[ok]).statistic))
  x = np.array(rho)
  if x.size < 2 or np.ptp(x) <= 1e-12 * np.abs(x).max():  # equal to rounding
    why = "the test needs 2 or more seeds" if x.size < 2 else f"every seed's rho is {x[0]:.3g}"
    t = {"statistic": None, "pvalue": None, "df": None, "note": f"not tested: {why}"}
  else:
    result = stats.ttest_1samp(x, 0.0)
    t = {"statistic": float(result.statistic), "pvalue": float(result.pvalue)}
    t |= {"df": float(result.df), "note": None}
  learning = kept[np.isfinite(logs).any(axis=0)]
  k = min(math.ceil(0.1 * len(learning)), len(learning) // 2)
  ends = []
  for part in (learning[:k], learning[-k:]):
    try:
      ends.append(gradient_size(run, metric, network, layer, part)["geometric_mean"])
    except TooFewValues:  # a seed or critic with no value in this tenth: n/a
      ends.append(float("nan"))
  ends_text = ["n/a" if np.isnan(e) else f"{e:.3g}" for e in ends]
  seeds, size = run.seeds.tolist(), GRADIENT_METRICS[metric]
  what = (
    f"each seed's Spearman rank correlation of the log {size} of the gradient of the "
    f"{_where(network, layer, names)} with the step, over its logged steps after learning "
    f"starts ({_span(learning.tolist())}), each of {len(seeds)} seeds: {len(seeds)} values"
  )
  return {
    "test": "one-sample t-test (scipy.stats.ttest_1samp), two-sided, of Spearman's rho "
    "(scipy.stats.spearmanr) against 0",
    **t,
    "rho": rho,
    "mean_rho": float(x.mean()),
    "ends": ends,
    "values": [rho],
    "described": f"rho {x.mean():+.2f} (mean over seeds); the {size} {ends_text[0]} over the "
    f"first tenth of those steps, {ends_text[1]} over the last (geometric means over seeds)",
    "samples": {
      "paired": False,
      "runs": [{"steps": learning.tolist(), "seeds": seeds, "what": what}],
      "description": f"{run.algo}: {what}",
    },
  }


def _what(steps: list, seeds: int, samples: str, n: int) -> str:
  """The sample of `describe_samples` in words, without the algorithm."""
  if len(steps) == 1:
    what = f"the last evaluation ({_span(steps)}) of each of {seeds} seeds"
  elif samples == "per_seed":
    what = (
      f"the mean of the last {len(steps)} evaluations ({_span(steps)}) of each of {seeds} seeds"
    )
  else:
    what = f"the last {len(steps)} evaluations ({_span(steps)}) of each of {seeds} seeds, pooled"
  return f"{what}: {n} values"


def describe_samples(run: RunData, window: int = 1, samples: str = "per_seed") -> dict:
  """Which evaluations of `run` make its final-performance sample.

  Args:
    run: the run.
    window: how many of each seed's last evaluations are used.
    samples: "per_seed" (one value per seed: the mean of its last `window` evaluations)
      or "pooled" (each of those evaluations is a value: S * window values).

  Returns:
    A dict: algo, env, selection, window, steps (the evaluation steps used), seeds, n (the
    number of values) and description (one sentence).
  """
  _check_selection(run, window, samples)
  steps = run.eval_steps[-window:].tolist()
  seeds = run.seeds.tolist()
  n = len(seeds) * (window if samples == "pooled" else 1)
  return {
    "algo": run.algo,
    "env": run.env,
    "selection": samples,
    "window": window,
    "steps": steps,
    "seeds": seeds,
    "n": n,
    "description": f"{run.algo}: {_what(steps, len(seeds), samples, n)}",
  }


def _pair_samples(a: RunData, b: RunData, window: int, samples: str, paired: bool) -> dict:
  """The samples of a two-run test on final performance."""
  runs = [describe_samples(a, window, samples), describe_samples(b, window, samples)]
  what = [_what(r["steps"], len(r["seeds"]), samples, r["n"]) for r in runs]
  how = "paired by seed" if paired else "unpaired"
  return {"paired": paired, "runs": runs, "description": f"{_both(a, b, *what, runs)}; {how}"}


def _both(a: RunData, b: RunData, what_a: str, what_b: str, runs: list) -> str:
  """'sac and snac each: ...' where both samples are alike, else each run's description."""
  if what_a == what_b:
    return f"{a.algo} and {b.algo} each: {what_a}"
  return "; ".join(r["description"] for r in runs)


def final_performance(run: RunData, window: int = 1, samples: str = "per_seed") -> dict:
  """Final performance of one run: the values, their mean and standard deviation.

  Args:
    run: the run.
    window: how many of each seed's last evaluations are used (default the last one).
    samples: "per_seed" (the mean of each seed's last `window` evaluations) or "pooled"
      (every one of those evaluations).

  Returns:
    A dict: returns (per seed: a value, or with "pooled" a list of `window` values), seeds,
    mean and std (ddof 0) over the sample's values, n and samples (see
    `describe_samples`).
  """
  values = final_values(run, window, samples)
  per_seed = values[:, 0] if samples == "per_seed" else values
  return {
    "returns": per_seed.tolist(),
    "seeds": run.seeds.tolist(),
    "mean": float(np.mean(values)),
    "std": float(np.std(values)),
    "n": values.size,
    "samples": describe_samples(run, window, samples),
  }


def _constant(*samples: np.ndarray) -> list[int]:
  """The indices of the samples whose values are all equal (variance 0)."""
  return [i for i, x in enumerate(samples) if np.ptp(x) == 0]


def _constant_note(names: tuple[str, ...], constant: list[int]) -> str | None:
  """'variance 0 (all values equal) in sac', or None where no sample is constant."""
  if not constant:
    return None
  return f"variance 0 (all values equal) in {' and '.join(names[i] for i in constant)}"


@contextlib.contextmanager
def _stated(constant: list[int]):
  """Silences SciPy's RuntimeWarnings where the note states a sample of variance 0 (they
  are about it); otherwise lets every warning through."""
  with warnings.catch_warnings():
    if constant:
      warnings.simplefilter("ignore", RuntimeWarning)
    yield


def _welch(x: np.ndarray, y: np.ndarray, names: tuple[str, str]) -> dict:
  """Welch's two-sided t-test of x against y: statistic, pvalue, df, note; None where
  undefined (a sample of fewer than 2 values, or both of variance 0)."""
  if min(x.size, y.size) < 2:
    return {
      "statistic": None,
      "pvalue": None,
      "df": None,
      "note": "not tested: Welch's test needs 2 or more values in each sample",
    }
  constant = _constant(x, y)
  note = _constant_note(names, constant)
  if len(constant) == 2:
    return {"statistic": None, "pvalue": None, "df": None, "note": f"not tested: {note}"}
  with _stated(constant):
    result = stats.ttest_ind(x, y, equal_var=False)
  return {
    "statistic": float(result.statistic),
    "pvalue": float(result.pvalue),
    "df": float(result.df),
    "note": note,
  }


def welch(a: RunData, b: RunData, window: int = 1, samples: str = "per_seed") -> dict:
  """Welch's two-sided t-test on final performance (the paper's Table 1).

  `scipy.stats.ttest_ind(x, y, equal_var=False)` with x the final returns of `a` and y
  those of `b`: the statistic is positive when `a` has the higher mean return.

  Args:
    a: the first run.
    b: the second run, of the same task.
    window: how many of each seed's last evaluations are used (default the last one).
    samples: "per_seed" or "pooled" (see `final_performance`).

  Returns:
    A dict: test, statistic, pvalue, df (each None if a sample has fewer than 2 values or
    both have variance 0), note (None, or which sample has variance 0), mean (of each
    sample) and samples (unpaired).

  Raises:
    ValueError: for runs of different tasks, or a window longer than a run's evaluations.
  """
  _same_task(a, b)
  x, y = final_values(a, window, samples), final_values(b, window, samples)
  return {
    "test": "Welch's t-test (scipy.stats.ttest_ind, equal_var=False), two-sided",
    **_welch(x.ravel(), y.ravel(), (a.algo, b.algo)),
    "mean": [float(np.mean(x)), float(np.mean(y))],
    "samples": _pair_samples(a, b, window, samples, False),
  }


def _check_summary(summary, name: str) -> None:
  """A reported (mean, std, n): finite mean, positive finite std, n of 2 or more."""
  mean, std, n = summary
  if not (math.isfinite(mean) and math.isfinite(std) and std > 0 and _count(n) and n >= 2):
    raise ValueError(
      f"{name} must be a reported (mean, std, n) with a positive std and n >= 2, got {summary}"
    )


def _summaries(first, second, ddof: int) -> tuple:
  """Both reported (mean, std, n), checked, with their stds as ddof 1: a reported std of
  ddof 0 times sqrt(n / (n - 1))."""
  _check_summary(first, "first")
  _check_summary(second, "second")
  if ddof not in (0, 1):
    raise ValueError(f"ddof must be 0 or 1, got {ddof!r}")
  scale = lambda n: math.sqrt(n / (n - 1)) if ddof == 0 else 1.0
  return tuple((mean, std * scale(n), n) for mean, std, n in (first, second))


def welch_from_summary(first, second, ddof: int = 1) -> dict:
  """Welch's two-sided t-test from two samples' reported (mean, std, n), the stds of
  `ddof` (`scipy.stats.ttest_ind_from_stats`, equal_var=False): statistic (t, positive
  when the first mean is higher), pvalue. For claims made of published means ± stds.

  Example:
    >>> r = welch_from_summary((7765.1, 256.42, 5), (5701.4, 1286.0, 5))
    >>> round(r["statistic"], 2), round(r["pvalue"], 4)
    (3.52, 0.0216)
  """
  first, second = _summaries(first, second, ddof)
  result = stats.ttest_ind_from_stats(*first, *second, equal_var=False)
  return {
    "test": f"Welch's t-test from mean, std (ddof {ddof}) and n "
    "(scipy.stats.ttest_ind_from_stats), two-sided",
    "statistic": float(result.statistic),
    "pvalue": float(result.pvalue),
  }


def variance_ratio_from_summary(first, second, ddof: int = 1) -> dict:
  """The F-test of equal variances from two samples' reported (mean, std, n), the stds of
  `ddof`, two-sided and assuming normal samples (the one spread test a reported std
  allows): statistic F, the ratio of the sample variances (ddof 1), on (n1 - 1, n2 - 1)
  degrees of freedom, `scipy.stats.f`; log_ratio, log F, is negative when the first
  spreads less.

  Example:
    >>> r = variance_ratio_from_summary((7765.1, 256.42, 5), (5701.4, 1286.0, 5))
    >>> round(r["statistic"], 4), round(r["pvalue"], 5)
    (0.0398, 0.00855)
  """
  first, second = _summaries(first, second, ddof)
  ratio = (first[1] / second[1]) ** 2
  f = stats.f(first[2] - 1, second[2] - 1)
  return {
    "test": f"F-test of the variance ratio from std (ddof {ddof}) and n (scipy.stats.f), "
    "two-sided, normal",
    "statistic": float(ratio),
    "pvalue": float(min(1.0, 2 * min(f.cdf(ratio), f.sf(ratio)))),
    "log_ratio": float(np.log(ratio)),
  }


def _planned(n) -> None:
  """A one-line ValueError for a planned sample size below 2."""
  if not _count(n) or n < 2:
    raise ValueError(f"n must be an integer of 2 or more, got {n!r}")


def _tails(above: float, below: float, sign: int) -> float:
  """The power counted in `sign`'s direction: +1 above, -1 below, 0 both."""
  if sign not in (1, -1, 0):
    raise ValueError(f"sign must be +1, -1 or 0, got {sign!r}")
  return float({1: above, -1: below, 0: above + below}[sign])


def welch_power(first, second, n: int, sign: int = 0, alpha: float = 0.05, ddof: int = 1):
  """The chance that Welch's two-sided test at level `alpha`, with `n` values per sample,
  is significant (with `sign` +1 or -1: significant with the first mean higher, or
  lower, as `verdict` confirms a claim of that sign; 0: either way), were the two
  populations normal with the reported (mean, std, n) as their truth: the noncentral t's
  mass beyond the critical values on Welch-Satterthwaite's degrees of freedom
  (`scipy.stats.nct`).

  Example:
    >>> round(welch_power((7765.1, 256.42, 5), (5701.4, 1286.0, 5), 10, sign=+1), 2)
    0.99
  """
  _check_alpha(alpha)
  _planned(n)
  (m1, s1, _), (m2, s2, _) = _summaries(first, second, ddof)
  v1, v2 = s1**2 / n, s2**2 / n
  df = (v1 + v2) ** 2 / ((v1**2 + v2**2) / (n - 1))
  ncp, critical = (m1 - m2) / math.sqrt(v1 + v2), stats.t.isf(alpha / 2, df)
  return _tails(stats.nct.sf(critical, df, ncp), stats.nct.cdf(-critical, df, ncp), sign)


def brown_forsythe_power(
  first,
  second,
  n: int,
  sign: int = 0,
  alpha: float = 0.05,
  ddof: int = 1,
  trials: int = 20_000,
  seed: int = 0,
) -> float:
  """The chance that the Brown-Forsythe test (`seed_spread`'s primary test), with `n`
  values per sample, is significant at `alpha` (`sign` -1: with the first's mean absolute
  deviation from its median the smaller, +1 the larger, 0 either way), were the two
  populations normal with the reported (mean, std, n) as their truth: the share of
  `trials` simulated pairs of samples (NumPy's generator of `seed`) in which it is, by
  `scipy.stats.f_oneway` on each sample's absolute deviations from its median.

  Example:
    >>> round(brown_forsythe_power((7765.1, 256.42, 5), (5701.4, 1286.0, 5), 10, -1), 2)
    0.9
  """
  _check_alpha(alpha)
  _planned(n)
  _check_resampling(seed, trials, "trials")
  (m1, s1, _), (m2, s2, _) = _summaries(first, second, ddof)
  rng = np.random.default_rng(seed)
  deviations = []
  for mean, std in ((m1, s1), (m2, s2)):
    x = rng.normal(mean, std, size=(trials, n))
    deviations.append(np.abs(x - np.median(x, axis=1, keepdims=True)))
  significant = stats.f_oneway(*deviations, axis=1).pvalue < alpha
  first_less = deviations[0].mean(axis=1) < deviations[1].mean(axis=1)
  return _tails(np.mean(significant & ~first_less), np.mean(significant & first_less), sign)


def common_steps(a: RunData, b: RunData) -> np.ndarray:
  """The evaluation steps that two runs share.

  Args:
    a: a run.
    b: another run.

  Returns:
    The steps in both `a.eval_steps` and `b.eval_steps`, increasing.

  Raises:
    ValueError: (one line) if they share none.
  """
  steps = np.intersect1d(a.eval_steps, b.eval_steps)
  if steps.size == 0:
    raise ValueError(f"{a.path} and {b.path} share no evaluation step")
  return steps


def _signed_rank(x: np.ndarray, y: np.ndarray, equal: str) -> dict:
  """`scipy.stats.wilcoxon(x, y)`: statistic, pvalue and note; None where x == y throughout
  (`equal` says so)."""
  if np.all(x == y):
    return {"statistic": None, "pvalue": None, "note": f"not tested: {equal}"}
  result = stats.wilcoxon(x, y)
  return {"statistic": float(result.statistic), "pvalue": float(result.pvalue), "note": None}


_FEW_SEEDS = "not tested: a test of spread needs 2 or more seeds in each run"


def wilcoxon_spread(a: RunData, b: RunData) -> dict:
  """Wilcoxon signed-rank test on the spread across seeds (the paper's Table 1).

  At each evaluation step of both runs, the standard deviation (ddof 0) of the returns
  across each run's seeds; `scipy.stats.wilcoxon(std_a, std_b)` (two-sided) over those
  steps, paired by step. The statistic is SciPy's two-sided one, min(W+, W-), which has
  no sign: `rank_difference`, W+ - W- of std_a - std_b (zero differences dropped, as
  SciPy's default does), is positive where `a` spreads more by the test's own ranks, and
  `mean_std` gives the spreads. Not run for a run of fewer than 2 seeds (its std is 0 at
  every step).

  Args:
    a: the first run.
    b: the second run, of the same task.

  Returns:
    A dict: test, statistic, pvalue, note (None, or why it was not tested; p is then None),
    rank_difference and mean_std (per run, over the steps; both None for fewer than 2 seeds)
    and samples (paired by step: the steps and each run's seeds).

  Raises:
    ValueError: for runs of different tasks or runs that share no evaluation step.
  """
  _same_task(a, b)
  steps = common_steps(a, b)
  spread = [np.std(_finite(r, np.isin(r.eval_steps, steps)), axis=0) for r in (a, b)]
  if min(a.seeds.size, b.seeds.size) < 2:
    w, mean_std, ranks = {"statistic": None, "pvalue": None, "note": _FEW_SEEDS}, None, None
  else:
    w = _signed_rank(spread[0], spread[1], "the two spreads are equal at every step")
    mean_std = [float(np.mean(s)) for s in spread]
    d = spread[0] - spread[1]
    d = d[d != 0]
    ranks = float(np.sum(np.sign(d) * stats.rankdata(np.abs(d))))
  samples = {
    "paired": True,
    "paired_by": "step",
    "steps": steps.tolist(),
    "n": steps.size,
    "seeds": {"first": a.seeds.tolist(), "second": b.seeds.tolist()},
    "description": f"the std (ddof 0) across seeds of {a.algo} ({a.seeds.size} "
    f"seeds) and of {b.algo} ({b.seeds.size} seeds) at each of "
    f"{steps.size} common evaluation steps ({_span(steps)}), "
    f"paired by step",
  }
  return {
    "test": "Wilcoxon signed-rank test (scipy.stats.wilcoxon) on the spread across "
    "seeds, two-sided",
    **w,
    "rank_difference": ranks,
    "mean_std": mean_std,
    "samples": samples,
  }


def holm(pvalues) -> np.ndarray:
  """Holm's step-down adjusted p-values (SciPy has Benjamini-Hochberg only).

  The i-th smallest of m p-values becomes max over j <= i of min(1, (m - j + 1) p_(j)), so
  rejecting where the adjusted p < alpha controls the chance of any false rejection at alpha,
  whatever the dependence between the tests.

  Args:
    pvalues: (m,) p-values.

  Returns:
    (m,) the adjusted p-values, in the order of `pvalues`.

  Example:
    >>> holm([0.01, 0.04, 0.03]).round(3).tolist()
    [0.03, 0.06, 0.06]

  References:
    Holm, 1979, A simple sequentially rejective multiple test procedure.
  """
  p = np.asarray(pvalues, dtype=float)
  order = np.argsort(p, kind="stable")
  scaled = (p.size - np.arange(p.size)) * p[order]
  adjusted = np.empty_like(p)
  adjusted[order] = np.minimum(1.0, np.maximum.accumulate(scaled))
  return adjusted


def curve_tests(a: RunData, b: RunData, alpha: float = 0.05) -> dict:
  """The learning curves compared step by step: Welch's test at each common evaluation step.

  At each step both runs evaluated, `scipy.stats.ttest_ind(x, y, equal_var=False)` on the
  seeds' returns there (one value per seed; the statistic > 0 when `a` is higher). The
  p-values of the steps tested are corrected for their number two ways: Holm (`holm`; the
  chance of any false step at most alpha) and Benjamini-Hochberg
  (`scipy.stats.false_discovery_control`, method "bh"; the expected share of false steps
  among those found at most alpha, for independent or positively dependent tests). A step
  where the test is undefined (both samples of variance 0, or fewer than 2 seeds) has
  None and is not counted.

  Args:
    a: the first run.
    b: the second run, of the same task.
    alpha: the significance level of the corrected p-values.

  Returns:
    A dict: test, steps, difference (mean return of `a` minus that of `b`, per step),
    statistic, pvalue, holm and bh (adjusted p-values), m (the steps tested), alpha,
    significant ({"holm": steps, "bh": steps}), untested (the steps not tested and why),
    noted (the steps tested with a note: one sample of variance 0) and samples.

  Raises:
    ValueError: for runs of different tasks or runs that share no evaluation step.
  """
  _check_alpha(alpha)
  _same_task(a, b)
  steps = common_steps(a, b)
  x, y = (_finite(r, np.isin(r.eval_steps, steps)) for r in (a, b))
  tests = [_welch(x[:, j], y[:, j], (a.algo, b.algo)) for j in range(steps.size)]
  tested = [j for j, t in enumerate(tests) if t["pvalue"] is not None]
  p = np.array([tests[j]["pvalue"] for j in tested])
  adjusted = (
    {"holm": holm(p), "bh": stats.false_discovery_control(p, method="bh")} if tested else {}
  )
  corrected = {m: [None] * steps.size for m in ("holm", "bh")}
  for m, values in adjusted.items():
    for j, v in zip(tested, values):
      corrected[m][j] = float(v)
  return {
    "test": "Welch's t-test (scipy.stats.ttest_ind, equal_var=False), two-sided, at each "
    "common evaluation step; p-values adjusted by Holm and by Benjamini-Hochberg "
    "(scipy.stats.false_discovery_control) over the steps tested",
    "steps": steps.tolist(),
    "difference": (x.mean(axis=0) - y.mean(axis=0)).tolist(),
    "statistic": [t["statistic"] for t in tests],
    "pvalue": [t["pvalue"] for t in tests],
    **corrected,
    "m": len(tested),
    "alpha": alpha,
    "significant": {
      m: [int(t) for t, v in zip(steps, corrected[m]) if v is not None and v < alpha]
      for m in corrected
    },
    "untested": [
      {"step": int(t), "note": tests[j]["note"]}
      for j, t in enumerate(steps)
      if tests[j]["pvalue"] is None
    ],
    "noted": [
      {"step": int(t), "note": tests[j]["note"]}
      for j, t in enumerate(steps)
      if tests[j]["pvalue"] is not None and tests[j]["note"]
    ],
    "samples": {
      "paired": False,
      "steps": steps.tolist(),
      "seeds": {"first": a.seeds.tolist(), "second": b.seeds.tolist()},
      "description": f"at each of {steps.size} common evaluation steps ({_span(steps)}) the "
      f"return of each of {a.seeds.size} seeds of {a.algo} against each of "
      f"{b.seeds.size} seeds of {b.algo}, unpaired",
    },
  }


def _log_variance_ratio(u, v, axis=-1):
  """log(var(u) / var(v)), ddof 1; infinite where a permuted sample of ties has variance 0."""
  with np.errstate(divide="ignore", invalid="ignore"):
    return np.log(np.var(u, axis=axis, ddof=1)) - np.log(np.var(v, axis=axis, ddof=1))


def seed_spread(
  a: RunData, b: RunData, window: int = 1, seed: int = 0, n_resamples: int = 9999
) -> dict:
  """Tests of the spread across seeds on one final-performance value per seed.

  x and y are each seed's final performance (the mean of its last `window` evaluations),
  one value per seed, so no two values of a sample come from one seed's correlated
  evaluations. Two tests, both two-sided and unpaired:

  - Brown-Forsythe (the primary one): `scipy.stats.levene(x, y, center="median")`, a
    one-way ANOVA of |x - median(x)| against |y - median(y)|; robust to non-normal returns
    and a standard, deterministic test. Its sign is that of `difference`, the mean
    absolute deviation from the median of `a` minus that of `b`.
  - A permutation test (`scipy.stats.permutation_test`, independent samples, `n_resamples`
    permutations or, where fewer exist, all of them: 252 for 5 seeds against 5) of
    log(var(x) / var(y)) (ddof 1) on each sample minus its own median, so that a difference
    of means is not taken for one of spread. It checks Brown-Forsythe's F approximation.

  Args:
    a: the first run.
    b: the second run, of the same task.
    window: how many of each seed's last evaluations are averaged (default the last one).
    seed: seed of the permutations' generator.
    n_resamples: the most permutations drawn.

  Returns:
    A dict: primary ("brown_forsythe"), brown_forsythe (test, statistic, pvalue, note,
    difference, mean_abs_deviation per run; None for fewer than 2 seeds), permutation
    (test, statistic: the log variance ratio, pvalue, permutations, note; each test's note
    says why it was not run, the permutation test's also where too few permutations exist
    for p < 0.05), variance (var(x) and
    var(y), ddof 1; None for fewer than 2 seeds), variance_ratio (var(x) / var(y); None
    where var(y) is 0), less_spread (the algorithm with the smaller variance, None if
    equal), note (both tests' notes, or None) and samples (unpaired).

  Raises:
    ValueError: for runs of different tasks.
  """
  _same_task(a, b)
  _check_resampling(seed, n_resamples)
  x, y = final_values(a, window)[:, 0], final_values(b, window)[:, 0]
  spread = _spread(x, y, (a.algo, b.algo), seed, n_resamples)
  return spread | {"samples": _pair_samples(a, b, window, "per_seed", False)}


def early_spread(a: RunData, b: RunData, steps: int, seed: int = 0, n_resamples: int = 9999):
  """`seed_spread`'s tests on early performance (`early_performance` up to `steps`), one
  value per seed, for a claim of a steadier start: the keys of `seed_spread`; each test's
  note and the whole's also say where a run ends before `steps`."""
  _same_task(a, b)
  _check_resampling(seed, n_resamples)
  early = early_performance(a, steps), early_performance(b, steps)
  x, y = (np.array(e["returns"]) for e in early)
  spread = _spread(x, y, (a.algo, b.algo), seed, n_resamples)
  ends = (early[0]["note"], early[1]["note"])
  joined = lambda note: "; ".join(dict.fromkeys(filter(None, (*ends, note)))) or None
  for test in ("brown_forsythe", "permutation"):
    spread[test]["note"] = joined(spread[test]["note"])
  samples = _unpaired(a, b, [e["samples"] for e in early])
  return spread | {"note": joined(spread["note"]), "samples": samples}


def _spread(x: np.ndarray, y: np.ndarray, names: tuple, seed: int, n_resamples: int) -> dict:
  """`seed_spread`'s tests of one value per seed, x against y, but its samples."""
  constant = _constant(x, y)
  note = None
  bf = {"statistic": None, "pvalue": None, "note": None}
  perm = {"statistic": None, "pvalue": None, "permutations": None, "note": None}
  var, ratio, less, mad = None, None, None, None
  if min(x.size, y.size) < 2:
    note = bf["note"] = perm["note"] = _FEW_SEEDS
  else:
    dev = [v - np.median(v) for v in (x, y)]
    mad = [float(np.mean(np.abs(d))) for d in dev]
    var = [float(np.var(v, ddof=1)) for v in (x, y)]
    less = None if var[0] == var[1] else names[int(var[1] < var[0])]
    ratio = var[0] / var[1] if var[1] else None
    notes = []
    if constant:
      perm["note"] = f"{_constant_note(names, constant)}: the permutation test not run"
      notes.append(perm["note"])
    else:
      result = stats.permutation_test(
        dev,
        _log_variance_ratio,
        permutation_type="independent",
        vectorized=True,
        n_resamples=n_resamples,
        alternative="two-sided",
        rng=np.random.default_rng(seed),
      )
      count = int(np.size(result.null_distribution))
      floor = 2 / count  # the observed split alone at one end, two-sided
      perm = {
        "statistic": float(result.statistic),
        "pvalue": float(result.pvalue),
        "permutations": count,
        "note": None
        if count == n_resamples or floor < 0.05
        else f"with {x.size} seeds against {y.size} there are {count} permutations, so p "
        f"cannot go below {floor:.2g}",
      }
      notes += [perm["note"]] if perm["note"] else []
    if all(_equally_far(v) for v in (x, y)):  # levene would divide by 0 (or by rounding)
      bf["note"] = "Brown-Forsythe not run: in each run every seed is equally far from the median"
      notes.append(bf["note"])
    else:
      with _stated(constant):
        result = stats.levene(x, y, center="median")
      bf = {"statistic": float(result.statistic), "pvalue": float(result.pvalue), "note": None}
    note = "; ".join(notes) or None
  return {
    "primary": "brown_forsythe",
    "brown_forsythe": {
      "test": "Brown-Forsythe test (scipy.stats.levene, center='median'), two-sided",
      **bf,
      "difference": None if mad is None else mad[0] - mad[1],
      "mean_abs_deviation": mad,
    },
    "permutation": {
      "test": "permutation test (scipy.stats.permutation_test, independent) of "
      "log(var(first) / var(second)), ddof 1, on each run's values minus their median, "
      f"two-sided, rng seed {seed}",
      **perm,
    },
    "variance": var,
    "variance_ratio": ratio,
    "less_spread": less,
    "note": note,
  }


def _equally_far(values: np.ndarray) -> bool:
  """Whether every value is as far from the values' median as the others, to float
  rounding (always so for two values, whose distances rounding may leave a few ulps
  apart): Brown-Forsythe's within-run spread is then 0."""
  distance = np.abs(values - np.median(values))
  return np.ptp(distance) <= 8 * np.finfo(float).eps * np.max(np.abs(values))


VERDICTS = ("confirmed", "not confirmed", "opposite")


def verdict(pvalue: float | None, statistic: float | None, expected_sign: int, alpha=0.05) -> str:
  """A claim's verdict from its test: the words of `VERDICTS`.

  Args:
    pvalue: the test's two-sided p-value; None where it could not be computed.
    statistic: a signed statistic (or difference) whose sign gives the direction found.
    expected_sign: +1 or -1, the sign the claim predicts.
    alpha: the significance level.

  Returns:
    "confirmed" (p < alpha in the claim's direction), "opposite" (p < alpha the other way)
    or "not confirmed" (p >= alpha, no p-value or no direction).

  Example:
    >>> verdict(0.01, -2.0, expected_sign=-1), verdict(0.36, 1.0, 1), verdict(0.01, 2.0, -1)
    ('confirmed', 'not confirmed', 'opposite')
  """
  if expected_sign not in (1, -1):
    raise ValueError(f"expected_sign must be +1 or -1, got {expected_sign}")
  _check_alpha(alpha)
  if pvalue is None or not pvalue < alpha or not statistic:
    return "not confirmed"
  return "confirmed" if np.sign(statistic) == expected_sign else "opposite"


def paired(a: RunData, b: RunData, window: int = 1) -> dict:
  """Paired tests across seeds on final performance: t-test and signed-rank test.

  Seed s of `a` is paired with seed s of `b` (one program gives them the same environment
  keys and warm-up data). Each seed's final performance is the mean of its last `window`
  evaluations. `scipy.stats.ttest_rel(x, y)` (statistic > 0 when `a` does better) and
  `scipy.stats.wilcoxon(x, y)`, both two-sided. With n pairs the exact two-sided
  signed-rank test cannot give p below 2 / 2**n (0.0625 for 5 seeds, 0.00195 for 10).

  Args:
    a: the first run.
    b: the second run, of the same task and with the same seed numbers.
    window: how many of each seed's last evaluations are averaged (default the last one).

  Returns:
    A dict: ttest_rel and wilcoxon (each with statistic and pvalue), min_pvalue (the
    signed-rank test's smallest possible p-value for these n pairs), note and samples.

  Raises:
    ValueError: for runs of different tasks or with different seed numbers.
  """
  _same_task(a, b)
  if not np.array_equal(a.seeds, b.seeds):
    raise ValueError(
      f"paired tests need the same seeds: {a.path} has {a.seeds.tolist()}, "
      f"{b.path} has {b.seeds.tolist()}"
    )
  x, y = final_values(a, window)[:, 0], final_values(b, window)[:, 0]
  n = x.size
  if n < 2:
    t = w = {
      "statistic": None,
      "pvalue": None,
      "note": "not tested: a paired test needs 2 or more seeds",
    }
  else:
    w = _signed_rank(x, y, "every pair is equal")
    if np.ptp(x - y) == 0:
      t = {"statistic": None, "pvalue": None, "note": "not tested: the differences are all equal"}
    else:
      result = stats.ttest_rel(x, y)
      t = {"statistic": float(result.statistic), "pvalue": float(result.pvalue), "note": None}
  min_p = 2 / 2**n
  return {
    "ttest_rel": {
      "test": "paired t-test (scipy.stats.ttest_rel), two-sided",
      **t,
    },
    "wilcoxon": {
      "test": "Wilcoxon signed-rank test (scipy.stats.wilcoxon) paired by seed, two-sided",
      **w,
    },
    "min_pvalue": min_p,
    "note": f"with {n} seeds the exact two-sided signed-rank test cannot give p below "
    f"2/2**{n} = {min_p:.4g}",
    "samples": _pair_samples(a, b, window, "per_seed", True),
  }


def _seed_bootstrap(values: list[np.ndarray], statistic, seed: int, n_resamples: int):
  """Bootstrap CI and how it was made: `scipy.stats.bootstrap` resampling the rows (seeds)
  of each (S, k) array; no CI (None) where a run has one seed."""
  _check_resampling(seed, n_resamples)
  how = (
    f"scipy.stats.bootstrap, percentile, {n_resamples} resamples of the seeds"
    + (" of each run independently" if len(values) > 1 else "")
    + f", rng seed {seed}"
  )
  if min(len(v) for v in values) < 2:
    return None, "no confidence interval: a bootstrap over seeds needs 2 or more seeds"

  def on_rows(*rows, axis=-1):
    del axis  # the index arrays' last axis is the resampled one
    return statistic(*(v[i].reshape(*i.shape[:-1], -1) for v, i in zip(values, rows)))

  rows = tuple(np.arange(len(v)) for v in values)
  ci = stats.bootstrap(
    rows,
    on_rows,
    vectorized=True,
    n_resamples=n_resamples,
    confidence_level=_CONFIDENCE,
    method="percentile",
    rng=np.random.default_rng(seed),
  ).confidence_interval
  return [float(ci.low), float(ci.high)], how


def iqm(
  run: RunData, window: int = 1, samples: str = "per_seed", seed: int = 0, n_resamples: int = 9999
) -> dict:
  """Interquartile mean of final performance with a 95% bootstrap confidence interval.

  The IQM is `scipy.stats.trim_mean(x, 0.25)` (rliable's aggregate; Agarwal et al., 2021).
  rliable's CI is a stratified bootstrap over runs and tasks; for one task it reduces to
  resampling seeds, so `scipy.stats.bootstrap` (percentile method, fixed seed) resamples
  the seeds, with all of a seed's values when `samples="pooled"`, instead of adding
  rliable as a dependency.

  Args:
    run: the run.
    window: how many of each seed's last evaluations are used (default the last one).
    samples: "per_seed" or "pooled" (see `final_performance`).
    seed: seed of the bootstrap's generator.
    n_resamples: bootstrap resamples.

  Returns:
    A dict: iqm, ci ([low, high]; None for a run of one seed), confidence, bootstrap (how
    it resampled) and samples.
  """
  values = final_values(run, window, samples)
  ci, how = _seed_bootstrap(
    [values], lambda x: stats.trim_mean(x, 0.25, axis=-1), seed, n_resamples
  )
  return {
    "iqm": float(stats.trim_mean(values.ravel(), 0.25)),
    "ci": ci,
    "confidence": _CONFIDENCE,
    "bootstrap": how,
    "samples": describe_samples(run, window, samples),
  }


def probability_of_improvement(
  a: RunData,
  b: RunData,
  window: int = 1,
  samples: str = "per_seed",
  seed: int = 0,
  n_resamples: int = 9999,
) -> dict:
  """P(X > Y) for X a final return of `a` and Y one of `b`, with a 95% bootstrap CI.

  rliable's definition (Agarwal et al., 2021): the Mann-Whitney U statistic of x against y
  over n*m (ties count one half), from `scipy.stats.mannwhitneyu`. The CI resamples the
  seeds of each run independently with `scipy.stats.bootstrap` (percentile method, fixed
  seed): rliable's stratified bootstrap reduces to that for one task.

  Args:
    a: the first run.
    b: the second run, of the same task.
    window: how many of each seed's last evaluations are used (default the last one).
    samples: "per_seed" or "pooled" (see `final_performance`).
    seed: seed of the bootstrap's generator.
    n_resamples: bootstrap resamples.

  Returns:
    A dict: probability, ci ([low, high]; None if a run has one seed), confidence,
    bootstrap and samples (unpaired).

  Raises:
    ValueError: for runs of different tasks.
  """
  _same_task(a, b)
  x, y = final_values(a, window, samples), final_values(b, window, samples)

  def poi(u, v):
    return stats.mannwhitneyu(u, v, axis=-1).statistic / (u.shape[-1] * v.shape[-1])

  ci, how = _seed_bootstrap([x, y], poi, seed, n_resamples)
  return {
    "probability": float(poi(x.ravel(), y.ravel())),
    "ci": ci,
    "confidence": _CONFIDENCE,
    "bootstrap": how,
    "samples": _pair_samples(a, b, window, samples, False),
  }
