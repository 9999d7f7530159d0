"""The op table: which aten ops do arithmetic, of what kind, and how much per element.

The profiler looks an aten op up here by its base name (the overload packet's name with
an in-place ``_`` suffix removed, so ``add_`` is ``add``). Every op falls in exactly one
group:

* ``SYNAPTIC``: matrix products and convolutions, counted value-aware (dense MACs, and MACs
  or ACs per operand) by ``spikeprof.profiler.synaptic``.
* ``NORM_OPS`` / ``SOFTMAX_OPS`` / ``ELEMENT_OPS`` / ``REDUCE_OPS``: other arithmetic, counted
  from shapes only (no device work) as additions and multiplications per element.
* ``FREE_OPS``: no arithmetic: views, copies, dtype casts, tensor creation, random draws
  (input generation, not network arithmetic), indexing and other data movement.

Anything else is *unclassified*: if it has a composite (decomposable) implementation the
profiler counts its decomposition, else the op is reported in the result, never counted as 0.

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
elementwise           per ``ELEMENT_OPS`` (bias and residual adds, ReLU, masks, ...)
reductions, pooling   1 per *input* element (exact for non-overlapping pooling)
==================  =====  ======  ===============================================
"""

from __future__ import annotations

from dataclasses import dataclass

# Column names of the "other arithmetic" terms, in report order.
NORM, SOFTMAX, SCALE, NEURON, ELEMENTWISE = "norm", "softmax", "scale", "neuron", "elementwise"
OTHER_COLUMNS = (NORM, SOFTMAX, SCALE, NEURON, ELEMENTWISE)


@dataclass(frozen=True)
class ElementCost:
    """Cost of a shape-counted op: ``adds`` and ``mults`` per element of ``basis`` ("out" or "in")."""

    column: str
    adds: int
    mults: int
    basis: str = "out"


SYNAPTIC = {
    "mm": "matmul",
    "addmm": "matmul",
    "bmm": "matmul",
    "baddbmm": "matmul",
    "mv": "matmul",
    "addmv": "matmul",
    "dot": "matmul",
    "convolution": "conv",
    "_convolution": "conv",
    "_scaled_dot_product_flash_attention_for_cpu": "sdpa",
    "_scaled_dot_product_flash_attention": "sdpa",
    "_scaled_dot_product_efficient_attention": "sdpa",
    "_scaled_dot_product_cudnn_attention": "sdpa",
    "_scaled_dot_product_fused_attention_overrideable": "sdpa",
}

LAYER_NORM = ElementCost(NORM, 4, 3)
BATCH_NORM_EVAL = ElementCost(NORM, 2, 2)
BATCH_NORM_TRAIN = ElementCost(NORM, 4, 3)

NORM_OPS = {
    "native_layer_norm": LAYER_NORM,
    "native_group_norm": LAYER_NORM,
    "_fused_rms_norm": ElementCost(NORM, 2, 3),
    # Batch norm: eval or train is decided per call from the op's ``training`` argument.
    "native_batch_norm": BATCH_NORM_TRAIN,
    "_native_batch_norm_legit": BATCH_NORM_TRAIN,
    "_native_batch_norm_legit_functional": BATCH_NORM_TRAIN,
    "_native_batch_norm_legit_no_training": BATCH_NORM_EVAL,
}

SOFTMAX_OPS = {
    "_softmax": ElementCost(SOFTMAX, 3, 2),
    "_safe_softmax": ElementCost(SOFTMAX, 3, 2),  # SDPA's reference path
    "_log_softmax": ElementCost(SOFTMAX, 3, 2),
}

# mul and div go to the "scale" column when one operand is a scalar (a number or a one-element
# tensor), else to "elementwise"; the dispatch mode decides per call.
SCALE_OPS = frozenset({"mul", "div"})

_ADD1 = ElementCost(ELEMENTWISE, 1, 0)
_MULT1 = ElementCost(ELEMENTWISE, 0, 1)
ELEMENT_OPS = {
    **dict.fromkeys(
        (
            "add",
            "sub",
            "rsub",
            "neg",
            "abs",
            "relu",
            "gt",
            "ge",
            "lt",
            "le",
            "eq",
            "ne",
            "maximum",
            "minimum",
            "clamp",
            "clamp_min",
            "clamp_max",
            "sign",
            "sgn",
            "heaviside",
            "threshold",
            "hardtanh",
            "where",
            "masked_fill",
            "logical_and",
            "logical_or",
            "logical_not",
            "logical_xor",
            "bitwise_and",
            "bitwise_or",
            "bitwise_not",
            "bitwise_xor",
            "floor",
            "ceil",
            "round",
            "trunc",
            "isnan",
            "isinf",
            "isfinite",
            "nan_to_num",
            "fmod",
            "remainder",
        ),
        _ADD1,
    ),
    **dict.fromkeys(
        (
            "mul",
            "div",
            "reciprocal",
            "exp",
            "exp2",
            "expm1",
            "log",
            "log2",
            "log1p",
            "sqrt",
            "rsqrt",
            "sigmoid",
            "tanh",
            "erf",
            "pow",
            "sin",
            "cos",
            "atan",
            "gelu",
            "silu",
            "softplus",
            "square",
        ),
        _MULT1,
    ),
    "leaky_relu": ElementCost(ELEMENTWISE, 1, 1),
    "elu": ElementCost(ELEMENTWISE, 2, 1),
    "hardsigmoid": ElementCost(ELEMENTWISE, 2, 1),
    "hardswish": ElementCost(ELEMENTWISE, 2, 2),
    "addcmul": ElementCost(ELEMENTWISE, 1, 1),
    "addcdiv": ElementCost(ELEMENTWISE, 1, 1),
    "lerp": ElementCost(ELEMENTWISE, 2, 1),
}

