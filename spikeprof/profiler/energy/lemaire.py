"""Lemaire et al. (ICONIP 2022)'s analytical energy model, as SpikingJelly 2.0 runs it, per layer (pJ).

Two estimators share one model (``estimators``: ``lemaire``, ``lemaire-exact``). Per layer, totals over
the profiled run; counts are elements (32-bit words: every access is ``WORD_BYTES`` = 4 bytes, as in
SpikingJelly, whatever the tensors' dtype); memory energy = words x 4 x pJ per byte of the array that
holds the datum (``byte_energy`` of its capacity); compute with int32 costs, ``add`` = 0.1 pJ and
``mac`` = mult + add = 3.2 pJ (Horowitz 2014). theta = input events of a layer (+1 and -1 alike),
F = its fan-out per event, FIFO = 1000 messages.

==============  ===========================================  ========================================
component       spiking input (event rule)                   real-valued input (dense rule)
==============  ===========================================  ========================================
ops             ACs: theta x F_ac (+ bias: outputs)          MACs: dense MACs (+ bias ACs: outputs)
addressing      adds: theta x F; MACs: 2 theta (convs)       adds: inputs + outputs (+ C_out/g x k^2
                                                             per conv call)
inputs          theta words at the FIFO                      Linear: inputs, conv: its MACs (one read
                                                             each), at the input array per call
parameters      theta x F weight words (+ bias: outputs)     dense MACs weight words (+ bias: outputs)
                at the layer's own parameters (weights +
                bias bytes per call and time step)
potentials      read + write: 2 x theta x F at the layer's   -
                outputs per time step
outputs         - (the neuron writes spikes)                 outputs at the output array per call, in
                                                             an ANN only (SpikingJelly: a net without
                                                             spiking neurons)
==============  ===========================================  ========================================

Spiking neurons (each neuron-step): potentials read + write (2 x neuron outputs, at one time step's
neurons), spikes (+1 and -1) written to the FIFO, one AC per spike (reset), one MAC per neuron-step
when the neuron leaks (a membrane multiply: spikeprof's and snnTorch's leaky neurons; SpikingJelly's
LIFNode). Norms, pooling, encoders, elementwise ops: outside the model (the paper has conv and FC).

``lemaire``: Lemaire's fan-out approximation, as SpikingJelly implements it (``OpGroup``): per input
event of a convolution F = C_out / groups x prod(k) weights read and membranes touched, and F_ac =
C_out / groups x prod(ceil(k / s)) accumulates, whatever the padding and the edges (at stride 3 and
k = 3 that is 9x the weight reads of the exact fan-out; F_ac is closer); a Linear's F = F_ac =
out_features (exact). Parameter synaptic ops only: Linear, Conv and functional projections (e.g.
``nn.MultiheadAttention``'s); attention products of two activations are outside the paper's formulas.

``lemaire-exact``: the same model with spikeprof's exact event fan-outs (F = F_ac = the counter's
ACs per input event: the event dataflow's weight reads and membrane read-modify-writes, padding and
stride included), and attention products too: per event of a spike operand, the other operand read
and the accumulator read + written per AC (coincidences when both are spikes), events read from the
FIFO; a real-valued product as a dense layer (both operands read per MAC, Lemaire's dense-conv
convention; output written in an ANN).

Against SpikingJelly's ``estimate_lemaire_energy`` (its module hooks see only nn.Linear / nn.Conv
and its own IFNode / LIFNode): it misses functional projections and attention products, and every
other neuron (spikeprof's, snnTorch's), so on those nets it charges no neuron terms at all, and it
writes a real-valued layer's output whenever the net has no SpikingJelly neuron; both estimators here
charge every spiking neuron the profiler knows. SpikingJelly classifies a spike input by values in
{0, 1} (a ternary call with a -1 becomes dense MACs); here a -1 is an event like a +1. SpikingJelly
sizes membranes by the whole call's outputs unless the module is in its multi-step mode; here by
one time step (``steps_per_call``). Capacities here are per op call, exact when a layer's calls have
one shape (an average otherwise).

Ranges: the compute costs are single figures (exact); each memory charge spans SpikingJelly's
interpolation (central) and qualia-plugin-snn's ``1.09e-5 x bits + 13.2`` pJ per 32-bit access
(low / high: the two, per byte), so tiny arrays (SpikingJelly: ~0 pJ; qualia: 3.3 pJ per byte) and
arrays above 1 MiB (SpikingJelly: flat at 25 pJ per byte) carry the widest spread.
"""

