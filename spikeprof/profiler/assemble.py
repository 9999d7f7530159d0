"""From raw counter totals to ``LayerProfile`` rows: one function for forward and training profiles."""

from __future__ import annotations

from collections.abc import Iterable
from typing import NamedTuple

from spikeprof.profiler import rules
from spikeprof.profiler.counters import RawTotals
from spikeprof.profiler.frameworks import NeuronSpec
from spikeprof.profiler.result import LayerProfile, StepProfile
from spikeprof.profiler.traffic import layer_synapses, layer_traffic, step_traffic


class Row(NamedTuple):
    """What a result row is besides its counts: counter row, module name and class, its neuron spec
    (None: not a spiking neuron), calls and neuron time steps (as ``LayerProfile``)."""

    row: int
    name: str
    kind: str
    neuron: NeuronSpec | None
    calls: int
    neuron_steps: int


def layer_profiles(raw: RawTotals, rows: Iterable[Row], address_bytes: int) -> tuple[LayerProfile, ...]:
    """One ``LayerProfile`` per row of ``rows`` that did work (containers without work of their own
    are left out), in the order given; spikes per time step from ``raw.steps``."""
    steps_by_row: dict[int, list[StepProfile]] = {}
    neuron_bytes: dict[int, int] = {}
    for (row, t), step in sorted(raw.steps.items()):
        events = step.pos + step.neg if step.events is None else step.events
        traffic = step_traffic(step.nbytes, events, address_bytes)
        steps_by_row.setdefault(row, []).append(
            StepProfile(t, step.numel, step.pos, step.neg, traffic, events=events)
        )
        neuron_bytes[row] = neuron_bytes.get(row, 0) + step.nbytes
    layers = []
    for info in rows:
        totals = raw.layers[info.row]
        steps = tuple(steps_by_row.get(info.row, ()))
        pos = sum(s.spikes_pos for s in steps)
        neg = sum(s.spikes_neg for s in steps)
        events = sum(s.events for s in steps)
        model = info.neuron.model if info.neuron is not None else None
        reset = (model.reset_adds, model.reset_mults) if model is not None else (0, 0)
        other = {col: adds + mults for col, (adds, mults) in totals.other.items()}
        reset_adds, reset_mults = reset[0] * (pos + neg), reset[1] * (pos + neg)
        other[rules.NEURON] += reset_adds + reset_mults
        adds = sum(a for a, _ in totals.other.values()) + reset_adds
        mults = sum(m for _, m in totals.other.values()) + reset_mults
        if not (totals.synaptic_ops or adds or mults or steps):
            continue  # containers with no work of their own
        layers.append(
            LayerProfile(
                name=info.name,
                kind=info.kind,
                spike_kind=info.neuron.kind if info.neuron is not None else None,
                calls=info.calls,
                neuron_steps=info.neuron_steps,
                dense_macs=totals.dense_macs,
                macs=totals.macs,
                acs=totals.acs,
                synaptic_ops=totals.synaptic_ops,
                input_nnz=totals.input_nnz,
                input_numel=totals.input_numel,
                norm_ops=other[rules.NORM],
                softmax_ops=other[rules.SOFTMAX],
                scale_ops=other[rules.SCALE],
                neuron_ops=other[rules.NEURON],
                elementwise_ops=other[rules.ELEMENTWISE],
                other_adds=adds,
                other_mults=mults,
                neuron_outputs=totals.neuron_outputs,
                spikes_pos=pos,
                spikes_neg=neg,
                events=events,
                reset_per_spike=reset,
                neuron_model=model.name if model is not None else "",
                steps=steps,
                traffic=layer_traffic(totals, neuron_bytes.get(info.row, 0), events, address_bytes),
                synapses=layer_synapses(totals),
            )
        )
    return tuple(layers)
