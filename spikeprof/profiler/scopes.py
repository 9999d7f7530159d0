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
has run since the current *sequence* started: one per call, or ``T`` for a call
``neuron(current, num_steps=T)`` of a neuron class that sets ``spikeprof_multistep = True``
(spikeprof's neurons; the output's first dimension then holds the T steps in time order).
With ``sequence="forward"`` (default) a sequence is one call of the root model: right for nets
that loop over T inside ``forward`` and run each neuron's T steps in time order (spikeprof's
nets, most snnTorch tutorials' ``Net.forward``). With ``sequence="manual"`` the caller marks
sequence starts with ``Profiler.new_sequence()``: right for a user loop
``for t in range(T): spk, mem = net(x[t])`` that calls the root once per step.
"""

from __future__ import annotations

from torch import nn

ROOT_NAME = "(root)"


class ScopeTracker:
    """Module-name stack, per-module call counts and per-sequence neuron step counters."""

    def __init__(self, model: nn.Module, neuron_kinds: dict[int, str], sequence: str):
        self.modules: list[nn.Module] = []
        self.names: list[str] = []
        for name, module in model.named_modules():
            self.names.append(name or ROOT_NAME)
            self.modules.append(module)
        self.neuron_kinds = neuron_kinds  # module index -> "binary" | "ternary"
        self.sequence = sequence
        self.stack: list[int] = []
        self.neuron_depth = 0  # > 0 while inside a spiking neuron (its ops are membrane updates)
        # Called with True when the innermost running module becomes a spiking neuron, False when
        # it stops being one: lets the profiler stop intercepting a neuron's own (uncounted) ops.
        self.on_neuron_scope = None
        self.on_neuron_output = None  # called as (index, output, num_steps or None) when a neuron returns
        # Leaf fast path (see ``dispatch``): modules whose calls may be counted from their input.
        self.leaf_indices: frozenset[int] = frozenset()
        self.on_leaf_enter = None  # called as (index, module, args) -> bool (True: counted)
        self.on_leaf_exit = None  # called after a leaf call that was counted returns (or raises)
        self.calls = [0] * len(self.names)
        self.forwards = 0
        self._steps = [0] * len(self.names)
        self._patched: list[tuple[nn.Module, object]] = []  # (module, its own instance forward)

    def attach(self) -> None:
        """Wrap every module's ``forward`` (called on entering the profiler)."""
        for index, module in enumerate(self.modules):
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
        self.stack.clear()
        self.neuron_depth = 0

    def new_sequence(self) -> None:
        """Start a new sequence: every neuron's next call is time step 0."""
        self._steps = [0] * len(self.names)

    def next_step(self, index: int, steps: int = 1) -> int:
        """Time index of this call of neuron ``index`` (its first step; advance by ``steps``)."""
        t = self._steps[index]
        self._steps[index] = t + steps
        return t

    def _wrap(self, index: int, module: nn.Module, forward):
        is_neuron = index in self.neuron_kinds
        is_root = index == 0
        is_leaf = index in self.leaf_indices
        multistep = is_neuron and getattr(type(module), "spikeprof_multistep", False)
        neurons = self.neuron_kinds
        stack = self.stack

        def call(*args, **kwargs):
            if is_root and not stack:
                self.forwards += 1
                if self.sequence == "forward":
                    self._steps = [0] * len(self.names)
            parent_is_neuron = bool(stack) and stack[-1] in neurons
            stack.append(index)
            self.calls[index] += 1
            if is_neuron:
                self.neuron_depth += 1
            if is_neuron != parent_is_neuron and self.on_neuron_scope is not None:
                self.on_neuron_scope(is_neuron)
            counted = is_leaf and not kwargs and self.on_leaf_enter(index, module, args)
            output = None
            try:
                output = forward(*args, **kwargs)
            finally:
                if counted:
                    self.on_leaf_exit()
                if is_neuron and output is not None and self.on_neuron_output is not None:
                    # Still suspended: its ops are not counted. A multi-step call ran num_steps steps.
                    self.on_neuron_output(index, output, kwargs.get("num_steps") if multistep else None)
                if stack and stack[-1] == index:
                    stack.pop()
                    if is_neuron:
                        self.neuron_depth -= 1
                    parent_is_neuron = bool(stack) and stack[-1] in neurons
                    if is_neuron != parent_is_neuron and self.on_neuron_scope is not None:
                        self.on_neuron_scope(parent_is_neuron)
            return output

        call.__wrapped__ = forward
        return call


_MISSING = object()
