"""``verdict.csv`` / ``verdict.png`` and one sentence per spiking model: does it save energy against the
ANN, in which deployment scenario, and does the answer survive the constants' ranges.

Rows (``columns.VERDICT``) per spiking model: one per **scenario** (``energy.scenarios``: the SNN on its
platform, the ANN on its own, each with its dataflow, weight reuse and precision; ``kind`` deployment,
formula or same chip) and one per selected **estimator** (kind ``estimator``: both nets priced by that
one estimator, as ``summary.csv``'s ratios). Each row: the ratio of the spiking net's energy per
decision to the reference ANN's, its range when every constant both nets use takes one value for both
(``energy.shared``: every corner) and the conservative interval-arithmetic range beside it, the whole
net's break-even input spike density, and ``wins`` (the shared range below 1), ``loses`` (above 1) or
``depends`` (it straddles 1). Only reports with an ANN and a spiking model have a verdict.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from spikeprof.profiler.energy.breakeven import floor_energy, input_density, whole_net
from spikeprof.profiler.energy.estimators import get_estimator
from spikeprof.profiler.energy.scenarios import (
    ACCELERATOR,
    DEPLOYMENT,
    Net,
    Scenario,
    estimator_name,
    scenario_ratio,
)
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


ESTIMATOR = "estimator"


def verdict_of(low: float, high: float) -> str:
    return "wins" if high < 1 else "loses" if low > 1 else "depends"


def net(run: Any) -> Net:
    """A report's run as a scenario prices it."""
    return Net(run.result, run.num_steps, run.decisions, run.param_bytes)


def scenario_row(run: Any, ref: Any, scenario: Scenario) -> dict[str, Any]:
    """One scenario's row for spiking ``run`` against the reference ANN ``ref``."""
    snn, ann = net(run), net(ref)
    e_snn, e_ann, shared, independent = scenario_ratio(scenario, snn, ann)
    side = scenario.snn
    ctx = side.context(run.num_steps, run.param_bytes).derive(run.result)
    floor = (floor_energy(run.result, get_estimator(estimator_name(side)), ctx) * (1 / run.decisions)
             + snn.static_energy(side))  # static power is paid whatever the spike rate
    density = input_density(run.result)
    d = whole_net(e_ann, floor, e_snn, density)["central"] if density is not None else None
    return {
        "model": run.name, "baseline": ref.name, "scenario": scenario.name, "kind": scenario.kind,
        "snn_platform": side.describe(), "ann_platform": scenario.ann.describe(),
        "weight_reuse": scenario.weight_reuse, "precision": scenario.precision, "ratio": shared.central,
        "ratio_low": shared.low, "ratio_high": shared.high, "ratio_independent_low": independent.low,
        "ratio_independent_high": independent.high, "snn_uj": e_snn.central / 1e6,
        "ann_uj": e_ann.central / 1e6, "breakeven_density": d if d is not None and 0 < d <= 1 else None,
        "verdict": verdict_of(shared.low, shared.high), "note": scenario.note,
        "structure": structure(scenario),
    }


def verdict_rows(report: EnergyReport, breakeven: Sequence[dict[str, Any]],
                 scenarios: Sequence[Scenario] = ()) -> list[dict[str, Any]]:
    """Rows of ``verdict.csv`` (``columns.VERDICT``): per spiking run, each scenario then each selected
    estimator; none without a reference ANN."""
    ref = report.reference
    if ref is None:
        return []
    whole = {(row["model"], row["estimator"]): row["breakeven"] for row in breakeven
             if row["layer"] == "(whole net)"}
    rows, names = [], {scenario.name for scenario in scenarios}
    for run in report.runs:
        if not run.result.neuron_layers:
            continue
        rows += [scenario_row(run, ref, scenario) for scenario in scenarios]
        for model in report.models:
            if model.spec in names:  # a scenario of the same name already prices both nets this way
                continue
            ratio, shared = report.ratio(run, model), report.shared_ratio(run, model)
            if ratio is None or shared is None:
                continue
            snn, ann = platforms(model)
            d = whole.get((run.name, model.spec))
            rows.append({
                "model": run.name, "baseline": ref.name, "scenario": model.spec, "kind": ESTIMATOR,
                "snn_platform": snn, "ann_platform": ann,
                "weight_reuse": model.reuse if model.estimator == "memory" else "",
                "precision": report.table.name, "ratio": shared.central, "ratio_low": shared.low,
                "ratio_high": shared.high, "ratio_independent_low": ratio.low,
                "ratio_independent_high": ratio.high,
                "snn_uj": report.of(run, model).total.central / 1e6,
                "ann_uj": report.of(ref, model).total.central / 1e6,
                "breakeven_density": d if d is not None and 0 < d <= 1 else None,
                "verdict": verdict_of(shared.low, shared.high), "note": "both nets priced by this estimator",
            })
    return rows


