"""Break-even input spike density: where a spiking layer's energy equals its ANN counterpart's.

For a synaptic layer with weights whose activation input is a spike tensor (dense MACs > 0, no MACs,
dense weight traffic > 0; attention products of two activations are left out: their ACs are
coincidences, quadratic in density), every estimator is linear in the input density ``d``:
events = d x input numel, ACs = events x the measured mean fan-out (ACs / input non-zeros), the
event dataflow's weight reads and accumulator read-modify-writes are linear in ACs (its bias
reads are fixed), and the input events are routed to the layer (``hardware``: events x
spike_routed; ``memory`` under ``event``: one word access per event at the layer's activation level);
``lemaire`` / ``lemaire-exact`` charge per event (FIFO read, weights, membranes, addressing) and
per output (bias), at capacities that do not depend on the density.
So ``E_snn(d) = fixed + slope x d``, evaluated at d = 0 and d = 1. ``paper`` and ``paper:worst`` read
``d`` as their density: ``E_snn(d) = dense_macs x E_AC x d``. ``memory`` prices the weights of both nets
under the context's reuse policy (``reuse``): the counterpart reads its weights once per decision under
``call`` and ``step`` (it runs one step), none under ``stationary``.

The ANN counterpart is the same layer run densely for one time step per decision: MACs = dense_macs
/ T, no ACs, the dense dataflow's traffic / T (weights read once per step), other ops / T, its
memory placed as the spiking layer's. This takes the layer's time steps from the profile: a time-
batched layer must declare ``steps_per_call = T`` (spikeprof's nets do), or its dense weight reads,
and with them the ANN's, are counted once per call instead of once per step. Break-even ``d* =
(E_ann - fixed) / slope``: below d* the spiking layer costs less. ``d* >= 1``: the spiking layer
always wins; ``d* <= 0``: it never does; slope 0: no break-even (None). Low / high: d* with every
constant at its low (resp. high) end in both nets, the smaller and the larger of the two (a
sensitivity, not an interval bound).
Whole net (``layer = "(net)"``): all such layers together at one common input density.

``breakeven_report`` gives one net's rows under one estimator with the whole net at no spike at all
(``floor_energy``: every neuron silent, every spike-driven layer at input density 0); ``whole_net``
the whole net's d* against a given ANN energy, the net's energy taken as linear in d between that
floor and the measured point (exact for per-event terms; the attention products of two spike tensors
are quadratic in d, so below the measured density the line overstates them).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace

from spikeprof.profiler.energy.estimators import ESTIMATORS, EstimatorInfo, get_estimator
from spikeprof.profiler.energy.models import Context
from spikeprof.profiler.energy.ranges import Range
from spikeprof.profiler.energy.reuse import DEFAULT_REUSE, check_reuse, words_per_access
from spikeprof.profiler.energy.tables import DEFAULT_TABLE, TABLES, EnergyTable
from spikeprof.profiler.result import LayerProfile, OpGroup, ProfileResult, Synapses, Traffic

NET = "(net)"
ENDS = ("low", "central", "high")


@dataclass(frozen=True)
class BreakEven:
    """One row: ``density`` measured (input non-zeros / numel), ``breakeven`` d* (central; None: slope 0),
    ``low`` / ``high`` d* at the constants' low / high ends, ``verdict``; energies pJ, totals over the run."""

    layer: str
    estimator: str
    dataflow: str | None
    density: float
    breakeven: float | None
    low: float | None
    high: float | None
    verdict: str
    snn_pj: Range  # E_snn at the measured density
    ann_pj: Range
    at0_pj: Range = Range.exact(0.0)  # E_snn with the layers' input density at 0 (the fixed part)
    at1_pj: Range = Range.exact(0.0)  # at input density 1


def eligible(layer: LayerProfile) -> bool:
    """A synaptic layer with weights driven by spikes only (see the module docstring)."""
    dense = layer.traffic.get("dense", Traffic())
    return layer.dense_macs > 0 and layer.macs == 0 and dense.weights > 0 and layer.input_nnz > 0


_EVENT_FIELDS = ("events", "acs", "conv_events", "lemaire_weight_uses", "lemaire_acs")  # linear in events


def _scale_events(group: OpGroup, scale: float) -> OpGroup:
    return replace(group, **{name: getattr(group, name) * scale for name in _EVENT_FIELDS})


