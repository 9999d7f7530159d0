"""Counting rules: small objects that know how to count one aten op, and the cost conventions.

A rule turns an op into counts. ``rule.counter(ctx, func)`` is called once per op overload
(then cached by the dispatch mode) and returns the counter ``(args, kwargs, out, layer)``: the
dispatch mode runs the op once, then hands the counter its arguments and output, which it
records into ``ctx.counters`` for module ``layer``; no rule runs the op itself.
The built-in table of which aten op gets which rule is ``optable``; users add or override
entries with ``profile(model, extra_rules={op: rule})`` (see ``as_rule`` for what a rule may be).

Rules:

* ``MATMUL`` / ``ADDMM`` / ``DOT`` (``Product``), ``CONV`` (``Convolution``), ``SDPA``
  (``Attention``): synaptic ops, counted value-aware (dense MACs, and MACs or ACs per operand)
  by ``spikeprof.profiler.synaptic``.
* ``ElementCost(column, adds, mults, basis)``: other arithmetic counted from shapes only (no
  device work): ``adds`` and ``mults`` per element of the output (``basis="out"``), of the
  first tensor argument (``"in"``) or of the argument at position ``basis`` (an int: e.g. the
  source of ``scatter_add``). ``ScaleOrElementwise`` (mul, div) goes to the ``scale``
  column when one operand is a scalar (a number or a one-element tensor), else ``elementwise``.
  ``ScaledCost`` (add / sub with ``alpha``, addcmul / addcdiv with ``value``): one more multiply
  per element when that factor is not 1. ``NormCost``: layer/group/batch norm (and their
  backward ops), eval or train per call from the op's ``training`` / ``train`` / ``update`` argument.
* ``FREE``: no arithmetic (views, copies, casts, creation, random draws, indexing).
* Backward and optimizer ops (``convolution_backward``, fused attention's backward,
  ``_foreach_*``, ``_fused_adam_``): ``grad_rules``.
* ``CountFn(fn)``: ``fn(args, kwargs, out) -> {column: (adds, mults)}`` for a user's op.

Cost conventions (per element; ``adds`` covers add, subtract, compare, select, max; ``mults``
covers multiply and divide; exp, log, sqrt, sigmoid, tanh are charged as one multiply each, a
lower bound since the 45 nm table has no figure for them):

==================  =====  ======  ===============================================
op                  adds   mults   why
==================  =====  ======  ===============================================
layer/group norm      4      3     mean (sum), centre, variance (sum of squares),
                                   scale by 1/std, affine (mult + add)
batch norm, eval      2      2     (x - mean) * (w / std) + b with running stats
batch norm, train     4      3     plus the batch mean and variance
softmax               3      2     max, subtract, exp, sum, divide
mul/div by scalar     0      1     "scale" column (e.g. attention omega, x / 255)
elementwise           per ``optable`` (bias and residual adds, ReLU, masks, ...)
reductions, pooling   1 per *input* element (exact for non-overlapping pooling)
==================  =====  ======  ===============================================

Inside a spiking neuron the ``elementwise`` and ``scale`` counts of element rules (and of
``CountFn`` rules) are skipped: those ops emulate the membrane update, which is counted per
neuron instead (see ``spikes``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from math import prod
from typing import Any, Protocol

import torch

from spikeprof.errors import SpikeprofError
from spikeprof.profiler.synaptic import conv_record, matmul_record

# Column names of the "other arithmetic" terms, in report order.
NORM, SOFTMAX, SCALE, NEURON, ELEMENTWISE = "norm", "softmax", "scale", "neuron", "elementwise"
OTHER_COLUMNS = (NORM, SOFTMAX, SCALE, NEURON, ELEMENTWISE)

Count = Callable[[tuple, dict, Any, int], None]
"""Records the counts of one op that ran: ``(args, kwargs, out, layer)``."""


class CountContext(Protocol):
    """What a rule's counter needs from the dispatch mode."""

    counters: Any  # ``counters.Counters``
    classifier: Any  # ``synaptic.OperandClassifier``

    def skip_in_neuron(self, column: str) -> bool: ...

    def element_owners(self, args: tuple, n: int, layer: int) -> list[int]:
        """The row of each of the ``n`` entries of a ``_foreach_*`` op's lists (``layer`` each, except
        in a training profile's optimizer phase, where each entry goes to its parameter's module)."""
        ...


