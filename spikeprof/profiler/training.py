"""Profiling a training step: its phases, the backward pass and the optimizer, with the same rules.

Example (one DQN update; ``phase`` marks what each part of the step is)::

    from spikeprof.profiler import profile_training

    with profile_training(q_net, target=target_net, optimizer=adam) as prof:
        with prof.phase("target_forward"):
            target = rewards + gamma * target_net(next_obs).max(1).values   # under no_grad
        with prof.phase("online_forward"):
            q = q_net(obs)
        with prof.phase("loss"):
            loss = F.smooth_l1_loss(q.gather(1, actions[:, None]).squeeze(1), target)
        adam.zero_grad()
        with prof.phase("backward"):
            loss.backward()
        with prof.phase("optimizer"):
            adam.step()
    result = prof.result()
    result.phase("backward").layer("fc1").macs        # the gradients' products of fc1

Phases (``PHASES``): ``online_forward``, ``target_forward``, ``loss``, ``backward``,
``optimizer``; ops run outside every phase are not counted, phases do not nest, and a phase may
run several times (its counts add up). Each phase's counts are a ``ProfileResult`` whose rows
are module names, as a forward profile's: the target net's modules share the rows of the online
net's modules of the same name (a target net is a copy). Ops of a phase that run outside every
module go to the row ``OUTSIDE`` ("(outside)"): in ``target_forward`` the TD target's
arithmetic, in ``loss`` the gather and the loss, in ``backward`` the loss's own gradient.

Attribution (the same ``CountingMode``, rules and counters as a forward profile):

* forward phases: as a forward profile (forward wrappers, module rules counted on entry, spiking
  neurons' membrane updates per neuron). The module rules count a call of ``nn.Linear`` /
  ``nn.Conv*`` on entry and stop intercepting until it returns: its forward ops are not seen,
  so nothing is counted twice; its backward runs later, in the backward phase.
* ``backward``: each op the autograd engine runs is attributed to the module whose forward
  created the autograd node being evaluated (``torch._C._current_autograd_node``). Every module
  call made while autograd records labels the nodes it created (sequence numbers from its entry
  on, reachable from its outputs) that no inner module labelled first; torch's
  ``ModuleTracker`` follows the backward with multi-grad hooks on module inputs and outputs
  instead, which cannot tell a module's own ops from its parent's ones in between. The sum of
  the gradients of a tensor used several times is run by the engine while the node that
  delivers the last of them is current, and is counted there. Neuron backward ops (the
  surrogate gradient, the membrane recurrence) are counted like any elementwise op, on the
  neuron's row: only the forward's membrane update is counted per neuron.
* ``optimizer``: an op goes to the module owning the parameter it updates, found by storage:
  the parameters, their gradients, the optimizer's state (``optimizer.state``), and every tensor
  an op derives from those while it is alive (``_foreach_*`` ops: entry by entry; a freed
  temporary's address, reused for the next parameter's, is not taken for it); ops touching none
  of them go to ``OUTSIDE``.

Value-aware counting applies in backward with the forward's rules: a weight gradient
``x^T @ grad`` of a spike input ``x`` is ``nnz(x) x out_features`` ACs (as the forward), the input
gradient ``grad @ W`` is dense MACs; see ``grad_rules`` for convolutions and fused attention
and the optimizer ops. Memory traffic is filled in with the forward's per-op rules (``traffic``),
not a model of a training accelerator.
"""

from __future__ import annotations

import contextlib
import types
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import torch
from torch import nn

from spikeprof.errors import SpikeprofError, check_choice
from spikeprof.profiler.assemble import Row, layer_profiles
from spikeprof.profiler.attribution import PHASES, OwnerMap, PhasedCounters, TrainingMode, label_nodes
from spikeprof.profiler.frameworks import recognise
from spikeprof.profiler.result import ProfileResult, UnclassifiedOp
from spikeprof.profiler.scopes import CallLog, Labeller, ModuleTable, NeuronSink, ScopeStack
from spikeprof.profiler.session import ProfilingSession
from spikeprof.profiler.spikes import NeuronRecorder
from spikeprof.profiler.synaptic import OperandClassifier
from spikeprof.profiler.traffic import ADDRESS_BYTES

