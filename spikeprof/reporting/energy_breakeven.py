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
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

from spikeprof.profiler.energy.breakeven import NET, ann_energy, breakeven, eligible, snn_energy, what_if
from spikeprof.profiler.energy.estimators import EstimatorInfo
from spikeprof.profiler.energy.models import Context
from spikeprof.profiler.energy.ranges import Range
from spikeprof.profiler.result import LayerProfile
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


def silent(layer: LayerProfile) -> LayerProfile:
    """``layer`` with no spike anywhere: a neuron emits none (no reset adds, nothing routed); a layer
    with spike-driven ACs gets input density 0 (``breakeven.what_if``); any other layer as it is."""
    if layer.is_neuron:
        fired = layer.spikes_pos + layer.spikes_neg
        reset_adds, reset_mults = (c * fired for c in layer.reset_per_spike)
        traffic = {flow: replace(t, spikes_routed=0) for flow, t in layer.traffic.items()}
        return replace(layer, spikes_pos=0, spikes_neg=0, events=0,
                       other_adds=max(layer.other_adds - reset_adds, 0),
                       other_mults=max(layer.other_mults - reset_mults, 0),
                       neuron_ops=max(layer.neuron_ops - reset_adds - reset_mults, 0), traffic=traffic,
                       steps=())
    if layer.acs > 0 and layer.input_nnz > 0 and "event" in layer.traffic:
        return what_if(layer, 0.0)
    return layer


def floor_energy(run: RolloutProfile, model: EnergyModel, ctx: Context) -> Range:
    """The whole net with no spike at all, pJ per decision (see ``silent``)."""
    return silent_energy(run, model.info, ctx)


def silent_energy(run: RolloutProfile, info: EstimatorInfo, ctx: Context) -> Range:
    """``run``'s net with no spike at all under estimator ``info`` and ``ctx``, pJ per decision."""
    quiet = replace(ctx, density=0.0, worst_density=0.0)
    total = Range.sum(Range.sum(info.function(silent(layer), quiet)[0].values())
                      for layer in run.result.layers)
    return total * (1 / run.decisions)


def spike_density(run: RolloutProfile) -> float | None:
    """The measured input density of ``run``'s spike-driven synaptic layers together (None: none)."""
    layers = [layer for layer in run.result.layers if eligible(layer)]
    if not layers:
        return None
    return sum(lay.input_nnz for lay in layers) / sum(lay.input_numel for lay in layers)


def whole_breakeven(ann: Range, floor: Range, measured: Range, density: float) -> dict[str, float | None]:
    """The whole net's d* at each end (``ENDS``): density x (ann - floor) / (measured - floor)."""
    return _star(ann, floor, measured, density)


def _star(ann: Range, floor: Range, measured: Range, density: float) -> dict[str, float | None]:
    stars: dict[str, float | None] = {}
    for end in ENDS:
        rise = getattr(measured, end) - getattr(floor, end)
        stars[end] = density * (getattr(ann, end) - getattr(floor, end)) / rise if rise > 0 else None
    return stars


def _verdict(star: float | None) -> str:
    return FLAT if star is None else ALWAYS if star >= 1 else NEVER if star <= 0 else EVEN


def net_lines(report: EnergyReport, run: RolloutProfile, model: EnergyModel) -> NetLines | None:
    """The lines of ``run`` under ``model`` (None: no spike-driven synaptic layer)."""
    layers = [layer for layer in run.result.layers if eligible(layer)]
    if not layers:
        return None
    ctx, info, scale = context(run, model, report.table), model.info, 1 / run.decisions
    at0 = Range.sum(snn_energy(info, lay, ctx, 0.0) for lay in layers) * scale
    at1 = Range.sum(snn_energy(info, lay, ctx, 1.0) for lay in layers) * scale
    counterpart = Range.sum(ann_energy(info, lay, ctx) for lay in layers) * scale
    own = Range.sum(snn_energy(info, lay, ctx, lay.input_nnz / lay.input_numel) for lay in layers) * scale
    density = sum(lay.input_nnz for lay in layers) / sum(lay.input_numel for lay in layers)
    slope = at1.central - at0.central
    star = (counterpart.central - at0.central) / slope if slope > 0 else None
    floor, measured = floor_energy(run, model, ctx), report.of(run, model).total
    ann = report.of(report.reference, model).total if report.reference is not None else None
    whole = _star(ann, floor, measured, density)["central"] if ann is not None else None
    return NetLines(run.name, model.spec, density, at0, at1, own, counterpart, floor, measured, ann, star,
                    whole)


