"""The built-in op table: which aten op gets which counting rule (``rules``).

Keyed by ``torch.ops.aten`` overload packets (``aten.mm``); an op's in-place variant
(``aten.add_`` for ``aten.add``) gets the same rule automatically, and ops absent from this
torch build are skipped. Every op falls in exactly one group below; anything else is
*unclassified*: if it has a composite (decomposable) implementation the profiler counts its
decomposition, else the op is reported in the result, never counted as 0.
``profile(model, extra_rules={op: rule})`` adds entries (an overload packet for all its
overloads, or one ``OpOverload``) and overrides built-in ones.

Costs of the backward ops a training step runs (adds, mults per element; ``g`` the output
gradient, ``xhat`` the normalised input, ``r`` the saved 1/std):

============================  ======  =====  =================================================
op                            adds    mults  why
============================  ======  =====  =================================================
threshold_backward (ReLU)       1      0    select g where x > 0
hardtanh_backward               2      0    two compares
leaky_relu_backward             1      1    compare, g x slope
sigmoid/tanh_backward           1      2    g y (1 - y), g (1 - y^2)
softmax backward                2      2    y (g - sum(g y)); log-softmax g - exp(y) sum(g)
layer/group norm backward       7      7    xhat (1, 1); g w (0, 1); grad w: sum g xhat (1, 1);
                                            grad b: sum g (1, 0); sum g w, sum g w xhat (2, 1);
                                            r / N (N g w - sum - xhat sum) (2, 3)
batch norm backward, train      5      5    as above without g w: xhat (1, 1), sum g (1, 0),
                                            sum g xhat (1, 1), w r / N (N g - ... ) (2, 3)
batch norm backward, eval       3      3    g (w r) (0, 1); grad w: sum g xhat with xhat
                                            (2, 2); grad b: sum g (1, 0)
smooth_l1 / huber loss          6      2    per input: difference, abs, compare, both
                                            branches (d^2 / 2 beta: 2 mults; |d| - beta / 2),
                                            select, mean's add
... backward                    3      3    per input: difference, / beta, clamp (2 compares),
                                            x grad / N (2 mults)
mse_loss / backward           2 / 1  1 / 2  (x - y)^2 summed / 2 (x - y) grad / N
scatter_add                     1      0    per source element (gather's backward)
============================  ======  =====  =================================================

Convolution and fused-attention backward, ``_foreach_*`` and fused Adam: ``grad_rules``.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import grad_rules, rules
from spikeprof.profiler.grad_rules import Foreach
from spikeprof.profiler.rules import ELEMENTWISE, NORM, SOFTMAX, ElementCost, NormCost, ScaledCost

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
    (
        "native_batch_norm _native_batch_norm_legit _native_batch_norm_legit_functional "
        "_batch_norm_with_update cudnn_batch_norm miopen_batch_norm",
        _BATCH_NORM,
    ),
    ("_native_batch_norm_legit_no_training _batch_norm_no_update", rules.NormCost(rules.BATCH_NORM_EVAL)),
    # softmax (``_safe_softmax``: SDPA's reference path)
    ("_softmax _safe_softmax _log_softmax", rules.SOFTMAX_COST),
    # mul / div: scale or elementwise, decided per call
    ("mul div", rules.ScaleOrElementwise(0, 1)),
    # elementwise; a + alpha * b and a + value * b * c: one more mult when the factor is not 1
    ("add sub rsub", ScaledCost(1, 0, "alpha", 2)),
    ("addcmul addcdiv", ScaledCost(1, 1, "value", 3)),
    (
        "neg abs relu gt ge lt le eq ne maximum minimum clamp clamp_min clamp_max sign sgn "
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
    ("leaky_relu", ElementCost(ELEMENTWISE, 1, 1)),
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
    # backward of activations, softmax, norms and losses (costs derived in the docstring)
    ("threshold_backward", _ADD1),
    ("hardtanh_backward", ElementCost(ELEMENTWISE, 2, 0)),
    ("leaky_relu_backward", ElementCost(ELEMENTWISE, 1, 1)),
    ("sigmoid_backward tanh_backward", ElementCost(ELEMENTWISE, 1, 2)),
    ("_softmax_backward_data _log_softmax_backward_data", ElementCost(SOFTMAX, 2, 2)),
    ("native_layer_norm_backward native_group_norm_backward", NormCost(ElementCost(NORM, 7, 7))),
    (
        "native_batch_norm_backward batch_norm_backward cudnn_batch_norm_backward miopen_batch_norm_backward",
        NormCost(ElementCost(NORM, 5, 5), ElementCost(NORM, 3, 3)),
    ),
    ("smooth_l1_loss huber_loss", ElementCost(ELEMENTWISE, 6, 2, basis="in")),
    ("smooth_l1_loss_backward huber_loss_backward", ElementCost(ELEMENTWISE, 3, 3, basis=1)),
    ("mse_loss", ElementCost(ELEMENTWISE, 2, 1, basis="in")),
    ("mse_loss_backward", ElementCost(ELEMENTWISE, 1, 2, basis=1)),
    ("scatter_add", ElementCost(ELEMENTWISE, 1, 0, basis=3)),
    # backward of convolutions and fused attention (``grad_rules``)
    ("convolution_backward", grad_rules.ConvolutionBackward()),
    (
        "_scaled_dot_product_flash_attention_for_cpu_backward _scaled_dot_product_flash_attention_backward "
        "_scaled_dot_product_efficient_attention_backward _scaled_dot_product_cudnn_attention_backward "
        "_scaled_dot_product_fused_attention_overrideable_backward",
        grad_rules.AttentionBackward(),
    ),
    # optimizers: ``_foreach_*`` per list entry, fused Adam (``grad_rules``)
    ("_foreach_add _foreach_sub", Foreach(1, 0, "alpha")),
    ("_foreach_mul _foreach_div", Foreach(0, 1, "scale")),
    ("_foreach_addcmul _foreach_addcdiv", Foreach(1, 1, "value")),
    ("_foreach_lerp", Foreach(2, 1)),
    (
        "_foreach_sqrt _foreach_rsqrt _foreach_exp _foreach_log _foreach_reciprocal _foreach_sigmoid "
        "_foreach_tanh _foreach_pow _foreach_sin _foreach_cos _foreach_erf _foreach_expm1 _foreach_log1p "
        "_foreach_log2 _foreach_log10",
        Foreach(0, 1),
    ),
    (
        "_foreach_neg _foreach_abs _foreach_sign _foreach_clamp_min _foreach_clamp_max _foreach_maximum "
        "_foreach_minimum _foreach_floor _foreach_ceil _foreach_round _foreach_trunc",
        Foreach(1, 0),
    ),
    ("_foreach_norm", Foreach(1, 1)),
    ("_foreach_copy _foreach_zero", rules.FREE),
    ("_fused_adam", grad_rules.FusedAdam(decoupled=False)),
    ("_fused_adamw", grad_rules.FusedAdam(decoupled=True)),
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
        "scatter select_backward slice_backward",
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
        "is_same_size equal item device",
        rules.FREE,
    ),
)


# Profiler annotations (``torch.optim`` wraps ``step`` in ``record_function``): no arithmetic.
PROFILER_OPS = ("_record_function_enter", "_record_function_enter_new", "_record_function_exit")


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
    """{aten overload packet: rule} for every op of ``GROUPS`` in this torch build, in-place variants too.

    A name listed twice is an error (a second listing would silently override the first); a name
    this torch build lacks is skipped (a test checks that the pinned build has every one, so a
    misspelling fails there)."""
    global _BUILTIN
    if _BUILTIN is None:
        table, seen = {}, set()
        for names, rule in GROUPS:
            for name in names.split():
                if name in seen:
                    raise SpikeprofError(f"optable lists aten.{name} twice")
                seen.add(name)
                packet = _packet(name)
                if packet is not None:
                    table.update(dict.fromkeys(_with_inplace(packet), rule))
        for name in PROFILER_OPS:
            packet = _packet(name, torch.ops.profiler)
            if packet is not None:
                table[packet] = rules.FREE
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
