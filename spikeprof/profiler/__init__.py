"""Per-layer spike densities and value-aware operation counts for any PyTorch/snnTorch model.

Example::

    import snntorch as snn, torch
    from spikeprof.profiler import profile

    net = torch.nn.Sequential(torch.nn.Linear(4, 8), snn.Leaky(beta=0.9, init_hidden=True),
                              torch.nn.Linear(8, 2))
    # The user loops over T = 5 steps, one root call each: time steps count across root calls
    # ("manual" sequences; call prof.new_sequence() before each new sample).
    with torch.no_grad(), profile(net, sequence="manual") as prof:
        for x in torch.rand(5, 1, 4):
            net(x)
    result = prof.result()
    result.layer("1").density, result.layer("2").acs   # LIF output density, ACs of the 2nd Linear
    [s.density for s in result.layer("1").steps]       # per time step t = 0..4

While active the profiler (a ``TorchDispatchMode`` plus module hooks) counts every aten op run
inside ``model``'s forward, attributes it to the innermost module by fully-qualified name and
records spiking neurons' outputs per time step. See ``result`` for the columns, ``synaptic``
for the MAC/AC rule, ``spikes`` for neurons and membrane-update costs, ``scopes`` for how the
time index is defined (``sequence=``), ``rules`` for the op table. Ops without a rule are
listed in ``ProfileResult.unclassified`` (or raise with ``strict=True``), never counted as 0.

Fused ``nn.MultiheadAttention``: its inference fast path (one ``_native_multi_head_attention``
op that hides the projections and products) is switched off while profiling, so the module
runs its reference path of linear, matmul/SDPA and softmax ops, which are counted; the
numbers it computes are the same up to floating-point rounding.
"""

from __future__ import annotations

import contextlib

import torch
from torch import nn

from spikeprof.errors import SpikeprofError, check_choice
from spikeprof.profiler import rules
from spikeprof.profiler.counters import (
    DENSE_MACS,
    INPUT_NUMEL,
    NEURON_OUTPUTS,
    OTHER_INDEX,
    SYNAPTIC_OPS,
    Counters,
)
from spikeprof.profiler.dispatch import CountingMode, leaf_kind
from spikeprof.profiler.result import LayerProfile, ProfileResult, StepProfile, UnclassifiedOp
from spikeprof.profiler.scopes import ScopeTracker
from spikeprof.profiler.spikes import RESET_ADDS_PER_SPIKE, find_neurons, membrane_update_cost
from spikeprof.profiler.synaptic import OperandClassifier

__all__ = ["LayerProfile", "ProfileResult", "Profiler", "StepProfile", "UnclassifiedOp", "profile"]

SEQUENCES = ("forward", "manual")


