"""Per-layer energy models, pJ as Ranges: the formulas behind the named estimators (``estimators``).

Each model is a function ``(layer, ctx) -> (components, counts)``: ``components`` maps a component
name to a Range in pJ (totals over the profiled run, every call of the layer); ``counts`` names the
event counts it charged (for notes and lower-bound flags). ``Context`` carries what a model needs
besides the layer: the compute table, T, the dataflow, a hardware profile and the memory placement
(``Context.derive`` fills the per-net facts in once per ``ProfileResult``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

from spikeprof.errors import SpikeprofError, check_choice
from spikeprof.profiler.energy import constants
from spikeprof.profiler.energy.compute import layerwise_energy, paper_energy
from spikeprof.profiler.energy.hardware import HardwareProfile, profile_energy
from spikeprof.profiler.energy.memory import LEVELS, MemoryLevel, place
from spikeprof.profiler.energy.precision import Precision
from spikeprof.profiler.energy.ranges import Range
from spikeprof.profiler.energy.reuse import (
    DEFAULT_REUSE,
    accumulator_traffic,
    check_reuse,
    weight_traffic,
    words_per_access,
)
from spikeprof.profiler.energy.tables import DEFAULT_TABLE, TABLES, EnergyTable
from spikeprof.profiler.result import DATAFLOWS, LayerProfile, ProfileResult, Traffic
from spikeprof.profiler.scopes import ROOT_NAME
from spikeprof.profiler.traffic import ADDRESS_BYTES

Components = dict[str, Range]
Counts = dict[str, float]
WEIGHT_ITEMSIZE = 4  # bytes per weight read (float32, spikeprof's nets) for ``simple``


def parameter_bytes(model: object) -> dict[str, int]:
    """{fully qualified module name ("(root)" for the model): bytes of its own parameters} (numel x itemsize).

    Pass it as ``param_bytes`` to place each layer's weights in the memory that holds them.
    """
    sizes = {}
    for name, module in model.named_modules():  # type: ignore[attr-defined]
        own = sum(p.numel() * p.element_size() for p in module.parameters(recurse=False))
        sizes[name or ROOT_NAME] = int(own)
    return sizes


@dataclass(frozen=True)
class Context:
    """What an estimator needs besides the counts.

    ``table``: compute pJ per op; ``num_steps``: T (time steps per decision; 1 for an ANN);
    ``dataflow``: ``"dense"`` / ``"event"`` (memory-aware models); ``hardware``: a profile;
    ``param_bytes``: {layer: parameter bytes} (``parameter_bytes(model)``; absent: a layer's dense
    weight bytes per call, which is ``steps_per_call`` x its parameters, an upper bound);
    ``address_bytes``: bytes per routed spike in a what-if (break-even); ``reuse``: the weight-reuse
    policy of the memory-traffic pricing (``reuse.REUSE_POLICIES``: call, step, stationary);
    ``precision``: the number formats the memory traffic is priced at (``precision``; None: the bytes
    as recorded; its compute row is the caller's ``table``). Derived
    per net by ``derive``: ``spiking``, the global ``density`` and the worst layer's
    (``worst_density``: the highest spike density of a neuron layer), and the memory level of each
    layer's weights, activations, routed spikes and event accumulators (one time step's outputs).
    """

    table: EnergyTable = TABLES[DEFAULT_TABLE]
    num_steps: int = 1
    dataflow: str | None = None
    hardware: HardwareProfile | None = None
    param_bytes: Mapping[str, int] | None = None
    address_bytes: int = ADDRESS_BYTES
    levels: tuple[MemoryLevel, ...] = LEVELS
    reuse: str = DEFAULT_REUSE
    precision: Precision | None = None
    spiking: bool = False
    density: float = 0.0
    worst_density: float = 0.0
    weight_level: Mapping[str, MemoryLevel] = field(default_factory=dict)
    act_level: Mapping[str, MemoryLevel] = field(default_factory=dict)
    spike_level: Mapping[str, MemoryLevel] = field(default_factory=dict)
    acc_level: Mapping[str, MemoryLevel] = field(default_factory=dict)

    def derive(self, result: ProfileResult) -> Context:
        """This context with the per-net facts of ``result`` filled in (see ``memory``)."""
        if self.num_steps < 1:
            raise SpikeprofError(f"num_steps must be >= 1, got {self.num_steps}")
        if self.dataflow is not None:
            check_choice("dataflow", self.dataflow, DATAFLOWS)
        check_reuse(self.reuse)
        ws, acts_scale, ms = self.scales
        weights, acts, accs = {}, {}, {}
        for layer in result.layers:
            dense = layer.traffic.get("dense", Traffic())
            calls = max(layer.calls, 1)
            own = self.param_bytes.get(layer.name) if self.param_bytes is not None else None
            wbytes = int(own if own is not None else dense.weights // calls)
            abytes = int((dense.inputs + dense.outputs) // calls)
            weights[layer.name] = place(_scaled(wbytes, ws), self.levels)
            acts[layer.name] = place(_scaled(abytes, acts_scale), self.levels)
            accs[layer.name] = place(_scaled(math.ceil(accumulator_traffic(layer).capacity), ms), self.levels)
        density = result.density
        clean = 0.0 if math.isnan(density) else density
        worst = max((lay.density for lay in result.neuron_layers if not math.isnan(lay.density)), default=0.0)
        return replace(self, spiking=bool(result.neuron_layers), density=clean, worst_density=worst,
                       weight_level=weights, act_level=acts, spike_level=dict(acts), acc_level=accs)

    @property
    def scales(self) -> tuple[float, float, float]:
        """Bytes moved per recorded byte of (weights, activations, membranes): 1 without a precision."""
        p = self.precision
        return (1.0, 1.0, 1.0) if p is None else (p.weight_scale, p.activation_scale, p.membrane_scale)


def _scaled(nbytes: int, scale: float) -> int:
    """``nbytes`` at ``scale`` bytes per recorded byte (whole bytes, rounded up)."""
    return nbytes if scale == 1.0 else math.ceil(nbytes * scale)


def paper_layer(layer: LayerProfile, ctx: Context, *, worst: bool = False) -> tuple[Components, Counts]:
    """The appendix formula on this layer's share: ``paper_energy(dense_macs / T, ...)`` (see ``compute``).

    SNN: ``dense_macs / T x e_ac x T x density``, density = the net's global spike density (``paper``)
    or, ``worst``, the highest spike density of any of its neuron layers (``paper:worst``: the paper's
    worked example, 17 % at T = 5: 0.9 x 5 x 0.17 = 0.765 pJ per op); ANN: ``dense_macs x e_mac`` (an
    ANN runs one step; ``T`` does not apply). Summed over layers this is the net's figure.
    """
    flops = layer.dense_macs / ctx.num_steps if ctx.spiking else layer.dense_macs
    density = ctx.worst_density if worst else ctx.density
    pj = paper_energy(flops, ctx.table, spiking=ctx.spiking, num_steps=ctx.num_steps, density=density)
    return {"compute": Range.exact(pj)}, {"flops": flops}


def paper_worst_layer(layer: LayerProfile, ctx: Context) -> tuple[Components, Counts]:
    """``paper:worst``: ``paper_layer`` at the worst (highest) neuron layer's spike density."""
    return paper_layer(layer, ctx, worst=True)


