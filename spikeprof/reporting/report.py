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
* ``report.md`` (with an energy section: estimators x models with ranges, break-even, notes,
  sources); with ``formats`` ``json``: ``layers.json`` + ``timesteps.json``.

Numbers are written with 10 significant digits, so the same profile gives byte-identical CSVs.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from spikeprof.files import atomic_write, atomic_write_text, cell, csv_text, json_text, write_folder
from spikeprof.profiler import energy
from spikeprof.profiler.energy.scenarios import Scenario, select_scenarios
from spikeprof.reporting import columns, energy_figures, figures
from spikeprof.reporting.energy_breakeven import NetLines, analyse
from spikeprof.reporting.energy_models import EnergyModel, EnergyReport, energy_report, parse_specs
from spikeprof.reporting.energy_sensitivity import base_scenario, crossings, plot_sensitivity, sensitivity
from spikeprof.reporting.energy_tables import (
    energy_rows,
    markdown_energy,
    models_doc,
    notes_doc,
    summary_energy,
)
from spikeprof.reporting.energy_verdict import plot_verdict, sentences, verdict_rows
from spikeprof.reporting.rollouts import RolloutProfile
from spikeprof.reporting.tables import layer_rows, summary_rows, timestep_rows

FORMATS = ("csv", "json", "md")
_FIGURES = (
    ("density_per_layer.png", figures.plot_density_per_layer),
    ("density_over_time.png", figures.plot_density_over_time),
)


def markdown_table(rows: Sequence[dict[str, Any]], names: Sequence[str]) -> str:
    """A Markdown table of ``rows`` with the columns ``names``, for reading: the CSVs' column names, a
    first row of units (densities in %, energies in µJ), numbers with 4 significant digits
    (``energy_tables.markdown_cell``; the CSVs keep every digit), numeric columns right-aligned;
    text cells as in the CSVs."""
    from spikeprof.reporting.energy_tables import markdown_cell, markdown_unit

    def number(value: Any) -> bool:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and value == value  # not NaN

    numeric = [any(number(row.get(c)) for row in rows) for c in names]
    units = ["*unit*" if i == 0 else markdown_unit(c) for i, c in enumerate(names)]
    lines = ["| " + " | ".join(names) + " |", "|" + "".join("---:|" if n else "---|" for n in numeric),
             "| " + " | ".join(units) + " |"]
    for row in rows:
        lines.append("| " + " | ".join(markdown_cell(c, row[c]) if number(row.get(c)) else cell(row.get(c))
                                       for c in names) + " |")
    return "\n".join(lines) + "\n"


def markdown_report(
    summary: Sequence[dict[str, Any]], layers: Sequence[dict[str, Any]], table_name: str, energy: str = "",
    unit: str = "decision",
) -> str:
    """``report.md``: the models table, ``energy`` (the energy section), the layers table (columns marked
    ``in_markdown``; the models table's energy is the compute-only layerwise figure). Counts and energies
    per ``unit``; numbers for reading (``markdown_table``), the exact ones in the CSVs."""
    return (
        f"# spikeprof profile\n\nPer {unit}; energies in µJ ({table_name} table), densities in % of the "
        "outputs (or inputs) that are non-zero, counts with k = thousand and M = million; 4 significant "
        "digits (the CSVs hold every digit, their energies in pJ and densities as fractions 0..1)."
        f"\n\n## Models\n\n{markdown_table(summary, columns.SUMMARY_MARKDOWN)}\n"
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
    scenarios: Sequence[Scenario] | None = None,
    figures: bool = True,
) -> ReportFiles:
    """Write every report file into the folder ``out``, as a unit (``files.write_folder``: a reader
    sees the previous report or this one, never a mix; other files in ``out`` are kept); return the
    paths written. ``report.md`` is always written; ``formats`` may add ``json``.

    ``energy_models``: the selected estimators (``energy_models.parse_specs``; None: the default);
    ``scenarios``: the deployment scenarios of ``verdict.csv`` (``scenarios.select_scenarios``; None:
    every built-in); ``figures``: False leaves the PNGs out (a sweep's trials: their tables are what
    the sweep aggregates and plots).
    """
    chosen = tuple(scenarios) if scenarios is not None else select_scenarios(None)
    document: dict[str, Any] = {}
    paths = write_folder(Path(out), REPORT_FILES, lambda folder: _write_files(
        folder, runs, table, formats=formats, run_info=run_info, energy_models=energy_models,
        scenarios=chosen, document=document, figures=figures))
    return ReportFiles(paths, document)


class ReportFiles(list):
    """The paths a report wrote (a list, in writing order) and ``summary``: the summary.json document
    they hold, in memory (what the console prints)."""

    def __init__(self, paths: Sequence[Path], summary: dict[str, Any]) -> None:
        super().__init__(paths)
        self.summary = summary