_IN_ADD1 = ElementCost(ELEMENTWISE, 1, 0, basis="in")
REDUCE_OPS = {
    **dict.fromkeys(
        (
            "sum",
            "amax",
            "amin",
            "max",
            "min",
            "argmax",
            "argmin",
            "aminmax",
            "cumsum",
            "any",
            "all",
            "count_nonzero",
            "max_pool1d",
            "max_pool2d",
            "max_pool2d_with_indices",
            "max_pool3d",
            "max_pool3d_with_indices",
            "avg_pool1d",
            "avg_pool2d",
            "avg_pool3d",
            "adaptive_avg_pool1d",
            "_adaptive_avg_pool2d",
            "_adaptive_avg_pool3d",
            "adaptive_max_pool2d",
            "adaptive_max_pool3d",
        ),
        _IN_ADD1,
    ),
    "mean": ElementCost(ELEMENTWISE, 1, 1, basis="in"),  # one add per input, one divide per output ~ upper
    "prod": ElementCost(ELEMENTWISE, 0, 1, basis="in"),
    "cumprod": ElementCost(ELEMENTWISE, 0, 1, basis="in"),
    "var": ElementCost(ELEMENTWISE, 2, 1, basis="in"),
    "std": ElementCost(ELEMENTWISE, 2, 1, basis="in"),
    "var_mean": ElementCost(ELEMENTWISE, 2, 1, basis="in"),
    "std_mean": ElementCost(ELEMENTWISE, 2, 1, basis="in"),
    "norm": ElementCost(ELEMENTWISE, 1, 1, basis="in"),
    "linalg_vector_norm": ElementCost(ELEMENTWISE, 1, 1, basis="in"),
    "logsumexp": ElementCost(ELEMENTWISE, 3, 1, basis="in"),
}

FREE_OPS = frozenset(
    {
        # views and layout
        "view",
        "_unsafe_view",
        "reshape",
        "_reshape_alias",
        "t",
        "transpose",
        "permute",
        "expand",
        "squeeze",
        "unsqueeze",
        "flatten",
        "unflatten",
        "split",
        "split_with_sizes",
        "chunk",
        "unbind",
        "select",
        "slice",
        "narrow",
        "as_strided",
        "alias",
        "detach",
        "view_as_real",
        "view_as_complex",
        "diagonal",
        "movedim",
        "unfold",
        # copies, casts and data movement
        "clone",
        "copy",
        "_to_copy",
        "contiguous",
        "cat",
        "stack",
        "repeat",
        "repeat_interleave",
        "index",
        "index_select",
        "gather",
        "masked_select",
        "constant_pad_nd",
        "flip",
        "roll",
        "tril",
        "triu",
        "one_hot",
        "lift_fresh",
        "lift_fresh_copy",
        "_local_scalar_dense",
        "set",
        "resize",
        "_has_compatible_shallow_copy_type",
        "nonzero",
        "embedding",
        "index_put",
        "scatter",
        # creation and random draws (input generation, not network arithmetic)
        "empty",
        "empty_like",
        "empty_strided",
        "zeros",
        "zeros_like",
        "ones",
        "ones_like",
        "full",
        "full_like",
        "fill",
        "zero",
        "new_zeros",
        "new_empty",
        "new_empty_strided",
        "new_ones",
        "new_full",
        "scalar_tensor",
        "arange",
        "linspace",
        "rand",
        "randn",
        "rand_like",
        "randn_like",
        "randint",
        "randint_like",
        "randperm",
        "bernoulli",
        "uniform",
        "normal",
        "random",
        "exponential",
        # metadata queries
        "size",
        "sym_size",
        "stride",
        "sym_stride",
        "numel",
        "sym_numel",
        "dim",
        "is_contiguous",
        "sym_is_contiguous",
        "is_strides_like_format",
        "is_non_overlapping_and_dense",
        "storage_offset",
        "sym_storage_offset",
        "is_nonzero",
        "is_same_size",
        "equal",
        "item",
        "layout",
        "device",
    }
)


def base_name(packet_name: str) -> str:
    """Op name without an in-place suffix: ``add_`` -> ``add``; dunder names are kept."""
    if packet_name.endswith("_") and not packet_name.endswith("__"):
        return packet_name[:-1]
    return packet_name
