"""Where a training step's ops are counted (``training``): one block of counter rows per phase,
the module of the autograd node being evaluated (backward), the module owning the parameter an
optimizer op updates (optimizer)."""

from __future__ import annotations

import weakref
from collections.abc import Sequence

import torch
from torch import nn
from torch.utils._pytree import tree_flatten

from spikeprof.profiler.counters import Counters
from spikeprof.profiler.dispatch import CountingMode
from spikeprof.profiler.records import SynapticRecord
from spikeprof.profiler.rules import count_nothing as _count_nothing

PHASES = ("online_forward", "target_forward", "loss", "backward", "optimizer")
_current_node = torch._C._current_autograd_node


def _tensors(value) -> list[torch.Tensor]:
    return [t for t in tree_flatten(value)[0] if isinstance(t, torch.Tensor)]


class PhasedCounters(Counters):
    """``Counters`` with one block of rows per phase: ``add_*`` take a module index (or the outside
    index) and count into that module's row of the current phase's block (``set_phase``)."""

    def __init__(self, row_of: Sequence[int], rows_per_phase: int, modules: Sequence[object], outside):
        super().__init__(len(PHASES) * rows_per_phase, outside, modules=list(modules) * len(PHASES))
        self._blocks = [[p * rows_per_phase + r for r in row_of] for p in range(len(PHASES))]
        self.rows = self._blocks[0]

    def set_phase(self, phase: int) -> None:
        self.rows = self._blocks[phase]

    def add_other(self, layer: int, column: str, adds: int, mults: int) -> None:
        super().add_other(self.rows[layer], column, adds, mults)

    def add_synaptic(self, layer: int, record: SynapticRecord, bias_bytes: int = 0) -> None:
        super().add_synaptic(self.rows[layer], record, bias_bytes)

    def add_spikes(self, layer: int, t: int, spikes: torch.Tensor, steps: int = 1):
        return super().add_spikes(self.rows[layer], t, spikes, steps)

    def add_events(self, layer: int, t: int, sums: torch.Tensor) -> None:
        super().add_events(self.rows[layer], t, sums)


def _storage(t: torch.Tensor) -> int | None:
    return t.untyped_storage().data_ptr() if t.numel() else None