#: Every file name a report folder may hold from spikeprof (owned by the unit write: an old one the
#: new report does not write is dropped, so no file of an earlier run stays beside a newer one).
REPORT_FILES = frozenset({
    "layers.csv", "timesteps.csv", "summary.csv", "energy.csv", "breakeven.csv", "summary.json",
    "layers.json", "timesteps.json", "report.md", "density_per_layer.png", "density_over_time.png",
    "energy_per_decision.png", "breakeven.png", "training_step.csv", "verdict.csv", "verdict.png",
    "sensitivity.png",
})


def _write_files(
    out: Path,
    runs: Sequence[RolloutProfile],
    table: energy.EnergyTable,
    *,
    formats: Sequence[str],
    run_info: dict[str, Any] | None,
    energy_models: Sequence[EnergyModel] | None,
    scenarios: Sequence[Scenario],
    document: dict[str, Any],
    figures: bool = True,
) -> list[Path]:
    models = tuple(energy_models) if energy_models is not None else parse_specs(None)
    report = energy_report(runs, models, table)
    layers, steps, summary = layer_rows(runs, table), timestep_rows(runs), summary_rows(runs, table)
    extra = summary_energy(report)
    summary = [{**row, **extra[row["model"]]} for row in summary]
    analysis = analyse(report)
    breakeven = analysis.rows
    written: list[Path] = []

    def text(name: str, content: str) -> None:
        written.append(atomic_write_text(out / name, content))

    text("layers.csv", csv_text(layers, columns.LAYER_COLUMNS))
    text("timesteps.csv", csv_text(steps, columns.TIMESTEP_COLUMNS))
    text("summary.csv", csv_text(summary, columns.names(columns.summary_table([m.spec for m in models]))))
    text("energy.csv", csv_text(energy_rows(report), columns.ENERGY_COLUMNS))
    text("breakeven.csv", csv_text(breakeven, columns.BREAKEVEN_COLUMNS))
    verdict = verdict_rows(report, breakeven, scenarios)
    base = base_scenario(scenarios)
    tornadoes = sensitivity(runs, report.reference, base) if verdict and base is not None else []
    said = sentences(verdict, crossings(tornadoes), base.name if base is not None else "")
    if verdict:
        text("verdict.csv", csv_text(verdict, columns.VERDICT_COLUMNS))
    unclassified = {
        run.name: [{"layer": op.layer, "op": op.op, "calls": op.calls} for op in run.result.unclassified]
        for run in runs
    }
    document.update({
        "run": dict(run_info or {}),
        "energy_table": {**table.as_dict(), "unit": "pJ"},
        "energy_models": models_doc(report),
        "reference_ann": report.reference.name if report.reference is not None else None,
        "models": summary,
        "energy_notes": notes_doc(report),
        "unclassified": unclassified,
        "nonfinite_layers": {run.name: list(run.result.nonfinite_layers) for run in runs
                             if run.result.nonfinite_layers},
        "verdict": said,
    })
    text("summary.json", json_text(document))
    if "json" in formats:
        text("layers.json", json_text(layers))
        text("timesteps.json", json_text(steps))
    energy_md = markdown_energy(report, breakeven)
    if verdict:
        energy_md = ("## Verdict\n\n" + "".join(f"- {line}\n" for line in said)
                     + "\nVerdicts use the shared-constant range (each constant one value for both nets, "
                     "every corner); the conservative one, each net on its own, is beside it in "
                     "`verdict.csv`, `verdict.png`.\n\n" + energy_md)
    text("report.md", markdown_report(summary, layers, table.name, energy_md, unit=report.unit))
    if not figures:
        return written
    for name, plot in _FIGURES:
        written.append(atomic_write(out / name, lambda handle, plot=plot: plot(handle, runs, table)))
    written += _energy_figures(out, report, analysis.lines)
    if verdict:
        written.append(atomic_write(out / "verdict.png",
                                    lambda handle: plot_verdict(handle, verdict, report.unit)))
    if tornadoes:
        written.append(atomic_write(out / "sensitivity.png", lambda handle: plot_sensitivity(
            handle, tornadoes, base, report.reference.name, report.unit)))
    return written


def _energy_figures(out: Path, report: EnergyReport, lines: Sequence[NetLines]) -> list[Path]:
    return [
        atomic_write(out / "energy_per_decision.png",
                     lambda handle: energy_figures.plot_energy_per_decision(handle, report)),
        atomic_write(out / "breakeven.png",
                     lambda handle: energy_figures.plot_breakeven(handle, report, lines)),
    ]
