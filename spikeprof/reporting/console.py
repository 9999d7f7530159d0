"""The console's summary table of a written report, rendered from the report's own summary document
(what ``summary.json`` holds, in memory): one row per model, and the verdict sentences below it."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from spikeprof.profiler.energy.ranges import Range
from spikeprof.reporting.energy_tables import times, uj


def summary_table(summary: Mapping[str, Any]) -> Any:
    """A rich Table: behaviour, sparsity, and per selected estimator the energy per decision (or sample)
    and the ratio to the reference ANN with its shared-constant range."""
    from rich.markup import escape
    from rich.table import Table

    specs = [doc["spec"] for doc in summary["energy_models"]]
    agents = any(row.get("return_mean") is not None for row in summary["models"])
    ann = summary["reference_ann"]
    vs = f", ratio to {ann} [low, high: shared constants]" if ann else ""
    compute = summary["energy_table"]["name"]
    unit = "decision" if agents else "sample"
    table = Table(title=escape(f"per {unit}; energy uJ [low, high]{vs}; {compute} compute table"))
    behaviour = ("return", "crash/ep") if agents else ()
    for column in ("model", "variant", *behaviour, "density % mean/max", "MACs (M)", "ACs (M)",
                   *specs, "unclassified"):
        table.add_column(column, justify="left" if column in ("model", "variant") else "right")
    for row in summary["models"]:
        density = (f"{100 * row['density_mean']:.2f} / {100 * row['density_max']:.2f}"
                   if row["density_mean"] is not None else "-")
        cells = []
        for spec in specs:
            energy = Range(row[f"energy_pj_low[{spec}]"], row[f"energy_pj[{spec}]"],
                           row[f"energy_pj_high[{spec}]"])
            ratio = None if row[f"vs_ann[{spec}]"] is None else Range(
                row[f"vs_ann_low[{spec}]"], row[f"vs_ann[{spec}]"], row[f"vs_ann_high[{spec}]"])
            cells.append(escape(f"{uj(energy)}\n{times(ratio)}" if ann else uj(energy)))
        shown = (f"{row['return_mean']:.2f}", f"{row['crash_rate']:.2f}") if agents else ()
        table.add_row(row["model"], row["variant"], *shown, density, f"{row['macs'] / 1e6:.3f}",
                      f"{row['acs'] / 1e6:.3f}", *cells, str(row["unclassified_ops"]))
    return table


def print_summary(summary: Mapping[str, Any]) -> None:
    """Print ``summary_table`` (wide enough not to wrap in a pipe or a log) and each verdict sentence."""
    from rich.console import Console

    specs = summary["energy_models"]
    console = Console()
    if not console.is_terminal:  # rich would wrap a pipe or log at 80 columns
        console = Console(width=110 + 24 * len(specs))
    console.print(summary_table(summary))
    for line in summary.get("verdict", []):
        print(f"verdict: {line}")
