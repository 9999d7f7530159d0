"""Which module is running: a stack of fully-qualified module names, kept by forward wrappers.

While profiling, every module of the model has its ``forward`` wrapped (an instance attribute,
removed again on exit): the wrapper pushes the module's index, runs the original forward and
pops it, also when it raises, so an op is attributed to the innermost running module, by its
``named_modules()`` name (the root is ``"(root)"``). A module reachable under several names
(shared) is registered once under its first name, so all its calls add up in one row.
Wrapping ``forward`` rather than registering forward hooks keeps ``nn.Module.__call__`` on
its fast path: one Python call per module call instead of two hooks and the hook machinery.
The user's own hooks still run, outside the wrapper: ops run by a hook count for the calling
(parent) module.

Time steps. A spiking neuron's time index ``t`` is the number of time steps that neuron module
has run since the current *sequence* started: one per call, or ``T`` per call for a neuron
with ``steps_per_call = T`` (an instance attribute, absent = 1: the neuron takes a
time-batched current ``[T*B, ...]`` and returns spikes ``[T*B, ...]``, step t in rows
``t*B .. (t+1)*B-1``; the profiler reads it at every call and counts each step as its own).
With ``sequence="forward"`` (also the default, ``None``) a sequence is one call of the root
model: right for nets that loop over T inside ``forward`` and run each neuron's T steps in time
order (spikeprof's nets, most snnTorch tutorials' ``Net.forward``). Under the default the
profiler warns on exit when the model looks stepped by hand: several root calls and every
neuron ran exactly one time step per root call (so all were time step 0). With
``sequence="manual"`` the caller marks sequence starts with ``Profiler.new_sequence()``: right
for a user loop ``for t in range(T): spk, mem = net(x[t])`` that calls the root once per step.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from typing import Any, Protocol

import torch
from torch import nn

ROOT_NAME = "(root)"


class ModuleTable:
    """The model's modules in ``named_modules()`` order, with their names (index = row).

    Several models (a training step's online and target nets): one after the other, each module
    once (the first time it is met); ``roots`` are the indices of the models themselves.
    """

    def __init__(self, model: nn.Module, *more: nn.Module):
        self.modules: list[nn.Module] = []
        self.names: list[str] = []
        self.roots: list[int] = []
        seen: set[int] = set()
        for root in (model, *more):
            for name, module in root.named_modules():
                if id(module) in seen:
                    continue
                seen.add(id(module))
                if module is root:
                    self.roots.append(len(self.modules))
                self.names.append(name or ROOT_NAME)
                self.modules.append(module)

    def __len__(self) -> int:
        return len(self.names)


class CallLog:
    """Per-module call counts, root calls, and per-sequence neuron step counters (kept across sessions)."""

    def __init__(self, n_modules: int, sequence: str):
        self.sequence = sequence
        self.calls = [0] * n_modules
        self.forwards = 0
        self._steps = [0] * n_modules

    def root_call(self) -> None:
        self.forwards += 1
        if self.sequence == "forward":
            self._steps = [0] * len(self.calls)

    def new_sequence(self) -> None:
        """Start a new sequence: every neuron's next call is time step 0."""
        self._steps = [0] * len(self.calls)

    def next_step(self, index: int, steps: int = 1) -> int:
        """Time index of this call of neuron ``index`` (its first step; advance by ``steps``)."""
        t = self._steps[index]
        self._steps[index] = t + steps
        return t


class ScopeStack:
    """The running modules (indices, innermost last) and how many spiking neurons enclose the top."""

    __slots__ = ("stack", "neuron_depth")

    def __init__(self):
        self.stack: list[int] = []
        self.neuron_depth = 0  # > 0 while inside a spiking neuron (its ops are membrane updates)


class Gate(Protocol):
    """What the wrappers tell the dispatch mode (``dispatch.CountingMode``)."""

    def suspend(self, inside_neuron: bool) -> None: ...

    def enter_leaf(self, index: int, module: nn.Module, args: tuple) -> bool: ...

    def exit_leaf(self) -> None: ...


NeuronSink = Callable[[int, nn.Module, Any], None]
Labeller = Callable[[int, Any, int], None]
"""``labeller(index, output, first_node)``: a module call returned ``output``; the autograd nodes it
created have sequence numbers ``>= first_node`` (``training`` labels them for the backward)."""

_next_node = torch._C._autograd._get_sequence_nr  # sequence number the next autograd node gets


class ScopeTracker:
    """Wraps every module's ``forward`` for one profiling session.

    ``gate``: told when the innermost module becomes / stops being a spiking neuron (so the mode
    stops intercepting a neuron's own, uncounted ops) and asked to count ``leaves`` (module
    indices with a module rule) on entry. ``on_neuron_output(index, module, output)``: called
    when a neuron returns, while still suspended. ``labeller`` (training profiles only): told
    about every module call that returns while autograd records, see ``Labeller``.
    A neuron holding weights of its own (a parameter of 2+ dimensions: norse's recurrent cells
    apply their input and recurrent weights inside the cell) is not suspended: the mode keeps
    intercepting inside it, so those products are counted by their rules, while its membrane
    arithmetic is still skipped (``skip_in_neuron``) and counted per neuron instead.
    """

    def __init__(
        self,
        table: ModuleTable,
        log: CallLog,
        scope: ScopeStack,
        neurons: Collection[int],
        *,
        gate: Gate,
        leaves: Collection[int],
        on_neuron_output: NeuronSink,
        labeller: Labeller | None = None,
    ):
        self.table, self.log, self.scope = table, log, scope
        self.roots = frozenset(getattr(table, "roots", (0,)))
        self.labeller = labeller
        self.neurons = frozenset(neurons)
        # The modules inside which the mode stops intercepting: neurons without weights of their own.
        self.suspended = frozenset(
            i for i in self.neurons
            if not any(p.dim() >= 2 for p in table.modules[i].parameters(recurse=False))
        )
        self.gate = gate
        self.leaves = frozenset(leaves)
        self.on_neuron_output = on_neuron_output
        self._patched: list[tuple[nn.Module, object]] = []  # (module, its own instance forward)

    def attach(self) -> None:
        """Wrap every module's ``forward`` (called on entering the profiler)."""
        for index, module in enumerate(self.table.modules):
            own = module.__dict__.get("forward", _MISSING)  # an instance-level forward of its own
            module.forward = self._wrap(index, module, module.forward)
            self._patched.append((module, own))

    def detach(self) -> None:
        for module, own in self._patched:
            if own is _MISSING:
                module.__dict__.pop("forward", None)
            else:
                module.__dict__["forward"] = own
        self._patched.clear()
        self.scope.stack.clear()
        self.scope.neuron_depth = 0

    def _wrap(self, index: int, module: nn.Module, forward):
        is_neuron = index in self.neurons
        inside = index in self.suspended  # the mode stops intercepting while this module runs
        is_root = index in self.roots
        is_leaf = index in self.leaves
        suspended, scope, stack, log = self.suspended, self.scope, self.scope.stack, self.log
        calls = log.calls
        suspend, enter_leaf, exit_leaf = self.gate.suspend, self.gate.enter_leaf, self.gate.exit_leaf
        record = self.on_neuron_output

        def call(*args, **kwargs):
            if is_root and not stack:
                log.root_call()
            parent_inside = bool(stack) and stack[-1] in suspended
            stack.append(index)
            calls[index] += 1
            if is_neuron:
                scope.neuron_depth += 1
            if inside != parent_inside:
                suspend(inside)
            counted = is_leaf and not kwargs and enter_leaf(index, module, args)
            output = None
            try:
                output = forward(*args, **kwargs)
            finally:
                if counted:
                    exit_leaf()
                if is_neuron and output is not None:
                    if not inside:  # a synaptic neuron: its recording is not the model's work
                        suspend(True)
                    record(index, module, output)  # suspended: its ops are not counted
                    if not inside:
                        suspend(False)
                if stack and stack[-1] == index:
                    stack.pop()
                    if is_neuron:
                        scope.neuron_depth -= 1
                    parent_inside = bool(stack) and stack[-1] in suspended
                    if inside != parent_inside:
                        suspend(parent_inside)
            return output

        if self.labeller is not None:
            call = _labelled(call, index, self.labeller)
        call.__wrapped__ = forward
        return call


def _labelled(call, index: int, labeller: Labeller):
    """``call``, telling ``labeller`` which autograd nodes each of its calls created."""
    grad_enabled = torch.is_grad_enabled

    def labelled(*args, **kwargs):
        if not grad_enabled():
            return call(*args, **kwargs)
        first = _next_node()
        output = call(*args, **kwargs)
        labeller(index, output, first)
        return output

    return labelled


_MISSING = object()
