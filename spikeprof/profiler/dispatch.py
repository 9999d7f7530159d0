"""The dispatch-level counting mode: sees every aten op run inside the profiled model.

Modelled on ``torch.utils.flop_counter.FlopCounterMode`` and SpikingJelly's ``op_counter``:
a ``TorchDispatchMode`` receives each aten op after autograd, so Python time loops, custom
autograd spike functions, functional calls (``@``, ``einsum``, SDPA) and stateful modules all
just work. An op's rule is looked up once per overload, in the rule table (``optable``: the
``OpOverload`` first, then its overload packet), bound to a counter and cached. The mode runs
each op once and hands its rule's counter the arguments and the output: rules only count. Ops
without a rule: their composite decomposition is run and counted op by op, else they are listed
as unclassified (``strict``: an error, before the op runs).
Ops run outside the model's forward (the caller's own tensor code) are not counted.

Modules with a module rule (``leaves``) are counted on entry and the mode stops intercepting
until they return. The user's hooks run outside the counted call (see ``scopes``), so their
ops are still seen.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence

import torch
from torch import nn
from torch.utils._python_dispatch import TorchDispatchMode

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import rules
from spikeprof.profiler.counters import Counters
from spikeprof.profiler.leaves import LeafRule
from spikeprof.profiler.scopes import ScopeStack
from spikeprof.profiler.synaptic import OperandClassifier

# The dispatch-mode stack, used directly: suspending the mode around every neuron call is hot.
_stack_len = torch._C._len_torch_dispatch_stack
_stack_at = torch._C._get_dispatch_stack_at
_stack_pop = torch._C._pop_torch_dispatch_stack
_stack_push = torch._C._push_on_torch_dispatch_stack
_any_autocast = torch._C._is_any_autocast_enabled
_grad_enabled, _set_grad = torch.is_grad_enabled, torch._C._set_grad_enabled
_count_nothing = rules.count_nothing
_SKIPPED_IN_NEURON = (rules.ELEMENTWISE, rules.SCALE)


def _decompose(args: tuple, kwargs: dict, out, layer: int) -> None:
    """The marker of an op without a rule that has a composite decomposition: the mode runs that
    instead of the op, and counts its ops (never called)."""


class CountingMode(TorchDispatchMode):
    """Counts every aten op of the profiled model into ``counters``, by innermost module.

    ``scope``: the running modules (shared with the forward wrappers); ``names``: module names
    (for messages); ``op_rules``: {OpOverload or OpOverloadPacket: rule}; ``leaf_rules``:
    {module index: module rule}; ``strict``: raise on an op without a rule.
    """

    def __init__(
        self,
        scope: ScopeStack,
        counters: Counters,
        classifier: OperandClassifier,
        *,
        names: Sequence[str],
        op_rules: Mapping,
        leaf_rules: Mapping[int, LeafRule],
        strict: bool,
    ):
        super().__init__()
        self.scope = scope
        self._stack = scope.stack  # the same list, read on every op
        self.counters = counters
        self.classifier = classifier
        self.names = names
        self.op_rules = op_rules
        self.leaf_rules = leaf_rules
        self.strict = strict
        self.paused = False
        self.unclassified: dict[tuple[int, str], int] = {}
        self._counts: dict[object, rules.Count] = {}  # OpOverload -> its counter, bound on first use
        self._popped = False

    @classmethod
    def _should_skip_dynamo(cls) -> bool:
        # Skips torch's per-op "disable dynamo" wrapper around __torch_dispatch__ (a cost on every op);
        # the profiler runs eager models, it is not meant to run under torch.compile.
        return False

    def suspend(self, inside_neuron: bool) -> None:
        """Stop intercepting ops while a spiking neuron runs (its ops are counted per neuron).

        Only done when this mode is the innermost dispatch mode; otherwise the ops still come
        here and are skipped by ``skip_in_neuron``.
        """
        if inside_neuron:
            if not self._popped and self._innermost():
                _stack_pop(None)
                self._popped = True
        elif self._popped:
            _stack_push(self)
            self._popped = False

    def _innermost(self) -> bool:
        n = _stack_len()
        return n > 0 and _stack_at(n - 1) is self

    @contextlib.contextmanager
    def outside(self) -> Iterator[None]:
        """Run bookkeeping ops uncounted, at full speed (popped) when this is the innermost mode."""
        if not self._popped and self._innermost():
            _stack_pop(None)
            try:
                yield
            finally:
                _stack_push(self)
            return
        paused, self.paused = self.paused, True
        try:
            yield
        finally:
            self.paused = paused

    def skip_in_neuron(self, column: str) -> bool:
        """A neuron's own elementwise ops emulate its membrane update, counted per neuron instead."""
        return self.scope.neuron_depth > 0 and column in _SKIPPED_IN_NEURON

    def element_owners(self, args: tuple, n: int, layer: int) -> list[int]:
        """Rows of the ``n`` entries of a ``_foreach_*`` op: all ``layer`` (see ``training`` for the
        optimizer phase, where each entry goes to its parameter's module)."""
        return [layer] * n

    # -- module rules (leaf fast path) ---------------------------------------------------------

    def enter_leaf(self, index: int, module: nn.Module, args: tuple) -> bool:
        """Count a call of a module with a module rule from its input and stop intercepting until
        ``exit_leaf``; False (nothing counted) when the aten path must count it."""
        if (
            self._popped
            or self.paused
            or self.scope.neuron_depth
            or len(args) != 1
            or type(args[0]) is not torch.Tensor
            or _any_autocast()
            or not self._innermost()
        ):
            return False
        x = args[0]
        rule = self.leaf_rules[index]
        if rule.floating_only and not x.is_floating_point():
            return False
        _stack_pop(None)  # first: the counting's own tensor ops are not the model's
        grad = _grad_enabled()
        try:
            if grad:  # in a training step: the counting's views and copies record no graph
                _set_grad(False)
            counted = rule.count(self, index, module, x)
        except BaseException:
            _stack_push(self)
            raise
        finally:
            if grad:
                _set_grad(True)
        if counted:
            self._popped = True
        else:
            _stack_push(self)
        return counted

    def exit_leaf(self) -> None:
        if self._popped:
            _stack_push(self)
            self._popped = False

    def __exit__(self, *exc):
        if self._popped:  # an exception inside a neuron or leaf left us popped
            _stack_push(self)
            self._popped = False
        return super().__exit__(*exc)

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        # The hot path of every op: one dict lookup (keyed by OpOverload) before running it.
        count = self._counts.get(func)
        stack = self._stack
        if count is _count_nothing or self.paused or not stack:  # most ops: views, copies, creation
            return func(*args, **kwargs) if kwargs else func(*args)
        layer, kwargs = stack[-1], kwargs or {}
        if count is None or count is _decompose:  # the first call of this overload, or a decomposition
            return self._run_counted(func, count, args, kwargs, layer)
        # ``_run_counted``'s work inline: one Python call less on every counted op (as many as the
        # model's arithmetic ops).
        out = func(*args, **kwargs)
        count(args, kwargs, out, layer)
        return out

    def _run_counted(self, func, count: rules.Count | None, args: tuple, kwargs: dict, layer: int):
        """Run the op once, then count it on ``layer`` with ``count``, its counter (None: not bound
        yet); returns the op's output."""
        if count is None:
            count = self._counts[func] = self._resolve(func, layer)
        if count is _decompose:
            with self:
                return func.decompose(*args, **kwargs)
        out = func(*args, **kwargs)
        count(args, kwargs, out, layer)
        return out

    def _resolve(self, func, layer: int) -> rules.Count:
        """The counter of ``func`` from its rule; raises (nothing cached, before the op runs) for an
        op without a rule or decomposition in strict mode."""
        rule = self.op_rules.get(func)
        if rule is None:
            rule = self.op_rules.get(func._overloadpacket)
        if rule is not None:
            return rule.counter(self, func)
        if torch._C._dispatch_has_kernel_for_dispatch_key(func.name(), "CompositeImplicitAutograd"):
            return _decompose
        qualified = func._overloadpacket._qualified_op_name  # "aten::mm", "mylib::op"
        if self.strict:
            raise SpikeprofError(
                f"op {qualified.replace('::', '.')} in layer {self.names[layer]!r} has no counting rule "
                "(strict mode)"
            )
        name = qualified[6:] if qualified.startswith("aten::") else qualified.replace("::", ".")
        unclassified = self.unclassified

        def count_call(args, kwargs, out, layer):
            key = (layer, name)
            unclassified[key] = unclassified.get(key, 0) + 1

        return count_call