def compute_layer(layer: LayerProfile, ctx: Context) -> tuple[Components, Counts]:
    """``layerwise_energy``: macs x e_mac, acs x e_ac, other_adds x e_add + other_mults x e_mult."""
    e = layerwise_energy(layer.macs, layer.acs, layer.other_adds, layer.other_mults, ctx.table)
    parts = {"mac": Range.exact(e.mac_pj), "ac": Range.exact(e.ac_pj), "other": Range.exact(e.other_pj)}
    return parts, {"macs": layer.macs, "acs": layer.acs}


def _compute_total(layer: LayerProfile, ctx: Context) -> Range:
    return Range.sum(compute_layer(layer, ctx)[0].values())


def memory_layer(layer: LayerProfile, ctx: Context) -> tuple[Components, Counts]:
    """compute + traffic x pJ of the level that holds the datum, under ``ctx.dataflow`` and ``ctx.reuse``.

    weights: the layer's weight bytes under the reuse policy (``reuse.weight_traffic``) at the level
    of its parameter bytes; activations: ``inputs + outputs`` and the neurons' state at the level
    placed by the layer's activation footprint per call (dense inputs + outputs bytes / calls);
    spikes: ``spikes_routed`` at the emitting neuron layer's activation level, standing in for the
    destination's (a ``ProfileResult`` has no graph, and its layer order is definition order, not
    data flow; the routed spikes are the emitter's output, the destination's input, a datum of the
    same size). Streams cost per byte (a word's energy / 8); the event dataflow's random accesses
    (reads per AC, accumulator read-modify-writes, routed spikes) cost one 64-bit word access each
    (``ceil(bytes / 8)`` words), the accumulators at the level of one time step's outputs.
    """
    if ctx.dataflow is None:
        raise SpikeprofError("the memory estimator needs a dataflow: dense or event")
    t = layer.traffic.get(ctx.dataflow, Traffic())
    ws, acts_scale, ms = ctx.scales
    act = ctx.act_level.get(layer.name, ctx.levels[0])
    wlevel = ctx.weight_level.get(layer.name, ctx.levels[0])
    w = weight_traffic(layer, ctx.dataflow, ctx.reuse)
    weights = wlevel.byte_energy * (w.stream * ws) + wlevel.word_energy * w.read_words
    spike_level = ctx.spike_level.get(layer.name, act)
    if ctx.dataflow == "event":
        acc = accumulator_traffic(layer)
        neuron_state = max(t.state - acc.nbytes, 0) * ms
        state = act.byte_energy * neuron_state + ctx.acc_level.get(layer.name, act).word_energy * acc.words
        spikes = layer.events if t.spikes_routed else 0
        spike_words = spikes * words_per_access(t.spikes_routed, spikes)
        routed = spike_level.word_energy * spike_words
    else:
        state, routed = act.byte_energy * (t.state * ms), spike_level.byte_energy * t.spikes_routed
    moved = (t.inputs + t.outputs) * acts_scale
    parts = {
        "compute": _compute_total(layer, ctx),
        "weights": weights,
        "activations": act.byte_energy * moved,
        "state": state,
        "spikes": routed,
    }
    priced = t.total - t.weights + w.stream + w.read_bytes
    if ctx.precision is not None:
        priced = moved + t.state * ms + t.spikes_routed + w.stream * ws + w.read_bytes
    return parts, {"bytes": priced, "fallback_ops": t.fallback_ops}


