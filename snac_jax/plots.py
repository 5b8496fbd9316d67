"""Figures from saved metrics only (matplotlib, Agg): learning curves, gradients, σ, and the
step-by-step comparison of learning curves.

Each function takes loaded runs (`snac_jax.results.RunData`) and returns a
`matplotlib.figure.Figure` drawn by the Agg canvas, not registered with pyplot (so
nothing global changes and nothing waits on a display); `save` writes it as a PNG. A
figure has exactly one axes per panel. An algorithm keeps its colour across panels.
"""

import pathlib
import textwrap
from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import EngFormatter, MaxNLocator

from snac_jax.results import RunData

DPI = 100
_PANEL_SIZE = (3.0, 2.2)  # inches per panel of a layer figure
_CURVE_SIZE = (4.5, 3.2)  # inches per panel of the learning curves
_MIN_WIDTH = 6.5  # inches: room for the title and legend above and below one column
_HEADS = ("mean", "log_std")  # the actor's output heads, after its trunk layers
_CURVE_TEST_COLUMNS = 3  # pairs side by side in curve_tests (Table 2 has nine)
_TITLE_CHARS = 40  # characters of a 9-point title line that fit a panel's 3 inches
_LEGEND_CHAR = 0.075  # inches per character of an 8-point legend entry
_SUPTITLE_CHAR = 0.09  # inches per character of the 10-point figure title
_LEGEND_HANDLE = 0.6  # inches of its marker and padding


# Each preset's colour in every figure, so an algorithm reads the same across studies.
_PRESET_COLOURS = {
  "sac": "C0",
  "snac": "C1",
  "snac_one": "C2",
  "snac_2[-1]": "C3",
  "snac_2[-2]": "C4",
  "snac_2[-3]": "C5",
  "snac_2[-3,-2]": "C6",
  "snac_4": "C7",
  "snac_critic": "C8",
  "snac_actor": "C9",
  "td3": "C0",
  "sn_td3": "C1",
  "ddpg": "C2",
  "sn_ddpg": "C3",
}


def _colours(runs: Sequence[RunData]) -> dict[str, str]:
  """One colour per algorithm: a preset's own (`_PRESET_COLOURS`) where no other algorithm
  of `runs` has it, else the first cycle colour free, in order of first appearance."""
  algos = list(dict.fromkeys(r.algo for r in runs))
  own = [_PRESET_COLOURS.get(a) for a in algos]
  taken = {c for c in own if c is not None and own.count(c) == 1}
  free = (f"C{i}" for i in range(10) if f"C{i}" not in taken)
  colours = {}
  for algo, colour in zip(algos, own):
    colours[algo] = colour if colour in taken else next(free, "0.5")
  return colours


def _label(run: RunData) -> str:
  """'snac (5 seeds)', or the seeds dropped too: 'snac (4 seeds; 1 dropped)'."""
  n = len(run.seeds)
  dropped = f"; {len(run.dropped)} dropped" if run.dropped else ""
  return f"{run.algo} ({n} seed{'s' if n != 1 else ''}{dropped})"


def _tasks(runs: Sequence[RunData]) -> list[str]:
  """The tasks of `runs`, in order of first appearance."""
  return list(dict.fromkeys(r.env for r in runs))


def _one_task(runs: Sequence[RunData]) -> str:
  """The task of `runs`; a one-line ValueError if there are none or several."""
  tasks = _tasks(runs)
  if len(tasks) != 1:
    raise ValueError(f"a figure of layers shows runs of one task, got {tasks or 'no runs'}")
  return tasks[0]


def _hidden_layers(run: RunData, network: str) -> int:
  """The hidden layers of `network` in `run`: its config's, else from the layers it logged
  (a critic's last is its output, the actor's heads come after its trunk)."""
  agent = run.config.get("agent") if isinstance(run.config, dict) else None
  if isinstance(agent, dict) and isinstance(agent.get("hidden_layers"), int):
    return agent["hidden_layers"]
  layers = {k.split("/")[2] for k in run.metrics if k.startswith(f"grad/{network}/")}
  trunk = [int(l.removeprefix("layer")) for l in layers if l not in _HEADS]
  return max(trunk, default=0) - (0 if layers & set(_HEADS) else 1)