def count_nothing(args: tuple, kwargs: dict, out: Any, layer: int) -> None:
    """The counter of a free op (the dispatch mode short-cuts it: the op just runs)."""


def _numel(x) -> int:
    if isinstance(x, torch.Tensor):
        return x.numel()
    if isinstance(x, (tuple, list)):
        return sum(_numel(v) for v in x)
    return 0


def _first_tensor(args) -> torch.Tensor | None:
    for a in args:
        if isinstance(a, torch.Tensor):
            return a
    return None


class Free:
    """No arithmetic: the op runs uncounted."""

    def counter(self, ctx: CountContext, func) -> Count:
        return count_nothing

    def __repr__(self) -> str:
        return "FREE"


FREE = Free()


@dataclass(frozen=True)
class ElementCost:
    """Cost of a shape-counted op: ``adds`` and ``mults`` per element of ``basis`` ("out", "in", or
    the position of the argument to count, an int)."""

    column: str
    adds: int
    mults: int
    basis: str | int = "out"

    def __post_init__(self):
        position = type(self.basis) is int and self.basis >= 0
        if self.column not in OTHER_COLUMNS or not (position or self.basis in ("out", "in")):
            raise SpikeprofError(
                f"ElementCost({self.column!r}, basis={self.basis!r}): column must be one of "
                f"{', '.join(OTHER_COLUMNS)} and basis 'out', 'in' or an argument position"
            )

    def counter(self, ctx: CountContext, func) -> Count:
        add_other, skip = ctx.counters.add_other, ctx.skip_in_neuron
        column, adds, mults, basis = self.column, self.adds, self.mults, self.basis
        basis_in, position = basis == "in", basis if type(basis) is int else None

        def count(args, kwargs, out, layer):
            if not skip(column):
                if position is not None:
                    n = _numel(args[position]) if len(args) > position else 0
                else:
                    n = _numel(_first_tensor(args)) if basis_in else _numel(out)
                add_other(layer, column, adds * n, mults * n)

        return count


def _factor(args: tuple, kwargs: dict, name: str, position: int):
    """The scalar factor argument ``name`` (keyword, or at ``position``); 1 when absent."""
    if name in kwargs:
        return kwargs[name]
    return args[position] if len(args) > position else 1


def is_unit(value) -> bool:
    """Whether a scale factor is exactly 1 (a multiply by it is free); a tensor factor is not."""
    return not isinstance(value, torch.Tensor) and value == 1


@dataclass(frozen=True)
class ScaledCost:
    """An elementwise op with a scalar factor: ``adds`` and ``mults`` per output element, plus one
    multiply per element when the factor ``name`` (keyword, or positional at ``position``) is not 1:
    ``add``/``sub``/``rsub`` with ``alpha`` (``a + alpha * b``), ``addcmul``/``addcdiv`` with
    ``value`` (``a + value * b * c``)."""

    adds: int
    mults: int
    name: str
    position: int
    column = ELEMENTWISE  # not a field: always this column

    def counter(self, ctx: CountContext, func) -> Count:
        add_other, skip = ctx.counters.add_other, ctx.skip_in_neuron
        adds, mults, name, position = self.adds, self.mults, self.name, self.position

        def count(args, kwargs, out, layer):
            if not skip(ELEMENTWISE):
                n = _numel(out)
                extra = 0 if is_unit(_factor(args, kwargs, name, position)) else 1
                add_other(layer, ELEMENTWISE, adds * n, (mults + extra) * n)

        return count


