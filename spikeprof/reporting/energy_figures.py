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
from spikeprof.reporting.figures import Target, new_figure, save_png, text_height, wrap_to

_COLOURS = {"mac": "#3b75af", "ac": "#e08a2c", "other": "#8c8c8c", "compute": "#3b75af",
            "weights": "#c23b3b", "activations": "#6aa84f", "state": "#8e6bbf", "spikes": "#e0c02c",
            "synaptic": "#3b75af", "neuron": "#8e6bbf", "routing": "#e0c02c", "parameters": "#c23b3b"}
_SPARE = ("#2ca6a4", "#b5651d", "#d45087", "#666666", "#a0c4ff", "#5a3e1b")
_MIN_DENSITY = 1e-3  # the left end of breakeven.png's density axis (0.1 %)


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
            ratio = times(report.shared_ratio(run, model)) if report.reference is not None else ""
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
    title = wrap_to(f"Energy per {report.unit} by estimator ({report.table.name} compute table)\n"
                    "bars: components at central constants; whiskers: every constant at its low..high end"
                    f"{vs}", fig.get_figwidth() - 0.3, 9)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()  # room for the (wrapped) suptitle included
    save_png(fig, target)


def _density_grid() -> list[float]:
    steps = 60
    return [_MIN_DENSITY * (1 / _MIN_DENSITY) ** (i / steps) for i in range(steps + 1)]


_RUN_COLOURS = ("#3b75af", "#c23b3b", "#2ca6a4", "#8e6bbf", "#e08a2c", "#5a3e1b", "#d45087", "#666666")


def _pct(density: float) -> str:
    return f"{100 * density:.3g} %"


def _verdict(star: float | None, whole: bool) -> str:
    """What d* says, in words, for a legend entry."""
    if star is None:
        return "no break-even (energy does not grow with d)"
    if star >= 1:
        return "cheaper at every density (d* above 100 %)" if star > 1 else "cheaper at every density"
    if star <= 0:
        return "never cheaper: its no-spike floor costs more" if whole else "never cheaper"
    return f"d* = {_pct(star)}"


Ends = tuple[float, float, float]  # (low, central, high): an energy, or a slope that may be negative


def _ends(value: Any) -> Ends:
    return value.low, value.central, value.high


def _ratio_lines(at0: Ends, slope: Ends, versus: Ends, xs: Sequence[float]) -> list[list[float]]:
    """Energy ÷ ``versus`` along ``xs`` at the low, central and high constants (NaN where not positive,
    as a log axis needs)."""
    return [[(base + rise * x) / ref if ref > 0 and base + rise * x > 0 else math.nan for x in xs]
            for base, rise, ref in zip(at0, slope, versus, strict=True)]


def _ratio_panel(ax: Any, found: Sequence[NetLines], colours: dict[str, str], ann_name: str | None) -> None:
    """One estimator: every spiking model's energy ÷ its dense version against the input density."""
    xs = _density_grid()
    pct = [100 * x for x in xs]
    values: list[float] = [1.0]
    ax.axhline(1, color="black", lw=0.9, label="1× = break-even: costs what the dense version does")
    for lines in found:
        colour = colours[lines.run]
        slope = tuple(b - a for a, b in zip(_ends(lines.at0), _ends(lines.at1), strict=True))
        c = lines.counterpart.central
        curves = [("spike-driven layers ÷ their dense counterpart", "-", "o", _ends(lines.at0), slope,
                   _ends(lines.counterpart), lines.breakeven, lines.layers.central / c if c > 0 else math.nan,
                   False)]
        if lines.ann is not None and lines.density > 0:
            d, f, m, a = lines.density, lines.floor, lines.measured, lines.ann.central
            rise = tuple((hi - lo) / d for lo, hi in zip(_ends(f), _ends(m), strict=True))
            curves.append((f"whole net ÷ {ann_name} (ANN)", "--", "s", _ends(f), rise, _ends(lines.ann),
                           lines.whole_breakeven, m.central / a if a > 0 else math.nan, True))
        for label, style, marker, at0, slope, versus, star, measured, whole in curves:
            low, mid, high = _ratio_lines(at0, slope, versus, xs)
            ax.plot(pct, mid, style, color=colour, lw=1.6,
                    label=f"{lines.run}: {label}: {_verdict(star, whole)}")
            if any(a != b for a, b in zip(low, high, strict=True)):
                ax.fill_between(pct, low, high, color=colour, alpha=0.12, lw=0)
            ax.plot([100 * lines.density], [measured], marker, color=colour, ms=5, zorder=4)
            if star is not None and _MIN_DENSITY <= star <= 1:
                ax.plot([100 * star] * 2, [0, 1], ":", color=colour, lw=1.2)
                ax.plot([100 * star], [1], "D", color=colour, ms=4, zorder=5)
            values += [v for v in (*low, *mid, *high, measured) if v == v]
    from matplotlib.ticker import FuncFormatter

    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(100 * _MIN_DENSITY, 100)
    ax.set_ylim(min(values) / 1.6, max(values) * 1.6)
    ax.xaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}×"))
    ax.grid(alpha=0.25, which="both")
    ax.set_xlabel("input spike density d of the spike-driven layers (%, log scale)", fontsize=7.5)
    ax.set_ylabel("energy ÷ the dense version's (×, log scale)", fontsize=7.5)
    ax.tick_params(labelsize=7)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), fontsize=6.8, frameon=False, ncol=1)