from __future__ import annotations

from spikeprof.profiler.energy import constants
from spikeprof.profiler.energy.models import Components, Context, Counts
from spikeprof.profiler.energy.ranges import Range
from spikeprof.profiler.result import LayerProfile, OpGroup, Traffic

WORD_BYTES = constants.LEMAIRE_WORD_BYTES
FIFO_BYTES = constants.LEMAIRE_FIFO.central * WORD_BYTES
MEMORY_COMPONENTS = ("inputs", "outputs", "parameters", "potentials")
COMPONENTS = ("ops", "addressing", *MEMORY_COMPONENTS)


def sj_byte_energy(capacity_bytes: float) -> float:
    """SpikingJelly's pJ per byte for an array of ``capacity_bytes``: linear through (0, 0) and the
    ``constants.LEMAIRE_SRAM`` points (their pJ per 32-bit access / 4), flat beyond the last."""
    points = [(0.0, 0.0)] + [(float(cap), c.central / WORD_BYTES) for cap, c in constants.LEMAIRE_SRAM]
    x = min(max(float(capacity_bytes), 0.0), points[-1][0])
    for (x0, y0), (x1, y1) in zip(points, points[1:], strict=False):
        if x <= x1:
            return y0 + (y1 - y0) / (x1 - x0) * (x - x0)
    return points[-1][1]  # pragma: no cover - x is clamped to the last point


def qualia_byte_energy(capacity_bytes: float) -> float:
    """qualia-plugin-snn's pJ per byte: (slope x bits in the array + intercept) per 32-bit access / 4."""
    bits = 8 * float(capacity_bytes)
    per_access = constants.QUALIA_SLOPE.central * bits + constants.QUALIA_INTERCEPT.central
    return per_access / WORD_BYTES


def byte_energy(capacity_bytes: float) -> Range:
    """pJ per byte accessed in an array of ``capacity_bytes``: central SpikingJelly, low / high the hull
    of SpikingJelly and qualia."""
    sj, qualia = sj_byte_energy(capacity_bytes), qualia_byte_energy(capacity_bytes)
    return Range(min(sj, qualia), sj, max(sj, qualia))


class _Tally:
    """Counts and memory charges of one layer."""

    def __init__(self) -> None:
        self.acs = self.macs = self.acc_addr = self.mac_addr = self.words = 0.0
        self.memory = {name: Range.exact(0.0) for name in MEMORY_COMPONENTS}

    def charge(self, component: str, words: float, capacity_bytes: float) -> None:
        """``words`` 32-bit accesses of an array of ``capacity_bytes`` bytes."""
        if words:
            charge = byte_energy(capacity_bytes) * (words * WORD_BYTES)
            self.memory[component] = self.memory[component] + charge
            self.words += words


def _per_op(total: float, group: OpGroup) -> float:
    return total / group.ops if group.ops else 0.0


def _weights(t: _Tally, layer: LayerProfile, ctx: Context, exact: bool, per_call: bool) -> None:
    """Parameter synaptic ops (Linear, Conv, projections): the table of the module docstring."""
    s = layer.synapses
    ev, dn = s.event_weights, s.dense_weights
    steps = ev.steps + dn.steps
    if not steps:
        return
    dense = layer.traffic.get("dense", Traffic())
    groups = (s.event_weights, s.event_products, s.dense_weights, s.dense_products)
    bias_bytes = max(dense.weights - sum(g.param_bytes for g in groups), 0)  # bias, read once per step
    param_capacity = (ev.param_bytes + dn.param_bytes + bias_bytes) / steps  # one step's weights + bias
    if ev.ops:
        uses = ev.acs if exact else ev.lemaire_weight_uses
        t.acs += ev.acs if exact else ev.lemaire_acs
        t.acc_addr += uses
        t.mac_addr += 2 * ev.conv_events  # locating the first output of a conv event: 2 multiplies
        t.charge("inputs", ev.events, FIFO_BYTES)
        t.charge("parameters", uses, param_capacity)
        t.charge("potentials", 2 * uses, ev.outputs / (ev.ops if per_call else ev.steps) * WORD_BYTES)
    if dn.ops:
        t.macs += dn.macs
        t.acc_addr += dn.inputs + dn.outputs + dn.taps
        t.charge("inputs", dn.inputs - dn.conv_inputs + dn.conv_macs, _per_op(dn.inputs, dn) * WORD_BYTES)
        t.charge("parameters", dn.macs, param_capacity)
        if not ctx.spiking:
            t.charge("outputs", dn.outputs, _per_op(dn.outputs, dn) * WORD_BYTES)
    if bias_bytes:
        bias_reads = ev.outputs + dn.outputs  # SpikingJelly: one bias read and one AC per output
        t.acs += bias_reads
        t.charge("parameters", bias_reads, param_capacity)