class OwnerMap:
    """Which module (index) owns a tensor in the optimizer phase, by storage: its parameters, their
    gradients and the optimizer's state (``refresh``), and the tensors ops derive from those
    (``adopt``). A derived tensor counts only while it is alive (a freed tensor's address is
    reused by the next allocation, which may belong to another parameter)."""

    def __init__(self, modules: Sequence[nn.Module], optimizer: torch.optim.Optimizer | None):
        self._params: dict[int, tuple[nn.Parameter, int]] = {}
        for index, module in enumerate(modules):
            for p in module._parameters.values():
                if p is not None and p.numel():
                    self._params.setdefault(_storage(p), (p, index))
        self.optimizer = optimizer
        self._fixed: dict[int, int] = {}
        self._derived: dict[int, tuple[weakref.ref, int]] = {}
        self.refresh()

    def refresh(self) -> None:
        """Re-read the gradients and the optimizer's state (created lazily by its first step)."""
        fixed = self._fixed
        for key, (p, index) in self._params.items():
            fixed[key] = index
            if p.grad is not None and p.grad.numel():
                fixed[_storage(p.grad)] = index
        if self.optimizer is not None:
            for p, state in self.optimizer.state.items():
                owner = self._params.get(_storage(p)) if isinstance(p, torch.Tensor) and p.numel() else None
                if owner is None:
                    continue
                for value in state.values():
                    if isinstance(value, torch.Tensor) and value.numel():
                        fixed[_storage(value)] = owner[1]

    def _owner_of(self, t: torch.Tensor) -> int | None:
        key = _storage(t)
        if key is None:
            return None
        owner = self._fixed.get(key)
        if owner is None and key in self._derived:
            ref, derived = self._derived[key]
            alive = ref()
            if alive is not None and _storage(alive) == key:
                return derived
            del self._derived[key]
        return owner

    def _find(self, tensors: Sequence[torch.Tensor]) -> int | None:
        for t in tensors:
            owner = self._owner_of(t)
            if owner is not None:
                return owner
        return None

    def _derive(self, t: torch.Tensor, owner: int, replace: bool) -> None:
        key = _storage(t)
        if key is not None and key not in self._fixed and (replace or self._owner_of(t) is None):
            self._derived[key] = (weakref.ref(t), owner)

    def owner(self, args: tuple, default: int) -> int:
        """Owner of the first known tensor in ``args`` (re-reading the state once), else ``default``."""
        tensors = _tensors(args)
        found = self._find(tensors)
        if found is None and tensors:
            self.refresh()
            found = self._find(tensors)
        return default if found is None else found

    def entries(self, args: tuple, n: int, default: int) -> list[int]:
        """Owner of each of the ``n`` entries of a ``_foreach_*`` op's tensor lists."""
        lists = [a for a in args if isinstance(a, (list, tuple)) and len(a) == n]

        def owners() -> list[int | None]:
            return [self._find([a[i] for a in lists if isinstance(a[i], torch.Tensor)]) for i in range(n)]

        found = owners()
        if None in found:
            self.refresh()
            found = owners()
        return [default if o is None else o for o in found]

    def adopt(self, args: tuple, out, owner: int, outside: int) -> None:
        """The outputs of an op attributed to ``owner`` belong to it, and so do its arguments of no
        known owner (``_foreach_*`` ops: entry by entry)."""
        outs = list(out) if isinstance(out, (list, tuple)) else [out]
        lists = [a for a in args if isinstance(a, (list, tuple)) and _tensors(a)]
        if lists:
            n = len(lists[0])
            for i, o in enumerate(self.entries(tuple(lists), n, outside)):
                if o == outside:
                    continue
                if len(outs) == n and isinstance(outs[i], torch.Tensor):
                    self._derive(outs[i], o, replace=True)
                for a in lists:
                    if len(a) == n and isinstance(a[i], torch.Tensor):
                        self._derive(a[i], o, replace=False)
            return
        if owner == outside:
            return
        for t in _tensors(outs):
            self._derive(t, owner, replace=True)
        for t in _tensors(args):
            self._derive(t, owner, replace=False)


class TrainingMode(CountingMode):
    """``CountingMode`` for a training step: ops outside every module are counted too, on the row of
    the autograd node's module (backward), of the owner of the tensors (``owners``: optimizer), or
    on ``outside``. Paused (nothing counted) outside every phase."""

    def __init__(self, *args, outside: int, labels: dict, **kwargs):
        super().__init__(*args, **kwargs)
        self.outside_index = outside
        self.labels = labels
        self.owners: OwnerMap | None = None
        self.paused = True

    def element_owners(self, args: tuple, n: int, layer: int) -> list[int]:
        if self.owners is None or self._stack:
            return [layer] * n
        return self.owners.entries(args, n, layer)

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        count = self._counts.get(func)
        if count is _count_nothing or self.paused:
            return func(*args, **kwargs) if kwargs else func(*args)
        stack, owners = self._stack, None
        if stack:
            layer = stack[-1]
        else:
            node = _current_node()
            if node is not None:
                layer = self.labels.get(node, self.outside_index)
            elif self.owners is not None:
                owners = self.owners
                layer = owners.owner(args, self.outside_index)
            else:
                layer = self.outside_index
        out = self._run_counted(func, count, args, kwargs or {}, layer)
        if owners is not None:
            owners.adopt(args, out, layer, self.outside_index)
        return out


def label_nodes(labels: dict, index: int, output, first: int) -> None:
    """Label with ``index`` the autograd nodes a call of module ``index`` created: those reachable
    from its ``output`` with sequence numbers ``>= first`` (made after its entry), unless an inner
    module (which returned first) labelled them already."""
    seen = set()
    todo = [t.grad_fn for t in _tensors(output) if t.grad_fn is not None]
    while todo:
        node = todo.pop()
        if node in seen:
            continue
        seen.add(node)
        if node._sequence_nr() < first:
            continue
        labels.setdefault(node, index)
        todo.extend(child for child, _ in node.next_functions if child is not None)
