"""Module rules: the leaf fast path, counting a whole module call from its input on entry.

The Python dispatch of an aten op costs several microseconds, and a plain ``nn.Linear``,
``nn.Conv1d/2d/3d``, ``nn.LayerNorm`` or ``nn.BatchNorm1d/2d/3d`` (eval) dispatches two to
six of them. A module whose *exact* class has a module rule, called with one plain input
tensor, no autocast, not inside a spiking neuron, is counted by its rule from its input and
parameters on entry, with the same record functions and numbers as the aten path (checked by
the tests), and the dispatch mode stops intercepting until it returns. A rule may decline a
call (return False), which then takes the aten path; so does anything without a rule.

Built-in: ``LINEAR``, ``CONV``, ``LAYER_NORM``, ``BATCH_NORM`` for the torch classes above.
``profile(model, module_rules={cls: rule})`` adds rules by exact class: a built-in rule for a
subclass whose forward does its base class's arithmetic (reshaping around it at most), or a
custom rule ``fn(module, x) -> {column: (adds, mults)} | None`` (None: take the aten path)
for a module without children whose forward does no products; its counts must equal what
the aten rules count (test it). Columns as ``rules.OTHER_COLUMNS``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import rules
from spikeprof.profiler.synaptic import conv_record, matmul_record


class LeafRule(Protocol):
    """Counts one call of ``module`` on input ``x`` into ``ctx.counters`` row ``index``; False: declined."""

    floating_only: bool

    def count(self, ctx: Any, index: int, module: nn.Module, x: torch.Tensor) -> bool: ...


class Linear:
    """``nn.Linear``: aten.linear runs addmm (bias) or mm on the input folded to 2-D: one product
    (1, M, K) @ (1, K, N) plus, with a bias, one add per output."""

    floating_only = True

    def count(self, ctx, index: int, module: nn.Linear, x: torch.Tensor) -> bool:
        w, bias = module.weight, module.bias
        if x.dim() == 0 or type(w) is not nn.Parameter or ctx.classifier.param_spike(x) is not None:
            return False
        k, n = w.shape[1], w.shape[0]
        if x.shape[-1] != k:
            return False  # let aten raise its own error
        m = x.numel() // k if k else 0
        record = matmul_record(x.reshape(1, m, k), w.t().unsqueeze(0), ctx.classifier)
        ctx.counters.add_synaptic(index, record, 0 if bias is None else bias.numel() * bias.element_size())
        if bias is not None:
            ctx.counters.add_other(index, rules.ELEMENTWISE, m * n, 0)
        return True


class Conv:
    """``nn.Conv1d/2d/3d`` with zero padding given as numbers."""

    floating_only = True

    def count(self, ctx, index: int, module: nn.Module, x: torch.Tensor) -> bool:
        w = module.weight
        nd = x.dim() - 2
        if (
            module.padding_mode != "zeros"
            or isinstance(module.padding, str)
            or nd != len(module.kernel_size)
            or type(w) is not nn.Parameter
            or x.shape[1] != w.shape[1] * module.groups
        ):
            return False
        stride, padding, dilation = module.stride, module.padding, module.dilation
        out_spatial = tuple(
            (size + 2 * p - d * (k - 1) - 1) // s + 1
            for size, k, s, p, d in zip(x.shape[2:], w.shape[2:], stride, padding, dilation, strict=True)
        )
        if min(out_spatial, default=1) <= 0:
            return False
        record = conv_record(
            x, w, out_spatial, stride, padding, dilation, False, module.groups, ctx.classifier
        )
        bias = module.bias
        ctx.counters.add_synaptic(index, record, 0 if bias is None else bias.numel() * bias.element_size())
        if bias is not None:
            ctx.counters.add_other(
                index, rules.ELEMENTWISE, x.shape[0] * w.shape[0] * math.prod(out_spatial), 0
            )
        return True


class LayerNorm:
    """``nn.LayerNorm``: ``rules.LAYER_NORM`` per input element."""

    floating_only = True

    def count(self, ctx, index: int, module: nn.Module, x: torch.Tensor) -> bool:
        n = x.numel()
        ctx.counters.add_other(index, rules.NORM, rules.LAYER_NORM.adds * n, rules.LAYER_NORM.mults * n)
        return True


class BatchNorm:
    """``nn.BatchNorm1d/2d/3d`` in eval mode (training also updates ``num_batches_tracked``: aten path)."""

    floating_only = True

    def count(self, ctx, index: int, module: nn.Module, x: torch.Tensor) -> bool:
        if module.training:
            return False
        # In eval, batch norm without running statistics normalises with the batch's own.
        batch_stats = module.running_mean is None and module.running_var is None
        cost = rules.BATCH_NORM_TRAIN if batch_stats else rules.BATCH_NORM_EVAL
        n = x.numel()
        ctx.counters.add_other(index, rules.NORM, cost.adds * n, cost.mults * n)
        return True


ModuleCountsFn = Callable[[nn.Module, torch.Tensor], Mapping[str, tuple[int, int]] | None]


@dataclass(frozen=True)
class CustomLeaf:
    """A user's module rule ``fn(module, x) -> {column: (adds, mults)} | None`` (any input dtype)."""

    fn: ModuleCountsFn
    floating_only = False

    def count(self, ctx, index: int, module: nn.Module, x: torch.Tensor) -> bool:
        counts = self.fn(module, x)
        if counts is None:
            return False
        for column, (adds, mults) in counts.items():
            if column not in rules.OTHER_COLUMNS:
                raise SpikeprofError(
                    f"the module rule for {type(module).__name__} returned column {column!r}; valid: "
                    f"{', '.join(rules.OTHER_COLUMNS)}"
                )
            ctx.counters.add_other(index, column, int(adds), int(mults))
        return True