def structure(scenario: Scenario) -> dict[str, str]:
    """The structural choices of ``scenario`` by name (what a flip is named after)."""
    found = {}
    for who, side in (("SNN", scenario.snn), ("ANN", scenario.ann)):
        accel = side.platform.kind == ACCELERATOR
        found[f"the {who}'s platform"] = ACCELERATOR if accel else side.platform.name
        found[f"the {who}'s precision"] = side.precision_name
        if accel:
            found[f"the {who}'s buffer"] = side.platform.buffer.name
            found[f"the {who}'s dataflow"] = side.dataflow or ""
    found["the weight reuse"] = scenario.weight_reuse
    return found


def flips(rows: Sequence[dict[str, Any]]) -> list[tuple[str, dict[str, Any], dict[str, Any]]]:
    """(choice, row, other row) for every two deployment rows of one model that differ in exactly one
    structural choice and disagree on the verdict."""
    found = []
    deployed = [row for row in rows if row.get("kind") == DEPLOYMENT and "structure" in row]
    for i, a in enumerate(deployed):
        for b in deployed[i + 1:]:
            if a["model"] != b["model"] or a["verdict"] == b["verdict"]:
                continue
            keys = set(a["structure"]) | set(b["structure"])
            differ = [k for k in keys if a["structure"].get(k) != b["structure"].get(k)]
            if len(differ) == 1:
                found.append((differ[0], a, b))
    return found


def times(value: float) -> str:
    """A ratio for reading: 3 significant digits, whole numbers from 1000 (``0.275x``, ``2,433x``)."""
    return f"{value:.3g}x" if value < 1000 else f"{value:,.0f}x"


def _listed(rows: Sequence[dict[str, Any]], limit: int = 4) -> str:
    """The rows' scenarios with their ratios; more than ``limit``: the span of their ratios."""
    if len(rows) > limit:
        ratios = [row["ratio"] for row in rows]
        return f"{times(min(ratios))} to {times(max(ratios))}"
    return ", ".join(f"{row['scenario']} {times(row['ratio'])}" for row in rows)


_WORDS = (("wins", "saves energy"), ("depends", "depends on the constants"), ("loses", "costs more"))


def sentences(rows: Sequence[dict[str, Any]], crossings: Mapping[str, Sequence[str]] | None = None,
              base: str = "") -> list[str]:
    """One sentence per spiking model: in how many deployment scenarios it saves energy, costs more or
    depends on the constants, which single structural choice flips the verdict, which of the
    sensitivity's bars (``crossings``: {model: bar names} of scenario ``base``) cross 1x on their own,
    then the formula, same-chip and estimator rows each with its ratio and verdict."""
    out = []
    for model in dict.fromkeys(row["model"] for row in rows):
        mine = [row for row in rows if row["model"] == model]
        deployed = [row for row in mine if row.get("kind") == DEPLOYMENT]
        parts = []
        if deployed:
            counts = [f"{words} in {len(chosen)} ({_listed(chosen)})" for verdict, words in _WORDS
                      if (chosen := [row for row in deployed if row["verdict"] == verdict])]
            plural = "s" if len(deployed) > 1 else ""
            parts.append(f"of {len(deployed)} deployment scenario{plural} it " + ", ".join(counts))
            examples: dict[str, str] = {}
            for choice, a, b in flips(deployed):
                pair = f"{a['scenario']} {a['verdict']}, {b['scenario']} {b['verdict']}"
                examples.setdefault(choice, pair)
            if examples:
                named = "; on ".join(f"{choice} ({pair})" for choice, pair in examples.items())
                parts.append(f"the verdict flips on {named}")
            elif len({row["verdict"] for row in deployed}) == 1:
                parts.append("no single structural choice among them flips it")
        crossing = (crossings or {}).get(model)
        if crossing:
            parts.append(f"in the sensitivity of {base}, {', '.join(crossing)} alone can flip it")
        others = [row for row in mine if row.get("kind") != DEPLOYMENT]
        if others:
            parts.append(", ".join(f"{r['scenario']} {times(r['ratio'])} {r['verdict']}" for r in others))
        reuse = {row["weight_reuse"]: row for row in others if row.get("kind") == ESTIMATOR
                 and row.get("weight_reuse")}
        if len({row["verdict"] for row in reuse.values()}) > 1:
            parts.append("the memory estimators' verdict flips with the weight-reuse policy")
        out.append(f"{model} vs {mine[0]['baseline']}: " + "; ".join(parts) + ".")
    return out