def _span(stars: dict[str, float | None]) -> tuple[float | None, float | None]:
    ends = [stars[end] for end in ("low", "high") if stars[end] is not None]
    return min(ends, default=None), max(ends, default=None)


def breakeven_rows(report: EnergyReport) -> list[dict[str, Any]]:
    """Rows of ``breakeven.csv`` (``columns.BREAKEVEN``) for every spiking run and selected model."""
    rows: list[dict[str, Any]] = []
    for run in report.runs:
        if not run.result.neuron_layers:
            continue
        for model in report.models:
            rows += _model_rows(report, run, model)
    return rows


def _model_rows(report: EnergyReport, run: RolloutProfile, model: EnergyModel) -> list[dict[str, Any]]:
    found = breakeven(run.result, num_steps=run.num_steps, estimators=[model.estimator], table=report.table,
                      param_bytes=run.param_bytes, hardware=model.hardware, reuse=model.reuse)
    found = [row for row in found if row.dataflow == model.dataflow]
    if not found:
        return []
    ctx, info, scale = context(run, model, report.table), model.info, 1 / run.decisions
    layers = {layer.name: layer for layer in run.result.layers if eligible(layer)}
    rows = []
    for row in found:
        members = list(layers.values()) if row.layer == NET else [layers[row.layer]]
        floor = Range.sum(snn_energy(info, lay, ctx, 0.0) for lay in members) * scale
        rows.append(_row(run, model, row.layer, COUNTERPART, row.density, row.breakeven, row.low, row.high,
                         row.verdict, row.snn_pj * scale, row.ann_pj * scale, floor))
    if report.reference is not None:
        lines = net_lines(report, run, model)
        if lines is not None and lines.ann is not None:
            stars = _star(lines.ann, lines.floor, lines.measured, lines.density)
            low, high = _span(stars)
            rows.append(_row(run, model, WHOLE, report.reference.name, lines.density, stars["central"], low,
                             high, _verdict(stars["central"]), lines.measured, lines.ann, lines.floor))
    return rows


def _row(run: RolloutProfile, model: EnergyModel, layer: str, versus: str, density: float,
         star: float | None, low: float | None, high: float | None, verdict: str, snn: Range, ann: Range,
         floor: Range) -> dict[str, Any]:
    return {"model": run.name, "layer": layer, "estimator": model.spec, "dataflow": model.dataflow or "",
            "versus": versus, "density": density, "breakeven": star, "breakeven_low": low,
            "breakeven_high": high, "verdict": verdict, "snn_pj": snn.central, "ann_pj": ann.central,
            "floor_pj": floor.central}


def all_lines(report: EnergyReport) -> list[NetLines]:
    """``net_lines`` of every spiking run under every model (runs without eligible layers left out)."""
    found = (net_lines(report, run, model) for run in report.runs if run.result.neuron_layers
             for model in report.models)
    return [lines for lines in found if lines is not None]


def summary_of(rows: Sequence[dict[str, Any]], model: str, spec: str) -> dict[str, dict[str, Any]]:
    """{layer: row} of ``model`` under ``spec`` (for report.md and the README's answer)."""
    return {row["layer"]: row for row in rows if row["model"] == model and row["estimator"] == spec}