LINEAR, CONV, LAYER_NORM, BATCH_NORM = Linear(), Conv(), LayerNorm(), BatchNorm()
BUILTIN_LEAVES: dict[type, LeafRule] = {
    nn.Linear: LINEAR,
    nn.LayerNorm: LAYER_NORM,
    **dict.fromkeys((nn.Conv1d, nn.Conv2d, nn.Conv3d), CONV),
    **dict.fromkeys((nn.BatchNorm1d, nn.BatchNorm2d, nn.BatchNorm3d), BATCH_NORM),
}


def module_rule_table(module_rules: Mapping | None) -> dict[type, LeafRule]:
    """Built-in module rules with the user's ``{class: rule}`` on top (validated)."""
    table = dict(BUILTIN_LEAVES)
    for cls, rule in (module_rules or {}).items():
        if not (isinstance(cls, type) and issubclass(cls, nn.Module)):
            raise SpikeprofError(f"module_rules keys must be nn.Module classes, got {cls!r}")
        if hasattr(rule, "floating_only") and callable(getattr(rule, "count", None)):
            table[cls] = rule
        elif callable(rule):
            table[cls] = CustomLeaf(rule)
        else:
            raise SpikeprofError(
                f"module rule for {cls.__name__} must be a leaves rule (leaves.LINEAR, ...) or a callable "
                f"(module, x) -> {{column: (adds, mults)}}, got {type(rule).__name__}"
            )
    return table


def leaf_rules(
    modules: list[nn.Module], table: Mapping[type, LeafRule], skip: set[int]
) -> dict[int, LeafRule]:
    """{module index: rule} for the modules (by exact class) that have one, except indices in ``skip``."""
    found = {}
    for index, module in enumerate(modules):
        rule = table.get(type(module))
        if rule is None or index in skip:
            continue
        if isinstance(rule, CustomLeaf) and next(module.children(), None) is not None:
            raise SpikeprofError(
                f"{type(module).__name__} has child modules: a custom module rule is for child-less modules"
            )
        found[index] = rule
    return found