_COLOURS = {"wins": "#2a9d4b", "depends": "#d08c00", "loses": "#c0392b"}
_KIND_LABEL = {DEPLOYMENT: "", "formula": "formula: ", "same chip": "", ESTIMATOR: "estimator: "}


def plot_verdict(target: Target, rows: Sequence[dict[str, Any]], unit: str = "decision") -> None:
    """One panel per spiking model, one line per scenario (then per estimator): its energy ratio to the
    ANN, the shared-constant range (thick), the conservative one (thin), the central value (dot), 1x."""
    models = list(dict.fromkeys(row["model"] for row in rows))
    order = sorted(dict.fromkeys((row["kind"], row["scenario"]) for row in rows),
                   key=lambda key: list(_KIND_LABEL).index(key[0]) if key[0] in _KIND_LABEL else 9)
    positions, y, previous = {}, 0.0, None
    for kind, scenario in dict.fromkeys(order):
        if previous is not None and kind != previous:
            y -= 0.7  # a gap between kinds
        positions[(kind, scenario)] = y
        previous, y = kind, y - 1
    height = 1.9 + 0.27 * len(positions)
    _, fig = new_figure(3.2 + 3.6 * len(models), height)
    axes = fig.subplots(1, len(models), sharex=True, sharey=True, squeeze=False)[0]
    lo = min(min(r["ratio_independent_low"] for r in rows), 0.5)
    hi = max(max(r["ratio_independent_high"] for r in rows), 2.0)
    for ax, model in zip(axes, models, strict=True):
        for row in (r for r in rows if r["model"] == model):
            yy, colour = positions[(row["kind"], row["scenario"])], _COLOURS[row["verdict"]]
            ax.plot([row["ratio_independent_low"], row["ratio_independent_high"]], [yy, yy], color=colour,
                    lw=1, alpha=0.45, solid_capstyle="butt")
            ax.plot([row["ratio_low"], row["ratio_high"]], [yy, yy], color=colour, lw=4,
                    solid_capstyle="butt")
            ax.plot([row["ratio"]], [yy], "o", color=colour, markeredgecolor="black", ms=4.5)
            ax.text(max(row["ratio_high"], row["ratio_independent_high"]) * 1.12, yy,
                    times(row["ratio"]), va="center", fontsize=6.5)
        ax.axvline(1.0, color="black", lw=1)
        ax.set_xscale("log")
        ax.set_xlim(lo / 1.5, hi * 4.0)
        ax.grid(axis="x", alpha=0.3, which="major")
        ax.set_title(f"{model} vs {rows[0]['baseline']}", fontsize=8)
        ax.set_xlabel(f"energy per {unit}, SNN / ANN (x, log)\n< 1x: the spiking net saves energy",
                      fontsize=7)
        ax.tick_params(axis="x", labelsize=7)
    labels = [f"{_KIND_LABEL.get(kind, kind + ': ')}{name}" for kind, name in positions]
    axes[0].set_yticks(list(positions.values()), labels, fontsize=7)
    axes[0].set_ylim(min(positions.values()) - 0.8, 0.8)
    fig.suptitle("Verdict per deployment scenario (each net on its platform), formula, same-chip view and "
                 "estimator\nthick bar: shared constants at one value for both nets; thin: each net's "
                 "constants free (conservative); green saves energy, red costs more, amber depends",
                 fontsize=7.5)
    fig.tight_layout()
    save_png(fig, target)