def breakeven_note(unit: str, ann_name: str | None) -> str:
    """The words under breakeven.png: what its curves, d* and the no-spike floor are."""
    whole = (f" Dashed: the whole spiking net ÷ the profiled ANN ({ann_name}), straight in d from its "
             "no-spike floor (its left end: what the net costs with no spike at all, i.e. its real-valued "
             "layers, norms, membrane updates and memory, whatever the spike rate) through the measured "
             "point."
             if ann_name else " (No ANN profiled: no whole-net comparison.)")
    return (f"Each curve: energy per {unit} ÷ what the dense (non-spiking) version costs, so 1× is "
            "break-even and below 1× spiking is cheaper. Solid: the spike-driven synaptic layers, all at "
            "one common input spike density d, ÷ the same layers run densely (their dense counterpart)."
            f"{whole} d* (the break-even input spike density, ◆): where a curve crosses 1×, i.e. where the "
            "spiking layers cost what their dense counterpart does; below d* spiking is cheaper. Dots / "
            "squares: as measured (the layers each at their own density). Bands: every energy constant "
            "at its low..high end. Exact figures: breakeven.csv.")


def plot_breakeven(target: Target, report: EnergyReport, found: Sequence[NetLines]) -> None:
    """One panel per estimator: each spiking model's energy ÷ its dense version against the input spike
    density, d* marked and explained in the legend and the note below (see the module docstring)."""
    specs = [m.spec for m in report.models if any(lines.spec == m.spec for lines in found)]
    if not found:
        _, fig = new_figure(6.4, 3.0)
        fig.suptitle("Break-even input spike density")
        fig.text(0.5, 0.5, "no spiking model with spike-driven synaptic layers", ha="center", va="center")
        return save_png(fig, target)
    runs = list(dict.fromkeys(lines.run for lines in found))
    colours = {run: _RUN_COLOURS[i % len(_RUN_COLOURS)] for i, run in enumerate(runs)}
    ann = report.reference.name if report.reference is not None else None
    cols = min(len(specs), 2 if len(specs) <= 4 else 3)
    rows = math.ceil(len(specs) / cols)
    entries = 1 + len(runs) * (2 if ann else 1)
    panel_height = 3.0 + 0.17 * entries + 0.45
    width = 5.0 * cols + 0.3
    note = wrap_to(breakeven_note(report.unit, ann), width - 0.4, 7.5)
    title = wrap_to("Where spiking pays off: energy relative to the dense version against the input spike "
                    f"density, per estimator ({report.table.name} compute table)", width - 0.4, 10)
    note_height, title_height = text_height(note, 7.5) + 0.25, text_height(title, 10) + 0.2
    _, fig = new_figure(width, rows * panel_height + note_height + title_height)
    fig.set_layout_engine("constrained")
    top, bottom = fig.subfigures(2, 1, height_ratios=[rows * panel_height + title_height, note_height])
    top.suptitle(title, fontsize=10)
    axes = top.subplots(rows, cols, squeeze=False, sharex=True)
    for ax in axes.flat[len(specs):]:
        ax.set_visible(False)
    for ax, spec in zip(axes.flat, specs, strict=False):
        _ratio_panel(ax, [lines for lines in found if lines.spec == spec], colours, ann)
        ax.set_title(spec, fontsize=9.5, fontweight="bold")
        ax.xaxis.set_tick_params(labelbottom=True)
    bottom.text(0.02, 0.95, note, fontsize=7.5, va="top", ha="left")
    save_png(fig, target)
