"""The spike test and the non-zero counts of one float32 CPU operand in a single read (C kernels);
also the spikes of a neuron call per time step.

``synaptic`` classifies every activation operand of a product or a convolution: is it a spike
tensor (all non-zero magnitudes equal), and how many non-zeros does it hold, in total or per
index of the dimensions a count needs (a convolution: per input position; a product of two
possible spike operands: per inner index). The PyTorch path does that with a private ``|x|`` copy
and several passes over it (sign, max, a multiply-add, sums). ``count(x, dims)`` does it in one
read of ``x`` with no copy, for a contiguous float32 CPU tensor, and returns one float64 tensor:
``[bad, sums...]``, ``bad`` 0.0 for a spike tensor and 1.0 otherwise, then the non-zero counts
(exact integers) in the order of ``x`` with the summed dimensions ``dims`` (a contiguous range)
removed. Those are the numbers the PyTorch path computes, so the counts do not depend on which
path ran; tests compare the two.

Anything else (other dtypes, devices, strides; a NaN or an infinity, whose spike test the PyTorch
path decides; more than 2^31 elements; no C compiler; ``SPIKEPROF_NATIVE=0``) returns None: the
caller takes the PyTorch path.

``count_flagged(x, dims, integers=True)`` also says whether a non-spike operand holds only integer
magnitudes (a count tensor: ``synaptic``'s count rule), in a second read (``all_integer``) made only
when asked and only for an operand that failed the spike test, so the first read stays one
vectorised pass.

``spike_counts(spikes, steps)`` counts a neuron call's outputs as ``counters`` folds them (non-zeros,
and the negative ones, per step) when it records the call, so the output need not be held.

Bit-level test (IEEE float32, exact): a magnitude is ``bits & 0x7fffffff``; non-zero iff that is
non-zero; the largest magnitude is at least ``0x7f800000`` iff there is an infinity or a NaN; all
non-zero magnitudes are equal iff the smallest non-zero one equals the largest. Integer min / max
and counts vectorise (AVX2 here), and read each element once.
"""

from __future__ import annotations

import ctypes
from functools import cache
from math import prod

import torch

from spikeprof import cbuild

SOURCE = cbuild.source(__package__, "nonzero.c")

_MAX_NUMEL = 2**31 - 1  # the kernel's uint32 counts


def _declare(lib: ctypes.CDLL) -> None:
    n, p = ctypes.c_long, ctypes.c_void_p
    lib.count_nonzero.argtypes = [p, n, n, n, p]
    lib.count_signs.argtypes = [p, n, n, p, p]
    lib.all_integer.argtypes = [p, n]
    for kernel in (lib.count_nonzero, lib.count_signs, lib.all_integer):
        kernel.restype = ctypes.c_int


@cache
def _library() -> ctypes.CDLL | None:
    """The kernels, built (or taken from the cache) on the first call; None where they cannot be."""
    return cbuild.load("nonzero", SOURCE, _declare)


def _kernel():
    lib = _library()
    return None if lib is None else lib.count_nonzero


_float32 = torch.float32


def count(x: torch.Tensor, dims: tuple[int, ...] | None) -> torch.Tensor | None:
    """``[bad, non-zeros summed over dims...]`` (float64, 1 + the remaining elements) of ``x``, or None
    where the PyTorch path must count it (see the module docstring). ``dims=None``: over all."""
    counted = count_flagged(x, dims)
    return None if counted is None else counted[0]


def count_flagged(
    x: torch.Tensor, dims: tuple[int, ...] | None, integers: bool = False
) -> tuple[torch.Tensor, bool] | None:
    """``count(x, dims)`` and, with ``integers``, whether ``x`` is a count tensor: not a spike tensor,
    every magnitude an integer (sinabs' multi-spikes, sum-pooled spikes; a second read, only then)."""
    if x.dtype is not _float32 or not x.is_cpu or not x.is_contiguous():
        return None
    n = x.numel()
    if not 0 < n <= _MAX_NUMEL:
        return None
    kernel = _kernel()
    if kernel is None:
        return None
    shape = x.shape
    if dims is None:
        p, q, r = 1, n, 1
    else:
        first, last = dims[0], dims[-1] + 1
        if dims != tuple(range(first, last)):
            return None
        p, q, r = prod(shape[:first]), prod(shape[first:last]), prod(shape[last:])
    out = torch.empty(1 + p * r, dtype=torch.float64)
    if kernel(x.data_ptr(), p, q, r, out.data_ptr()) != 0:
        return None
    integer = integers and out[0].item() != 0 and _library().all_integer(x.data_ptr(), n) == 1
    return out, integer


def spike_counts(spikes: torch.Tensor, steps: int) -> tuple[list[int], list[int], bool] | None:
    """(non-zeros, negative values) per step of a neuron call's ``spikes`` (``steps`` equal blocks
    along dim 0), counted now, and whether the non-zero magnitudes differ (not binary or ternary
    spikes); None where the PyTorch path must count them (other dtypes, devices or strides, a NaN,
    2^31 outputs per step or more, no C compiler)."""
    if spikes.dtype is not _float32 or not spikes.is_cpu or not spikes.is_contiguous():
        return None
    n = spikes.numel() // steps
    if not 0 < n <= _MAX_NUMEL:
        return None
    lib = _library()
    if lib is None:
        return None
    nz, neg = (ctypes.c_long * steps)(), (ctypes.c_long * steps)()
    code = lib.count_signs(spikes.data_ptr(), steps, n, nz, neg)
    if code < 0:
        return None
    return nz[:], neg[:], code == 1
