"""Named energy constants, each with its range, unit and source (pJ throughout).

Range policy: a single published figure is an exact range (low = central = high) and its note
says so; a spread appears only where the sources themselves give one (a published interval, or two
published implementations of the same model that disagree). No figure here is invented; where a
central value is derived (a midpoint), the note says how.

Sources:

* Horowitz, "Computing's energy problem (and what we can do about it)", ISSCC 2014, 45 nm, 0.9 V:
  compute energies (add / mult / MAC), SRAM and DRAM access energies.
* SpikingJelly 2.0 ``op_counter``, its port of Lemaire et al. (ICONIP 2022, arXiv 2210.13107):
  ~10 / 20 / 100 pJ per 64-bit SRAM access at 8 KiB / 32 KiB / 1 MiB; its ``estimate_simple_energy``:
  24.96 pJ per byte of weights read.
* qualia-plugin-snn's implementation of Lemaire et al.: ``1.09e-5 x bits_in_array + 13.2`` pJ per
  access (it agrees with a least-squares line through the three Horowitz SRAM points above).
* Lemaire et al. (ICONIP 2022) as SpikingJelly 2.0's ``estimate_lemaire_energy`` runs it
  (``op_counter/analytical_energy.py``): 32-bit accesses (4 bytes), int32 add 0.1 pJ and mult 3.1
  pJ (Horowitz), and per byte the linear interpolation of (0 B, 0 pJ), (8 KiB, 10 / 4), (32 KiB,
  20 / 4), (1 MiB, 100 / 4) in the capacity of the array, flat beyond 1 MiB: it charges the 10 /
  20 / 100 pJ figures per 32-bit access, where Horowitz quotes 64-bit ones (the ``memory`` levels
  above keep 64-bit). Input / output FIFO of each spiking layer: 1000 messages (the paper's setup).
"""

from __future__ import annotations

from dataclasses import dataclass

from spikeprof.profiler.energy.ranges import Range

HOROWITZ = 'Horowitz, "Computing\'s energy problem", ISSCC 2014 (45 nm, 0.9 V)'
SJ_LEMAIRE = "SpikingJelly 2.0 op_counter, Lemaire et al. port (ICONIP 2022, arXiv 2210.13107)"
SJ_SIMPLE = "SpikingJelly 2.0 op_counter, estimate_simple_energy"
QUALIA = "qualia-plugin-snn, Lemaire et al. energy estimation (ICONIP 2022, arXiv 2210.13107)"
LEMAIRE = ('Lemaire et al., "An analytical estimation of spiking neural networks energy efficiency", '
           "ICONIP 2022 (arXiv 2210.13107)")
SINGLE = "single published figure: low = central = high"


@dataclass(frozen=True)
class Constant:
    """One named constant: its ``range`` in ``unit``, the ``source`` it comes from, a ``note`` (caveats)."""

    name: str
    range: Range
    unit: str
    source: str
    note: str = SINGLE

    @property
    def central(self) -> float:
        return self.range.central


def _compute(kind: str, op: str, pj: float) -> Constant:
    return Constant(f"{kind} {op}", Range.exact(pj), "pJ per operation", HOROWITZ, SINGLE + "; compute only")


# Horowitz 45 nm compute (pJ per operation): add / mult / MAC, the rows of energy.tables.TABLES.
_HOROWITZ_ROWS = {"fp32": (0.9, 3.7, 4.6), "fp16": (0.4, 1.1, 1.5), "int32": (0.1, 3.1, 3.2),
                  "int8": (0.03, 0.2, 0.23)}
COMPUTE: dict[str, Constant] = {
    c.name: c
    for kind, values in _HOROWITZ_ROWS.items()
    for c in (_compute(kind, op, pj) for op, pj in zip(("add", "mult", "mac"), values, strict=True))
}

# qualia's SRAM formula: pJ per access = slope x bits in the array + intercept.
QUALIA_SLOPE = Constant(
    "qualia sram slope", Range.exact(1.09e-5), "pJ per access per bit of array capacity", QUALIA,
    SINGLE + "; E_access = slope x bits_in_array + intercept",
)
QUALIA_INTERCEPT = Constant(
    "qualia sram intercept", Range.exact(13.2), "pJ per access", QUALIA,
    SINGLE + "; E_access = slope x bits_in_array + intercept",
)


def qualia_sram_access_pj(capacity_bytes: int) -> float:
    """qualia's per-access SRAM energy, pJ per (64-bit) access, for an array of ``capacity_bytes`` bytes."""
    return QUALIA_SLOPE.central * 8 * capacity_bytes + QUALIA_INTERCEPT.central


KIB = 1024
_SPREAD = "range spans the SpikingJelly table (central) and qualia's formula for the same array"


