"""Memory traffic in bytes, per layer and per time step, under two named dataflows.

Counted in the same single profiling pass as the operations, from what the engine already
has: the shapes and itemsizes of every synaptic op's operands (host integers, recorded with
the op), the ACs of its value-aware fold, and the neurons' outputs and spikes per time step.
No extra device sync and no extra device op in the hot path; the event-dataflow bytes are a
few elementwise ops on the fold's per-op columns (``event_terms``).

Bytes per element are the itemsize of each tensor as it is run (float32: 4). A neuron's
state bytes are the itemsize of its output (the membrane has the output's dtype in
spikeprof's nets and snnTorch's). A routed spike event costs ``ADDRESS_BYTES`` (a 32-bit
neuron index; ``profile(..., address_bytes=...)`` overrides it). ``s`` is the layer's
``steps_per_call`` (absent = 1): a stateless layer that runs T time-batched steps in one call
declares ``steps_per_call = T`` like a multi-step neuron (see ``spikeprof.profiler``).

Categories (``result.Traffic``): ``weights`` (weights and biases read; under ``event`` also
the other operand of a spike-driven activation x activation product), ``inputs``
(activations read), ``outputs`` (outputs / spikes written), ``state`` (neuron membranes;
under ``event`` also the synaptic targets' accumulators), ``spikes_routed`` (address traffic),
``fallback_ops`` (synaptic ops that fell back to the dense rule under ``event``; a count).

``dense``, an ANN-style accelerator, per synaptic op (matmul, conv, attention products;
module-rule Linear / Conv): weights = s x (parameter operand bytes + bias bytes), read once
per time step with full reuse inside the call; inputs = the activation operands' bytes, read
once; outputs = output elements x itemsize, written once. Attention products with two
activations (Q K^T, A V) read both as inputs; fused attention counts as its two products
(the score matrix written and read once, as unfused). Per neuron layer: state = 2 x outputs
x state bytes (membrane read and write per neuron-step), outputs = outputs x itemsize.

``event``, a neuromorphic core, per synaptic op whose activation operand is a spike tensor
(binary or ternary; a -1 is an event too): weights (or other-operand) read = ACs x the other
operand's itemsize (ACs = events x the exact fan-out, or the coincidences when both operands
are spikes); the target accumulators' read-modify-write = 2 x ACs x output itemsize (in
``state``); no input read (the events arrive routed) and no output write; bias = s x bias
bytes (once per step). A synaptic op with no spike activation operand (real-valued input)
falls back to the dense rule and counts in ``fallback_ops``. Per neuron layer: state as
under dense, spikes routed = (+1 and -1 spikes) x ``ADDRESS_BYTES``, no dense output write.

Op groups (``result.Synapses``, for energy models that count accesses rather than bytes, e.g.
Lemaire et al.'s): the same fold also sums, per layer, element counts of its synaptic ops in four
groups (event / dense rule x parameter operand / two activations): ops, time steps, input events,
ACs, dense MACs, input and output elements, parameter bytes, and the convolutions' geometry
(``taps``: C_out / groups x prod(kernel), and the fan-outs Lemaire's approximation gives).

Boundaries: traffic covers synaptic ops and neurons only (norms, elementwise ops, pooling and
the like are left out: their per-call inputs and outputs would need the forward wrappers to
inspect every module's output, and counting them per aten op would add intermediates).
Per time step: neuron layers only (their state and spikes / outputs per step); synaptic
layers have totals per layer (per-step synaptic traffic would need per-step folds). A neuron's
input current is the synaptic op's output; its read is not counted a second time.
"""

from __future__ import annotations

from dataclasses import fields

import torch

from spikeprof.profiler.result import DATAFLOWS, OpGroup, Synapses, Traffic

ADDRESS_BYTES = 4  # bytes per routed spike event: a 32-bit neuron index
DENSE, EVENT = DATAFLOWS
TRAFFIC_COLUMNS = 6  # per op: fallback, event weights, event state, fallback params / inputs / outputs
GROUPS = tuple(f.name for f in fields(Synapses))  # event_weights, event_products, dense_weights, ...
GROUP_FIELDS = tuple(f.name for f in fields(OpGroup))
FOLD_COLUMNS = TRAFFIC_COLUMNS + len(GROUPS) * len(GROUP_FIELDS)  # then ``synapses`` columns


