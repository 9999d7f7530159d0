"""``sensitivity.png``: a tornado per spiking model of how far its energy ratio to the ANN moves.

The scenario is the first deployment scenario of the report's selection (``verdict.csv``); the bars are
the engine's (``energy.sensitivity.tornado``): each shared constant to its ends, each structural
choice flipped. A bar that crosses the 1x line is an assumption that can flip the verdict on its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from spikeprof.profiler.energy.scenarios import DEPLOYMENT, Scenario
from spikeprof.profiler.energy.sensitivity import CONSTANT, Bar, tornado
from spikeprof.reporting.energy_verdict import net, times
from spikeprof.reporting.figures import Target, new_figure, save_png


def base_scenario(scenarios: Sequence[Scenario]) -> Scenario | None:
    """The scenario the tornado varies: the first deployment one (None: no deployment scenario)."""
    return next((s for s in scenarios if s.kind == DEPLOYMENT), None)


Tornado = tuple[str, float, list[Bar]]


def sensitivity(runs: Sequence[Any], reference: Any, scenario: Scenario) -> list[Tornado]:
    """(spiking run's name, its central ratio, its bars) for every spiking run against ``reference``."""
    return [(run.name, *tornado(scenario, net(run), net(reference)))
            for run in runs if run.result.neuron_layers]


def crossings(found: Sequence[Tornado]) -> dict[str, list[str]]:
    """{model: the bars whose ends lie on both sides of 1x (each alone can flip the verdict)}."""
    return {model: [bar.name for bar in bars if bar.low < 1 < bar.high] for model, _, bars in found}


def plot_sensitivity(target: Target, found: Sequence[tuple[str, float, list[Bar]]], scenario: Scenario,
                     baseline: str, unit: str = "decision") -> None:
    """One tornado panel per spiking model (bars widest first), log x, the scenario's ratio and 1x."""
    rows = max(len(bars) for _, _, bars in found)
    _, fig = new_figure(4.2 + 4.4 * len(found), 1.9 + 0.36 * rows)
    axes = fig.subplots(1, len(found), sharex=True, squeeze=False)[0]
    lo = min(min(bar.low for bar in bars) for _, _, bars in found)
    hi = max(max(bar.high for bar in bars) for _, _, bars in found)
    lo, hi = min(lo, 0.5), max(hi, 2.0)
    for ax, (model, base, bars) in zip(axes, found, strict=True):
        for y, bar in enumerate(bars):
            colour = "#4c72b0" if bar.kind == CONSTANT else "#dd8452"
            width = max(bar.high - bar.low, base * 1e-3)
            ax.barh(-y, width, left=bar.low, height=0.6, color=colour, edgecolor="black", lw=0.5)
            ax.text(bar.low / 1.08, -y, f"{bar.low_label}: {times(bar.low)}", ha="right", va="center",
                    fontsize=6)
            ax.text(bar.high * 1.08, -y, f"{bar.high_label}: {times(bar.high)}", ha="left", va="center",
                    fontsize=6)
        ax.set_yticks([-y for y in range(len(bars))], [bar.name for bar in bars], fontsize=7)
        ax.axvline(base, color="black", lw=1, ls="--")
        ax.axvline(1.0, color="#c0392b", lw=1.2)
        ax.set_xscale("log")
        ax.set_xlim(lo / 6, hi * 6)
        ax.set_ylim(-len(bars) + 0.4, 0.6)
        ax.set_title(f"{model} vs {baseline}: {times(base)} (dashed)", fontsize=8)
        ax.set_xlabel(f"energy per {unit}, SNN / ANN (x, log); red line: 1x", fontsize=7)
        ax.tick_params(axis="x", labelsize=7)
    fig.suptitle(f"Sensitivity of scenario {scenario.name} (SNN on {scenario.snn.describe()}, ANN on "
                 f"{scenario.ann.describe()})\nblue: a shared constant from its low to its high end; "
                 "orange: one structural choice flipped (labels: its lowest and highest alternative)",
                 fontsize=7.5)
    fig.tight_layout()
    save_png(fig, target)