def what_if(layer: LayerProfile, density: float) -> LayerProfile:
    """``layer`` with its input density set to ``density``: ACs, event-dataflow traffic and the event
    groups' event counts (``synapses``, e.g. ``lemaire``) scaled."""
    events = density * layer.input_numel
    scale = events / layer.input_nnz
    event = layer.traffic.get("event", Traffic())
    itemsize = event.state / (2 * layer.acs) if layer.acs else 0.0  # accumulator bytes per AC
    linear = layer.acs * itemsize  # weight bytes read by the events (the rest: bias, once per step)
    fixed = max(event.weights - linear, 0)
    scaled = replace(event, weights=fixed + linear * scale, state=event.state * scale)
    syn = layer.synapses
    synapses = replace(syn, event_weights=_scale_events(syn.event_weights, scale),
                       event_products=_scale_events(syn.event_products, scale))
    return replace(layer, acs=layer.acs * scale, input_nnz=events, traffic={**layer.traffic, "event": scaled},
                   synapses=synapses)


def ann_counterpart(layer: LayerProfile, num_steps: int) -> LayerProfile:
    """The layer run densely for one time step per decision (see the module docstring)."""
    t = num_steps
    dense = layer.traffic.get("dense", Traffic())
    one_step = Traffic(dense.weights / t, dense.inputs / t, dense.outputs / t, dense.state / t)
    ev = layer.synapses.event_weights  # an eligible layer's parameter ops are all event-driven
    dense_ops = OpGroup(ops=ev.ops, steps=ev.steps / t, events=ev.inputs / t, macs=ev.macs / t,
                        inputs=ev.inputs / t, outputs=ev.outputs / t, param_bytes=ev.param_bytes / t,
                        conv_inputs=ev.conv_inputs / t, conv_macs=ev.conv_macs / t, taps=ev.taps)
    return replace(layer, dense_macs=layer.dense_macs / t, macs=layer.dense_macs / t, acs=0,
                   other_adds=layer.other_adds / t, other_mults=layer.other_mults / t,
                   input_nnz=layer.input_numel / t, input_numel=layer.input_numel / t,
                   traffic={"dense": one_step, "event": one_step}, synapses=Synapses(dense_weights=dense_ops))


def _routing(info: EstimatorInfo, layer: LayerProfile, ctx: Context, events: float) -> Range:
    name = info.name
    if name.startswith("hardware"):
        profile = ctx.hardware or info.profile
        routed = profile.spike_routed if profile is not None else None
        return routed * events if routed is not None else Range.exact(0.0)
    if name == "memory" and ctx.dataflow == "event":  # one word access per routed spike (``reuse``)
        level = ctx.act_level.get(layer.name, ctx.levels[0])
        return level.word_energy * (events * words_per_access(ctx.address_bytes, 1))
    return Range.exact(0.0)


def snn_energy(info: EstimatorInfo, layer: LayerProfile, ctx: Context, density: float) -> Range:
    """E_snn(density) of one eligible layer, pJ (totals over the run)."""
    scaled = what_if(layer, density)
    parts, _ = info.function(scaled, replace(ctx, density=density, worst_density=density))
    return Range.sum(parts.values()) + _routing(info, layer, ctx, density * layer.input_numel)


def ann_energy(info: EstimatorInfo, layer: LayerProfile, ctx: Context) -> Range:
    """E_ann of one layer's counterpart, pJ: one dense step per decision, dense dataflow."""
    ann_ctx = replace(ctx, spiking=False, num_steps=1, dataflow="dense" if ctx.dataflow else None)
    parts, _ = info.function(ann_counterpart(layer, ctx.num_steps), ann_ctx)
    return Range.sum(parts.values())


def _row(name: str, info: EstimatorInfo, ctx: Context, layers: list[LayerProfile]) -> BreakEven:
    at0 = Range.sum(snn_energy(info, lay, ctx, 0.0) for lay in layers)
    at1 = Range.sum(snn_energy(info, lay, ctx, 1.0) for lay in layers)
    ann = Range.sum(ann_energy(info, lay, ctx) for lay in layers)
    numel = sum(lay.input_numel for lay in layers)
    measured = sum(lay.input_nnz for lay in layers) / numel
    snn = Range.sum(snn_energy(info, lay, ctx, lay.input_nnz / lay.input_numel) for lay in layers)
    stars: dict[str, float | None] = {}
    for end in ENDS:
        fixed, slope = getattr(at0, end), getattr(at1, end) - getattr(at0, end)
        stars[end] = (getattr(ann, end) - fixed) / slope if slope > 0 else None
    central = stars["central"]
    ends = [value for value in (stars["low"], stars["high"]) if value is not None]
    verdict = ("no break-even (energy does not grow with density)" if central is None
               else "always wins (d* >= 1)" if central >= 1 else "never wins (d* <= 0)" if central <= 0
               else "breaks even")
    return BreakEven(name, info.name, ctx.dataflow, measured, central, min(ends, default=None),
                     max(ends, default=None), verdict, snn, ann, at0, at1)


