"""Training curves of DQN runs: evaluation return, crashes and speed vs step, spike density vs step.

Reads run folders written by :func:`spikeprof.rl.dqn.train` (``config.json``, ``eval.csv``,
``checkpoints/step_NNNNNNN.pt``) without writing into them, so it is safe on a run that is still
training. The behaviour curves come straight from ``eval.csv`` (greedy evaluations during
training); the density curve is measured here, by profiling every saved checkpoint of a spiking
run over ``episodes`` greedy episodes (episode i resets with ``seed + i``, as in
``spikeprof profile``). Files (:func:`write_curves`, all atomic):

* ``training_curves.csv``: one row per run and step (``CURVE_COLUMNS``); a step with an
  evaluation but no checkpoint has an empty density, a checkpoint without an evaluation row
  (a run caught between the two writes) has empty behaviour cells;
* ``training_return.png``: return (mean +- std band), crash frequency and speed vs env step
  (the paper's Figures 4-6);
* ``training_density.png``: global spike density (%) vs env step for spiking runs (Figure 7).

Units: env steps are transitions summed over the run's parallel environments (the paper's
"training steps"); return in reward units per episode; crash frequency in crashes per decision
step (the paper's definition) and per episode; speed in m/s; density is the fraction of neuron
outputs that are non-zero (0..1 in the CSV, % in the figure).
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spikeprof.errors import SpikeprofError, check_positive, check_seed
from spikeprof.files import atomic_write, atomic_write_text, csv_errors, csv_text, read_json
from spikeprof.reporting.figures import Target, new_figure, save_png

CURVE_COLUMNS = ("run", "variant", "step", "return_mean", "return_std", "crash_per_episode", "crash_per_step",
                 "speed_mean", "density_mean")
# The eval.csv columns read here (the trainer writes more); named here, not imported from the
# trainer, so reading curves does not depend on (or import) the training code.
_EVAL_FLOATS = ("return_mean", "return_std", "crash_per_episode", "crash_per_step", "speed_mean")
_EVAL_READ = ("step", *_EVAL_FLOATS)
_CHECKPOINT_NAME = re.compile(r"step_(\d+)\.pt")
#: Variants drawn dashed in the return figure: the uni-modal Nature-DQN baselines of MM-DQN.
_BASELINE_VARIANTS = ("dqn-4frame", "dqn-1frame")


@dataclass
class RunCurves:
    """One run folder: its identity, evaluation rows (by step) and measured densities (by step)."""

    name: str  # the folder's name, e.g. ``ttsa-highway-s0``
    folder: Path
    variant: str
    scenario: str
    preset: str
    evals: dict[int, dict[str, float]]  # step -> the eval.csv row's _EVAL_FLOATS
    checkpoints: dict[int, Path]  # step -> checkpoints/step_NNNNNNN.pt
    density: dict[int, float] = field(default_factory=dict)  # step -> global spike density (0..1)

    @property
    def spiking(self) -> bool:
        from spikeprof.nets import SPIKING_VARIANTS

        return self.variant in SPIKING_VARIANTS

    @property
    def label(self) -> str:
        """The folder name, with variant and scenario added where the name does not say them."""
        extra = [word for word in (self.variant, self.scenario) if word not in self.name]
        return f"{self.name} ({', '.join(extra)})" if extra else self.name


def read_run(folder: Path) -> RunCurves:
    """Read a run folder's ``config.json``, ``eval.csv`` and checkpoint list (SpikeprofError if not a run)."""
    folder = Path(folder).expanduser()
    if not folder.is_dir():
        raise SpikeprofError(f"run folder not found: {folder}")
    missing = [name for name in ("config.json", "eval.csv") if not (folder / name).is_file()]
    if missing:
        raise SpikeprofError(f"{folder} is not a training run folder: no {' or '.join(missing)}")
    config = read_json(folder / "config.json", "run config")
    try:
        variant, scenario, preset = (str(config[key]) for key in ("variant", "scenario", "preset"))
    except (ValueError, KeyError, TypeError) as exc:
        raise SpikeprofError(f"{folder / 'config.json'} is not a run config: {type(exc).__name__} "
                             f"{exc}") from None
    return RunCurves(
        name=folder.name,
        folder=folder,
        variant=variant,
        scenario=scenario,
        preset=preset,
        evals=_read_evals(folder / "eval.csv"),
        checkpoints=_list_checkpoints(folder / "checkpoints"),
    )


