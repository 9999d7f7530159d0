"""Counting rules for the ops of a training step that a forward pass never runs: the backward ops
of convolutions and fused attention, and the optimizer's ``_foreach_*`` / ``_fused_adam_`` ops.

The other backward ops (``mm`` / ``bmm`` of a product's gradients, ``threshold_backward``, the
surrogate gradients' elementwise ops, norm and loss backward ops) are plain table entries in
``optable`` with costs from ``rules``; the costs of the new ones are derived in ``optable``.

Synaptic ops, value-aware with the same rules as the forward (``synaptic``):

* ``convolution_backward``: the input gradient is the transposed convolution of the output
  gradient with the weights (``conv_record``: dense MACs = the forward's; ACs only if the
  output gradient were a spike tensor); the weight gradient is the product
  ``grad_out^T (g, C_out/g, N*L) @ im2col(x) (g, N*L, C_in/g * prod(kernel))`` per group (for a
  transposed convolution ``x^T @ im2col(grad_out)``), so a spike input makes it
  ``nnz(im2col(x)) x C_out/g`` ACs: exactly the forward's ACs (every input event meets the same
  windows and output channels); the bias gradient is one add per output-gradient element.
  Each gradient is counted only when the op computes it (``output_mask``).
* fused attention backward (``_scaled_dot_product_*_backward``): as ``torch.utils.flop_counter``
  counts it, five products: the scores ``Q K^T`` recomputed, ``dP = dO V^T``, ``dV = P^T dO``,
  ``dQ = dS K``, ``dK = dS^T Q`` (P and dS dense); per score the softmax recomputed (1 add,
  1 exp) and differentiated (``dS = P (dP - D)``: 1 add, 1 mult) in ``softmax``, plus
  ``D = rowsum(dO * O)`` (1 add, 1 mult per element of dO); two scalings per score (the
  recomputed scores and dS) in ``scale``; one add per score for a mask.

Optimizer ops, elementwise, per element of each tensor in the op's first list (``Foreach``): the
cost of the matching single-tensor op (``lerp`` 2 adds 1 mult; ``addcmul``/``addcdiv`` 1 add,
1 mult, plus 1 mult when ``value`` is not 1; ``add`` 1 add, plus 1 mult when ``alpha`` is not 1;
``mul``/``div`` 1 mult, ``scale`` when the other operand is a scalar; ``sqrt`` and the like
1 mult). Each list entry is counted on its own row (``ctx.element_owners``: in a training
profile's optimizer phase, the module owning that parameter). Adam with its defaults (no weight
decay, no amsgrad), per parameter element, on either of torch's paths (foreach, or one tensor
at a time): ``lerp`` of exp_avg, ``mul`` and ``addcmul`` of exp_avg_sq, ``sqrt``, ``div`` by the
bias correction, ``add`` of eps, ``addcdiv`` into the parameter = 5 adds and 8 mults (2 of
them, by beta2 and by the bias correction, in ``scale``), plus 1 add per parameter tensor for
its step counter; ``FusedAdam`` charges the
same for ``_fused_adam_`` / ``_fused_adamw_`` (plus weight decay, amsgrad, maximize, unscaling).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import prod

import torch
import torch.nn.functional as F

from spikeprof.profiler.records import SynapticRecord
from spikeprof.profiler.rules import ELEMENTWISE, SCALE, SOFTMAX, Count, CountContext, is_unit
from spikeprof.profiler.synaptic import OperandClassifier, conv_record, matmul_record


def _tuple(v, n: int) -> tuple[int, ...]:
    v = tuple(v) if isinstance(v, (list, tuple)) else (v,)
    return v * n if len(v) == 1 else v


def im2col(
    x: torch.Tensor,
    kernel: tuple[int, ...],
    stride: tuple[int, ...],
    padding: tuple[int, ...],
    dilation: tuple[int, ...],
    out_spatial: tuple[int, ...],
) -> torch.Tensor:
    """The convolution windows of ``x`` (N, C, *spatial): (N, C, *out_spatial, *kernel), zero padded."""
    pads = [p for size in reversed(padding) for p in (size, size)]
    cols = F.pad(x, pads) if any(padding) else x
    for d, (k, s, dil, out) in enumerate(zip(kernel, stride, dilation, out_spatial, strict=True)):
        cols = cols.unfold(2 + d, dil * (k - 1) + 1, s)[..., ::dil].narrow(2 + d, 0, out)
    return cols


def weight_grad_record(
    grad: torch.Tensor,
    x: torch.Tensor,
    w: torch.Tensor,
    stride: tuple[int, ...],
    padding: tuple[int, ...],
    dilation: tuple[int, ...],
    transposed: bool,
    groups: int,
    classifier: OperandClassifier,
) -> SynapticRecord:
    """Record of a convolution's weight gradient as the per-group product ``act^T @ im2col(src)``
    (act = output gradient, src = input; transposed convolution: act = input, src = gradient)."""
    act, src = (x, grad) if transposed else (grad, x)
    kernel = tuple(w.shape[2:])
    n, g = act.shape[0], groups
    positions = prod(act.shape[2:])
    a = act.reshape(n, g, act.shape[1] // g, positions).permute(1, 2, 0, 3).reshape(g, -1, n * positions)
    cols = im2col(src, kernel, stride, padding, dilation, tuple(act.shape[2:]))
    c = src.shape[1] // g
    b = cols.reshape(n, g, c, positions, prod(kernel)).permute(1, 0, 3, 2, 4).reshape(g, n * positions, -1)
    return matmul_record(a, b, classifier)


class ConvolutionBackward:
    """``aten.convolution_backward``: input, weight and bias gradients (see the module docstring)."""

    def counter(self, ctx: CountContext, func) -> Count:
        counters, classifier = ctx.counters, ctx.classifier

        def count(args, kwargs, out, layer):
            grad, x, w = args[:3]
            nd = x.dim() - 2
            stride, padding, dilation = (_tuple(v, nd) for v in args[4:7])
            transposed, groups, mask = bool(args[7]), args[9], args[10]
            if mask[0]:
                record = conv_record(
                    grad, w, tuple(x.shape[2:]), stride, padding, dilation, not transposed, groups, classifier
                )
                counters.add_synaptic(layer, record)
            if mask[1]:
                record = weight_grad_record(
                    grad, x, w, stride, padding, dilation, transposed, groups, classifier
                )
                counters.add_synaptic(layer, record)
            if mask[2]:
                counters.add_other(layer, ELEMENTWISE, grad.numel(), 0)

        return count


class AttentionBackward:
    """The backward ops of fused attention (``(grad_out, query, key, value, ...)``)."""

    def counter(self, ctx: CountContext, func) -> Count:
        counters, classifier = ctx.counters, ctx.classifier
        names = [a.name for a in func._schema.arguments]
        mask_at = next((names.index(n) for n in ("attn_bias", "attn_mask") if n in names), None)
        mask_name = names[mask_at] if mask_at is not None else None

        def count(args, kwargs, out, layer):
            grad_out, q, k, v = args[:4]
            if k.dim() >= 3 and k.shape[-3] != q.shape[-3]:  # grouped-query: repeat the kv heads
                rep = q.shape[-3] // k.shape[-3]
                k, v = k.repeat_interleave(rep, dim=-3), v.repeat_interleave(rep, dim=-3)
            length, dim, source, dim_v = q.shape[-2], q.shape[-1], k.shape[-2], v.shape[-1]
            batch = prod(q.shape[:-2])
            qb, kb = q.reshape(batch, length, dim), k.reshape(batch, source, dim)
            vb, gb = v.reshape(batch, source, dim_v), grad_out.reshape(batch, length, dim_v)
            for record in (
                matmul_record(qb, kb.transpose(1, 2), classifier),  # scores recomputed
                matmul_record(gb, vb.transpose(1, 2), classifier),  # dP = dO V^T
                matmul_record(None, gb, classifier, a_shape=(batch, source, length)),  # dV = P^T dO
                matmul_record(None, kb, classifier, a_shape=(batch, length, source)),  # dQ = dS K
                matmul_record(None, qb, classifier, a_shape=(batch, source, length)),  # dK = dS^T Q
            ):
                counters.add_synaptic(layer, record)
            scores, grads = batch * length * source, gb.numel()
            counters.add_other(layer, SOFTMAX, 2 * scores + grads, 2 * scores + grads)
            counters.add_other(layer, SCALE, 0, 2 * scores)
            mask = kwargs.get(mask_name) if mask_name in kwargs else None
            if mask is None and mask_at is not None and len(args) > mask_at:
                mask = args[mask_at]
            if isinstance(mask, torch.Tensor):
                counters.add_other(layer, ELEMENTWISE, scores, 0)

        return count


def _entry(value, i: int):
    """Entry ``i`` of a per-tensor argument (a list), or the argument itself (a scalar, a tensor)."""
    return value[i] if isinstance(value, (list, tuple)) else value


def _is_scalar(value) -> bool:
    return not isinstance(value, torch.Tensor) or value.numel() == 1


@dataclass(frozen=True)
class Foreach:
    """A ``_foreach_*`` op, per element of each tensor of its first list. ``kind``: ``"plain"``
    (``adds``, ``mults``), ``"scale"`` (mul / div: ``scale`` column when the other operand of that
    entry is a scalar), ``"alpha"`` (add / sub: one more mult when ``alpha`` is not 1), ``"value"``
    (addcmul / addcdiv: one more mult when that entry's ``value`` / ``scalars`` is not 1)."""

    adds: int
    mults: int
    kind: str = "plain"

    def counter(self, ctx: CountContext, func) -> Count:
        add_other, skip, owners = ctx.counters.add_other, ctx.skip_in_neuron, ctx.element_owners
        adds, mults, kind = self.adds, self.mults, self.kind
        names = [a.name for a in func._schema.arguments]
        factor = {"alpha": "alpha", "value": names[3] if len(names) > 3 else "value"}.get(kind)

        def count(args, kwargs, out, layer):
            tensors = args[0]
            rows = owners(args, len(tensors), layer)
            value = kwargs.get(factor, args[3] if kind == "value" and len(args) > 3 else 1)
            for i, (t, row) in enumerate(zip(tensors, rows, strict=True)):
                n, column, extra = t.numel(), ELEMENTWISE, 0
                if kind == "scale" and len(args) > 1 and _is_scalar(_entry(args[1], i)):
                    column = SCALE
                elif kind in ("alpha", "value"):
                    extra = 0 if is_unit(_entry(value, i)) else 1
                if not skip(column):
                    add_other(row, column, adds * n, (mults + extra) * n)

        return count


@dataclass(frozen=True)
class FusedAdam:
    """``_fused_adam_`` / ``_fused_adamw_`` (``decoupled``): per parameter element Adam's 5 adds and
    8 mults, 2 of them in ``scale`` (see the module docstring), plus weight decay (coupled: 1 add
    1 mult; decoupled: 1 mult), amsgrad (1 add), maximize (1 add), unscaling by ``grad_scale``
    (1 mult)."""

    decoupled: bool

    def counter(self, ctx: CountContext, func) -> Count:
        add_other, owners, decoupled = ctx.counters.add_other, ctx.element_owners, self.decoupled

        def count(args, kwargs, out, layer):
            adds, mults = 5, 6  # elementwise; 2 more mults per element in ``scale``
            if kwargs.get("weight_decay", 0):
                adds, mults = (adds, mults + 1) if decoupled else (adds + 1, mults + 1)
            adds += bool(kwargs.get("amsgrad")) + bool(kwargs.get("maximize"))
            mults += kwargs.get("grad_scale") is not None
            params = args[0]
            for t, row in zip(params, owners(args, len(params), layer), strict=True):
                add_other(row, ELEMENTWISE, adds * t.numel(), mults * t.numel())
                add_other(row, SCALE, 0, 2 * t.numel())

        return count