def _configs(names: Iterable[str] | None) -> list[tuple[EstimatorInfo, str | None]]:
    chosen = [get_estimator(name) for name in (names if names is not None else ESTIMATORS)]
    flows = {True: ("dense", "event"), False: (None,)}
    return [(info, flow) for info in chosen for flow in flows[info.needs_dataflow]]


def breakeven(
    result: ProfileResult,
    *,
    num_steps: int,
    estimators: Iterable[str] | None = None,
    table: EnergyTable = TABLES[DEFAULT_TABLE],
    param_bytes: Mapping[str, int] | None = None,
    hardware=None,  # noqa: ANN001 - a HardwareProfile for the plain "hardware" estimator
    reuse: str = DEFAULT_REUSE,
) -> list[BreakEven]:
    """Rows per eligible layer and for the whole net (last), per estimator and dataflow (memory: both).

    ``num_steps``: the spiking net's T; ``reuse``: the weight-reuse policy (``memory``). An empty list
    when no layer is eligible.
    """
    layers = [layer for layer in result.layers if eligible(layer)]
    rows: list[BreakEven] = []
    if not layers:
        return rows
    for info, flow in _configs(estimators):
        ctx = Context(table, num_steps, flow, hardware, param_bytes, reuse=check_reuse(reuse)).derive(result)
        rows += _rows(info, ctx, layers)
    return rows


def _rows(info: EstimatorInfo, ctx: Context, layers: list[LayerProfile]) -> list[BreakEven]:
    """Each eligible layer's row, then ``NET`` (all of them at one density); none without layers."""
    if not layers:
        return []
    return [*(_row(layer.name, info, ctx, [layer]) for layer in layers), _row(NET, info, ctx, layers)]


def input_density(result: ProfileResult) -> float | None:
    """The measured input spike density of ``result``'s eligible layers together (None: none)."""
    layers = [layer for layer in result.layers if eligible(layer)]
    if not layers:
        return None
    return sum(lay.input_nnz for lay in layers) / sum(lay.input_numel for lay in layers)


def silent(layer: LayerProfile) -> LayerProfile:
    """``layer`` with no spike anywhere: a neuron emits none (no reset adds, nothing routed); a layer
    with spike-driven ACs gets input density 0 (``what_if``); any other layer as it is."""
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


def floor_energy(result: ProfileResult, info: EstimatorInfo, ctx: Context) -> Range:
    """The whole net with no spike at all under ``info`` and ``ctx`` (``silent``), pJ, totals over the run."""
    quiet = replace(ctx, density=0.0, worst_density=0.0)
    return Range.sum(Range.sum(info.function(silent(layer), quiet)[0].values()) for layer in result.layers)


def whole_net(ann: Range, floor: Range, measured: Range, density: float) -> dict[str, float | None]:
    """The whole spiking net's d* against an ANN at each end (``ENDS``), energies in one unit: the net's
    energy taken as linear in d from ``floor`` (d = 0) to ``measured`` (d = ``density``), d* =
    density x (ann - floor) / (measured - floor); None where it does not grow with d."""
    stars: dict[str, float | None] = {}
    for end in ENDS:
        rise = getattr(measured, end) - getattr(floor, end)
        stars[end] = density * (getattr(ann, end) - getattr(floor, end)) / rise if rise > 0 else None
    return stars


@dataclass(frozen=True)
class BreakEvenReport:
    """One net under one estimator and context: the rows (each eligible layer, then ``NET``) and the
    whole net with no spike (``floor``), pJ totals over the run; the caller scales per decision."""

    rows: tuple[BreakEven, ...]
    floor: Range

    @property
    def net(self) -> BreakEven | None:
        """The ``NET`` row (all spike-driven layers at one density); None without eligible layers."""
        return self.rows[-1] if self.rows else None


def breakeven_report(result: ProfileResult, info: EstimatorInfo, ctx: Context) -> BreakEvenReport:
    """``BreakEvenReport`` of ``result`` under ``info`` with the derived context ``ctx``."""
    layers = [layer for layer in result.layers if eligible(layer)]
    return BreakEvenReport(tuple(_rows(info, ctx, layers)), floor_energy(result, info, ctx))
