"""Weight reuse, a stated choice of the memory-traffic pricing, and the event dataflow's random accesses.

A profile records, per layer, what every policy needs (``traffic`` and ``result.Synapses``): the dense
rule's weight reads once per time step (``s x`` parameter and bias bytes, ``s`` = the layer's
``steps_per_call``) and the event rule's reads per accumulate. The policy is applied when the traffic
is priced (``models.memory_layer``, ``Context.reuse``), so one profile prices all three:

==============  ===========================================================================
policy          weights (and biases) read from the memory level that holds them
==============  ===========================================================================
``call``        once per call, whatever the layer's ``steps_per_call`` (the default: a
                time-batched layer reuses its weights across its T steps)
``step``        once per time step: ``s x`` the parameter bytes (spikeprof's behaviour before
                the policy existed)
``stationary``  never: the weights stay in the cores (no off-core weight traffic), the
                neuromorphic chips' own assumption (``hardware:*`` charge no weight reads)
==============  ===========================================================================

The event dataflow's reads per accumulate (an input event reads the synapses it touches) are the
event rule's own: ``call`` and ``step`` keep them (each AC reads its weight where the weights live),
``stationary`` drops the parameter ones; the other operand of a product of two activations (attention
Q K^T, A V) is an activation, read per AC under every policy.

``s`` is derived exactly from the record, ``OpGroup.steps / OpGroup.ops`` of the layer's parameter
ops (constant when the module's ``steps_per_call`` is, as a module attribute is); per-call bytes are
the per-step bytes / ``s``. A layer whose only synaptic ops are products of two activations records
no ``s`` (1). Where one layer has both parameter ops and products driven by events, the event reads
are split between them by their ACs (exact when their operands share an itemsize).

Random accesses (Horowitz's figures are per 64-bit access): an event dataflow access of one element
(a weight or other operand read per AC, an accumulator read or write per AC, a routed spike's address)
costs ``ceil(bytes / 8)`` word accesses of the memory it hits, not its bytes' share of a word. Streams
(the dense rule's weights, inputs, outputs, neuron membranes swept per neuron-step) stay per byte.
An event op's accumulators are the outputs of one time step (Lemaire et al.): the array is placed by
one step's output bytes of the layer's event ops (``accumulator_bytes``), not its whole call's.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from spikeprof.errors import check_choice
from spikeprof.profiler.result import LayerProfile, Traffic

CALL, STEP, STATIONARY = REUSE_POLICIES = ("call", "step", "stationary")
DEFAULT_REUSE = CALL
WORD_BYTES = 8  # one 64-bit access (``memory.WORD_BYTES``)
REUSE_NOTES = {
    CALL: "weights read once per call, whatever the layer's steps_per_call",
    STEP: "weights read once per time step: steps_per_call x parameter bytes",
    STATIONARY: "weights stay on chip: no weight traffic (the neuromorphic profiles' assumption)",
}


def check_reuse(name: str) -> str:
    """``name`` if it is a weight-reuse policy, else a one-line SpikeprofError listing them."""
    return check_choice("weight reuse policy", name, REUSE_POLICIES)


def steps_per_call(layer: LayerProfile) -> float:
    """The layer's time steps per call of its parameter ops (``OpGroup.steps / ops``), at least 1."""
    syn = layer.synapses
    ops = syn.event_weights.ops + syn.dense_weights.ops
    steps = syn.event_weights.steps + syn.dense_weights.steps
    return max(steps / ops, 1.0) if ops else 1.0


def words_per_access(nbytes: float, accesses: float) -> int:
    """64-bit words one access of ``nbytes / accesses`` bytes touches (at least 1)."""
    if accesses <= 0:
        return 0
    return max(math.ceil(round(nbytes / accesses, 6) / WORD_BYTES), 1)


def word_accesses(nbytes: float, accesses: float) -> float:
    """64-bit word accesses of ``accesses`` random accesses of ``nbytes`` in all."""
    return accesses * words_per_access(nbytes, accesses)


class WeightTraffic(NamedTuple):
    """A layer's weight-side bytes under one dataflow and policy: ``stream`` bytes (priced per byte)
    and ``reads`` random accesses of ``read_bytes`` bytes in all (the event rule's reads per AC)."""

    stream: float
    reads: float
    read_bytes: float

    @property
    def read_words(self) -> float:
        """64-bit word accesses of the random reads."""
        return word_accesses(self.read_bytes, self.reads)


def weight_traffic(layer: LayerProfile, dataflow: str, reuse: str) -> WeightTraffic:
    """The weight bytes of ``layer.traffic[dataflow]`` under ``reuse`` (see the module docstring)."""
    check_reuse(reuse)
    t = layer.traffic.get(dataflow, Traffic())
    dense = layer.traffic.get("dense", Traffic())
    syn = layer.synapses
    groups = (syn.event_weights, syn.event_products, syn.dense_weights, syn.dense_products)
    bias = max(dense.weights - sum(g.param_bytes for g in groups), 0)  # s x bias bytes
    if dataflow == "dense":
        per_step, reads, read_bytes = dense.weights, 0.0, 0.0
    else:
        per_step = syn.dense_weights.param_bytes + bias  # the dense rule's reads (fallback) and bias
        reads = float(syn.event_weights.acs + syn.event_products.acs)
        read_bytes = max(t.weights - per_step, 0)
    if reuse == STEP:
        return WeightTraffic(per_step, reads, read_bytes)
    if reuse == CALL:
        return WeightTraffic(per_step / steps_per_call(layer), reads, read_bytes)
    kept = syn.event_products.acs / reads if reads else 0.0  # products' operand reads: activations
    return WeightTraffic(0.0, reads * kept, read_bytes * kept)


class AccumulatorTraffic(NamedTuple):
    """The event rule's accumulator read-modify-writes of a layer: ``accesses`` (2 per AC) of
    ``nbytes`` in all, and ``capacity`` the bytes of one time step's outputs of its event ops."""

    accesses: float
    nbytes: float
    capacity: float

    @property
    def words(self) -> float:
        """64-bit word accesses of the read-modify-writes."""
        return word_accesses(self.nbytes, self.accesses)


def accumulator_traffic(layer: LayerProfile) -> AccumulatorTraffic:
    """The accumulators of ``layer``'s event ops: ``event.state`` less the neurons' own state."""
    event = layer.traffic.get("event", Traffic())
    dense = layer.traffic.get("dense", Traffic())
    nbytes = max(event.state - dense.state, 0)
    syn = layer.synapses
    acs = syn.event_weights.acs + syn.event_products.acs
    ops = syn.event_weights.ops + syn.event_products.ops
    if not acs or not ops or not nbytes:
        return AccumulatorTraffic(0.0, float(nbytes), 0.0)
    itemsize = nbytes / (2 * acs)
    outputs = (syn.event_weights.outputs + syn.event_products.outputs) / ops  # per call
    return AccumulatorTraffic(2.0 * acs, float(nbytes), outputs / steps_per_call(layer) * itemsize)