def _place(run: RunData, network: str, layer: str) -> tuple:
  """Where `layer` is in its network, alike in networks of any depth: (0,) the input, (1, k)
  the hidden layer k linear layers from the output (k < 0, as `sn_layers` counts: -2 is
  the last hidden), (2,) a critic's output, (3, i) the actor's i-th head."""
  if layer in _HEADS:
    return (3, _HEADS.index(layer))
  i, hidden = int(layer.removeprefix("layer")), _hidden_layers(run, network)
  if i == 0:
    return (0,)
  return (2,) if i == hidden + 1 else (1, i - hidden - 2)


def _place_text(place: tuple, heads: bool) -> str:
  """input, hidden -2, output, mean head (with log_std: SAC's) or output (TD3's one head)."""
  if place[0] == 3:
    return f"{_HEADS[place[1]]} head" if heads else "output"
  return ("input", f"hidden {place[-1]}", "output")[place[0]]


def _network_order(network: str) -> tuple:
  """Critics first (the paper's Figures 1 and 2 put them left), then the actor."""
  return (network == "actor", network)


def _panels(runs: Sequence[RunData], family: str, stat: str | None = None) -> dict:
  """The per-layer panels of `runs`, in order: (network, place) -> {algo: metric name}.

  A panel holds one layer of each run at the same place in its network (`_place`): the
  input, the hidden layer that many layers from the output, the output or a head, so runs
  of different depths line up."""
  panels = {}
  for r in runs:
    for k in r.metrics:
      if k.startswith(f"{family}/") and (stat is None or k.endswith(f"/{stat}")):
        network, layer = k.split("/")[1:3]
        panels.setdefault((network, _place(r, network, layer)), {})[r.algo] = k
  return dict(sorted(panels.items(), key=lambda p: (_network_order(p[0][0]), p[0][1])))


def layer_metrics(runs: Sequence[RunData], family: str, stat: str | None = None) -> list[str]:
  """The per-layer metrics of `runs`, in panel order.

  Args:
    runs: loaded runs.
    family: "grad" (`grad/<network>/<layer>/<stat>`) or "sigma" (`sigma/<network>/<layer>`).
    stat: for "grad", "mean" or "norm".

  Returns:
    The metric names that any run logged, grouped by network (critics, then the actor)
    and ordered by the layer's place (input first; the actor's mean and log_std heads last).
  """
  panels = _panels(runs, family, stat)
  return list(dict.fromkeys(k for names in panels.values() for k in names.values()))


def _title(network: str, place: tuple, names: dict, runs: Sequence[RunData]) -> str:
  """'critic0 layer2 (output)': the network, its layer and the layer's place; where runs
  of different depths share the panel, the place, then which layer it is of which
  algorithms ('layer1 of sac, snac; layer2 of snac_2[-1]'), wrapped to the panel."""
  heads = any(k.startswith(f"grad/{network}/log_std/") for r in runs for k in r.metrics)
  where = _place_text(place, heads)
  layers = {algo: k.split("/")[2] for algo, k in names.items()}
  if len(set(layers.values())) == 1:
    return f"{network} {next(iter(layers.values()))} ({where})"
  by_layer = {}
  for algo, layer in layers.items():
    by_layer.setdefault(layer, []).append(algo)
  lines = []  # whole groups to a line where they fit
  for group in (f"{layer} of {', '.join(algos)}" for layer, algos in by_layer.items()):
    if lines and len(lines[-1]) + 2 + len(group) <= _TITLE_CHARS:
      lines[-1] += f"; {group}"
    else:
      lines += textwrap.wrap(group, _TITLE_CHARS)
  return "\n".join([f"{network} {where}", *lines])


def _figure(rows: int, cols: int, size: tuple[float, float] = _PANEL_SIZE) -> Figure:
  """A figure of rows x cols panels of `size` inches (and the legend) on the Agg canvas."""
  fig = Figure(
    figsize=(max(size[0] * cols, _MIN_WIDTH), size[1] * rows + 0.6), dpi=DPI, layout="constrained"
  )
  FigureCanvasAgg(fig)
  return fig


