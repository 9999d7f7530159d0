"""Energy tables, pJ per operation: the Horowitz 45 nm rows and user tables (JSON or ``--e-mac/--e-ac``).

Horowitz, "Computing's energy problem (and what we can do about it)", ISSCC 2014, 45 nm, 0.9 V,
compute only; the same figures, with their sources, are named constants in
:mod:`spikeprof.profiler.energy.constants` (a test checks that the two agree).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from spikeprof.errors import SpikeprofError
from spikeprof.files import read_json

#: The largest energy per operation or event accepted, pJ (1 J). Far above any device (fp32 MAC:
#: 4.6 pJ, SpiNNaker 1 neuron update: 26000 pJ), low enough that a value times a realistic op count
#: (1e15) stays a finite float. Tables and hardware profiles both refuse anything above it.
MAX_PJ = 1e12


def check_pj(value: object, what: str) -> float:
    """``value`` as a float if it is a finite positive number of pJ, at most ``MAX_PJ``, else a
    one-line SpikeprofError naming ``what``."""
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not (number and math.isfinite(value) and value > 0):
        raise SpikeprofError(f"{what} must be a positive pJ number, got {value!r}")
    if value > MAX_PJ:
        raise SpikeprofError(f"{what} must be at most {MAX_PJ:g} pJ, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class EnergyTable:
    """Energy per operation, pJ."""

    name: str
    e_mac: float
    e_ac: float
    e_add: float
    e_mult: float

    def as_dict(self) -> dict[str, str | float]:
        """Name and pJ values as plain types (for JSON reports and baselines)."""
        return {"name": self.name, "e_mac": self.e_mac, "e_ac": self.e_ac, "e_add": self.e_add,
                "e_mult": self.e_mult}

    @classmethod
    def custom(
        cls,
        e_mac: float,
        e_ac: float,
        e_add: float | None = None,
        e_mult: float | None = None,
        name: str = "custom",
    ) -> EnergyTable:
        """A user table; ``e_add`` defaults to ``e_ac`` and ``e_mult`` to ``e_mac - e_ac``."""
        values = {"e_mac": e_mac, "e_ac": e_ac}
        if e_add is not None:
            values["e_add"] = e_add
        if e_mult is not None:
            values["e_mult"] = e_mult
        for key, value in values.items():
            check_pj(value, f"energy table value {key}")
        if e_mult is None and not e_mac > e_ac:
            raise SpikeprofError(
                f"e_mac ({e_mac}) must exceed e_ac ({e_ac}) to derive e_mult = e_mac - e_ac; give e_mult"
            )
        return cls(
            name,
            float(e_mac),
            float(e_ac),
            float(e_ac if e_add is None else e_add),
            float(e_mac - e_ac if e_mult is None else e_mult),
        )


TABLES = {
    "fp32": EnergyTable("fp32", e_mac=4.6, e_ac=0.9, e_add=0.9, e_mult=3.7),
    "fp16": EnergyTable("fp16", e_mac=1.5, e_ac=0.4, e_add=0.4, e_mult=1.1),
    "int32": EnergyTable("int32", e_mac=3.2, e_ac=0.1, e_add=0.1, e_mult=3.1),
    "int8": EnergyTable("int8", e_mac=0.23, e_ac=0.03, e_add=0.03, e_mult=0.2),
}
DEFAULT_TABLE = "fp32"
_JSON_KEYS = ("e_mac", "e_ac", "e_add", "e_mult", "name")


def get_table(name: str) -> EnergyTable:
    """A built-in table by name (``fp32``, ``fp16``, ``int32``, ``int8``)."""
    if name not in TABLES:
        choices = ", ".join(TABLES)
        raise SpikeprofError(f"unknown energy table {name!r}; valid choices: {choices} or a .json file")
    return TABLES[name]


def load_table(path: str | Path) -> EnergyTable:
    """A user table from a JSON object: ``e_mac``, ``e_ac`` (optional ``e_add``, ``e_mult``, ``name``)."""
    path = Path(path)
    data = read_json(path, "energy table")
    if not isinstance(data, dict):
        raise SpikeprofError(f"energy table {path} must be a JSON object with keys e_mac and e_ac")
    unknown = sorted(set(data) - set(_JSON_KEYS))
    if unknown:
        raise SpikeprofError(
            f"energy table {path} has unknown keys {', '.join(unknown)}; valid: {', '.join(_JSON_KEYS)}"
        )
    missing = [key for key in ("e_mac", "e_ac") if key not in data]
    if missing:
        raise SpikeprofError(f"energy table {path} lacks {', '.join(missing)}")
    name = data.get("name", path.stem)
    return EnergyTable.custom(
        data["e_mac"], data["e_ac"], data.get("e_add"), data.get("e_mult"), name=str(name)
    )


def resolve_table(
    spec: str | None = None, e_mac: float | None = None, e_ac: float | None = None
) -> EnergyTable:
    """The table the CLI asks for: ``--e-mac/--e-ac`` (both), else a name or a ``.json`` path, else fp32."""
    if (e_mac is None) != (e_ac is None):
        raise SpikeprofError("give both --e-mac and --e-ac, or neither")
    if e_mac is not None:
        if spec is not None:
            raise SpikeprofError("give either an energy table or --e-mac/--e-ac, not both")
        check_pj(e_mac, "--e-mac")
        check_pj(e_ac, "--e-ac")
        if not e_mac > e_ac:  # the command line has no --e-mult: a JSON table can give e_mult
            raise SpikeprofError(f"--e-mac ({e_mac:g}) must exceed --e-ac ({e_ac:g}): the multiply energy "
                                 "is --e-mac minus --e-ac; to give it separately use --energy-table "
                                 "FILE.json with e_mult")
        return EnergyTable.custom(e_mac, e_ac)
    if spec is None:
        return TABLES[DEFAULT_TABLE]
    if spec.endswith(".json"):
        return load_table(spec)
    return get_table(spec)
