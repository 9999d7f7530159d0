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

While active the profiler (a ``TorchDispatchMode`` plus forward wrappers on every module) counts
every aten op run inside ``model``'s forward, attributes it to the innermost module by fully-
qualified name and records spiking neurons' outputs per time step. See ``result`` for the
columns, ``synaptic`` for the MAC/AC rule, ``spikes`` for neurons and membrane-update costs,
``scopes`` for how the time index is defined (``sequence=``), ``rules`` for the counting rules
and ``optable`` for which aten op gets which, ``leaves`` for module rules. Ops without a rule
are listed in ``ProfileResult.unclassified`` (or raise with ``strict=True``), never counted as
0.

Multi-step calls: a spiking neuron with the instance attribute ``steps_per_call = T``
(absent = 1) takes a time-batched current ``[T*B, ...]`` and returns spikes ``[T*B, ...]``
(step t in rows ``t*B .. (t+1)*B-1``) in one call; each block is counted as its own time step.
Any other module may declare it too: a stateless layer (Linear, Conv2d, ...) that runs T
time-batched steps in one call sets ``steps_per_call = T``, so its weights count as read once
per time step (memory traffic; its operation counts do not depend on it).

Memory traffic: ``layer.traffic["dense"]`` / ``["event"]`` (``Traffic``: weights, inputs,
outputs, state, spikes_routed in bytes, and fallback_ops), ``step.traffic`` per time step of a
neuron layer, ``result.traffic("event")`` for the model; the two dataflows and their rules are
in ``traffic`` (``address_bytes``: bytes per routed spike event, default ``ADDRESS_BYTES`` = 4).

Training steps: ``profile_training(model, target=, optimizer=)`` counts the phases of an update
(``with prof.phase("backward"): loss.backward()``: online and target forward, loss, backward,
optimizer) with the same rules, backward ops attributed to the module whose forward they
differentiate, optimizer ops to the module owning the parameter; ``result().phase(name)`` is a
``ProfileResult`` per phase (see ``training``; the backward and optimizer rules: ``grad_rules``).

Extending the counts::

    from spikeprof.profiler import leaves, rules
    profile(net, extra_rules={torch.ops.mylib.spmm: rules.MATMUL,            # a product (a, b)
                              torch.ops.mylib.gain: rules.ElementCost("elementwise", 0, 1),
                              torch.ops.mylib.odd: lambda args, kwargs, out: {"elementwise": (3, 0)},
                              torch.ops.aten.relu: rules.FREE},               # overrides a built-in
            module_rules={MyBatchNorm: leaves.BATCH_NORM,                      # reshapes around BN
                          MyEncoder: lambda module, x: {"elementwise": (x.numel(), 0)}})

Fused ``nn.MultiheadAttention``: its inference fast path (one ``_native_multi_head_attention``
op that hides the projections and products) is switched off while profiling, so the module
runs its reference path of linear, matmul/SDPA and softmax ops, which are counted; the
numbers it computes are the same up to floating-point rounding.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

from torch import nn

from spikeprof.errors import SpikeprofError, check_choice
from spikeprof.profiler import frameworks
from spikeprof.profiler.assemble import Row, layer_profiles
from spikeprof.profiler.counters import Counters
from spikeprof.profiler.dispatch import CountingMode
from spikeprof.profiler.driver import profile_model
from spikeprof.profiler.result import LayerProfile, ProfileResult, StepProfile, Traffic, UnclassifiedOp
from spikeprof.profiler.scopes import CallLog, ModuleTable, NeuronSink, ScopeStack
from spikeprof.profiler.session import ProfilingSession
from spikeprof.profiler.spikes import NeuronRecorder, find_neurons
from spikeprof.profiler.synaptic import OperandClassifier
from spikeprof.profiler.traffic import ADDRESS_BYTES
from spikeprof.profiler.training import OUTSIDE, PHASES, TrainingProfiler, TrainingResult, profile_training

__all__ = [
    "ADDRESS_BYTES",
    "OUTSIDE",
    "PHASES",
    "LayerProfile",
    "ProfileResult",
    "Profiler",
    "StepProfile",
    "Traffic",
    "TrainingProfiler",
    "TrainingResult",
    "UnclassifiedOp",
    "profile",
    "profile_model",
    "profile_training",
]