class Profiler:
    """Context manager that profiles ``model``; read the counts with ``result()``."""

    def __init__(self, model: nn.Module, *, sequence: str = "forward", strict: bool = False):
        if not isinstance(model, nn.Module):
            raise SpikeprofError(f"can only profile a torch.nn.Module, got {type(model).__name__}")
        self.model = model
        self.sequence = check_choice("sequence", sequence, SEQUENCES)
        self.strict = strict
        self._neurons = find_neurons(model)
        self._neuron_cost = {i: membrane_update_cost(kind, 1) for i, kind in self._neurons.items()}
        self._neuron_steps = dict.fromkeys(self._neurons, 0)  # time steps run, per neuron
        self._scopes = ScopeTracker(model, self._neurons, self.sequence)
        self._counters = Counters(len(self._scopes.names))
        self._mode: CountingMode | None = None
        self._fastpath: bool | None = None
        self._active = False

    def __enter__(self) -> Profiler:
        if self._active:
            raise SpikeprofError("this profiler is already active")
        classifier = OperandClassifier(self.model.parameters())
        self._mode = CountingMode(self._scopes, self._counters, classifier, self.strict)
        self._scopes.on_neuron_output = self._neuron_output
        self._scopes.on_neuron_scope = self._mode.suspend
        self._counters.outside = self._mode.outside
        self._mode.leaf_kinds = {
            i: kind
            for i, m in enumerate(self._scopes.modules)
            if i not in self._neurons and (kind := leaf_kind(m)) is not None
        }
        self._scopes.leaf_indices = frozenset(self._mode.leaf_kinds)
        self._scopes.on_leaf_enter = self._mode.enter_leaf
        self._scopes.on_leaf_exit = self._mode.exit_leaf
        self._scopes.attach()
        self._fastpath = torch.backends.mha.get_fastpath_enabled()
        torch.backends.mha.set_fastpath_enabled(False)
        self._mode.__enter__()
        self._active = True
        return self

    def __exit__(self, *exc) -> None:
        try:
            self._mode.__exit__(*exc)
        finally:
            torch.backends.mha.set_fastpath_enabled(self._fastpath)
            self._scopes.detach()
            self._scopes.on_neuron_scope = None
            self._counters.outside = contextlib.nullcontext
            self._scopes.on_neuron_output = None
            self._active = False

    def new_sequence(self) -> None:
        """With ``sequence="manual"``: the next call of every neuron is time step 0."""
        self._scopes.new_sequence()

    def _neuron_output(self, index: int, output, num_steps: int | None = None) -> None:
        """A spiking neuron returned ``output`` (``num_steps`` steps stacked along dim 0, or one):
        record its spikes per time step and its membrane-update cost."""
        spk = output[0] if isinstance(output, (tuple, list)) else output
        if not isinstance(spk, torch.Tensor):
            name = self._scopes.names[index]
            raise SpikeprofError(f"spiking neuron {name!r} returned {type(spk).__name__}, expected spikes")
        spk = spk.detach()
        if num_steps is not None and (
            type(num_steps) is not int or num_steps < 1 or spk.dim() == 0 or spk.shape[0] % num_steps
        ):
            name = self._scopes.names[index]
            raise SpikeprofError(
                f"spiking neuron {name!r} was called with num_steps={num_steps!r} but returned spikes "
                f"of shape {tuple(spk.shape)}; the first dimension must hold the steps"
            )
        counters = self._counters
        steps = 1 if num_steps is None else num_steps
        # Counted in bulk at the next fold.
        counters.add_spikes(index, self._scopes.next_step(index, steps), spk, steps)
        self._neuron_steps[index] += steps
        adds, mults = self._neuron_cost[index]  # per neuron; the cost is linear in neurons
        n = spk.numel()
        counters.add_other(index, rules.NEURON, adds * n, mults * n)

    def result(self) -> ProfileResult:
        """The counts so far (one host read of the device accumulators)."""
        raw = self._counters.read()
        steps_by_layer: dict[int, list[StepProfile]] = {}
        for (layer, t), (numel, pos, neg) in sorted(raw.steps.items()):
            steps_by_layer.setdefault(layer, []).append(StepProfile(t, numel, pos, neg))
        layers = []
        for index, name in enumerate(self._scopes.names):
            row, (macs, acs, nnz) = raw.host[index], raw.synaptic[index]
            steps = tuple(steps_by_layer.get(index, ()))
            pos = sum(s.spikes_pos for s in steps)
            neg = sum(s.spikes_neg for s in steps)
            other = {col: row[i] + row[i + 1] for col, i in OTHER_INDEX.items()}
            reset_adds = RESET_ADDS_PER_SPIKE * (pos + neg)
            other[rules.NEURON] += reset_adds
            adds = sum(row[i] for i in OTHER_INDEX.values()) + reset_adds
            mults = sum(row[i + 1] for i in OTHER_INDEX.values())
            if not (row[SYNAPTIC_OPS] or adds or mults or steps):
                continue  # containers with no work of their own
            layers.append(
                LayerProfile(
                    name=name,
                    kind=type(self._scopes.modules[index]).__name__,
                    spike_kind=self._neurons.get(index),
                    calls=self._scopes.calls[index],
                    neuron_steps=self._neuron_steps.get(index, 0),
                    dense_macs=row[DENSE_MACS],
                    macs=macs,
                    acs=acs,
                    synaptic_ops=row[SYNAPTIC_OPS],
                    input_nnz=nnz,
                    input_numel=row[INPUT_NUMEL],
                    norm_ops=other[rules.NORM],
                    softmax_ops=other[rules.SOFTMAX],
                    scale_ops=other[rules.SCALE],
                    neuron_ops=other[rules.NEURON],
                    elementwise_ops=other[rules.ELEMENTWISE],
                    other_adds=adds,
                    other_mults=mults,
                    neuron_outputs=row[NEURON_OUTPUTS],
                    spikes_pos=pos,
                    spikes_neg=neg,
                    steps=steps,
                )
            )
        unclassified = (
            tuple(
                UnclassifiedOp(self._scopes.names[layer], op, calls)
                for (layer, op), calls in sorted(self._mode.unclassified.items())
            )
            if self._mode is not None
            else ()
        )
        return ProfileResult(type(self.model).__name__, self._scopes.forwards, tuple(layers), unclassified)


def profile(model: nn.Module, *, sequence: str = "forward", strict: bool = False) -> Profiler:
    """Profile ``model`` inside a ``with`` block; see the module docstring.

    ``sequence``: ``"forward"`` (a neuron's time index restarts at every call of ``model``) or
    ``"manual"`` (restarts at ``Profiler.new_sequence()``). ``strict``: raise ``SpikeprofError``
    on an op with no counting rule instead of listing it in ``result().unclassified``.
    """
    return Profiler(model, sequence=sequence, strict=strict)