def _read_evals(path: Path) -> dict[int, dict[str, float]]:
    """eval.csv's rows by step; a file that is not UTF-8 CSV text, lacks a column or holds a
    non-number is a SpikeprofError naming it."""
    with csv_errors(path):
        return _parse_evals(path)


def _parse_evals(path: Path) -> dict[int, dict[str, float]]:
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        absent = [c for c in _EVAL_READ if c not in (reader.fieldnames or ())]
        if absent:
            raise SpikeprofError(f"{path} lacks the eval.csv columns {', '.join(absent)} "
                                 f"(curves reads {', '.join(_EVAL_READ)})")
        evals = {}
        for line, row in enumerate(reader, start=2):
            try:
                evals[int(row["step"])] = {c: float(row[c]) for c in _EVAL_FLOATS}
            except (TypeError, ValueError):
                raise SpikeprofError(f"{path}, line {line}: not a number in {row}") from None
    return evals


def _list_checkpoints(folder: Path) -> dict[int, Path]:
    if not folder.is_dir():
        return {}
    found = {}
    for path in folder.iterdir():
        match = _CHECKPOINT_NAME.fullmatch(path.name)
        if match:
            found[int(match.group(1))] = path
    return dict(sorted(found.items()))


def measure_density(run: RunCurves, *, episodes: int, seed: int, device: str = "cpu",
                    log: Callable[[str], None] | None = None) -> None:
    """Profile each checkpoint of a spiking ``run`` over ``episodes`` greedy episodes; fill ``run.density``.

    The model is profiled on the scenario and preset it was trained on. Does nothing for a
    non-spiking run.
    """
    from spikeprof.reporting.rollouts import profile_rollouts
    from spikeprof.rl import checkpoint

    if not run.spiking:
        return
    for step, path in run.checkpoints.items():
        model, info = checkpoint.load(path, map_location=device)
        if info["variant"] != run.variant:
            raise SpikeprofError(f"{path} holds a {info['variant']!r} model, but {run.folder} is a "
                                 f"{run.variant!r} run")
        if log is not None:
            log(f"profiling {run.name} step {step} ({episodes} episode{'s' * (episodes != 1)})")
        profiled = profile_rollouts(model, name=f"{run.name}@{step}", scenario=info["scenario"],
                                    preset=info["preset"], episodes=episodes, seed=seed, device=device)
        run.density[step] = profiled.result.density


def curve_rows(runs: Sequence[RunCurves]) -> list[dict[str, Any]]:
    """One row per run and step that has an evaluation or a checkpoint, in run order then step order."""
    rows = []
    for run in runs:
        steps = sorted(set(run.evals) | (set(run.checkpoints) if run.spiking else set()))
        for step in steps:
            row: dict[str, Any] = {"run": run.name, "variant": run.variant, "step": step}
            row.update(run.evals.get(step, {}))
            row["density_mean"] = run.density.get(step)
            rows.append(row)
    return rows


def collect(folders: Sequence[Path], *, episodes: int = 3, seed: int = 0, device: str = "cpu",
            log: Callable[[str], None] | None = None) -> list[RunCurves]:
    """Read every run folder (all validated before any profiling), then measure the spiking runs' density."""
    check_positive("density-episodes", episodes)
    check_seed(seed, "seed")
    if not folders:
        raise SpikeprofError("give at least one run folder")
    runs = [read_run(folder) for folder in folders]
    names = [run.name for run in runs]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise SpikeprofError(f"run folders must have distinct names; repeated: {', '.join(repeated)}")
    for run in runs:
        measure_density(run, episodes=episodes, seed=seed, device=device, log=log)
    return runs


def write_curves(out: Path, runs: Sequence[RunCurves], *, density_note: str = "") -> list[Path]:
    """Write ``training_curves.csv`` and the two figures into the existing folder ``out``."""
    out = Path(out)
    return [
        atomic_write_text(out / "training_curves.csv", csv_text(curve_rows(runs), CURVE_COLUMNS)),
        atomic_write(out / "training_return.png", lambda handle: plot_training_return(handle, runs)),
        atomic_write(
            out / "training_density.png", lambda handle: plot_training_density(handle, runs, density_note)
        ),
    ]


