"""The profile report: per-layer, per-time-step and per-model tables and figures, written atomically.

Every count and energy in the tables is **per decision** (one environment step = one forward of
the agent over its T time steps), averaged over all decisions of the profiled episodes; energy
is in pJ (``energy_pj_episode``: per episode). Files (``write_report``):

* ``layers.csv``: one row per model and layer (``LAYER_COLUMNS``);
* ``timesteps.csv``: one row per model, spiking layer and time step ``t`` (``TIMESTEP_COLUMNS``);
* ``summary.csv`` / ``summary.json``: one row per model (``SUMMARY_COLUMNS``); the JSON also
  records the run (seed, episodes, energy table, versions) and any unclassified ops;
* ``density_per_layer.png``, ``energy_per_decision.png``, ``density_over_time.png``;
* with ``formats`` ``json`` / ``md``: ``layers.json`` + ``timesteps.json`` / ``report.md``.

Numbers are written with 10 significant digits, so the same profile gives byte-identical CSVs.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

from spikeprof.profiler import energy
from spikeprof.reporting.rollouts import RolloutProfile

LAYER_COLUMNS = (
    "model",
    "variant",
    "layer",
    "kind",
    "spike_kind",
    "neurons",
    "density",
    "pos_rate",
    "neg_rate",
    "input_density",
    "dense_macs",
    "macs",
    "acs",
    "norm_ops",
    "softmax_ops",
    "scale_ops",
    "neuron_ops",
    "elementwise_ops",
    "other_ops",
    "energy_mac_pj",
    "energy_ac_pj",
    "energy_other_pj",
    "energy_pj",
)
TIMESTEP_COLUMNS = ("model", "layer", "t", "density", "pos_rate", "neg_rate")
SUMMARY_COLUMNS = (
    "model",
    "variant",
    "scenario",
    "preset",
    "num_steps",
    "episodes",
    "decisions",
    "return_mean",
    "crash_rate",
    "speed_mean",
    "density_mean",
    "density_max",
    "dense_macs",
    "macs",
    "acs",
    "other_ops",
    "energy_mac_pj",
    "energy_ac_pj",
    "energy_other_pj",
    "energy_pj",
    "energy_pj_paper",
    "energy_pj_episode",
    "energy_vs_ann",
    "energy_table",
    "unclassified_ops",
)
FORMATS = ("csv", "json", "md")
_COUNT_COLUMNS = (
    "dense_macs",
    "macs",
    "acs",
    "norm_ops",
    "softmax_ops",
    "scale_ops",
    "neuron_ops",
    "elementwise_ops",
    "other_ops",
)


# -- rows -------------------------------------------------------------------------------------


def _nan_to_none(value: float) -> float | None:
    return None if isinstance(value, float) and math.isnan(value) else value


def layer_rows(runs: Sequence[RolloutProfile], table: energy.EnergyTable) -> list[dict[str, Any]]:
    """One row per model and layer, counts and energy per decision."""
    rows = []
    for run in runs:
        n = run.decisions
        for layer in run.result.layers:
            e = energy.layerwise_energy(layer.macs, layer.acs, layer.other_adds, layer.other_mults, table)
            row: dict[str, Any] = {
                "model": run.name,
                "variant": run.variant,
                "layer": layer.name,
                "kind": layer.kind,
                "spike_kind": layer.spike_kind or "",
                "neurons": _nan_to_none(layer.neurons),
                "density": _nan_to_none(layer.density),
                "pos_rate": _nan_to_none(layer.pos_rate),
                "neg_rate": _nan_to_none(layer.neg_rate),
                "input_density": _nan_to_none(layer.input_density),
            }
            for column in _COUNT_COLUMNS:
                row[column] = getattr(layer, column) / n
            row.update(
                energy_mac_pj=e.mac_pj / n,
                energy_ac_pj=e.ac_pj / n,
                energy_other_pj=e.other_pj / n,
                energy_pj=e.total_pj / n,
            )
            rows.append(row)
    return rows


def timestep_rows(runs: Sequence[RolloutProfile]) -> list[dict[str, Any]]:
    """One row per model, spiking layer and time step."""
    return [
        {
            "model": run.name,
            "layer": layer.name,
            "t": step.t,
            "density": step.density,
            "pos_rate": step.pos_rate,
            "neg_rate": step.neg_rate,
        }
        for run in runs
        for layer in run.result.neuron_layers
        for step in layer.steps
    ]


def summary_rows(runs: Sequence[RolloutProfile], table: energy.EnergyTable) -> list[dict[str, Any]]:
    """One row per model: episode statistics, global densities, counts and energy per decision.

    ``energy_pj_paper`` applies the appendix formula with FLOPs = dense MACs of one time step
    (``dense_macs / num_steps``) and the global density (see ``spikeprof.profiler.energy``);
    ``energy_vs_ann`` divides ``energy_pj`` by that of the first ``ann`` model in ``runs``.
    """
    rows = []
    for run in runs:
        n, res, stats = run.decisions, run.result, run.summary
        e = energy.layerwise_energy(
            res.total("macs"), res.total("acs"), res.total("other_adds"), res.total("other_mults"), table
        )
        spiking = bool(res.neuron_layers)
        density = res.density if spiking else math.nan
        dense = res.total("dense_macs") / n
        paper = energy.paper_energy(
            dense / run.num_steps,
            table,
            spiking=spiking,
            num_steps=run.num_steps,
            density=0.0 if math.isnan(density) else density,
        )
        rows.append(
            {
                "model": run.name,
                "variant": run.variant,
                "scenario": run.scenario,
                "preset": run.preset,
                "num_steps": run.num_steps,
                "episodes": len(run.episodes),
                "decisions": n,
                "return_mean": stats["return_mean"],
                "crash_rate": stats["crash_per_episode"],
                "speed_mean": stats["speed_mean"],
                "density_mean": _nan_to_none(density),
                "density_max": _nan_to_none(res.density_max),
                "dense_macs": dense,
                "macs": res.total("macs") / n,
                "acs": res.total("acs") / n,
                "other_ops": res.total("other_ops") / n,
                "energy_mac_pj": e.mac_pj / n,
                "energy_ac_pj": e.ac_pj / n,
                "energy_other_pj": e.other_pj / n,
                "energy_pj": e.total_pj / n,
                "energy_pj_paper": paper,
                "energy_pj_episode": energy.per_episode(e.total_pj / n, n, len(run.episodes)),
                "energy_vs_ann": None,
                "energy_table": table.name,
                "unclassified_ops": sum(op.calls for op in res.unclassified),
            }
        )
    ann = next((row for row in rows if row["variant"] == "ann"), None)
    if ann is not None and ann["energy_pj"]:
        for row in rows:
            row["energy_vs_ann"] = row["energy_pj"] / ann["energy_pj"]
    return rows


# -- writers ----------------------------------------------------------------------------------


def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.10g}"
    return str(value)


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp)`` on a temporary file in ``path``'s folder, then rename it to ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def csv_text(rows: Iterable[dict[str, Any]], columns: Sequence[str]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row.get(column)) for column in columns])
    return buffer.getvalue()


def json_text(data: Any) -> str:
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def markdown_table(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for row in rows:
        lines.append("| " + " | ".join(_cell(row.get(c)) for c in columns) + " |")
    return "\n".join(lines) + "\n"


def write_report(
    out: Path,
    runs: Sequence[RolloutProfile],
    table: energy.EnergyTable,
    *,
    formats: Sequence[str] = ("csv",),
    run_info: dict[str, Any] | None = None,
) -> list[Path]:
    """Write every report file into the existing folder ``out``; return the paths written."""
    out = Path(out)
    layers, steps, summary = layer_rows(runs, table), timestep_rows(runs), summary_rows(runs, table)
    written: list[Path] = []

    def text(name: str, content: str) -> None:
        atomic_write_text(out / name, content)
        written.append(out / name)

    text("layers.csv", csv_text(layers, LAYER_COLUMNS))
    text("timesteps.csv", csv_text(steps, TIMESTEP_COLUMNS))
    text("summary.csv", csv_text(summary, SUMMARY_COLUMNS))
    unclassified = {
        run.name: [{"layer": op.layer, "op": op.op, "calls": op.calls} for op in run.result.unclassified]
        for run in runs
    }
    document = {
        "run": dict(run_info or {}),
        "energy_table": {**table.as_dict(), "unit": "pJ"},
        "models": summary,
        "unclassified": unclassified,
    }
    text("summary.json", json_text(document))
    if "json" in formats:
        text("layers.json", json_text(layers))
        text("timesteps.json", json_text(steps))
    if "md" in formats:
        md_columns = (
            "model",
            "variant",
            "episodes",
            "return_mean",
            "crash_rate",
            "density_mean",
            "density_max",
            "dense_macs",
            "macs",
            "acs",
            "energy_pj",
            "energy_pj_paper",
            "energy_vs_ann",
        )
        layer_md = (
            "model",
            "layer",
            "kind",
            "density",
            "input_density",
            "dense_macs",
            "macs",
            "acs",
            "other_ops",
            "energy_pj",
        )
        text(
            "report.md",
            "# spikeprof profile\n\nPer decision; energy in pJ "
            f"({table.name} table).\n\n## Models\n\n{markdown_table(summary, md_columns)}\n"
            f"## Layers\n\n{markdown_table(layers, layer_md)}",
        )
    for name, plot in (
        ("density_per_layer.png", plot_density_per_layer),
        ("energy_per_decision.png", plot_energy_per_decision),
        ("density_over_time.png", plot_density_over_time),
    ):
        atomic_write(out / name, lambda tmp, plot=plot: plot(tmp, runs, table))
        written.append(out / name)
    return written


# -- figures ----------------------------------------------------------------------------------


def _figure(width: float, height: float):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt, plt.figure(figsize=(width, height), dpi=110)


def _save(plt, fig, path: Path) -> None:
    fig.savefig(path, format="png", metadata={"Software": None})
    plt.close(fig)


def _spiking(runs: Sequence[RolloutProfile]) -> list[RolloutProfile]:
    return [run for run in runs if run.result.neuron_layers]


def _no_data(plt, fig, path: Path, title: str) -> None:
    fig.suptitle(title)
    fig.text(0.5, 0.5, "no spiking neurons in the profiled models", ha="center", va="center")
    _save(plt, fig, path)


def plot_density_per_layer(path: Path, runs: Sequence[RolloutProfile], table: energy.EnergyTable) -> None:
    """Per-layer output spike density, one panel per spiking model side by side (+1 and -1 stacked)."""
    spiking = _spiking(runs)
    title = "Spike density per layer (non-zero outputs, % of neuron outputs)"
    height = 1.4 + 0.28 * max((len(r.result.neuron_layers) for r in spiking), default=4)
    plt, fig = _figure(5.2 * max(len(spiking), 1) + 1.5, height)
    if not spiking:
        return _no_data(plt, fig, path, title)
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
        ax.set_xlabel("spike density (%)")
        ax.set_title(f"{run.name} ({run.variant}), mean {100 * run.result.density:.2f} %", fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(plt, fig, path)


def plot_energy_per_decision(path: Path, runs: Sequence[RolloutProfile], table: energy.EnergyTable) -> None:
    """Energy per decision per model: MAC, AC and other-arithmetic parts stacked; paper estimate marked."""
    rows = summary_rows(runs, table)
    plt, fig = _figure(max(4.5, 1.6 * len(rows) + 2.5) + 2.6, 4.2)
    ax = fig.add_subplot()
    x = range(len(rows))
    mac = [row["energy_mac_pj"] / 1e6 for row in rows]
    ac = [row["energy_ac_pj"] / 1e6 for row in rows]
    other = [row["energy_other_pj"] / 1e6 for row in rows]
    ax.bar(x, mac, color="#3b75af", label=f"MACs x {table.e_mac:g} pJ")
    ax.bar(x, ac, bottom=mac, color="#e08a2c", label=f"ACs x {table.e_ac:g} pJ")
    ax.bar(
        x,
        other,
        bottom=[m + a for m, a in zip(mac, ac, strict=True)],
        color="#8c8c8c",
        label="norm, softmax, scale, membrane, elementwise",
    )
    ax.scatter(
        x,
        [row["energy_pj_paper"] / 1e6 for row in rows],
        marker="D",
        color="black",
        zorder=3,
        label="paper formula (appendix)",
    )
    for i, row in enumerate(rows):
        ax.text(
            i, row["energy_pj"] / 1e6, f"{row['energy_pj'] / 1e6:.3g}", ha="center", va="bottom", fontsize=8
        )
    ax.set_xticks(list(x), [f"{row['model']}\n({row['variant']})" for row in rows], fontsize=8)
    ax.set_ylabel("energy per decision (µJ)")
    ax.set_title(f"Energy per decision, compute only ({table.name} table, 45 nm)", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    _save(plt, fig, path)


def plot_density_over_time(path: Path, runs: Sequence[RolloutProfile], table: energy.EnergyTable) -> None:
    """Spike density of every spiking layer at every time step t, a heatmap per spiking model."""
    spiking = _spiking(runs)
    title = "Spike density over the T time steps (% of neuron outputs)"
    height = 1.6 + 0.28 * max((len(r.result.neuron_layers) for r in spiking), default=4)
    plt, fig = _figure(4.8 * max(len(spiking), 1) + 1.5, height)
    if not spiking:
        return _no_data(plt, fig, path, title)
    axes = fig.subplots(1, len(spiking), squeeze=False)[0]
    for ax, run in zip(axes, spiking, strict=True):
        layers = run.result.neuron_layers
        steps = max(len(lay.steps) for lay in layers)
        grid = [
            [100 * s.density for s in lay.steps] + [math.nan] * (steps - len(lay.steps)) for lay in layers
        ]
        image = ax.imshow(grid, aspect="auto", cmap="viridis", vmin=0)
        bright = 0.6 * max((v for row in grid for v in row if not math.isnan(v)), default=0.0)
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
        ax.set_xlabel("time step t")
        ax.set_title(f"{run.name} ({run.variant})", fontsize=9)
        fig.colorbar(image, ax=ax, label="density (%)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    _save(plt, fig, path)
