"""The memory hierarchy: where a datum lives and what reading or writing it costs (pJ).

Four levels, 45 nm (constants and sources in :mod:`spikeprof.profiler.energy.constants`):

===========  ===============  ==========================================
level        capacity, bytes  pJ per 64-bit access: central (low - high)
===========  ===============  ==========================================
sram 8 KiB   8192             10 (10 - 13.91)
sram 32 KiB  32768            20 (16.06 - 20)
sram 1 MiB   1048576          100 (100 - 104.6)
dram         unbounded        1950 (1300 - 2600)
===========  ===============  ==========================================

SRAM central values: SpikingJelly's port of Lemaire et al. (Horowitz 2014's ~10 / 20 / 100 pJ);
low / high: the hull of those and qualia's formula ``1.09e-5 x bits + 13.2`` for the same array.
DRAM: Horowitz's 1.3-2.6 nJ, central = the midpoint (a choice).

A datum is placed in the smallest level that holds all of it (``place``). The estimators charge
traffic per byte (``byte_energy`` = the 64-bit word's energy / 8: streams of whole words);
``access_energy`` prices one access of ``n`` bytes as ``ceil(n / 8)`` words. Not modelled: caches
and reuse (each access is charged), bank conflicts, leakage, the energy of moving data between
levels, and whether a real chip has these levels at all.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from spikeprof.errors import SpikeprofError
from spikeprof.profiler.energy import constants
from spikeprof.profiler.energy.ranges import Range

WORD_BYTES = 8  # one 64-bit access


@dataclass(frozen=True)
class MemoryLevel:
    """A memory: ``capacity_bytes`` (None: unbounded) and ``word_energy``, pJ per 64-bit access."""

    name: str
    capacity_bytes: int | None
    word_energy: Range
    source: str
    note: str

    @property
    def byte_energy(self) -> Range:
        """pJ per byte: the 64-bit access energy / 8 (a byte costs an eighth of a word)."""
        return self.word_energy * (1 / WORD_BYTES)

    def holds(self, nbytes: int) -> bool:
        """True when a datum of ``nbytes`` bytes fits (exactly the capacity fits)."""
        return self.capacity_bytes is None or nbytes <= self.capacity_bytes


def _level(constant: constants.Constant, capacity_bytes: int | None) -> MemoryLevel:
    return MemoryLevel(constant.name, capacity_bytes, constant.range, constant.source, constant.note)


LEVELS: tuple[MemoryLevel, ...] = (
    _level(constants.SRAM_8KIB, 8 * constants.KIB),
    _level(constants.SRAM_32KIB, 32 * constants.KIB),
    _level(constants.SRAM_1MIB, 1024 * constants.KIB),
    _level(constants.DRAM, None),
)


def _check_bytes(nbytes: int) -> int:
    if isinstance(nbytes, bool) or not isinstance(nbytes, int) or nbytes < 0:
        raise SpikeprofError(f"a size in bytes must be a non-negative integer, got {nbytes!r}")
    return nbytes


def get_level(name: str, levels: tuple[MemoryLevel, ...] = LEVELS) -> MemoryLevel:
    """A level by name (``sram 8 KiB``, ``sram 32 KiB``, ``sram 1 MiB``, ``dram``)."""
    for level in levels:
        if level.name == name:
            return level
    raise SpikeprofError(f"unknown memory level {name!r}; valid choices: {', '.join(x.name for x in levels)}")


def place(nbytes: int, levels: tuple[MemoryLevel, ...] = LEVELS) -> MemoryLevel:
    """The smallest level (in ``levels``' order) that holds ``nbytes`` bytes."""
    _check_bytes(nbytes)
    for level in levels:
        if level.holds(nbytes):
            return level
    raise SpikeprofError(f"no memory level holds {nbytes} bytes")


def access_energy(nbytes: int, level: MemoryLevel | str) -> Range:
    """pJ to access ``nbytes`` bytes at ``level``: ``ceil(nbytes / 8)`` 64-bit accesses."""
    if isinstance(level, str):
        level = get_level(level)
    words = math.ceil(_check_bytes(nbytes) / WORD_BYTES)
    return level.word_energy * words
