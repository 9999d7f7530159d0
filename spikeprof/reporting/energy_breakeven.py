"""Break-even input spike densities of the profiled spiking models per selected estimator (breakeven.csv).

Two comparisons, every energy in pJ per decision:

* **per synaptic layer and ``(net)``** (``versus = "counterpart"``): the engine's
  ``spikeprof.profiler.energy.breakeven``: each spike-driven synaptic layer against the same layer
  run densely for one time step (its ANN counterpart, derived from the spiking layer itself), and
  ``(net)``: all those layers together at one common input density. Energy is linear in the input
  density d, so d* is exact (the engine's docstring has the rules).
* **``(whole net)``** (``versus`` = the reference ANN's name, only with an ANN profiled): the
  whole spiking net against the profiled ANN model. ``floor_pj``: the spiking net with no spike
  at all (every AC, spike and spike-driven byte removed: what its real-valued layers, norms and
  membrane updates cost whatever the spike rate). Between that floor (d = 0) and the measured
  energy (d = the measured ``(net)`` density) the energy is taken as linear in d, every spike count
  scaled by the same factor: exact for the estimators' per-event terms, except the attention
  products of two spike tensors (coincidences, quadratic in d: below the measured density the line
  overstates them, so the true whole-net d* is, if anything, a little higher). d* =
  d_measured x (E_ann - floor) / (E_measured - floor); ``floor >= E_ann``: no spike rate makes the
  spiking net cheaper (``never wins``).

``breakeven`` / ``breakeven_low`` / ``breakeven_high``: d* at the central constants and the smaller /
larger of d* at the constants' low and high ends (a sensitivity, as in the engine).

The engine computes every figure (``breakeven.breakeven_report``: rows, fixed parts, the no-spike
floor; ``breakeven.whole_net``) once per run and estimator; this module scales them per decision
and formats them (``analyse``: the CSV rows and the figure's lines together).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from spikeprof.profiler.energy.breakeven import breakeven_report, whole_net
from spikeprof.profiler.energy.ranges import Range
from spikeprof.reporting.energy_models import EnergyModel, EnergyReport, context
from spikeprof.reporting.rollouts import RolloutProfile

WHOLE = "(whole net)"
COUNTERPART = "counterpart"
ENDS = ("low", "central", "high")
NEVER, ALWAYS, EVEN, FLAT = ("never wins (d* <= 0)", "always wins (d* >= 1)", "breaks even",
                             "no break-even (energy does not grow with density)")


@dataclass(frozen=True)
class NetLines:
    """What ``breakeven.png`` draws for one spiking run under one model, pJ per decision.

    ``at0`` / ``at1``: the spike-driven layers, all at input density 0 / 1 (a straight line between:
    one common density, as the engine's ``(net)`` d*); ``layers``: the same layers as measured, each at
    its own density (off that line where the layers' densities and fan-outs differ); ``counterpart``:
    their dense ANN counterpart; ``density``: the measured ``(net)`` input density;
    ``floor`` / ``measured``: the whole net at no spikes / as profiled; ``ann``: the reference ANN
    model (None without one); ``breakeven`` / ``whole_breakeven``: d* of the two comparisons.
    """

    run: str
    spec: str
    density: float
    at0: Range
    at1: Range
    layers: Range
    counterpart: Range
    floor: Range
    measured: Range
    ann: Range | None
    breakeven: float | None
    whole_breakeven: float | None


@dataclass(frozen=True)
class Analysis:
    """Every spiking run under every selected model: ``rows`` of ``breakeven.csv`` (``columns.BREAKEVEN``)
    and the ``lines`` of ``breakeven.png`` (runs without spike-driven synaptic layers have none)."""

    rows: list[dict[str, Any]]
    lines: list[NetLines]


def _verdict(star: float | None) -> str:
    return FLAT if star is None else ALWAYS if star >= 1 else NEVER if star <= 0 else EVEN


def _span(stars: dict[str, float | None]) -> tuple[float | None, float | None]:
    ends = [stars[end] for end in ("low", "high") if stars[end] is not None]
    return min(ends, default=None), max(ends, default=None)


def _one(report: EnergyReport, run: RolloutProfile, model: EnergyModel) -> tuple[list[dict[str, Any]],
                                                                                NetLines | None]:
    """The rows and the lines of ``run`` under ``model``, from one engine report."""
    found = breakeven_report(run.result, model.info, context(run, model, report.table))
    scale = 1 / run.decisions
    rows = [_row(run, model, row.layer, COUNTERPART, row.density, row.breakeven, row.low, row.high,
                 row.verdict, row.snn_pj * scale, row.ann_pj * scale, row.at0_pj * scale)
            for row in found.rows]
    net = found.net
    if net is None:
        return rows, None
    at0, at1, counterpart = net.at0_pj * scale, net.at1_pj * scale, net.ann_pj * scale
    slope = at1.central - at0.central
    star = (counterpart.central - at0.central) / slope if slope > 0 else None
    floor, measured = found.floor * scale, report.of(run, model).total
    ann = report.of(report.reference, model).total if report.reference is not None else None
    stars = whole_net(ann, floor, measured, net.density) if ann is not None else None
    lines = NetLines(run.name, model.spec, net.density, at0, at1, net.snn_pj * scale, counterpart, floor,
                     measured, ann, star, stars["central"] if stars is not None else None)
    if stars is not None:
        low, high = _span(stars)
        rows.append(_row(run, model, WHOLE, report.reference.name, net.density, stars["central"], low, high,
                         _verdict(stars["central"]), measured, ann, floor))
    return rows, lines


def analyse(report: EnergyReport) -> Analysis:
    """``breakeven.csv``'s rows and ``breakeven.png``'s lines of every spiking run and selected model."""
    rows: list[dict[str, Any]] = []
    lines: list[NetLines] = []
    for run in report.runs:
        if not run.result.neuron_layers:
            continue
        for model in report.models:
            found, drawn = _one(report, run, model)
            rows += found
            if drawn is not None:
                lines.append(drawn)
    return Analysis(rows, lines)


def breakeven_rows(report: EnergyReport) -> list[dict[str, Any]]:
    """Rows of ``breakeven.csv`` (``columns.BREAKEVEN``) for every spiking run and selected model."""
    return analyse(report).rows


def all_lines(report: EnergyReport) -> list[NetLines]:
    """The lines of every spiking run under every model (runs without eligible layers left out)."""
    return analyse(report).lines


def _row(run: RolloutProfile, model: EnergyModel, layer: str, versus: str, density: float,
         star: float | None, low: float | None, high: float | None, verdict: str, snn: Range, ann: Range,
         floor: Range) -> dict[str, Any]:
    return {"model": run.name, "layer": layer, "estimator": model.spec, "dataflow": model.dataflow or "",
            "versus": versus, "density": density, "breakeven": star, "breakeven_low": low,
            "breakeven_high": high, "verdict": verdict, "snn_pj": snn.central, "ann_pj": ann.central,
            "floor_pj": floor.central}


def summary_of(rows: Sequence[dict[str, Any]], model: str, spec: str) -> dict[str, dict[str, Any]]:
    """{layer: row} of ``model`` under ``spec`` (for report.md and the README's answer)."""
    return {row["layer"]: row for row in rows if row["model"] == model and row["estimator"] == spec}
