"""The records synaptic ops leave for the deferred fold (``synaptic`` makes them, ``counters`` folds them)."""

from __future__ import annotations

from typing import NamedTuple

import torch


class MatmulKey(NamedTuple):
    """Group key of a product ``(batch, m, k) @ (batch, k, n)``: records with equal keys fold together."""

    kind: str  # "mm"
    a_role: int
    b_role: int
    shape: tuple[int, int, int, int]  # batch, m, k, n
    a_form: str  # "copy" or "reduced"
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


class SynapticRecord(NamedTuple):
    """One synaptic op: its group key, host integers, and the pending operand values (or None)."""

    key: MatmulKey | ConvKey
    dense: int  # dense MACs
    a_mult: int  # ACs per unit of ``a_work`` when only A is a spike operand
    b_mult: int
    in_numel: int  # elements of the activation (non-parameter) operands
    a_pending: object
    b_pending: object