def hardware_layer(layer: LayerProfile, ctx: Context, profile: HardwareProfile | None = None) -> tuple[
        Components, Counts]:
    """Per-event chip energy (``hardware.profile_energy``) of this layer's events.

    synaptic ops = ACs + MACs (a chip has no native MAC: each MAC of a real-valued input is charged
    as one synaptic op, so the figure is a lower bound wherever MACs > 0); neuron updates: active =
    spikes (+1 and -1), inactive = neuron_outputs - spikes; spikes routed = spikes, 0 hops.
    """
    profile = profile or ctx.hardware
    if profile is None:
        raise SpikeprofError("the hardware estimator needs a hardware profile")
    spikes = layer.spikes_pos + layer.spikes_neg
    synops = layer.acs + layer.macs
    parts = {
        "synaptic": profile_energy(profile, synops, 0, 0, 0),
        "neuron": profile_energy(profile, 0, spikes, max(layer.neuron_outputs - spikes, 0), 0),
        "routing": profile_energy(profile, 0, 0, 0, spikes),
    }
    counts = {"synaptic_ops": synops, "macs_as_synaptic_ops": layer.macs,
              "neuron_updates": layer.neuron_outputs, "spikes_routed": spikes}
    return parts, counts


def simple_layer(layer: LayerProfile, ctx: Context) -> tuple[Components, Counts]:
    """SpikingJelly 2.0's ``estimate_simple_energy`` on spikeprof's counts.

    mac = macs x e_mac, ac = acs x e_ac; parameters = 24.96 pJ/byte x weight bytes read per use
    (4 bytes per MAC or AC of an op with a parameter operand, no reuse: SJ's Linear / Conv; the
    products of two activations in the same layer, e.g. attention's Q K^T and A V, read no
    weights); state = 24.96 pJ/byte x the membranes read + written per neuron-step (the dense
    ``state`` bytes of neuron layers).
    """
    per_byte = constants.SJ_SIMPLE_PER_BYTE.range
    e = layerwise_energy(layer.macs, layer.acs, 0, 0, ctx.table)
    dense = layer.traffic.get("dense", Traffic())
    syn = layer.synapses
    # real-valued inputs: every dense MAC reads its weight; spike inputs: one weight per AC
    weight_uses = syn.dense_weights.macs + syn.event_weights.acs
    weight_bytes = weight_uses * WEIGHT_ITEMSIZE
    state_bytes = dense.state if layer.is_neuron else 0
    parts = {"mac": Range.exact(e.mac_pj), "ac": Range.exact(e.ac_pj), "parameters": per_byte * weight_bytes,
             "state": per_byte * state_bytes}
    return parts, {"weight_bytes": weight_bytes, "state_bytes": state_bytes}
