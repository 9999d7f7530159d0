"""The profile report: every table and figure of ``spikeprof profile``, written atomically into one folder.

Every count and energy in the tables is **per decision** (one environment step = one forward of
the agent over its T time steps), averaged over all decisions of the profiled episodes; energy
is in pJ (``energy_pj_episode``: per episode). Files (:func:`write_report`):

* ``layers.csv``: one row per model and layer (``columns.LAYER``);
* ``timesteps.csv``: one row per model, spiking layer and time step ``t`` (``columns.TIMESTEP``);
* ``summary.csv`` / ``summary.json``: one row per model (``columns.SUMMARY``); the JSON also
  records the run (seed, episodes, energy table, versions) and any unclassified ops;
* ``density_per_layer.png``, ``energy_per_decision.png``, ``density_over_time.png`` (``figures``);
* with ``formats`` ``json`` / ``md``: ``layers.json`` + ``timesteps.json`` / ``report.md``.

Numbers are written with 10 significant digits, so the same profile gives byte-identical CSVs.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from spikeprof.files import atomic_write, atomic_write_text, cell, csv_text, json_text
from spikeprof.profiler import energy
from spikeprof.reporting import columns, figures
from spikeprof.reporting.rollouts import RolloutProfile
from spikeprof.reporting.tables import layer_rows, summary_rows, timestep_rows

FORMATS = ("csv", "json", "md")
_FIGURES = (
    ("density_per_layer.png", figures.plot_density_per_layer),
    ("energy_per_decision.png", figures.plot_energy_per_decision),
    ("density_over_time.png", figures.plot_density_over_time),
)


def markdown_table(rows: Sequence[dict[str, Any]], names: Sequence[str]) -> str:
    """A Markdown table of ``rows`` with the columns ``names`` (cells as in the CSVs)."""
    lines = ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]
    for row in rows:
        lines.append("| " + " | ".join(cell(row.get(c)) for c in names) + " |")
    return "\n".join(lines) + "\n"


def markdown_report(
    summary: Sequence[dict[str, Any]], layers: Sequence[dict[str, Any]], table_name: str
) -> str:
    """``report.md``: the models and layers tables, with the columns marked ``in_markdown``."""
    return (
        "# spikeprof profile\n\nPer decision; energy in pJ "
        f"({table_name} table).\n\n## Models\n\n{markdown_table(summary, columns.SUMMARY_MARKDOWN)}\n"
        f"## Layers\n\n{markdown_table(layers, columns.LAYER_MARKDOWN)}"
    )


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
        written.append(atomic_write_text(out / name, content))

    text("layers.csv", csv_text(layers, columns.LAYER_COLUMNS))
    text("timesteps.csv", csv_text(steps, columns.TIMESTEP_COLUMNS))
    text("summary.csv", csv_text(summary, columns.SUMMARY_COLUMNS))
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
        text("report.md", markdown_report(summary, layers, table.name))
    for name, plot in _FIGURES:
        written.append(atomic_write(out / name, lambda handle, plot=plot: plot(handle, runs, table)))
    return written
