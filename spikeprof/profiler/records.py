"""The records synaptic ops leave for the deferred fold (``synaptic`` makes them, ``counters`` folds them).

Each record is made by keyword (``op_bytes(params=..., ...)``): a field cannot land in another's place.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple, TypeVar

import torch

R = TypeVar("R", bound=tuple)


class MatmulKey(NamedTuple):
    """Group key of a product ``(batch, m, k) @ (batch, k, n)``: records with equal keys fold together."""

    kind: str  # "mm"
    a_role: int
    b_role: int
    shape: tuple[int, int, int, int]  # batch, m, k, n
    a_form: str  # "copy", "reduced" or "native" (see synaptic._side)
    b_form: str
    a_dtype: object
    b_dtype: object
    device: torch.device


class ConvKey(NamedTuple):
    """Group key of a convolution (x: input, w: weight)."""

    kind: str  # "conv"
    a_role: int
    b_role: int
    x_shape: tuple[int, ...]
    w_shape: tuple[int, ...]
    out_spatial: tuple[int, ...]
    stride: tuple[int, ...]
    padding: tuple[int, ...]
    dilation: tuple[int, ...]
    transposed: bool
    groups: int
    a_form: str
    b_form: str
    a_dtype: object
    b_dtype: object
    device: torch.device


class OpBytes(NamedTuple):
    """Host integers of one synaptic op for its memory traffic (``traffic``), in bytes, and the
    element counts of its ``result.OpGroup`` (``traffic.event_terms``).

    ``a_act`` / ``b_act``: 1 when that operand is an activation (not a parameter), else 0.
    """

    params: int  # bytes of the parameter operands (weights), bias excluded, one read (x steps per call)
    inputs: int  # bytes of the activation operands, one read
    outputs: int  # bytes of the output, one write
    a_item: int  # itemsize of operand A (bytes per element)
    b_item: int
    out_item: int
    a_act: int
    b_act: int
    params_once: int  # ``params`` before the steps-per-call factor
    in_elems: int  # elements of the activation operands
    out_elems: int  # output elements
    dense: int  # dense MACs
    taps: int  # convolutions: C_out / groups x prod(kernel) (Lemaire's fan-out per event); 0 otherwise
    tap_acs: int  # convolutions: C_out / groups x prod(ceil(kernel / stride)); 0 otherwise


class SynapticRecord(NamedTuple):
    """One synaptic op: its group key, host integers, and the pending operand values (or None)."""

    key: MatmulKey | ConvKey
    dense: int  # dense MACs
    a_mult: int  # ACs per unit of ``a_work`` when only A is a spike operand
    b_mult: int
    in_numel: int  # elements of the activation (non-parameter) operands
    a_pending: object
    b_pending: object
    traffic: OpBytes


def keyword_builder(cls: type[R]) -> Callable[..., R]:
    """A keyword-only constructor of the NamedTuple ``cls``, generated from ``cls._fields`` (so every
    field is named, in ``cls``'s order). Calling ``cls(field=...)`` itself is slower (benchmarks/
    RESULTS.md): the type call packs the keywords into a dict for the Python-level ``__new__``; this
    function binds them directly (the hot path makes several records per synaptic op)."""
    fields = ", ".join(cls._fields)
    namespace = {"_new": tuple.__new__, "_cls": cls}
    exec(f"def {cls.__name__}(*, {fields}):\n    return _new(_cls, ({fields},))", namespace)
    build = namespace[cls.__name__]
    build.__doc__ = f"A ``{cls.__name__}`` from its fields, by keyword."
    return build


matmul_key = keyword_builder(MatmulKey)
conv_key = keyword_builder(ConvKey)
op_bytes = keyword_builder(OpBytes)
synaptic_record = keyword_builder(SynapticRecord)
