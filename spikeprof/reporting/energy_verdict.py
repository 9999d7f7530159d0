"""``verdict.csv`` / ``verdict.png`` and one sentence per spiking model: does it save energy against the
ANN, under which estimator (the deployment each one stands for), and does the answer survive the
constants' ranges.

A row per spiking model and selected estimator (``columns.VERDICT``): the ratio of its energy per
decision to the reference ANN's, with its range when the constants both nets share take one value
for both (``EnergyReport.shared_ratio``: every corner of the memory levels' and the chip's ranges;
an estimator's internal constants stay independent) and the conservative interval-arithmetic range
beside it (``EnergyReport.ratio``), the whole net's break-even input spike density, and ``wins``
(the shared range below 1), ``loses`` (above 1) or ``depends`` (it straddles 1). Only reports with
an ANN and a spiking model have a verdict.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from spikeprof.reporting.energy_models import EnergyModel, EnergyReport
from spikeprof.reporting.figures import Target, new_figure, save_png

_PLATFORMS = {  # estimator -> (where the spiking net is priced, where the ANN is)
    "paper": ("the paper's formula (E_AC x T x density per FLOP)", "the paper's formula (E_MAC per FLOP)"),
    "paper:worst": ("the paper's formula at the densest layer", "the paper's formula (E_MAC per FLOP)"),
    "compute": ("45 nm compute only", "45 nm compute only"),
    "simple": ("SpikingJelly's simple estimate", "SpikingJelly's simple estimate"),
    "lemaire": ("Lemaire et al.'s accelerator model", "Lemaire et al.'s accelerator model"),
    "lemaire-exact": ("Lemaire et al.'s model, exact fan-outs", "Lemaire et al.'s model, exact fan-outs"),
}


def platforms(model: EnergyModel) -> tuple[str, str]:
    """(SNN platform, ANN platform) that ``model`` stands for, in words."""
    if model.estimator == "memory":
        return (f"45 nm accelerator with memory, {model.dataflow} dataflow",
                "45 nm accelerator with memory, dense dataflow")
    if model.estimator.startswith("hardware"):
        chip = model.hardware.name if model.hardware is not None else model.estimator.split(":", 1)[-1]
        return chip, f"{chip} (same chip: one synaptic op per MAC)"
    return _PLATFORMS.get(model.estimator, (model.estimator, model.estimator))


def verdict_of(low: float, high: float) -> str:
    return "wins" if high < 1 else "loses" if low > 1 else "depends"


def verdict_rows(report: EnergyReport, breakeven: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows of ``verdict.csv`` (``columns.VERDICT``); none without a reference ANN."""
    ref = report.reference
    if ref is None:
        return []
    whole = {(row["model"], row["estimator"]): row["breakeven"] for row in breakeven
             if row["layer"] == "(whole net)"}
    rows = []
    for run in report.runs:
        if not run.result.neuron_layers:
            continue
        for model in report.models:
            ratio, shared = report.ratio(run, model), report.shared_ratio(run, model)
            if ratio is None or shared is None:
                continue
            snn, ann = platforms(model)
            d = whole.get((run.name, model.spec))
            rows.append({
                "model": run.name, "baseline": ref.name, "scenario": model.spec, "snn_platform": snn,
                "ann_platform": ann, "weight_reuse": model.reuse if model.estimator == "memory" else "",
                "precision": report.table.name, "ratio": shared.central, "ratio_low": shared.low,
                "ratio_high": shared.high, "ratio_independent_low": ratio.low,
                "ratio_independent_high": ratio.high,
                "breakeven_density": d if d is not None and 0 < d <= 1 else None,
                "verdict": verdict_of(shared.low, shared.high),
            })
    return rows


def sentences(rows: Sequence[dict[str, Any]]) -> list[str]:
    """One sentence per spiking model: under which estimators it saves energy, loses, or depends."""
    out = []
    for model in dict.fromkeys(row["model"] for row in rows):
        mine = [row for row in rows if row["model"] == model]
        parts = []
        for verdict, words in (("wins", "saves energy under"), ("depends", "depends on the constants under"),
                               ("loses", "costs more under")):
            specs = [f"{row['scenario']} ({row['ratio']:.3g}x)" for row in mine if row["verdict"] == verdict]
            if specs:
                parts.append(f"{words} {', '.join(specs)}")
        reuse = {row["weight_reuse"]: row for row in mine if row["weight_reuse"]}
        flip = ""
        if len({row["verdict"] for row in reuse.values()}) > 1:
            flip = "; the memory estimators' verdict flips with the weight-reuse policy"
        out.append(f"{model} vs {mine[0]['baseline']}: " + "; ".join(parts) + flip + ".")
    return out


def plot_verdict(target: Target, rows: Sequence[dict[str, Any]]) -> None:
    """Each spiking model's energy ratio to the ANN per estimator: central point, low..high bar, 1x line."""
    models = list(dict.fromkeys(row["model"] for row in rows))
    specs = list(dict.fromkeys(row["scenario"] for row in rows))
    height = 1.2 + 0.32 * len(specs) * max(len(models), 1)
    _, fig = new_figure(7.6, height)
    ax = fig.subplots()
    colours = {"wins": "#2a9d4b", "depends": "#d08c00", "loses": "#c0392b"}
    ticks, labels, y = [], [], 0
    for model in models:
        for spec in specs:
            row = next((r for r in rows if r["model"] == model and r["scenario"] == spec), None)
            if row is None:
                continue
            colour = colours[row["verdict"]]
            ax.plot([row["ratio_independent_low"], row["ratio_independent_high"]], [y, y], color=colour,
                    lw=1, alpha=0.45, solid_capstyle="butt")
            ax.plot([row["ratio_low"], row["ratio_high"]], [y, y], color=colour, lw=4, solid_capstyle="butt")
            ax.plot([row["ratio"]], [y], "o", color=colour, markeredgecolor="black", ms=5)
            ax.text(max(row["ratio_high"], row["ratio_independent_high"]) * 1.08, y,
                    f"{row['ratio']:.3g}x {row['verdict']}", va="center", fontsize=7)
            ticks.append(y)
            labels.append(f"{model}: {spec}")
            y -= 1
        y -= 0.6
    ax.axvline(1.0, color="black", lw=1)
    ax.set_xscale("log")
    ax.set_yticks(ticks, labels, fontsize=7)
    ax.set_xlabel("energy per decision, spiking net / ANN (x, log scale)\nleft of the 1x line: the spiking "
                  "net saves energy", fontsize=8)
    lo = min(min(r["ratio_independent_low"] for r in rows), 0.5)
    hi = max(max(r["ratio_independent_high"] for r in rows), 2.0)
    ax.set_xlim(lo / 1.5, hi * 3.0)
    ax.grid(axis="x", alpha=0.3, which="both")
    ax.set_title("Verdict per estimator: thick bar = the shared constants (one value for both nets) over "
                 "their ranges,\nthin = every constant free per net (conservative), dot = central; green: "
                 "saves energy, red: costs more, amber: depends", fontsize=8)
    fig.tight_layout()
    save_png(fig, target)
