"""The energy rows of the reports: ``energy.csv``, the estimator columns of ``summary.csv``, report.md's
energy section. Every energy in pJ per decision (columns: ``reporting.columns``)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from spikeprof.profiler.energy.ranges import Range
from spikeprof.reporting.energy_breakeven import COUNTERPART, WHOLE
from spikeprof.reporting.energy_models import EnergyReport, ModelEnergy, notes

NET = "(net)"


def _zero(value: Range) -> bool:
    return value.low == value.central == value.high == 0


def _energy_row(energy: ModelEnergy, layer: str, t: int | None, component: str,
                value: Range) -> dict[str, Any]:
    return {"model": energy.run.name, "layer": layer, "t": t, "estimator": energy.model.spec,
            "dataflow": energy.model.dataflow or "", "component": component, "pJ": value.central,
            "low": value.low, "high": value.high}


def energy_rows(report: EnergyReport) -> list[dict[str, Any]]:
    """``energy.csv`` (``columns.ENERGY``): per model and estimator, each layer's components (a spiking
    neuron layer's split over its time steps t where that split adds up exactly), then ``(net)``."""
    rows = []
    for run in report.runs:
        for model in report.models:
            energy = report.of(run, model)
            for layer in run.result.layers:
                steps = energy.step_components.get(layer.name)
                if steps:
                    rows += [_energy_row(energy, layer.name, t, name, value) for t, parts in steps
                             for name, value in parts.items() if not _zero(value)]
                else:
                    parts = energy.estimate.layers[layer.name]
                    rows += [_energy_row(energy, layer.name, None, name, value)
                             for name, value in parts.items() if not _zero(value)]
            rows += [_energy_row(energy, NET, None, name, value)
                     for name, value in energy.estimate.components.items()]
    return rows


def summary_energy(report: EnergyReport) -> dict[str, dict[str, Any]]:
    """{model: the estimator columns of its summary row} (``columns.estimator_columns``): the ratios to
    the ANN with shared constants (``EnergyReport.shared_ratio``)."""
    out: dict[str, dict[str, Any]] = {}
    for run in report.runs:
        row: dict[str, Any] = {}
        for model in report.models:
            total, ratio = report.of(run, model).total, report.shared_ratio(run, model)
            spec = model.spec
            row[f"energy_pj[{spec}]"] = total.central
            row[f"energy_pj_low[{spec}]"] = total.low
            row[f"energy_pj_high[{spec}]"] = total.high
            row[f"vs_ann[{spec}]"] = ratio.central if ratio else None
            row[f"vs_ann_low[{spec}]"] = ratio.low if ratio else None
            row[f"vs_ann_high[{spec}]"] = ratio.high if ratio else None
        out[run.name] = row
    return out


def uj(value: Range) -> str:
    """``17.2 [15.1, 20.3]`` in µJ (one figure when the range is a point)."""
    c, lo, hi = (value.central / 1e6, value.low / 1e6, value.high / 1e6)
    return f"{c:.4g}" if value.is_exact else f"{c:.4g} [{lo:.4g}, {hi:.4g}]"


def times(value: Range | None) -> str:
    """``1.81x [1.2, 2.4]`` (``-`` for no ratio; one figure when the range is a point)."""
    if value is None:
        return "-"
    return f"{value.central:.2f}x" if value.is_exact else (
        f"{value.central:.2f}x [{value.low:.2f}, {value.high:.2f}]")


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{significant(100 * value)} %"


def models_doc(report: EnergyReport) -> list[dict[str, Any]]:
    """summary.json's ``energy_models``: each selected estimator with what it includes, excludes, sources."""
    docs = []
    for model in report.models:
        info = model.info
        source = model.hardware.source if model.hardware is not None else info.sources
        docs.append({"spec": model.spec, "estimator": info.name, "dataflow": model.dataflow,
                     "includes": info.includes, "excludes": info.excludes, "sources": source, "unit": "pJ"})
    return docs


def notes_doc(report: EnergyReport) -> dict[str, dict[str, list[str]]]:
    """{model: {spec: notes}} for summary.json (models with no notes under a spec left out)."""
    out: dict[str, dict[str, list[str]]] = {}
    for run in report.runs:
        found = {m.spec: notes(report.of(run, m)) for m in report.models}
        out[run.name] = {spec: lines for spec, lines in found.items() if lines}
    return out


