"""The built-in op table: which aten op gets which counting rule (``rules``).

Keyed by ``torch.ops.aten`` overload packets (``aten.mm``); an op's in-place variant
(``aten.add_`` for ``aten.add``) gets the same rule automatically, and ops absent from this
torch build are skipped. Every op falls in exactly one group below; anything else is
*unclassified*: if it has a composite (decomposable) implementation the profiler counts its
decomposition, else the op is reported in the result, never counted as 0.
``profile(model, extra_rules={op: rule})`` adds entries (an overload packet for all its
overloads, or one ``OpOverload``) and overrides built-in ones.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import rules
from spikeprof.profiler.rules import ELEMENTWISE, NORM, ElementCost

_ADD1 = ElementCost(ELEMENTWISE, 1, 0)
_MULT1 = ElementCost(ELEMENTWISE, 0, 1)
_IN_ADD1 = ElementCost(ELEMENTWISE, 1, 0, basis="in")
_IN_MOMENTS = ElementCost(ELEMENTWISE, 2, 1, basis="in")
_BATCH_NORM = rules.NormCost(rules.BATCH_NORM_TRAIN, rules.BATCH_NORM_EVAL)  # eval/train per call

# (op names, rule): the groups of the table, in the order of the ``rules`` docstring.
GROUPS: tuple[tuple[str, object], ...] = (
    # synaptic: matrix products, convolutions, fused attention
    ("mm bmm mv", rules.MATMUL),
    ("addmm baddbmm addmv", rules.ADDMM),
    ("dot", rules.DOT),
    ("convolution _convolution", rules.CONV),
    (
        "_scaled_dot_product_flash_attention_for_cpu _scaled_dot_product_flash_attention "
        "_scaled_dot_product_efficient_attention _scaled_dot_product_cudnn_attention "
        "_scaled_dot_product_fused_attention_overrideable",
        rules.SDPA,
    ),
    # norms
    ("native_layer_norm native_group_norm", rules.NormCost(rules.LAYER_NORM)),
    ("_fused_rms_norm", rules.NormCost(ElementCost(NORM, 2, 3))),
    ("native_batch_norm _native_batch_norm_legit _native_batch_norm_legit_functional", _BATCH_NORM),
    ("_native_batch_norm_legit_no_training", rules.NormCost(rules.BATCH_NORM_EVAL)),
    # softmax (``_safe_softmax``: SDPA's reference path)
    ("_softmax _safe_softmax _log_softmax", rules.SOFTMAX_COST),
    # mul / div: scale or elementwise, decided per call
    ("mul div", rules.ScaleOrElementwise(0, 1)),
    # elementwise
    (
        "add sub rsub neg abs relu gt ge lt le eq ne maximum minimum clamp clamp_min clamp_max sign sgn "
        "heaviside threshold hardtanh where masked_fill logical_and logical_or logical_not logical_xor "
        "bitwise_and bitwise_or bitwise_not bitwise_xor floor ceil round trunc isnan isinf isfinite "
        "nan_to_num fmod remainder",
        _ADD1,
    ),
    (
        "reciprocal exp exp2 expm1 log log2 log1p sqrt rsqrt sigmoid tanh erf pow sin cos atan gelu "
        "silu softplus square",
        _MULT1,
    ),
    ("leaky_relu addcmul addcdiv", ElementCost(ELEMENTWISE, 1, 1)),
    ("elu hardsigmoid lerp", ElementCost(ELEMENTWISE, 2, 1)),
    ("hardswish", ElementCost(ELEMENTWISE, 2, 2)),
    # reductions and pooling, per input element
    (
        "sum amax amin max min argmax argmin aminmax cumsum any all count_nonzero max_pool1d max_pool2d "
        "max_pool2d_with_indices max_pool3d max_pool3d_with_indices avg_pool1d avg_pool2d avg_pool3d "
        "adaptive_avg_pool1d _adaptive_avg_pool2d _adaptive_avg_pool3d adaptive_max_pool2d "
        "adaptive_max_pool3d",
        _IN_ADD1,
    ),
    ("mean norm linalg_vector_norm", ElementCost(ELEMENTWISE, 1, 1, basis="in")),  # mean: ~ upper bound
    ("prod cumprod", ElementCost(ELEMENTWISE, 0, 1, basis="in")),
    ("var std var_mean std_mean", _IN_MOMENTS),
    ("logsumexp", ElementCost(ELEMENTWISE, 3, 1, basis="in")),
    # free: views and layout
    (
        "view _unsafe_view reshape _reshape_alias t transpose permute expand squeeze unsqueeze flatten "
        "unflatten split split_with_sizes chunk unbind select slice narrow as_strided alias detach "
        "view_as_real view_as_complex diagonal movedim unfold",
        rules.FREE,
    ),
    # free: copies, casts and data movement
    (
        "clone copy _to_copy contiguous cat stack repeat repeat_interleave index index_select gather "
        "masked_select constant_pad_nd flip roll tril triu one_hot lift_fresh lift_fresh_copy "
        "_local_scalar_dense set resize _has_compatible_shallow_copy_type nonzero embedding index_put "
        "scatter",
        rules.FREE,
    ),
    # free: creation and random draws (input generation, not network arithmetic)
    (
        "empty empty_like empty_strided zeros zeros_like ones ones_like full full_like fill zero new_zeros "
        "new_empty new_empty_strided new_ones new_full scalar_tensor arange linspace rand randn rand_like "
        "randn_like randint randint_like randperm bernoulli uniform normal random exponential",
        rules.FREE,
    ),
    # free: metadata queries
    (
        "size sym_size stride sym_stride numel sym_numel dim is_contiguous sym_is_contiguous "
        "is_strides_like_format is_non_overlapping_and_dense storage_offset sym_storage_offset is_nonzero "
        "is_same_size equal item layout device",
        rules.FREE,
    ),
)


def _packet(name: str, namespace=torch.ops.aten):
    try:
        return getattr(namespace, name)
    except AttributeError:  # not in this torch build
        return None


def _with_inplace(packet) -> list:
    """``packet`` and its in-place variant (``add`` -> ``add_``), where that exists."""
    namespace = getattr(torch.ops, packet._qualified_op_name.split("::")[0])
    inplace = _packet(packet.__name__ + "_", namespace) if not packet.__name__.endswith("_") else None
    return [packet] if inplace is None else [packet, inplace]


_BUILTIN: dict | None = None


def builtin_rules() -> dict:
    """{aten overload packet: rule} for every op of ``GROUPS`` in this torch build, in-place variants too."""
    global _BUILTIN
    if _BUILTIN is None:
        table = {}
        for names, rule in GROUPS:
            for name in names.split():
                packet = _packet(name)
                if packet is not None:
                    table.update(dict.fromkeys(_with_inplace(packet), rule))
        _BUILTIN = table
    return _BUILTIN


def rule_table(extra: Mapping | None = None) -> dict:
    """The built-in table with ``extra`` ({OpOverloadPacket or OpOverload: rule}) added on top.

    A packet's rule also applies to its in-place variant (``aten.relu`` covers ``aten.relu_``), as
    in the built-in table; an ``OpOverload`` key is that one overload only.
    """
    table = dict(builtin_rules())
    for op, rule in (extra or {}).items():
        if isinstance(op, torch._ops.OpOverloadPacket):
            ops = _with_inplace(op)
        elif isinstance(op, torch._ops.OpOverload):
            ops = [op]
        else:
            raise SpikeprofError(
                f"extra_rules keys must be ops such as torch.ops.aten.mm or torch.ops.mylib.op.default, "
                f"got {op!r}"
            )
        table.update(dict.fromkeys(ops, rules.as_rule(rule)))
    return table