def event_terms(
    terms: list[torch.Tensor], a_mult: torch.Tensor, b_mult: torch.Tensor, op_bytes: torch.Tensor
) -> torch.Tensor:
    """(R, ``FOLD_COLUMNS``) float64 columns of R synaptic ops, from ``fold_group`` terms, the host
    ``a_mult`` / ``b_mult`` and ``op_bytes`` (R, 14): ``records.OpBytes`` rows with ``params``
    already times steps per call. First the event dataflow's ``TRAFFIC_COLUMNS``, then the
    ``OpGroup`` fields of each of the ``Synapses`` groups (each op falls in exactly one)."""
    a_bad, b_bad, a_work, b_work, ab_work, _, in_events = terms
    (params, inputs, outputs, a_item, b_item, out_item, a_act, b_act,
     params_once, in_elems, out_elems, dense, taps, tap_acs) = op_bytes.unbind(1)
    a = (a_bad == 0).double()
    b = (b_bad == 0).double()
    na, nb = 1 - a, 1 - b
    reads_b = a * b * ab_work + a * nb * a_work * a_mult  # ACs whose events read operand B
    reads_a = na * b * b_work * b_mult  # ACs whose events read operand A
    event = 1 - (1 - a * a_act) * (1 - b * b_act)  # 1: an activation operand is a spike tensor
    fallback = 1 - event
    weights = event * (reads_b * b_item + reads_a * a_item)
    acs = reads_b + reads_a
    state = event * 2 * acs * out_item
    traffic = [fallback, weights, state, fallback * params, fallback * inputs, fallback * outputs]
    return torch.cat([torch.stack(traffic, dim=1), _group_terms(
        event, a_act * b_act, in_events, acs, params, params_once, in_elems, out_elems, dense, taps, tap_acs
    )], dim=1)


def _group_terms(event, products, in_nnz, acs, params, params_once, in_elems, out_elems, dense, taps,
                 tap_acs) -> torch.Tensor:
    """The ``OpGroup`` columns of every group (``GROUPS`` x ``GROUP_FIELDS``), float64, exact."""
    conv = (taps > 0).double()
    steps = torch.where(params_once > 0, params / params_once.clamp(min=1), torch.ones_like(params))
    conv_events = conv * in_nnz
    per_op = {
        "ops": torch.ones_like(event), "steps": steps, "events": in_nnz, "acs": acs, "macs": dense,
        "inputs": in_elems, "outputs": out_elems, "param_bytes": params, "conv_events": conv_events,
        "conv_inputs": conv * in_elems, "conv_macs": conv * dense, "taps": taps,
        "lemaire_weight_uses": conv_events * taps + (1 - conv) * acs,
        "lemaire_acs": conv_events * tap_acs + (1 - conv) * acs,
    }
    weights = 1 - products
    select = {"event_weights": event * weights, "event_products": event * products,
              "dense_weights": (1 - event) * weights, "dense_products": (1 - event) * products}
    return torch.stack([select[group] * per_op[name] for group in GROUPS for name in GROUP_FIELDS], dim=1)


def layer_traffic(totals, neuron_bytes: int, spikes: int, address_bytes: int) -> dict[str, Traffic]:
    """{dataflow: Traffic} of one layer from its ``counters.LayerTotals``, the bytes of its neuron
    outputs (numel x itemsize, summed over steps) and its spikes (+1 and -1)."""
    weights, inputs, outputs, bias = totals.dense_bytes
    fallback, ev_weights, ev_state, fb_params, fb_inputs, fb_outputs = totals.event_bytes[:TRAFFIC_COLUMNS]
    state = 2 * neuron_bytes
    return {
        DENSE: Traffic(weights, inputs, outputs + neuron_bytes, state),
        EVENT: Traffic(
            ev_weights + fb_params + bias,
            fb_inputs,
            fb_outputs,
            ev_state + state,
            spikes * address_bytes,
            fallback,
        ),
    }


def step_traffic(neuron_bytes: int, spikes: int, address_bytes: int) -> dict[str, Traffic]:
    """{dataflow: Traffic} of one neuron layer at one time step (state and outputs / spikes)."""
    state = 2 * neuron_bytes
    return {
        DENSE: Traffic(outputs=neuron_bytes, state=state),
        EVENT: Traffic(state=state, spikes_routed=spikes * address_bytes),
    }


def layer_synapses(totals) -> Synapses:
    """The ``Synapses`` of one layer from its ``counters.LayerTotals`` (the fold's group columns)."""
    columns = totals.event_bytes[TRAFFIC_COLUMNS:]
    width = len(GROUP_FIELDS)
    if not columns:
        return Synapses()
    return Synapses(*(OpGroup(*columns[i * width:(i + 1) * width]) for i in range(len(GROUPS))))
