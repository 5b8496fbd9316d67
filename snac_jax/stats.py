"""Statistics over runs (SciPy underneath); every result says which samples it used.

Final performance is taken from each seed's evaluations: by default its last evaluation;
with `window=K` the mean of its last K evaluations (one value per seed), or with
`samples="pooled"` every one of those K evaluations (S*K values). Seed s of every algorithm
of one program shares its environment keys and warm-up data with seed s of the others, so
`paired` tests pair final performance by seed number. Pairwise functions take two runs of
one task; a test's statistic is positive when the first run does better (higher return).
"""

import numpy as np
from scipy import stats

from snac_jax.results import RunData

SELECTIONS = ("per_seed", "pooled")
_CONFIDENCE = 0.95


def _span(steps) -> str:
  """'step 1000' or 'steps 600-1000'."""
  steps = list(steps)
  return f"step {steps[0]}" if len(steps) == 1 else f"steps {steps[0]}-{steps[-1]}"


def _check_selection(run: RunData, window: int, samples: str) -> None:
  """A one-line ValueError for a window the run cannot fill or an unknown selection."""
  if samples not in SELECTIONS:
    raise ValueError(f"samples must be one of {', '.join(SELECTIONS)}, got {samples!r}")
  if not 1 <= window <= len(run.eval_steps):
    raise ValueError(f"window {window} needs 1 to {len(run.eval_steps)} evaluations of {run.path}")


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
  last = run.eval_return[:, -window:]
  return last if samples == "pooled" else last.mean(axis=1, keepdims=True)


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
  text = (
    f"{a.algo} and {b.algo} each: {what[0]}"
    if what[0] == what[1]
    else "; ".join(r["description"] for r in runs)
  )
  how = "paired by seed" if paired else "unpaired"
  return {"paired": paired, "runs": runs, "description": f"{text}; {how}"}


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
    A dict: test, statistic, pvalue, df and samples (unpaired).

  Raises:
    ValueError: for runs of different tasks, or a window longer than a run's evaluations.
  """
  _same_task(a, b)
  x, y = final_values(a, window, samples), final_values(b, window, samples)
  result = stats.ttest_ind(x.ravel(), y.ravel(), equal_var=False)
  return {
    "test": "Welch's t-test (scipy.stats.ttest_ind, equal_var=False), two-sided",
    "statistic": float(result.statistic),
    "pvalue": float(result.pvalue),
    "df": float(result.df),
    "samples": _pair_samples(a, b, window, samples, False),
  }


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


def wilcoxon_spread(a: RunData, b: RunData) -> dict:
  """Wilcoxon signed-rank test on the spread across seeds (the paper's Table 1).

  At each evaluation step of both runs, the standard deviation (ddof 0) of the returns
  across each run's seeds; `scipy.stats.wilcoxon(std_a, std_b)` (two-sided) over those
  steps, paired by step. The statistic is SciPy's two-sided one, min(W+, W-), which has
  no sign: `mean_std` says which run spreads more.

  Args:
    a: the first run.
    b: the second run, of the same task.

  Returns:
    A dict: test, statistic, pvalue, mean_std (per run, over the steps) and samples
    (paired by step: the steps and each run's seeds).

  Raises:
    ValueError: for runs of different tasks or runs that share no evaluation step.
  """
  _same_task(a, b)
  steps = common_steps(a, b)
  spread = [np.std(r.eval_return[:, np.isin(r.eval_steps, steps)], axis=0) for r in (a, b)]
  result = stats.wilcoxon(spread[0], spread[1])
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
    "statistic": float(result.statistic),
    "pvalue": float(result.pvalue),
    "mean_std": [float(np.mean(s)) for s in spread],
    "samples": samples,
  }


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
  t, w = stats.ttest_rel(x, y), stats.wilcoxon(x, y)
  n = x.size
  min_p = 2 / 2**n
  return {
    "ttest_rel": {
      "test": "paired t-test (scipy.stats.ttest_rel), two-sided",
      "statistic": float(t.statistic),
      "pvalue": float(t.pvalue),
    },
    "wilcoxon": {
      "test": "Wilcoxon signed-rank test (scipy.stats.wilcoxon) paired by seed, two-sided",
      "statistic": float(w.statistic),
      "pvalue": float(w.pvalue),
    },
    "min_pvalue": min_p,
    "note": f"with {n} seeds the exact two-sided signed-rank test cannot give p below "
    f"2/2**{n} = {min_p:.4g}",
    "samples": _pair_samples(a, b, window, "per_seed", True),
  }


def _seed_bootstrap(values: list[np.ndarray], statistic, seed: int, n_resamples: int):
  """Bootstrap CI and how it was made: `scipy.stats.bootstrap` resampling the rows (seeds)
  of each (S, k) array; no CI (None) where a run has one seed."""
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