SEQUENCES = ("forward", "manual")

MANUAL_LOOP_WARNING = (
    "every spiking neuron ran exactly one time step per call of the model over {forwards} calls, so "
    'all were counted as time step 0: if you step the model by hand, use profile(model, sequence="manual") '
    "and call new_sequence() before each sample (or spikeprof.profile_model(model, inputs), which does); "
    "if each neuron call holds several time steps ([T, B, ...] in one call), pass "
    'time_layout="time-major" (or "batch-major", or a callable); a net with T = 1 is fine as it is '
    '(pass sequence="forward" to silence this)'
)
NONFINITE_WARNING = (
    "the parameters of {layers} hold NaN or infinite values: the model computes NaN, so its spike "
    "densities and value-dependent counts describe nothing (result.nonfinite_layers names them)"
)
NO_NEURON_WARNING = (
    "no spiking neuron was recognised in {model}, but the inputs of {layers} were spike-valued: "
    "declare the neuron classes with profile(model, neurons={{MyNeuron: 'binary'}}) (or 'ternary' / "
    "'count') to get their densities and membrane costs"
)


class Profiler(ProfilingSession):
    """Context manager that profiles ``model``; read the counts with ``result()``."""

    def __init__(
        self,
        model: nn.Module,
        *,
        sequence: str | None = None,
        strict: bool = False,
        extra_rules: Mapping | None = None,
        module_rules: Mapping | None = None,
        address_bytes: int = ADDRESS_BYTES,
        neurons: frameworks.NeuronOverride | None = None,
        time_layout: str | frameworks.Layout | None = None,
        count_inputs: bool | None = None,
    ):
        if not isinstance(model, nn.Module):
            raise SpikeprofError(f"can only profile a torch.nn.Module, got {type(model).__name__}")
        self.model = model
        # None: "forward", with a check for a hand-stepped model on exit.
        self._check_sequence = sequence is None
        self.sequence = check_choice("sequence", "forward" if sequence is None else sequence, SEQUENCES)
        super().__init__(strict=strict, extra_rules=extra_rules, address_bytes=address_bytes)
        table = ModuleTable(model)
        found = find_neurons(model, frameworks.check_overrides(neurons))
        if count_inputs is None:  # count tensors are events where the model makes them
            count_inputs = any(s.kind == "count" or s.framework == "sinabs" for s in found.values())
        self.count_inputs = bool(count_inputs)
        self._use_modules(table, found, module_rules)
        self._log = CallLog(len(table), self.sequence)
        self._counters = Counters(len(table), outside=self._outside, modules=table.modules)
        self._recorder = NeuronRecorder(
            self._neurons, table.modules, table.names, self._counters, self._log,
            frameworks.layout_override(time_layout),
        )  # fmt: skip
        self.samples: int | None = None  # set by profile_model: the samples its inputs held
        self.nonfinite_layers: tuple[str, ...] = ()  # layers whose parameters hold NaN / inf
        self._warned_no_neuron = False

    def _classifier(self) -> OperandClassifier:
        classifier = OperandClassifier(self.model.parameters(), counts=self.count_inputs)
        self.nonfinite_layers = tuple(
            name for name, module in zip(self._table.names, self._table.modules, strict=True)
            if any(p.untyped_storage().data_ptr() in classifier.nonfinite
                   for p in module.parameters(recurse=False))
        )
        if self.nonfinite_layers:  # stacklevel: the user's ``with`` (through ``__enter__``)
            warnings.warn(NONFINITE_WARNING.format(layers=", ".join(self.nonfinite_layers[:8])), stacklevel=3)
        return classifier

    def _counting_mode(self, scope: ScopeStack, classifier: OperandClassifier) -> CountingMode:
        return CountingMode(
            scope, self._counters, classifier, names=self._table.names, op_rules=self._op_rules,
            leaf_rules=self._leaf_rules, strict=self.strict,
        )  # fmt: skip

    def _neuron_sink(self) -> NeuronSink:
        return self._recorder.record

    def __exit__(self, *exc) -> None:
        super().__exit__(*exc)
        if exc[0] is None and self._check_sequence and self._looks_hand_stepped():
            warnings.warn(MANUAL_LOOP_WARNING.format(forwards=self._log.forwards), stacklevel=2)

    def _looks_hand_stepped(self) -> bool:
        """Several root calls, and every neuron was called once, for one time step, per root call."""
        forwards = self._log.forwards
        return (
            forwards > 1
            and bool(self._neurons)
            and all(
                self._log.calls[i] == forwards and self._recorder.steps[i] == forwards for i in self._neurons
            )
        )

    def new_sequence(self) -> None:
        """With ``sequence="manual"``: the next call of every neuron is time step 0."""
        self._log.new_sequence()

    def result(self) -> ProfileResult:
        """The counts so far (one host read of the device accumulators)."""
        raw = self._counters.read()
        names, modules = self._table.names, self._table.modules
        rows = (
            Row(
                index,
                names[index],
                type(modules[index]).__name__,
                self._neurons.get(index),
                self._log.calls[index],
                self._recorder.steps.get(index, 0),
            )
            for index in range(len(raw.layers))
        )
        layers = layer_profiles(raw, rows, self.address_bytes)
        unclassified = (
            tuple(
                UnclassifiedOp(names[layer], op, calls)
                for (layer, op), calls in sorted(self._mode.unclassified.items())
            )
            if self._mode is not None
            else ()
        )
        result = ProfileResult(type(self.model).__name__, self._log.forwards, layers, unclassified,
                               samples=self.samples, nonfinite_layers=self.nonfinite_layers)
        if not self._neurons and not self._warned_no_neuron:
            spiking = [lay.name for lay in layers if lay.synapses.event_weights.events
                       or lay.synapses.event_products.events]
            if spiking:
                self._warned_no_neuron = True
                shown = ", ".join(spiking[:5]) + (f" and {len(spiking) - 5} more" if len(spiking) > 5 else "")
                warnings.warn(NO_NEURON_WARNING.format(model=result.model, layers=shown), stacklevel=2)
        return result


