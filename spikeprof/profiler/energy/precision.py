"""Number formats a deployment runs at: compute energy per op and the bytes every datum moves.

A profile records traffic at the bytes of the operands it saw (float32 for spikeprof's nets and for
most users' models: ``RECORDED_BITS``). A precision prices the same counts as if the deployment stored
weights in ``weight_bits``, activations in ``activation_bits`` and membrane potentials / event
accumulators in ``membrane_bits``, and computed with its row of the compute table:

=========  ======  ===========  ========  ==========================================================
precision  weight  activation   membrane  compute (pJ: add / mult / MAC)
=========  ======  ===========  ========  ==========================================================
fp32       32      32           32        Horowitz fp32: 0.9 / 3.7 / 4.6 (the paper's E_MAC, E_AC)
fp16       16      16           16        Horowitz fp16: 0.4 / 1.1 / 1.5
int8       8       8            32        Horowitz int8: 0.03 / 0.2 / 0.23; int32 membranes (Lemaire)
int4       4       4            32        derived from int8, not published: add x 1/2 (linear in
                                          bits), mult x 1/4 (quadratic): 0.015 / 0.05 / 0.065
=========  ======  ===========  ========  ==========================================================

Streams (weights swept by the dense rule, inputs, outputs, membranes per neuron-step) scale by
``bits / RECORDED_BITS``, and so does the size that places a datum in a memory level (an int8
``head.fc1`` fits where its fp32 copy does not). A random event access still costs one 64-bit word
access whatever its width (``reuse.words_per_access``). Routed spikes are addresses, not values: their
bytes do not scale. A per-event chip profile (``hardware``) has its own fixed format: precision
changes nothing there.
"""

from __future__ import annotations

from dataclasses import dataclass

from spikeprof.errors import SpikeprofError
from spikeprof.profiler.energy.tables import TABLES, EnergyTable

RECORDED_BITS = 32  # the operand width the profile's traffic bytes were recorded at (float32)
_INT4 = EnergyTable("int4", e_mac=0.065, e_ac=0.015, e_add=0.015, e_mult=0.05)


@dataclass(frozen=True)
class Precision:
    """A deployment's number formats: bits per weight, activation and membrane; ``table``: pJ per op."""

    name: str
    weight_bits: int
    activation_bits: int
    membrane_bits: int
    table: EnergyTable
    note: str = ""

    def __post_init__(self) -> None:
        for what in ("weight_bits", "activation_bits", "membrane_bits"):
            bits = getattr(self, what)
            if isinstance(bits, bool) or not isinstance(bits, int) or not 1 <= bits <= 64:
                raise SpikeprofError(f"precision {self.name}: {what} must be an integer from 1 to 64, got "
                                     f"{bits!r}")

    @property
    def weight_scale(self) -> float:
        """Bytes moved per recorded (float32) weight byte."""
        return self.weight_bits / RECORDED_BITS

    @property
    def activation_scale(self) -> float:
        return self.activation_bits / RECORDED_BITS

    @property
    def membrane_scale(self) -> float:
        return self.membrane_bits / RECORDED_BITS


PRECISIONS: dict[str, Precision] = {
    "fp32": Precision("fp32", 32, 32, 32, TABLES["fp32"], "Horowitz 2014 fp32 row; the nets as profiled"),
    "fp16": Precision("fp16", 16, 16, 16, TABLES["fp16"], "Horowitz 2014 fp16 row"),
    "int8": Precision("int8", 8, 8, 32, TABLES["int8"],
                      "Horowitz 2014 int8 row; membranes and accumulators int32 (Lemaire et al. 2022)"),
    "int4": Precision("int4", 4, 4, 32, _INT4,
                      "derived from Horowitz's int8 row (add linear, mult quadratic in bits): not a "
                      "published figure; membranes int32"),
}
DEFAULT_PRECISION = "fp32"


def get_precision(name: str) -> Precision:
    """A built-in precision by name (``fp32``, ``fp16``, ``int8``, ``int4``)."""
    if name not in PRECISIONS:
        raise SpikeprofError(f"unknown precision {name!r}; valid choices: {', '.join(PRECISIONS)}")
    return PRECISIONS[name]