def markdown_energy(report: EnergyReport, breakeven: Sequence[dict[str, Any]]) -> str:
    """report.md's energy section: estimators x models with ranges, break-even, notes and sources."""
    ref = report.reference.name if report.reference is not None else None
    names = [run.name for run in report.runs]
    lines = ["## Energy by estimator", "",
             f"Per {report.unit}, µJ: central [low, high] (every constant at its low / high end; interval "
             "arithmetic, constants independent, so a conservative bound, not a confidence interval)"
             + (f"; ratio to {ref} (its own ratio: 1) [low, high] with each constant both nets share at one "
                "value for both (every corner)." if ref else "; no ann model profiled, so no ratios."),
             "", "| estimator | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for model in report.models:
        cells = [f"{uj(report.of(run, model).total)}<br>{times(report.shared_ratio(run, model))}"
                 if ref else uj(report.of(run, model).total) for run in report.runs]
        lines.append(f"| {model.spec} | " + " | ".join(cells) + " |")
    lines += ["", "Each estimator's components per layer (and per time step t for spiking neuron layers): "
              "`energy.csv`; side by side: `energy_per_decision.png`.", ""]
    if any(m.dataflow == "event" for m in report.models):
        lines += ["The event dataflow charges each spike event its exact fan-out of weight reads and target "
                  "read-modify-writes; a synaptic op with real-valued inputs falls back to the dense rule. "
                  "An ANN has no spike inputs, so under an event-dataflow estimator every one of its "
                  "synaptic ops falls back: it is charged as on a dense accelerator (its figure equals the "
                  "dense dataflow's), the SNN as on a neuromorphic core, both with the same memory levels.",
                  ""]
    lines += _breakeven_section(report, breakeven) + _notes_section(report) + _sources_section(report)
    return "\n".join(lines) + "\n"


def _breakeven_section(report: EnergyReport, breakeven: Sequence[dict[str, Any]]) -> list[str]:
    if not breakeven:
        return []
    ann = report.reference.name if report.reference else "the ANN"
    lines = ["## Break-even input spike density", "",
             "d: input spike density of the spike-driven synaptic layers (non-zero inputs / inputs). "
             "Spike-driven vs counterpart (`(net)`): all those layers at one common d against the same "
             "layers run densely for one step per decision (MACs); the SNN figure is at each layer's own "
             f"measured density. Whole vs {ann} (`(whole net)`): the whole spiking net, linear in d from its "
             "floor (no spikes at all) through its measured energy. d* <= 0 (`none`): it never wins, even "
             "without spikes. [low, high]: d* with every constant at its low end and at its high end, the "
             "smaller first (a sensitivity; the central d* need not lie between them). Per layer: "
             "`breakeven.csv`; plot: `breakeven.png`.", "",
             "| spiking model | estimator | compared | measured d | d* [low, high] | verdict | SNN µJ | "
             "floor µJ | ANN µJ |", "|---|---|---|---|---|---|---|---|---|"]
    for row in breakeven:
        if row["layer"] not in (NET, WHOLE):
            continue
        star = _pct(row["breakeven"]) if row["breakeven"] is None or row["breakeven"] > 0 else "none"
        low, high = row["breakeven_low"], row["breakeven_high"]
        if star != "none" and low is not None and low != high:
            star += f" [{_pct(low)}, {_pct(high)}]"
        versus = ("spike-driven vs counterpart" if row["versus"] == COUNTERPART
                  else f"whole vs {row['versus']}")
        lines.append(f"| {row['model']} | {row['estimator']} | {versus} | {_pct(row['density'])} | {star} | "
                     f"{row['verdict']} | {significant(row['snn_pj'] / 1e6)} | "
                     f"{significant(row['floor_pj'] / 1e6)} | {significant(row['ann_pj'] / 1e6)} |")
    return [*lines, ""]


def _notes_section(report: EnergyReport) -> list[str]:
    lines = []
    for run in report.runs:
        for model in report.models:
            lines += [f"- {run.name}, {model.spec}: {note}" for note in notes(report.of(run, model))]
    return ["## Notes on the estimates", "", *lines, ""] if lines else []


def _sources_section(report: EnergyReport) -> list[str]:
    lines = ["## Estimators: what each includes, excludes, and the sources of its constants", ""]
    for doc in models_doc(report):
        lines += [f"- **{doc['spec']}**: includes {doc['includes']}. Excludes: {doc['excludes']}. "
                  f"Sources: {doc['sources']}."]
    lines += ["", f"Compute energies: the {report.table.name} table (e_mac {report.table.e_mac:g}, e_ac "
              f"{report.table.e_ac:g}, e_add {report.table.e_add:g}, e_mult {report.table.e_mult:g} pJ); "
              "every constant with its range: `spikeprof energy-models`."]
    return lines


# -- report.md's numbers: 4 significant digits, densities in %, energies in µJ --------------------

#: Significant digits of report.md's numbers (the CSVs keep 10).
DIGITS = 4
_SI = ((1e9, 1e9, " G"), (1e6, 1e6, " M"), (1e4, 1e3, " k"))  # (from, divide by, suffix)


def significant(value: float, digits: int = DIGITS) -> str:
    """``value`` with ``digits`` significant digits, positional (``0.00007948``, ``2168``, ``16.16``)."""
    if value == 0 or not math.isfinite(value):
        return f"{value:g}"
    decimals = digits - 1 - math.floor(math.log10(abs(value)))
    rounded = round(value, decimals)  # decimals < 0: 9530581 -> 9531000
    text = f"{rounded:.{max(decimals, 0)}f}"
    return text.rstrip("0").rstrip(".") if "." in text else text


def count(value: float) -> str:
    """A per-decision count: 4 significant digits, ``k`` / ``M`` / ``G`` from 10,000 (``10.04 M``)."""
    for start, scale, suffix in _SI:
        if abs(value) >= start:
            return significant(value / scale) + suffix
    return significant(value)


def markdown_unit(column: str) -> str:
    """The unit report.md writes ``column`` in: ``%`` (densities), ``µJ`` (pJ energies), ``×`` (ratios to
    the ANN), else ``""``."""
    if "density" in column:
        return "%"
    if "vs_ann" in column:
        return "×"
    return "µJ" if "_pj" in column else ""


def markdown_cell(column: str, value: float) -> str:
    """report.md's cell of the number ``value`` in ``column``: densities in %, energies in µJ, other
    numbers (counts, returns, ratios) with 4 significant digits, counts from 10,000 with k / M / G."""
    unit = markdown_unit(column)
    if unit == "%":
        return significant(100 * value)
    if unit == "µJ":
        return significant(value / 1e6)
    return count(value)