@dataclass(frozen=True)
class ScaleOrElementwise:
    """mul / div: ``scale`` when an operand is a scalar, else ``elementwise``; cost per output element."""

    adds: int = 0
    mults: int = 1

    def counter(self, ctx: CountContext, func) -> Count:
        add_other, skip = ctx.counters.add_other, ctx.skip_in_neuron
        adds, mults = self.adds, self.mults

        def count(args, kwargs, out, layer):
            scalar = any(not isinstance(a, torch.Tensor) or a.numel() == 1 for a in args[:2])
            column = SCALE if scalar else ELEMENTWISE
            if not skip(column):
                n = _numel(out)
                add_other(layer, column, adds * n, mults * n)

        return count


LAYER_NORM = ElementCost(NORM, 4, 3)
BATCH_NORM_EVAL = ElementCost(NORM, 2, 2)
BATCH_NORM_TRAIN = ElementCost(NORM, 4, 3)


@dataclass(frozen=True)
class NormCost:
    """A norm op, per input element: ``cost``, or ``eval_cost`` when the op's ``training`` (backward
    ops: ``train`` or ``update``) argument is False (batch norm with running statistics); an op
    without such an argument always costs ``cost``."""

    cost: ElementCost
    eval_cost: ElementCost | None = None

    def counter(self, ctx: CountContext, func) -> Count:
        add_other = ctx.counters.add_other
        arg_names = [a.name for a in func._schema.arguments]
        flag = next((name for name in ("training", "train", "update") if name in arg_names), None)
        training_arg = arg_names.index(flag) if flag is not None else None
        if self.eval_cost is None:
            training_arg = None
        cost, eval_cost = self.cost, self.eval_cost

        def count(args, kwargs, out, layer):
            c = cost
            if training_arg is not None and len(args) > training_arg and not args[training_arg]:
                c = eval_cost
            n = args[0].numel()
            add_other(layer, c.column, c.adds * n, c.mults * n)

        return count


@dataclass(frozen=True)
class Product:
    """A (batched) matrix product, counted value-aware. ``form``: ``"mm"`` (``a, b`` first: mm, bmm,
    mv), ``"addmm"`` (``bias, a, b``: addmm, baddbmm, addmv; the bias add is elementwise, a
    non-unit alpha/beta a scale), ``"dot"`` (two vectors)."""

    form: str = "mm"

    def counter(self, ctx: CountContext, func) -> Count:
        counters, classifier = ctx.counters, ctx.classifier
        biased, dot = self.form == "addmm", self.form == "dot"

        def count(args, kwargs, out, layer):
            bias_bytes = 0
            if biased:
                a, b = args[1], args[2]
                bias = args[0]
                # A parameter (nn.Linear's bias) is read as weights; an activation added here (a
                # residual, a mask) is elementwise input, outside traffic like other elementwise ops.
                if isinstance(bias, torch.Tensor) and classifier.param_spike(bias) is not None:
                    bias_bytes = bias.numel() * bias.element_size()
                counters.add_other(layer, ELEMENTWISE, out.numel(), 0)
                if kwargs.get("alpha", 1) != 1 or kwargs.get("beta", 1) not in (0, 1):
                    counters.add_other(layer, SCALE, 0, out.numel())
            else:
                a, b = args[0], args[1]
            if dot:
                a, b = a.unsqueeze(0), b.unsqueeze(1)
            if b.dim() == 1:  # mv / addmv
                b = b.unsqueeze(1)
            if a.dim() == 2:
                a, b = a.unsqueeze(0), b.unsqueeze(0)
            counters.add_synaptic(layer, matmul_record(a, b, classifier), bias_bytes)

        return count


MATMUL, ADDMM, DOT = Product("mm"), Product("addmm"), Product("dot")