def _layer_grid(panels: list[tuple]) -> tuple[Figure, list]:
  """One row per network, one panel per layer; the axes in the order of `panels`, each
  (network, place)."""
  networks = list(dict.fromkeys(network for network, _ in panels))
  per_row = [[p for p in panels if p[0] == n] for n in networks]
  cols = max(len(r) for r in per_row)
  fig = _figure(len(networks), cols)
  grid = fig.add_gridspec(len(networks), cols)
  axes = [fig.add_subplot(grid[i, j]) for i, row in enumerate(per_row) for j in range(len(row))]
  return fig, axes


def _mean_std_band(ax, steps: np.ndarray, values: np.ndarray, colour: str, label: str):
  """Mean ± one std (ddof 0) over seeds, at the steps where every seed has a value (a
  metric only some seeds logged at a step is not averaged over the others)."""
  logged = np.isfinite(values).all(axis=0)
  steps, values = steps[logged], values[:, logged]
  mean, std = values.mean(axis=0), values.std(axis=0)
  ax.plot(steps, mean, color=colour, label=label, lw=1.2)
  ax.fill_between(steps, mean - std, mean + std, color=colour, alpha=0.25, lw=0)


def _finish(fig: Figure, axes: list, suptitle: str, ncols: int | None = None) -> Figure:
  """Axis labels, short step ticks, one legend for the figure (in `ncols` columns, default
  one row), and the title, wrapped to the figure's width."""
  for ax in axes:
    ax.set_xlabel("environment steps", fontsize=8)
    # Short step labels ("250k", "1M"), few enough not to run together in a narrow panel.
    ax.xaxis.set_major_locator(MaxNLocator(nbins=4, steps=[1, 2, 2.5, 5, 10]))
    ax.xaxis.set_major_formatter(EngFormatter(sep=""))
    ax.tick_params(labelsize=7)
    ax.yaxis.get_offset_text().set_fontsize(7)
  handles, labels = axes[0].get_legend_handles_labels()
  for ax in axes[1:]:  # an algorithm missing from the first panel still gets an entry
    for h, l in zip(*ax.get_legend_handles_labels()):
      if l not in labels:
        handles.append(h)
        labels.append(l)
  if ncols is None:  # one row, or as many columns as the figure's width holds
    entry = _LEGEND_CHAR * max(map(len, labels), default=1) + _LEGEND_HANDLE
    ncols = max(1, min(len(labels), int(fig.get_figwidth() // entry)))
  fig.legend(handles, labels, loc="outside lower center", ncols=ncols, fontsize=8)
  width = int(fig.get_figwidth() / _SUPTITLE_CHAR)
  fig.suptitle("\n".join(textwrap.wrap(suptitle, width)), fontsize=10)
  return fig


def learning_curves(runs: Sequence[RunData]) -> Figure:
  """Evaluation return over training (the paper's Figures 3-5): one panel per task.

  Args:
    runs: loaded runs, of one or several tasks.

  Returns:
    A figure with one axes per task; per algorithm the mean over seeds (line) and the
    minimum and maximum over seeds (band) at each evaluation step.

  Raises:
    ValueError: for no runs.
  """
  tasks, colours = _tasks(runs), _colours(runs)
  if not tasks:
    raise ValueError("learning curves need at least one run")
  cols = min(3, len(tasks))
  rows = -(-len(tasks) // cols)
  fig = _figure(rows, cols, _CURVE_SIZE)
  grid = fig.add_gridspec(rows, cols)
  axes = [fig.add_subplot(grid[i // cols, i % cols]) for i in range(len(tasks))]
  for ax, task in zip(axes, tasks):
    for r in (r for r in runs if r.env == task):
      ax.plot(
        r.eval_steps, r.eval_return.mean(axis=0), color=colours[r.algo], lw=1.2, label=_label(r)
      )
      ax.fill_between(
        r.eval_steps,
        r.eval_return.min(axis=0),
        r.eval_return.max(axis=0),
        color=colours[r.algo],
        alpha=0.25,
        lw=0,
      )
    ax.set_title(task, fontsize=9)
    ax.set_ylabel("evaluation return", fontsize=8)
  return _finish(fig, axes, "Evaluation return, mean and min-max over seeds")


def _layer_figure(runs: Sequence[RunData], panels: dict, suptitle: str) -> Figure:
  """One panel per entry of `panels` (`_panels`); per algorithm mean ± std over seeds."""
  colours = _colours(runs)
  fig, axes = _layer_grid(list(panels))
  for ax, ((network, place), names) in zip(axes, panels.items()):
    for r in (r for r in runs if r.algo in names):
      _mean_std_band(ax, r.log_steps, r.metrics[names[r.algo]], colours[r.algo], _label(r))
    ax.set_title(_title(network, place, names, runs), fontsize=9)
  return _finish(fig, axes, suptitle)


def gradient_dynamics(runs: Sequence[RunData], stat: str = "norm", ends: bool = False) -> Figure:
  """Gradient mean (the paper's Figure 1) or norm (Figure 2) per layer over training; with
  `ends`, of the first and last layers only (Figure 6, the depth study).

  Args:
    runs: loaded runs of one task, of one depth or several (layers line up by their place
      in the network: the input, the hidden layers counted from the output, the output).
    stat: "mean" (`grad/<network>/<layer>/mean`) or "norm" (`.../norm`).
    ends: only each network's input and output layers (the actor's heads).

  Returns:
    A figure with one axes per layer place that the metrics hold (a row per network:
    critic0, critic1, actor; the actor's mean and log_std heads last), per algorithm the
    mean and ± one standard deviation (ddof 0) over seeds at each logging step where
    every seed logged it; the legend gives each algorithm's seeds.

  Raises:
    ValueError: for runs of several tasks, or no such gradient metrics.
  """
  if stat not in ("mean", "norm"):
    raise ValueError(f"stat must be 'mean' or 'norm', got {stat!r}")
  task = _one_task(runs)
  panels = _panels(runs, "grad", stat)
  if ends:
    panels = {key: names for key, names in panels.items() if key[1][0] != 1}
  if not panels:
    raise ValueError(f"the runs of {task} hold no grad/.../{stat} metrics")
  what = "mean of the gradient" if stat == "mean" else "gradient norm"
  layers = "first and last layer" if ends else "layer"
  return _layer_figure(runs, panels, f"{task}: {what} per {layers}, mean ± std over seeds")


def depths(runs: Sequence[RunData]) -> set[int]:
  """The hidden-layer counts of `runs`' networks (several: a depth study)."""
  return {
    _hidden_layers(r, k.split("/")[1]) for r in runs for k in r.metrics if k.startswith("grad/")
  }


def sigma_curves(runs: Sequence[RunData]) -> Figure:
  """σ (spectral norm estimate) of each normalised layer over training.

  Args:
    runs: loaded runs of one task; those without normalised layers draw nothing.

  Returns:
    A figure with one axes per normalised layer place (`sigma/<network>/<layer>`; layers
    line up as in `gradient_dynamics`), per algorithm the mean and ± one standard
    deviation (ddof 0) over seeds at each logging step.

  Raises:
    ValueError: for runs of several tasks, or none with a normalised layer.
  """
  task = _one_task(runs)
  panels = _panels(runs, "sigma")
  if not panels:
    raise ValueError(f"no run of {task} has a spectrally normalised layer")
  title = f"{task}: σ(W) of each normalised layer's raw kernel W (it applies c·W/σ(W))"
  title += ", mean ± std over seeds"
  return _layer_figure(runs, panels, title)


def curve_tests(task: str, tests: dict[str, dict]) -> Figure:
  """The learning curves compared step by step (`snac_jax.stats.curve_tests`).

  Args:
    task: the task, for the title.
    tests: pair name ("snac vs sac") -> `stats.curve_tests` of that pair.

  Returns:
    A figure with two axes per pair, one above the other, the pairs in rows of up to
    `_CURVE_TEST_COLUMNS`: the difference of mean returns
    (first minus second) at each common evaluation step, with the steps significant after
    Holm's correction (filled) and Benjamini-Hochberg's (open) marked; and the p-values on
    a log axis, raw and both adjusted, with the significance level.

  Raises:
    ValueError: for no pairs.
  """
  if not tests:
    raise ValueError(f"{task} has no pair of runs to compare step by step")
  cols = min(len(tests), _CURVE_TEST_COLUMNS)
  rows = -(-len(tests) // cols)
  fig = _figure(2 * rows, cols, _CURVE_SIZE)
  grid = fig.add_gridspec(2 * rows, cols)
  axes = []
  for j, (pair, t) in enumerate(tests.items()):
    row, col = 2 * (j // cols), j % cols
    steps, diff = np.array(t["steps"]), np.array(t["difference"])
    ax = fig.add_subplot(grid[row, col])
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.plot(steps, diff, color="k", lw=1.2, label="difference of means")
    for method, style in (("bh", {"mfc": "none", "ms": 7}), ("holm", {"ms": 4})):
      marked = np.isin(steps, t["significant"][method])
      label = f"p < {t['alpha']} after {'Holm' if method == 'holm' else 'Benjamini-Hochberg'}"
      if marked.any():  # no legend entry for markers that are not there
        ax.plot(steps[marked], diff[marked], "o", color="C3", ls="none", label=label, **style)
    ax.set_title(f"{pair}: difference of means", fontsize=9)
    ax.set_ylabel("return, first - second", fontsize=8)
    ax_p = fig.add_subplot(grid[row + 1, col])
    for key, colour, label in (
      ("pvalue", "0.45", "Welch p"),
      ("holm", "C3", "Holm-adjusted p"),
      ("bh", "C2", "Benjamini-Hochberg-adjusted p"),
    ):
      p = np.array([np.nan if v is None else v for v in t[key]], dtype=float)
      ax_p.plot(steps, p, color=colour, lw=1.0, label=label)
    ax_p.axhline(t["alpha"], color="0.3", ls="--", lw=0.8, label=f"alpha {t['alpha']}")
    if t["m"]:  # a log axis of no positive value would warn
      ax_p.set_yscale("log")
    ax_p.set_title(f"{pair}: p-values ({t['m']} steps tested)", fontsize=9)
    ax_p.set_ylabel("p-value", fontsize=8)
    axes += [ax, ax_p]
  return _finish(fig, axes, f"{task}: Welch's test at each evaluation step, across seeds", 2)


def swept_fields(runs: Sequence[RunData]) -> list[str]:
  """The per-run settings (`presets.split_settings`) that take two or more numeric values
  among `runs`' names, in order of first appearance."""
  from snac_jax.presets import split_settings

  values = {}
  for run in runs:
    for field, text in split_settings(run.algo)[1].items():
      values.setdefault(field, set()).add(text)
  numeric = lambda texts: all(_number(t) is not None for t in texts)
  return [f for f, texts in values.items() if len(texts) > 1 and numeric(texts)]


def _number(text: str) -> float | None:
  try:
    return float(text)
  except ValueError:
    return None


def sweep(runs: Sequence[RunData], field: str) -> Figure:
  """Final return (each seed's last evaluation: mean ± std over seeds, and the seeds
  themselves) against the value of `field`, one line per preset and other settings; on a
  log axis where the values are positive and span a factor of 10 or more."""
  from snac_jax.presets import split_settings, with_settings

  task = _one_task(runs)
  lines = {}
  for run in runs:
    base, settings = split_settings(run.algo)
    if field in settings:
      rest = with_settings(base, {k: v for k, v in settings.items() if k != field})
      lines.setdefault(rest, []).append((float(settings[field]), run.eval_return[:, -1]))
  fig = _figure(1, 1, _CURVE_SIZE)
  ax = fig.add_subplot()
  for i, (name, points) in enumerate(lines.items()):
    points.sort(key=lambda p: p[0])
    x = np.asarray([p[0] for p in points])
    mean = np.asarray([np.mean(p[1]) for p in points])
    std = np.asarray([np.std(p[1]) for p in points])
    ax.errorbar(x, mean, yerr=std, color=f"C{i % 10}", label=name, capsize=3, lw=1.2)
    for value, finals in points:
      ax.scatter(np.full(len(finals), value), finals, color=f"C{i % 10}", s=8, alpha=0.5)
  values = [p[0] for points in lines.values() for p in points]
  if min(values) > 0 and max(values) >= 10 * min(values):  # learning rates: a log axis
    ax.set_xscale("log")
  ax.set_xlabel(field, fontsize=8)
  ax.set_ylabel("final return", fontsize=8)
  ax.tick_params(labelsize=7)
  ax.legend(fontsize=7)
  fig.suptitle(f"{task}: final return (mean ± std over seeds) against {field}", fontsize=10)
  return fig


def save(fig: Figure, path) -> pathlib.Path:
  """Writes `fig` as a PNG at `DPI` dots per inch and returns the path."""
  path = pathlib.Path(path)
  fig.savefig(path, dpi=DPI)
  return path
