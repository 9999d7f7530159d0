"""One profiling session: what a forward profile (``Profiler``) and a training-step profile
(``training.TrainingProfiler``) share. The rule tables, the module table and its neurons, and, while
the session is active, the counting mode (``dispatch``) and the forward wrappers (``scopes``) on every
module, with ``nn.MultiheadAttention``'s fused fast path switched off (its one op would hide the
products). Each kind of profile adds its own counters, call log, neuron recorder and counting mode
through the hooks below.
"""

from __future__ import annotations

import contextlib
from collections.abc import Mapping
from typing import TypeVar

import torch

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import leaves, optable
from spikeprof.profiler.counters import Counters
from spikeprof.profiler.dispatch import CountingMode
from spikeprof.profiler.scopes import CallLog, Labeller, ModuleTable, NeuronSink, ScopeStack, ScopeTracker
from spikeprof.profiler.spikes import NeuronSpec
from spikeprof.profiler.synaptic import OperandClassifier
from spikeprof.profiler.traffic import ADDRESS_BYTES

S = TypeVar("S", bound="ProfilingSession")


class ProfilingSession:
    """A context manager counting the ops of the modules of ``_table`` while active.

    A subclass calls ``__init__`` (the op rules), then ``_use_modules`` (the modules, their neurons and
    module rules), sets ``_log`` and ``_counters`` (whose ``outside`` is ``_outside``), and implements
    ``_classifier``, ``_counting_mode`` and ``_neuron_sink``.
    """

    _log: CallLog
    _counters: Counters

    def __init__(self, *, strict: bool, extra_rules: Mapping | None, address_bytes: int = ADDRESS_BYTES):
        if type(address_bytes) is not int or address_bytes < 0:
            raise SpikeprofError(f"address_bytes must be a non-negative int, got {address_bytes!r}")
        self.strict = strict
        self.address_bytes = address_bytes
        self._op_rules = optable.rule_table(extra_rules)
        self._mode: CountingMode | None = None
        self._tracker: ScopeTracker | None = None
        self._fastpath: bool | None = None
        self._active = False

    def _use_modules(
        self, table: ModuleTable, neurons: dict[int, NeuronSpec], module_rules: Mapping | None
    ) -> None:
        """Profile the modules of ``table``; ``neurons``: {module index: spec} of its spiking neurons
        (counted per neuron, never by module rules)."""
        self._table = table
        self._neurons = neurons
        rule_table = leaves.module_rule_table(module_rules)
        self._leaf_rules = leaves.leaf_rules(table.modules, rule_table, set(neurons))

    # -- hooks -----------------------------------------------------------------------------------

    def _classifier(self) -> OperandClassifier:
        """The operand classifier of this session's parameters (made on entering)."""
        raise NotImplementedError

    def _counting_mode(self, scope: ScopeStack, classifier: OperandClassifier) -> CountingMode:
        """The dispatch mode of this session (made on entering, after the classifier)."""
        raise NotImplementedError

    def _neuron_sink(self) -> NeuronSink:
        """What is called with ``(index, module, output)`` when a spiking neuron returns (the mode
        still suspended)."""
        raise NotImplementedError

    def _labeller(self) -> Labeller | None:
        """Told about every module call that returns while autograd records (training profiles)."""
        return None

    # -- the session -----------------------------------------------------------------------------

    def _outside(self) -> contextlib.AbstractContextManager:
        """Where the counters' folds and other bookkeeping run: uncounted while the session is active."""
        return self._mode.outside() if self._active else contextlib.nullcontext()

    def __enter__(self: S) -> S:
        if self._active:
            raise SpikeprofError("this profiler is already active")
        scope = ScopeStack()
        self._mode = self._counting_mode(scope, self._classifier())
        self._tracker = ScopeTracker(
            self._table, self._log, scope, self._neurons, gate=self._mode, leaves=self._leaf_rules,
            on_neuron_output=self._neuron_sink(), labeller=self._labeller(),
        )  # fmt: skip
        self._tracker.attach()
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
            self._tracker.detach()
            self._active = False
