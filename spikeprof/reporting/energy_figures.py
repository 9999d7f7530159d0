"""The energy figures (PNG): ``energy_per_decision.png`` and ``breakeven.png``.

* ``energy_per_decision.png``: one panel per selected estimator (each its own µJ scale, linear),
  the models side by side, each bar the estimator's components stacked at central constants, a
  whisker from the total's low to its high end, the total and its ratio to the reference ANN on top.
* ``breakeven.png``: one panel per spiking model and estimator, energy per decision (µJ, log scale)
  against the input spike density (%, log scale): the spike-driven layers at one common density d (a
  straight line in d, band = low..high) against their dense counterpart, and the whole net (between its
  no-spike floor and its measured energy) against the profiled ANN; measured points (the spike-driven
  layers' at each layer's own density, so off the common-density line where densities and fan-outs
  differ) and break-even densities marked.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from spikeprof.reporting.energy_breakeven import NetLines
from spikeprof.reporting.energy_models import EnergyReport
from spikeprof.reporting.energy_tables import times
from spikeprof.reporting.figures import Target, new_figure, save_png

_COLOURS = {"mac": "#3b75af", "ac": "#e08a2c", "other": "#8c8c8c", "compute": "#3b75af",
            "weights": "#c23b3b", "activations": "#6aa84f", "state": "#8e6bbf", "spikes": "#e0c02c",
            "synaptic": "#3b75af", "neuron": "#8e6bbf", "routing": "#e0c02c", "parameters": "#c23b3b"}
_SPARE = ("#2ca6a4", "#b5651d", "#d45087", "#666666", "#a0c4ff", "#5a3e1b")
_MIN_DENSITY = 1e-3  # the left end of breakeven.png's density axis (0.1 %)
_MAX_COLUMNS = 5  # breakeven.png: estimators per row of panels (more wrap onto the next row)


def _short(value: float) -> str:
    """A µJ label: no exponent (``2167``, ``17.2``, ``0.915``)."""
    return f"{value:.0f}" if value >= 100 else f"{value:.3g}"


def _colour(name: str, spare: dict[str, str]) -> str:
    if name in _COLOURS:
        return _COLOURS[name]
    return spare.setdefault(name, _SPARE[len(spare) % len(_SPARE)])


def plot_energy_per_decision(target: Target, report: EnergyReport) -> None:
    """Components per estimator side by side per model (see the module docstring)."""
    models, runs = report.models, report.runs
    cols = min(len(models), 2 if len(models) <= 4 else 3)
    rows = math.ceil(len(models) / cols)
    width, height = max(3.8, 1.05 * len(runs) + 1.6), 3.5 * rows + 0.7
    _, fig = new_figure(width * cols + 0.4, height)
    axes = fig.subplots(rows, cols, squeeze=False)
    spare: dict[str, str] = {}
    labels = [f"{run.name}\n({run.variant})" for run in runs]
    for index, model in enumerate(models):
        ax = axes[index // cols][index % cols]
        energies = [report.of(run, model) for run in runs]
        names = list(dict.fromkeys(name for e in energies for name in e.estimate.components))
        bottom = [0.0] * len(runs)
        for name in names:
            heights = [e.estimate.components.get(name).central / 1e6 if name in e.estimate.components else 0.0
                       for e in energies]
            ax.bar(range(len(runs)), heights, bottom=bottom, color=_colour(name, spare), label=name,
                   width=0.62)
            bottom = [b + h for b, h in zip(bottom, heights, strict=True)]
        totals = [e.total for e in energies]
        central = [t.central / 1e6 for t in totals]
        err = [[c - t.low / 1e6 for c, t in zip(central, totals, strict=True)],
               [t.high / 1e6 - c for c, t in zip(central, totals, strict=True)]]
        ax.errorbar(range(len(runs)), central, yerr=err, fmt="none", ecolor="black", capsize=4, lw=1,
                    label="low..high")
        top = max((t.high / 1e6 for t in totals), default=1.0) or 1.0
        for i, (run, value) in enumerate(zip(runs, central, strict=True)):
            ratio = times(report.ratio(run, model)) if report.reference is not None else ""
            text = _short(value) + (f"\n{ratio.replace(' [', chr(10) + '[')}" if ratio else "")
            ax.text(i, totals[i].high / 1e6 + 0.02 * top, text, ha="center", va="bottom", fontsize=6.5)
        ax.set_ylim(0, top * 1.45)
        ax.set_xticks(range(len(runs)), labels, fontsize=7)
        ax.set_ylabel(f"µJ per {report.unit}")
        ax.set_title(model.spec, fontsize=10, fontweight="bold")
        ax.legend(fontsize=6.5, loc="upper left", ncol=3, frameon=False)
        ax.grid(axis="y", alpha=0.3)
    for index in range(len(models), rows * cols):
        axes[index // cols][index % cols].set_visible(False)
    ref = report.reference
    vs = f"; above each bar: total (µJ) and ratio to {ref.name} [low, high]" if ref is not None else ""
    fig.suptitle(f"Energy per {report.unit} by estimator ({report.table.name} compute table)\n"
                 "bars: components at "
                 f"central constants; whiskers: every constant at its low..high end{vs}", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.55 / height))
    save_png(fig, target)


def _band(ax: Any, xs: Sequence[float], low: Sequence[float], mid: Sequence[float], high: Sequence[float],
          colour: str, label: str, style: str = "-") -> None:
    ax.plot(xs, mid, style, color=colour, lw=1.5, label=label)
    if any(h != lo for h, lo in zip(high, low, strict=True)):
        ax.fill_between(xs, low, high, color=colour, alpha=0.15, lw=0)


def _density_grid() -> list[float]:
    steps = 60
    return [_MIN_DENSITY * (1 / _MIN_DENSITY) ** (i / steps) for i in range(steps + 1)]


def _panel(ax: Any, lines: NetLines, ann_name: str | None) -> None:
    xs = _density_grid()
    pct = [100 * x for x in xs]

    def line(at0: float, at1: float) -> list[float]:
        return [(at0 + (at1 - at0) * x) / 1e6 for x in xs]

    a0, a1 = lines.at0, lines.at1
    _band(ax, pct, line(a0.low, a1.low), line(a0.central, a1.central), line(a0.high, a1.high), "#3b75af",
          "spike-driven layers")
    c = lines.counterpart
    _band(ax, pct, [c.low / 1e6] * len(xs), [c.central / 1e6] * len(xs), [c.high / 1e6] * len(xs), "#3b75af",
          "their dense counterpart", "--")
    ax.plot([100 * lines.density], [lines.layers.central / 1e6], "o", color="#3b75af", ms=5, zorder=4)
    if lines.ann is not None:
        f, m, d = lines.floor, lines.measured, lines.density

        def whole(end: str) -> list[float]:
            lo, hi = getattr(f, end), getattr(m, end)
            return [(lo + (hi - lo) * x / d) / 1e6 for x in xs]

        _band(ax, pct, whole("low"), whole("central"), whole("high"), "#c23b3b", "whole net")
        a = lines.ann
        _band(ax, pct, [a.low / 1e6] * len(xs), [a.central / 1e6] * len(xs), [a.high / 1e6] * len(xs),
              "#c23b3b", f"{ann_name} (ANN)", "--")
        ax.plot([100 * d], [m.central / 1e6], "o", color="#c23b3b", ms=5, zorder=4)
    for k, (star, colour) in enumerate(((lines.breakeven, "#3b75af"), (lines.whole_breakeven, "#c23b3b"))):
        if star is not None and _MIN_DENSITY <= star <= 1:
            ax.axvline(100 * star, color=colour, ls=":", lw=1.2)
            right = star > 0.1
            ax.text(100 * star, 0.97 - 0.08 * k, f"d* {100 * star:.3g} %", color=colour, fontsize=7,
                    ha="right" if right else "left", va="top", transform=ax.get_xaxis_transform(),
                    bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1})
    ax.axvline(100 * lines.density, color="black", lw=0.6, alpha=0.4)
    from matplotlib.ticker import FuncFormatter

    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(100 * _MIN_DENSITY, 100)
    ax.xaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    ax.grid(alpha=0.25, which="both")


def plot_breakeven(target: Target, report: EnergyReport, found: Sequence[NetLines]) -> None:
    """Energy against input spike density per spiking model and estimator (see the module docstring)."""
    runs = list(dict.fromkeys(lines.run for lines in found))
    specs = [m.spec for m in report.models]
    by = {(lines.run, lines.spec): lines for lines in found}
    cols = min(max(len(specs), 1), _MAX_COLUMNS)
    per_run = math.ceil(len(specs) / cols)  # rows of panels per spiking model
    height = 3.0 * max(len(runs) * per_run, 1) + 1.1
    _, fig = new_figure(3.3 * cols + 0.6, height)
    if not found:
        fig.suptitle("Break-even input spike density")
        fig.text(0.5, 0.5, "no spiking model with spike-driven synaptic layers", ha="center", va="center")
        return save_png(fig, target)
    axes = fig.subplots(len(runs) * per_run, cols, squeeze=False)
    for ax in axes.flat:
        ax.set_visible(False)
    ann = report.reference.name if report.reference is not None else None
    for i, run in enumerate(runs):
        for k, spec in enumerate(specs):
            lines = by.get((run, spec))
            if lines is None:
                continue
            ax = axes[i * per_run + k // cols][k % cols]
            ax.set_visible(True)
            _panel(ax, lines, ann)
            ax.set_title(f"{run}: {spec}", fontsize=8.5)
            ax.set_xlabel("input spike density, % (log)", fontsize=7.5)
            if k % cols == 0:
                ax.set_ylabel(f"µJ per {report.unit} (log)", fontsize=8)
            ax.tick_params(labelsize=7)
    shown = [ax for ax in axes.flat if ax.get_visible()]
    handles, labels = max((ax.get_legend_handles_labels() for ax in shown), key=lambda hl: len(hl[1]))
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7.5, frameon=False)
    fig.suptitle("Energy against input spike density (bands: low..high; dots: measured, each layer at its "
                 "own density; dotted: break-even d*)\nspike-driven layers: all at one common density d; "
                 "whole net: linear from its no-spike floor through the measured point", fontsize=9)
    fig.tight_layout(rect=(0, 0.45 / height, 1, 1 - 0.6 / height))
    save_png(fig, target)
