"""The profile report: every table and figure of ``spikeprof profile``, written atomically into one folder.

Every count and energy in the tables is **per decision** (one environment step = one forward of
the agent over its T time steps), averaged over all decisions of the profiled episodes; energy
is in pJ (``energy_pj_episode``: per episode). Files (:func:`write_report`):

* ``layers.csv``: one row per model and layer (``columns.LAYER``);
* ``timesteps.csv``: one row per model, spiking layer and time step ``t`` (``columns.TIMESTEP``);
* ``summary.csv`` / ``summary.json``: one row per model (``columns.SUMMARY``, then six columns per
  selected energy estimator: ``columns.estimator_columns``); the JSON also records the run (seed,
  episodes, energy table, versions), the estimators (what each includes / excludes, sources), the
  notes each estimate carries, and any unclassified ops;
* ``energy.csv``: tidy energy per model, layer (and time step), estimator and component (``columns.ENERGY``);
* ``breakeven.csv``: break-even input spike densities of the spiking models (``columns.BREAKEVEN``);
* ``density_per_layer.png``, ``density_over_time.png`` (``figures``), ``energy_per_decision.png``,
  ``breakeven.png`` (``energy_figures``);
* with ``formats`` ``json`` / ``md``: ``layers.json`` + ``timesteps.json`` / ``report.md`` (with an
  energy section: estimators x models with ranges, break-even, notes, sources).

Numbers are written with 10 significant digits, so the same profile gives byte-identical CSVs.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from spikeprof.files import atomic_write, atomic_write_text, cell, csv_text, json_text
from spikeprof.profiler import energy
from spikeprof.reporting import columns, energy_figures, figures
from spikeprof.reporting.energy_breakeven import all_lines, breakeven_rows
from spikeprof.reporting.energy_models import EnergyModel, EnergyReport, energy_report, parse_specs
from spikeprof.reporting.energy_tables import (
    energy_rows,
    markdown_energy,
    models_doc,
    notes_doc,
    summary_energy,
)
from spikeprof.reporting.rollouts import RolloutProfile
from spikeprof.reporting.tables import layer_rows, summary_rows, timestep_rows

FORMATS = ("csv", "json", "md")
_FIGURES = (
    ("density_per_layer.png", figures.plot_density_per_layer),
    ("density_over_time.png", figures.plot_density_over_time),
)


def markdown_table(rows: Sequence[dict[str, Any]], names: Sequence[str]) -> str:
    """A Markdown table of ``rows`` with the columns ``names`` (cells as in the CSVs)."""
    lines = ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]
    for row in rows:
        lines.append("| " + " | ".join(cell(row.get(c)) for c in names) + " |")
    return "\n".join(lines) + "\n"


def markdown_report(
    summary: Sequence[dict[str, Any]], layers: Sequence[dict[str, Any]], table_name: str, energy: str = "",
    unit: str = "decision",
) -> str:
    """``report.md``: the models table, ``energy`` (the energy section), the layers table (columns marked
    ``in_markdown``; the models table's energy is the compute-only layerwise figure)."""
    return (
        f"# spikeprof profile\n\nPer {unit}; energy in pJ "
        f"({table_name} table).\n\n## Models\n\n{markdown_table(summary, columns.SUMMARY_MARKDOWN)}\n"
        f"{energy + chr(10) if energy else ''}"
        f"## Layers\n\n{markdown_table(layers, columns.LAYER_MARKDOWN)}"
    )


def write_report(
    out: Path,
    runs: Sequence[RolloutProfile],
    table: energy.EnergyTable,
    *,
    formats: Sequence[str] = ("csv",),
    run_info: dict[str, Any] | None = None,
    energy_models: Sequence[EnergyModel] | None = None,
) -> list[Path]:
    """Write every report file into the existing folder ``out``; return the paths written.

    ``energy_models``: the selected estimators (``energy_models.parse_specs``; None: the default).
    """
    out = Path(out)
    models = tuple(energy_models) if energy_models is not None else parse_specs(None)
    report = energy_report(runs, models, table)
    layers, steps, summary = layer_rows(runs, table), timestep_rows(runs), summary_rows(runs, table)
    extra = summary_energy(report)
    summary = [{**row, **extra[row["model"]]} for row in summary]
    breakeven = breakeven_rows(report)
    written: list[Path] = []

    def text(name: str, content: str) -> None:
        written.append(atomic_write_text(out / name, content))

    text("layers.csv", csv_text(layers, columns.LAYER_COLUMNS))
    text("timesteps.csv", csv_text(steps, columns.TIMESTEP_COLUMNS))
    text("summary.csv", csv_text(summary, columns.names(columns.summary_table([m.spec for m in models]))))
    text("energy.csv", csv_text(energy_rows(report), columns.ENERGY_COLUMNS))
    text("breakeven.csv", csv_text(breakeven, columns.BREAKEVEN_COLUMNS))
    unclassified = {
        run.name: [{"layer": op.layer, "op": op.op, "calls": op.calls} for op in run.result.unclassified]
        for run in runs
    }
    document = {
        "run": dict(run_info or {}),
        "energy_table": {**table.as_dict(), "unit": "pJ"},
        "energy_models": models_doc(report),
        "reference_ann": report.reference.name if report.reference is not None else None,
        "models": summary,
        "energy_notes": notes_doc(report),
        "unclassified": unclassified,
    }
    text("summary.json", json_text(document))
    if "json" in formats:
        text("layers.json", json_text(layers))
        text("timesteps.json", json_text(steps))
    if "md" in formats:
        text("report.md", markdown_report(summary, layers, table.name, markdown_energy(report, breakeven),
                                          unit=report.unit))
    for name, plot in _FIGURES:
        written.append(atomic_write(out / name, lambda handle, plot=plot: plot(handle, runs, table)))
    written += _energy_figures(out, report)
    return written


def _energy_figures(out: Path, report: EnergyReport) -> list[Path]:
    lines = all_lines(report)
    return [
        atomic_write(out / "energy_per_decision.png",
                     lambda handle: energy_figures.plot_energy_per_decision(handle, report)),
        atomic_write(out / "breakeven.png",
                     lambda handle: energy_figures.plot_breakeven(handle, report, lines)),
    ]
