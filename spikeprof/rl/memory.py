"""Keep freed memory in the process for reuse: glibc ``malloc`` settings for the learner's big tensors.

A spiking net's update allocates and frees the same large tensors every time (at the paper preset,
batch 32, the LiDAR input spikes are 43 MB, a conv output 12 MB). Under glibc's defaults a
block above the mmap threshold (128 kB, rising to at most 32 MB) gets fresh pages from the kernel
on every allocation and returns them on free, and the top of the heap is trimmed back to the
kernel: each update then pays a page fault and the zeroing of every page of those tensors again.
``keep_freed_memory()`` turns both off for this process: blocks come from the heap and freed ones
are reused, so the process keeps its peak footprint (fine for a training run); the same run
otherwise, faster (``benchmarks/bench_update.py``).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4  # glibc's mallopt parameters (malloc.h)
_DONE = False


def keep_freed_memory() -> bool:
    """Ask glibc to serve every block from the heap and never trim it (``mallopt``); returns whether
    the settings took (False off glibc, e.g. on macOS or musl: nothing is changed there)."""
    global _DONE
    if _DONE or not sys.platform.startswith("linux"):
        return _DONE
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    _DONE = bool(mallopt(M_MMAP_MAX, 0)) and bool(mallopt(M_TRIM_THRESHOLD, 2**31 - 1))
    return _DONE