def profile(
    model: nn.Module,
    *,
    sequence: str | None = None,
    strict: bool = False,
    extra_rules: Mapping | None = None,
    module_rules: Mapping | None = None,
    address_bytes: int = ADDRESS_BYTES,
    neurons: frameworks.NeuronOverride | None = None,
    time_layout: str | frameworks.Layout | None = None,
    count_inputs: bool | None = None,
) -> Profiler:
    """Profile ``model`` inside a ``with`` block; see the module docstring.

    ``sequence``: ``"forward"`` (a neuron's time index restarts at every call of ``model``) or
    ``"manual"`` (restarts at ``Profiler.new_sequence()``); ``None`` (default) is ``"forward"``
    plus a warning on exit when the model looks stepped by hand (several calls, every neuron one
    time step per call). ``strict``: raise ``SpikeprofError`` on an op with no counting rule
    instead of listing it in ``result().unclassified``. ``extra_rules``: {``torch.ops`` op
    (overload packet or one overload): rule}, on top of the built-in ``optable`` (see ``rules``
    for the rule objects; a plain callable ``fn(args, kwargs, out) -> {column: (adds, mults)}``
    also works). ``module_rules``: {module class (exact): ``leaves`` rule or callable
    ``fn(module, x) -> {column: (adds, mults)} | None``}, on top of the built-in ones.
    ``address_bytes``: bytes per routed spike event in the event dataflow's memory traffic.
    ``neurons``: {module class: ``"binary"`` | ``"ternary"`` | ``"count"`` or a
    ``frameworks.NeuronSpec``} for neurons the built-in recognition (snnTorch, SpikingJelly, norse,
    sinabs, spikeprof; see ``frameworks``) does not know, or to override it. ``time_layout``:
    ``"time-major"`` | ``"batch-major"`` | ``fn(module, spikes) -> (steps, layout)``: how a neuron
    call's output holds its time steps, for every neuron (None: each framework's own).
    ``count_inputs``: charge a count-valued operand (integer magnitudes, not all one: sinabs'
    multi-spikes, sum-pooled spikes, event-count frames) value x fan-out ACs, as sinabs does, instead
    of dense MACs; None (default): when the model has count neurons or sinabs neurons.
    """
    return Profiler(
        model,
        sequence=sequence,
        strict=strict,
        extra_rules=extra_rules,
        module_rules=module_rules,
        address_bytes=address_bytes,
        neurons=neurons,
        time_layout=time_layout,
        count_inputs=count_inputs,
    )