def _sram(size: str, capacity_bytes: int, sj_pj: float) -> Constant:
    """An SRAM level: central = SpikingJelly's figure, range = hull of it and qualia's formula."""
    qualia = qualia_sram_access_pj(capacity_bytes)
    spread = Range(min(sj_pj, qualia), sj_pj, max(sj_pj, qualia))
    note = f"~{sj_pj:g} pJ (Horowitz 2014 via SpikingJelly); qualia gives {qualia:.4g} pJ; {_SPREAD}"
    return Constant(f"sram {size}", spread, "pJ per 64-bit access", f"{SJ_LEMAIRE}; {QUALIA}", note)


SRAM_8KIB = _sram("8 KiB", 8 * KIB, 10.0)
SRAM_32KIB = _sram("32 KiB", 32 * KIB, 20.0)
SRAM_1MIB = _sram("1 MiB", 1024 * KIB, 100.0)


def sram_buffer(capacity_bytes: int) -> Constant:
    """A global SRAM buffer above 1 MiB (a 45 nm accelerator's declared buffer), pJ per 64-bit access.

    No Horowitz figure exists above 1 MiB: central = qualia's formula for the array (the one model here
    that grows with capacity), low = the 1 MiB figure (SpikingJelly's table, flat beyond 1 MiB).
    """
    qualia = qualia_sram_access_pj(capacity_bytes)
    low = min(SRAM_1MIB.central, qualia)
    size = f"{capacity_bytes / (1024 * KIB):g} MiB"
    note = (f"qualia's formula gives {qualia:.4g} pJ (central); low = the 1 MiB figure {SRAM_1MIB.central:g} "
            "pJ (SpikingJelly is flat beyond 1 MiB); no published figure for this size")
    word = Range(low, qualia, max(qualia, low))
    return Constant(f"sram {size}", word, "pJ per 64-bit access", QUALIA, note)


DRAM = Constant(
    "dram", Range(1300.0, 1950.0, 2600.0), "pJ per 64-bit access", HOROWITZ,
    "published as 1.3-2.6 nJ; central = the midpoint (a choice, not a published figure)",
)
MEMORY: dict[str, Constant] = {c.name: c for c in (SRAM_8KIB, SRAM_32KIB, SRAM_1MIB, DRAM)}

SJ_SIMPLE_PER_BYTE = Constant(
    "sj simple per byte", Range.exact(24.96), "pJ per byte", SJ_SIMPLE,
    SINGLE + "; charged per byte of weights read per use (no reuse) and of neuron state",
)
LEMAIRE_WORD_BYTES = 4  # SpikingJelly's _LEMAIRE_ACCESS_WIDTH_BYTES: every access is one 32-bit word
_LEMAIRE_CURVE = ("SpikingJelly interpolates pJ per byte linearly in the array's capacity through (0 B, 0) "
                  "and the three points, flat beyond 1 MiB; range: the hull with qualia's formula per "
                  "32-bit access")


def _lemaire_sram(size: str, capacity_bytes: int, pj: float) -> Constant:
    return Constant(f"lemaire sram {size}", Range.exact(pj), "pJ per 32-bit access",
                    f"{SJ_LEMAIRE}; {HOROWITZ}", f"{SINGLE} (SpikingJelly's point, {pj / 4:g} pJ per byte); "
                    + _LEMAIRE_CURVE)


LEMAIRE_SRAM = (
    (8 * KIB, _lemaire_sram("8 KiB", 8 * KIB, 10.0)),
    (32 * KIB, _lemaire_sram("32 KiB", 32 * KIB, 20.0)),
    (1024 * KIB, _lemaire_sram("1 MiB", 1024 * KIB, 100.0)),
)
LEMAIRE_FIFO = Constant(
    "lemaire fifo", Range.exact(1000.0), "32-bit messages per layer FIFO", SJ_LEMAIRE,
    SINGLE + "; spike reads and writes are charged at this array's size (SpikingJelly's default, "
    "after the paper's experiments)",
)
INT32_ADD = COMPUTE["int32 add"]  # Lemaire et al. / SpikingJelly / qualia: 45 nm int32
INT32_MULT = COMPUTE["int32 mult"]
OTHER: dict[str, Constant] = {c.name: c for c in (QUALIA_SLOPE, QUALIA_INTERCEPT, SJ_SIMPLE_PER_BYTE,
                                                  *(c for _, c in LEMAIRE_SRAM))}
# LEMAIRE_FIFO is a size, not an energy: it is not among the (pJ) CONSTANTS; catalog names it.

CONSTANTS: dict[str, Constant] = {**COMPUTE, **MEMORY, **OTHER}