def _products(t: _Tally, layer: LayerProfile, ctx: Context) -> None:
    """Two-activation products (``lemaire-exact`` only; see the module docstring)."""
    ev, dn = layer.synapses.event_products, layer.synapses.dense_products
    if ev.ops:
        t.acs += ev.acs
        t.acc_addr += ev.acs
        t.charge("inputs", ev.events, FIFO_BYTES)
        t.charge("inputs", ev.acs, _per_op(ev.inputs, ev) * WORD_BYTES)  # the other operand, per AC
        t.charge("potentials", 2 * ev.acs, _per_op(ev.outputs, ev) * WORD_BYTES)
    if dn.ops:
        t.macs += dn.macs
        t.acc_addr += dn.inputs + dn.outputs
        t.charge("inputs", 2 * dn.macs, _per_op(dn.inputs, dn) * WORD_BYTES)
        if not ctx.spiking:
            t.charge("outputs", dn.outputs, _per_op(dn.outputs, dn) * WORD_BYTES)


def _neurons(t: _Tally, layer: LayerProfile) -> None:
    """A spiking neuron layer: potentials per neuron-step, spikes to the FIFO, reset ACs, leak MACs."""
    if not layer.is_neuron or not layer.neuron_steps:
        return
    outputs = layer.neuron_outputs
    spikes = layer.spikes_pos + layer.spikes_neg
    t.charge("potentials", 2 * outputs, outputs / layer.neuron_steps * WORD_BYTES)
    t.charge("outputs", spikes, FIFO_BYTES)
    t.acs += spikes
    if layer.other_mults:  # a membrane multiply: the neuron leaks (spikeprof's costs per class)
        t.macs += outputs


def lemaire_model(layer: LayerProfile, ctx: Context, *, exact: bool,
                  membranes_per_call: bool = False) -> tuple[Components, Counts]:
    """The model of the module docstring on one layer: ``exact`` False is ``lemaire``, True ``lemaire-exact``.

    Components, pJ: ops, addressing, inputs, outputs, parameters, potentials. Counts: ACs, MACs, the
    addressing adds and MACs, 32-bit words accessed. ``membranes_per_call``: size a synaptic layer's
    membrane array by its whole call's outputs, as SpikingJelly does for a module outside its
    multi-step mode (the cross-check benchmark's what-if), instead of by one time step.
    """
    t = _Tally()
    _weights(t, layer, ctx, exact, membranes_per_call)
    if exact:
        _products(t, layer, ctx)
    _neurons(t, layer)
    add = constants.INT32_ADD.range
    mac = add + constants.INT32_MULT.range
    parts = {"ops": add * t.acs + mac * t.macs, "addressing": add * t.acc_addr + mac * t.mac_addr, **t.memory}
    counts = {"acs": t.acs, "macs": t.macs, "acc_addr": t.acc_addr, "mac_addr": t.mac_addr, "words": t.words}
    return parts, counts


def lemaire_layer(layer: LayerProfile, ctx: Context) -> tuple[Components, Counts]:
    """``lemaire``: Lemaire's fan-out approximation (see the module docstring)."""
    return lemaire_model(layer, ctx, exact=False)


def lemaire_exact_layer(layer: LayerProfile, ctx: Context) -> tuple[Components, Counts]:
    """``lemaire-exact``: exact event fan-outs, attention products included."""
    return lemaire_model(layer, ctx, exact=True)
