"""Small C kernels (``c_kernels.c``), compiled on first use and loaded with ctypes
(``spikeprof.cbuild``): TTSA's attention map, the LIF neurons' multi-step recurrence and the
Bernoulli rate encoder.

``lib()`` returns the loaded library, or None when there is no C compiler, the build fails, or
``SPIKEPROF_NATIVE=0``; callers then take their pure-PyTorch reference paths. A build is made once
per machine and cached (see ``cbuild``). ctypes releases the GIL during a call, so several threads
can run kernels on disjoint batch-heads at once.

The vector code has three branches, picked by the compiler's target: AVX-512 (16 float lanes in
one register), AVX2 + FMA (two 8-lane halves) and a portable one-lane-at-a-time version; all do
the same operations lane by lane (tests build each branch with ``build_with`` and compare them
with the reference). Without the AVX2 branch an AVX2-only CPU ran the portable loops, which gcc
left scalar: many times slower.

``ttsa_forward`` runs TTSA's ``BSN(Q K^T) V`` for a block of 16 queries of one batch-head at a
time, all T steps of it, with the attention map's membrane ``[Nk, 16]`` kept in the core's L1
cache instead of streaming a ``[B*H, Nq, Nk]`` map through memory several times per step. Bit
for bit the reference path's numbers:

* ``Q K^T``: Q and K are ternary spikes, so every product and partial sum is a small integer,
  exact in float32 in any order;
* the membrane: ``fmaf(mem, beta, score)`` (PyTorch's ``add(alpha=beta)`` is one fused
  multiply-add on this path), then ``- threshold`` where the last step fired, then ``> threshold``;
* ``S V``: each output sums its selected V rows in key order, one rounding per term, as MKL's
  ``bmm`` does for these shapes (tests compare bit for bit).

``ttsa_backward`` recomputes the membrane trace of one batch-head (``[T, Nk, Nq]``, 1.1 MB at the
paper preset) as the forward computes it, then runs the reverse-time recurrence of
``lif_kernels`` (arctangent surrogate, ``beta`` carried back) and the three product gradients,
vectorised over keys; equal to autograd's to float rounding (the sums run in another order).

``lif_forward`` / ``lif_backward`` are ``lif_kernels``' recurrences, the same operations per element
in the same order (bit for bit forward), in one call for all T steps instead of a few PyTorch ops
per step. They and the others run only while no dispatch mode watches (``usable``).

``rate_encode_u8`` draws the encoder's uniform integers from a torch CPU generator's own mt19937
state (the numbers ``Tensor.random_`` would draw, leaving the generator where it would) and
compares them with the pixels' thresholds in the same pass (``encoding`` checks it against
``random_`` once per process before using it).
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import torch

from spikeprof import cbuild

SOURCE = cbuild.source(__package__, "c_kernels.c")  # the kernels: see c_kernels.c

_POOL: ThreadPoolExecutor | None = None
_stack_len = torch._C._len_torch_dispatch_stack


def watched() -> bool:
    """Whether a ``TorchDispatchMode`` is active (an op-counting profiler, say): it should then see
    the reference paths' aten ops, not a C call or a cheaper formulation."""
    return _stack_len() > 0


def usable() -> bool:
    """Whether the kernels may run now: built, and no ``TorchDispatchMode`` active (a mode that
    watches aten ops, such as an op-counting profiler, sees none inside a C call: callers then
    take their PyTorch paths, whose ops it sees)."""
    return not watched() and lib() is not None


def ptr(x: torch.Tensor | None) -> ctypes.c_void_p | None:
    """The data pointer of a tensor for a kernel argument (None: NULL)."""
    return None if x is None else ctypes.c_void_p(x.data_ptr())


def split_run(kernel, total: int, args: tuple, work_floats: int = 0, grain: int = 1) -> None:
    """``kernel(*args, [work,] begin, end)`` over ``[0, total)``, split across torch's thread count in
    parts of at least ``grain`` (ctypes releases the GIL), each part with its own ``work`` buffer of
    ``work_floats`` floats when asked for."""
    global _POOL
    parts = max(1, min(torch.get_num_threads(), total // max(grain, 1)))
    bounds = [total * part // parts for part in range(parts + 1)]
    works = [torch.empty(work_floats) for _ in range(parts)] if work_floats else None

    def one(part: int) -> None:
        work = (ptr(works[part]),) if works else ()
        kernel(*args, *work, bounds[part], bounds[part + 1])

    if parts == 1:
        one(0)
        return
    if _POOL is None or _POOL._max_workers < parts:
        _POOL = ThreadPoolExecutor(max_workers=parts)
    list(_POOL.map(one, range(parts)))


def _declare(loaded: ctypes.CDLL) -> None:
    i, f, p = ctypes.c_int, ctypes.c_float, ctypes.c_void_p
    loaded.ttsa_forward.argtypes = [i] * 5 + [p] * 3 + [f, f, f, i, p, p, i, i]
    loaded.ttsa_backward.argtypes = [i] * 5 + [p] * 4 + [f, f, f, i, f, p, p, p, p, i, i]
    loaded.rate_encode_u8.argtypes = [i, ctypes.c_long, p, p, p]
    n = ctypes.c_long
    loaded.lif_forward.argtypes = [i, i, n] + [p] * 3 + [f] * 3 + [p, p, n, n]
    loaded.lif_backward.argtypes = [i, i, n] + [p] * 4 + [f] * 4 + [p, n, n]
    for kernel in ("ttsa_forward", "ttsa_backward", "rate_encode_u8", "lif_forward", "lif_backward"):
        getattr(loaded, kernel).restype = None


_LIB: ctypes.CDLL | None = None
_TRIED = False


def build_with(extra_flags: Sequence[str], target: Path) -> ctypes.CDLL:
    """The kernels compiled with ``extra_flags`` after the usual ones (``-mno-avx512f``: the AVX2
    branch on an AVX-512 CPU) into ``target`` and loaded; for tests of each vector branch.
    Raises ``OSError`` / ``subprocess.SubprocessError`` where it cannot be built."""
    cbuild.build(SOURCE, target, tuple(extra_flags))
    return cbuild.load_built(target, _declare)


def lib() -> ctypes.CDLL | None:
    """The compiled kernels (built and cached on first call), or None where they cannot be built."""
    global _LIB, _TRIED
    if not _TRIED:
        _TRIED = True
        _LIB = cbuild.load("ttsa", SOURCE, _declare)
    return _LIB
