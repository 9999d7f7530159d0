"""The profile report's figures (PNG), and the figure helpers every spikeprof PNG is drawn with.

* ``density_per_layer.png``: per-layer output spike density (%), +1 and -1 spikes stacked (one x scale);
* ``density_over_time.png``: spike density (%) of each spiking layer at each time step t (one colour
  scale for every model).

The energy figures (``energy_per_decision.png``, ``breakeven.png``) are in ``energy_figures``.

A plot writes to ``target``: a path or a binary file handle (``spikeprof.files.atomic_write``
passes one). :func:`new_figure` and :func:`save_png` fix the size in pixels (110 dpi) and drop
the PNG's ``Software`` tag, so the same numbers give the same image bytes on every run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

from spikeprof.profiler import energy
from spikeprof.reporting.rollouts import RolloutProfile

#: Where a figure goes: a file path or an open binary handle.
Target = Path | IO[bytes]


def new_figure(width: float, height: float) -> tuple[Any, Any]:
    """``(pyplot, figure)`` of ``width`` x ``height`` inches at 110 dpi, on the Agg (file-only) backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt, plt.figure(figsize=(width, height), dpi=110)


def save_png(fig: Any, target: Target) -> None:
    """Write ``fig`` as PNG to ``target`` and close it (pyplot keeps every open figure alive)."""
    import matplotlib.pyplot as plt

    fig.savefig(target, format="png", metadata={"Software": None})
    plt.close(fig)


def wrap_to(text: str, width: float, fontsize: float) -> str:
    """``text`` wrapped to fit ``width`` inches at ``fontsize`` points (each paragraph, i.e. each line of
    ``text``, on its own lines): a title or note that is never cut off at the figure's edges."""
    import textwrap

    chars = max(int(width * 72 / (0.55 * fontsize)), 20)  # a generous mean glyph width (DejaVu Sans)
    return "\n".join(textwrap.fill(line, chars) for line in text.split("\n"))


def text_height(text: str, fontsize: float) -> float:
    """The height in inches of ``text`` (already wrapped) at ``fontsize`` points, line spacing included."""
    return (text.count("\n") + 1) * fontsize * 1.25 / 72


def _spiking(runs: Sequence[RolloutProfile]) -> list[RolloutProfile]:
    return [run for run in runs if run.result.neuron_layers]


def _spiking_panels(runs: Sequence[RolloutProfile], panel_width: float,
                    base_height: float) -> tuple[list[RolloutProfile], Any]:
    """The spiking runs and a figure sized for one panel each (a row of 0.28 in per neuron layer)."""
    spiking = _spiking(runs)
    height = base_height + 0.28 * max((len(r.result.neuron_layers) for r in spiking), default=4)
    _, fig = new_figure(panel_width * max(len(spiking), 1) + 1.5, height)
    return spiking, fig


def _no_data(fig, target: Target, title: str) -> None:
    fig.suptitle(title)
    fig.text(0.5, 0.5, "no spiking neurons in the profiled models", ha="center", va="center")
    save_png(fig, target)


def plot_density_per_layer(target: Target, runs: Sequence[RolloutProfile], table: energy.EnergyTable) -> None:
    """Per-layer output spike density, one panel per spiking model side by side (+1 and -1 stacked)."""
    title = "Spike density per layer (non-zero outputs, % of neuron outputs)"
    spiking, fig = _spiking_panels(runs, 5.2, 1.4)
    if not spiking:
        return _no_data(fig, target, title)
    axes = fig.subplots(1, len(spiking), squeeze=False, sharex=True)[0]
    top = max(max(lay.density for lay in r.result.neuron_layers) for r in spiking)
    for ax, run in zip(axes, spiking, strict=True):
        layers = run.result.neuron_layers
        y = range(len(layers))
        pos = [100 * lay.pos_rate for lay in layers]
        neg = [100 * lay.neg_rate for lay in layers]
        ax.barh(y, pos, color="#3b75af", label="+1 spikes")
        ax.barh(y, neg, left=pos, color="#e08a2c", label="-1 spikes")
        for i, lay in enumerate(layers):
            ax.text(100 * lay.density, i, f" {100 * lay.density:.2f}", va="center", fontsize=7)
        ax.set_yticks(list(y), [lay.name for lay in layers], fontsize=7)
        ax.invert_yaxis()
        ax.set_xlim(0, max(100 * top * 1.25, 1.0))
        ax.set_xlabel("spike density (% of the layer's outputs)")
        ax.set_title(f"{run.name} ({run.variant}), mean {100 * run.result.density:.2f} %", fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_png(fig, target)


def plot_density_over_time(target: Target, runs: Sequence[RolloutProfile], table: energy.EnergyTable) -> None:
    """Spike density of every spiking layer at every time step t, a heatmap per spiking model."""
    title = "Spike density over the T time steps (% of neuron outputs)"
    spiking, fig = _spiking_panels(runs, 4.8, 1.6)
    if not spiking:
        return _no_data(fig, target, title)
    axes = fig.subplots(1, len(spiking), squeeze=False)[0]
    top = max((100 * s.density for r in spiking for lay in r.result.neuron_layers for s in lay.steps),
              default=0.0) or 1.0  # one colour scale: the panels compare at a glance
    for ax, run in zip(axes, spiking, strict=True):
        layers = run.result.neuron_layers
        steps = max(len(lay.steps) for lay in layers)
        grid = [
            [100 * s.density for s in lay.steps] + [math.nan] * (steps - len(lay.steps)) for lay in layers
        ]
        image = ax.imshow(grid, aspect="auto", cmap="viridis", vmin=0, vmax=top)
        bright = 0.6 * top
        for i, values in enumerate(grid):
            for t, v in enumerate(values):
                if not math.isnan(v):
                    ax.text(
                        t,
                        i,
                        f"{v:.1f}",
                        ha="center",
                        va="center",
                        fontsize=6,
                        color="black" if v > bright else "white",
                    )
        ax.set_yticks(range(len(layers)), [lay.name for lay in layers], fontsize=7)
        ax.set_xticks(range(steps))
        ax.set_xlabel("time step t within a decision (0..T-1)")
        ax.set_title(f"{run.name} ({run.variant})", fontsize=9)
        fig.colorbar(image, ax=ax, label="spike density (% of the layer's outputs)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_png(fig, target)