# -- figures ----------------------------------------------------------------------------------


# The figure helpers are figures.py's, so every spikeprof PNG has the same dpi and metadata.


def _step_axis(ax) -> None:
    from matplotlib.ticker import StrMethodFormatter

    ax.set_xlabel("training step (env transitions)")
    ax.xaxis.set_major_formatter(StrMethodFormatter("{x:,.0f}"))


def _scenarios(runs: Sequence[RunCurves]) -> str:
    return ", ".join(dict.fromkeys(run.scenario for run in runs))


def plot_training_return(target: Target, runs: Sequence[RunCurves]) -> None:
    """Three panels vs env step: eval return (mean line, +-1 std band), crashes per decision step, speed."""
    plt, fig = new_figure(13.5, 4.2)
    axes = fig.subplots(1, 3)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    panels = (
        (axes[0], "return_mean", "eval return per episode", "(a) Average reward (mean ± std)"),
        (axes[1], "crash_per_step", "crashes per decision step", "(b) Crash frequency"),
        (axes[2], "speed_mean", "ego speed (m/s)", "(c) Average speed"),
    )
    for i, run in enumerate(runs):
        steps = sorted(run.evals)
        style = {"color": colors[i % len(colors)], "marker": "o", "markersize": 3,
                 "linestyle": "--" if run.variant in _BASELINE_VARIANTS else "-"}
        for ax, column, _, _ in panels:
            values = [run.evals[s][column] for s in steps]
            ax.plot(steps, values, label=run.label, **style)
        mean = [run.evals[s]["return_mean"] for s in steps]
        std = [run.evals[s]["return_std"] for s in steps]
        low = [m - s for m, s in zip(mean, std, strict=True)]
        high = [m + s for m, s in zip(mean, std, strict=True)]
        axes[0].fill_between(steps, low, high, color=style["color"], alpha=0.15, linewidth=0)
    for ax, _, ylabel, title in panels:
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
        _step_axis(ax)
    axes[1].set_ylim(bottom=0)
    if any(run.evals for run in runs):
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 4), fontsize=9, frameon=False)
    else:
        fig.text(0.5, 0.5, "no evaluations in eval.csv yet", ha="center", va="center")
    fig.suptitle(f"Greedy evaluations during training ({_scenarios(runs)})", fontsize=11)
    rows = math.ceil(len(runs) / 4)
    fig.tight_layout(rect=(0, 0.04 + 0.05 * rows, 1, 1))
    save_png(fig, target)


def plot_training_density(target: Target, runs: Sequence[RunCurves], note: str = "") -> None:
    """Global spike density (%) of each spiking run's checkpoints vs env step."""
    plt, fig = new_figure(7.0, 4.4)
    ax = fig.subplots()
    spiking = [run for run in runs if run.spiking]
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, run in enumerate(runs):
        if run.spiking and run.density:
            steps = sorted(run.density)
            ax.plot(steps, [100 * run.density[s] for s in steps], marker="o", markersize=4,
                    color=colors[i % len(colors)], label=run.label)
    ax.set_ylabel("mean spike density (% of neuron outputs)")
    ax.grid(alpha=0.3)
    _step_axis(ax)
    if any(run.density for run in spiking):
        top = max(100 * d for run in spiking for d in run.density.values())
        ax.set_ylim(0, 1.15 * top if top > 0 else 1)
        ax.legend(fontsize=9)
    else:
        message = "no spiking runs given" if not spiking else "no checkpoints saved yet"
        ax.text(0.5, 0.5, message, ha="center", va="center", transform=ax.transAxes)
    ax.set_title(f"Spike density vs training step ({_scenarios(runs)})", fontsize=11)
    if note:
        fig.text(0.5, 0.01, note, ha="center", va="bottom", fontsize=8, color="0.3")
    fig.tight_layout(rect=(0, 0.04 if note else 0, 1, 1))
    save_png(fig, target)