OUTSIDE = "(outside)"
__all__ = ["OUTSIDE", "PHASES", "TrainingProfiler", "TrainingResult", "profile_training"]


@dataclass(frozen=True)
class TrainingResult:
    """What a training-step profile counted: one ``ProfileResult`` per phase (``PHASES`` order, every
    phase, empty when it did not run); totals over all the steps profiled."""

    model: str
    phases: Mapping[str, ProfileResult]

    def phase(self, name: str) -> ProfileResult:
        check_choice("phase", name, PHASES)
        return self.phases[name]

    def total(self, column: str) -> int:
        """Sum of an integer ``LayerProfile`` column over every layer of every phase."""
        return sum(result.total(column) for result in self.phases.values())


class TrainingProfiler(ProfilingSession):
    """Context manager profiling training steps of ``model`` by phase (see the module docstring)."""

    def __init__(
        self,
        model: nn.Module,
        *,
        target: nn.Module | None = None,
        optimizer: torch.optim.Optimizer | None = None,
        strict: bool = False,
        extra_rules: Mapping | None = None,
        module_rules: Mapping | None = None,
        address_bytes: int = ADDRESS_BYTES,
    ):
        for what, value in (("model", model), ("target", target)):
            if value is not None and not isinstance(value, nn.Module):
                raise SpikeprofError(f"can only profile a torch.nn.Module, got {what} {type(value).__name__}")
        if optimizer is not None and not isinstance(optimizer, torch.optim.Optimizer):
            raise SpikeprofError(f"optimizer must be a torch.optim.Optimizer, got {type(optimizer).__name__}")
        super().__init__(strict=strict, extra_rules=extra_rules, address_bytes=address_bytes)
        self.model, self.optimizer = model, optimizer
        table = ModuleTable(model, *([target] if target is not None else []))
        modules, n = table.modules, len(table)
        self._outside_index = n  # the module index of ops outside every module
        self._row_names = list(dict.fromkeys(table.names)) + [OUTSIDE]
        index_of_row = {name: r for r, name in enumerate(self._row_names)}
        self._row_of = [index_of_row[name] for name in table.names] + [len(self._row_names) - 1]
        first: dict[str, int] = {}
        for i, name in enumerate(table.names):
            first.setdefault(name, i)
        self._row_module = [first[name] for name in self._row_names[:-1]]  # a module index per row
        row_modules = [modules[i] for i in self._row_module] + [types.SimpleNamespace()]
        neurons = {i: spec for i, m in enumerate(modules) if (spec := recognise(m)) is not None}
        self._use_modules(table, neurons, module_rules)
        self._log = CallLog(n, "forward")
        self._counters = PhasedCounters(self._row_of, len(self._row_names), row_modules, self._outside)
        self._recorder = NeuronRecorder(self._neurons, modules, table.names, self._counters, self._log)
        self._labels: dict = {}
        self._owners: OwnerMap | None = None
        self._phase: int | None = None
        rows = len(self._row_names)
        self._calls = [[0] * rows for _ in PHASES]
        self._steps = [[0] * rows for _ in PHASES]
        self._forwards = [0] * len(PHASES)
        self._unclassified: list[dict[tuple[int, str], int]] = [{} for _ in PHASES]
        self._marks: tuple | None = None

    def _classifier(self) -> OperandClassifier:
        params = (p for m in self._table.modules for p in m._parameters.values() if p is not None)
        return OperandClassifier(params)

    def _counting_mode(self, scope: ScopeStack, classifier: OperandClassifier) -> TrainingMode:
        self._owners = OwnerMap(self._table.modules, self.optimizer)  # read as each session starts
        return TrainingMode(
            scope, self._counters, classifier, names=[*self._table.names, OUTSIDE], op_rules=self._op_rules,
            leaf_rules=self._leaf_rules, strict=self.strict, outside=self._outside_index, labels=self._labels,
        )  # fmt: skip

    def _neuron_sink(self) -> NeuronSink:
        return self._neuron_output

    def _labeller(self) -> Labeller:
        return self._label

    def __exit__(self, *exc) -> None:
        try:
            if self._phase is not None:
                self._end_phase()
        finally:
            self._labels.clear()
            super().__exit__(*exc)

    @contextlib.contextmanager
    def phase(self, name: str) -> Iterator[None]:
        """Count what runs inside the block as phase ``name`` (one of ``PHASES``)."""
        check_choice("phase", name, PHASES)
        if not self._active:
            raise SpikeprofError("phase() works inside the profiler's with block")
        if self._phase is not None:
            raise SpikeprofError(f"phase {name!r} inside phase {PHASES[self._phase]!r}: phases do not nest")
        self._begin_phase(PHASES.index(name))
        try:
            yield
        finally:
            self._end_phase()

    def _begin_phase(self, phase: int) -> None:
        self._phase = phase
        self._counters.set_phase(phase)
        self._marks = (list(self._log.calls), dict(self._recorder.steps), self._log.forwards,
                       dict(self._mode.unclassified))  # fmt: skip
        if PHASES[phase] == "optimizer":
            self._owners.refresh()
            self._mode.owners = self._owners
        self._mode.paused = False

    def _end_phase(self) -> None:
        phase, (calls, steps, forwards, unclassified) = self._phase, self._marks
        self._mode.paused = True
        self._mode.owners = None
        self._phase = None
        for i, (now, then) in enumerate(zip(self._log.calls, calls, strict=True)):
            self._calls[phase][self._row_of[i]] += now - then
        for i, now in self._recorder.steps.items():
            self._steps[phase][self._row_of[i]] += now - steps.get(i, 0)
        self._forwards[phase] += self._log.forwards - forwards
        seen = self._unclassified[phase]
        for key, count in self._mode.unclassified.items():
            if count != unclassified.get(key, 0):
                seen[key] = seen.get(key, 0) + count - unclassified.get(key, 0)

    def _neuron_output(self, index: int, module: nn.Module, output) -> None:
        if self._phase is not None:
            self._recorder.record(index, module, output)

    def _label(self, index: int, output, first: int) -> None:
        label_nodes(self._labels, index, output, first)

    def result(self) -> TrainingResult:
        """The counts so far, one ``ProfileResult`` per phase (one host read of the accumulators)."""
        raw = self._counters.read()
        per_phase = len(self._row_names)
        kinds = [type(self._table.modules[i]).__name__ for i in self._row_module] + ["-"]
        spikes = [self._neurons.get(i) for i in self._row_module] + [None]
        model = type(self.model).__name__
        phases = {}
        for p, name in enumerate(PHASES):
            calls, steps = self._calls[p], self._steps[p]
            rows = (
                Row(p * per_phase + r, self._row_names[r], kinds[r], spikes[r], calls[r], steps[r])
                for r in range(per_phase)
            )
            unclassified = tuple(
                UnclassifiedOp(self._row_names[self._row_of[layer]], op, calls)
                for (layer, op), calls in sorted(self._unclassified[p].items())
            )
            layers = layer_profiles(raw, rows, self.address_bytes)
            phases[name] = ProfileResult(model, self._forwards[p], layers, unclassified)
        return TrainingResult(model, phases)


def profile_training(
    model: nn.Module,
    *,
    target: nn.Module | None = None,
    optimizer: torch.optim.Optimizer | None = None,
    strict: bool = False,
    extra_rules: Mapping | None = None,
    module_rules: Mapping | None = None,
    address_bytes: int = ADDRESS_BYTES,
) -> TrainingProfiler:
    """Profile training steps of ``model`` inside a ``with`` block, phase by phase (``prof.phase``);
    see the module docstring. ``target``: a target network run in the step (its modules are
    counted on the rows of ``model``'s modules of the same name); ``optimizer``: the optimizer
    whose state the optimizer phase attributes to parameters. ``strict``, ``extra_rules``,
    ``module_rules``, ``address_bytes``: as ``profile``."""
    return TrainingProfiler(
        model, target=target, optimizer=optimizer, strict=strict, extra_rules=extra_rules,
        module_rules=module_rules, address_bytes=address_bytes,
    )  # fmt: skip