class Convolution:
    """``aten.convolution`` (any dimensionality, groups, padding, stride, dilation, transposed)."""

    def counter(self, ctx: CountContext, func) -> Count:
        counters, classifier = ctx.counters, ctx.classifier

        def count(args, kwargs, out, layer):
            x, w, bias, stride, padding, dilation, transposed = args[:7]
            groups = args[8] if len(args) > 8 else kwargs.get("groups", 1)
            record = conv_record(
                x, w, tuple(out.shape[2:]), stride, padding, dilation, transposed, groups, classifier
            )
            bias_bytes = 0 if bias is None else bias.numel() * bias.element_size()
            counters.add_synaptic(layer, record, bias_bytes)
            if bias is not None:
                counters.add_other(layer, ELEMENTWISE, out.numel(), 0)

        return count


CONV = Convolution()
SOFTMAX_COST = ElementCost(SOFTMAX, 3, 2)


class Attention:
    """Fused attention ``softmax(Q K^T * scale + mask) V``: two products, softmax, scale, mask add.

    The softmax output is taken as dense (never a spike tensor). Dropout is not counted.
    """

    def counter(self, ctx: CountContext, func) -> Count:
        counters, classifier = ctx.counters, ctx.classifier

        def count(args, kwargs, out, layer):
            q, k, v = args[:3]
            if k.shape[-3:-2] != q.shape[-3:-2] and k.dim() >= 3:  # grouped-query: repeat kv heads
                rep = q.shape[-3] // k.shape[-3]
                k, v = k.repeat_interleave(rep, dim=-3), v.repeat_interleave(rep, dim=-3)
            length, dim, source = q.shape[-2], q.shape[-1], k.shape[-2]
            batch = prod(q.shape[:-2])
            qb = q.reshape(batch, length, dim)
            kb = k.reshape(batch, source, dim).transpose(1, 2)
            vb = v.reshape(batch, source, v.shape[-1])
            counters.add_synaptic(layer, matmul_record(qb, kb, classifier))
            counters.add_synaptic(layer, matmul_record(None, vb, classifier, a_shape=(batch, length, source)))
            scores = batch * length * source
            counters.add_other(layer, SOFTMAX, SOFTMAX_COST.adds * scores, SOFTMAX_COST.mults * scores)
            counters.add_other(layer, SCALE, 0, scores)
            positional_mask = args[3] if len(args) > 3 and isinstance(args[3], torch.Tensor) else None
            if kwargs.get("attn_mask", positional_mask) is not None:
                counters.add_other(layer, ELEMENTWISE, scores, 0)

        return count


SDPA = Attention()

CountsFn = Callable[[tuple, dict, Any], Mapping[str, tuple[int, int]] | None]


@dataclass(frozen=True)
class CountFn:
    """A user's rule: ``fn(args, kwargs, out) -> {column: (adds, mults)}`` (columns as
    ``OTHER_COLUMNS``) or None for nothing; called after the op ran."""

    fn: CountsFn

    def counter(self, ctx: CountContext, func) -> Count:
        add_other, skip, fn = ctx.counters.add_other, ctx.skip_in_neuron, self.fn
        name = getattr(fn, "__name__", type(fn).__name__)

        def count(args, kwargs, out, layer):
            for column, (adds, mults) in (fn(args, kwargs, out) or {}).items():
                if column not in OTHER_COLUMNS:
                    raise SpikeprofError(
                        f"rule {name} returned column {column!r}; valid: {', '.join(OTHER_COLUMNS)}"
                    )
                if not skip(column):
                    add_other(layer, column, int(adds), int(mults))

        return count


def as_rule(rule: object):
    """A rule object from what a user passed: one of this module's rule objects (anything with a
    ``counter(ctx, func)`` method), or a plain callable ``fn(args, kwargs, out)`` (wrapped in ``CountFn``)."""
    if callable(getattr(rule, "counter", None)):
        return rule
    if callable(rule):
        return CountFn(rule)
    raise SpikeprofError(
        f"a counting rule must be a rule object (rules.FREE, rules.ElementCost, ...) or a callable "
        f"(args, kwargs, out) -> {{column: (adds, mults)}}, got {type(rule).__name__}"
    )
