"""Energy estimates from operation counts: compute only, in picojoules (pJ).

Tables (Horowitz, ISSCC 2014, 45 nm, 0.9 V; pJ per operation):

=========  =====  ======  =====
table      add    mult    MAC
=========  =====  ======  =====
fp32       0.9    3.7     4.6   (default; the paper's E_MAC = 4.6, E_AC = 0.9)
fp16       0.4    1.1     1.5
int32      0.1    3.1     3.2
int8       0.03   0.2     0.23
=========  =====  ======  =====

An accumulate (AC, one spike-driven add) costs ``e_ac`` = the add energy. Other arithmetic
(normalisation, softmax, scaling, membrane updates, elementwise) is charged per elementary
op: ``e_add`` per addition, ``e_mult`` per multiplication. A user table gives ``e_mac`` and
``e_ac`` (and optionally ``e_add``, ``e_mult``; by default ``e_add = e_ac`` and
``e_mult = e_mac - e_ac``, as MAC = mult + add holds in every Horowitz row), on the command
line or as a JSON file ``{"e_mac": 4.6, "e_ac": 0.9}``. Memory traffic is not modelled, and
compute-only figures flatter spiking nets: counting memory too, SNNs beat equivalent quantised
ANNs only below roughly 6 % spike rate at T = 5 (Yan et al. 2024, arXiv 2409.08290).

Two estimates, side by side:

* ``layerwise``: ``macs x e_mac + acs x e_ac + other_adds x e_add + other_mults x e_mult``,
  from the profiler's value-aware counts; every term included.
* ``paper`` (the seed paper's appendix): ``E_ANN = FLOPs x E_MAC`` and
  ``E_SNN = FLOPs x E_AC x T x density``, where FLOPs = the dense MACs of one time step of
  one decision (the profiler's ``dense_macs`` per decision divided by T: a spiking net's
  stateless layers run over all T steps, so counting T again would double it) and density =
  the global spike density (all non-zero spikes / all neuron outputs, every layer and step).
  With a single density this is ``dense_macs_per_decision x E_AC x density``. The paper itself
  quotes the worst-case layer density (~17 %); pass ``density_max`` for that bound.

Per decision = one environment step = one forward over the T time steps.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from spikeprof.errors import SpikeprofError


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
            number = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not (number and math.isfinite(value) and value > 0):
                raise SpikeprofError(f"energy table value {key} must be a positive pJ number, got {value!r}")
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
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise SpikeprofError(f"cannot read energy table {path}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise SpikeprofError(f"energy table {path} is not valid JSON: {exc.msg}, line {exc.lineno}") from None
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
        return EnergyTable.custom(e_mac, e_ac)
    if spec is None:
        return TABLES[DEFAULT_TABLE]
    if spec.endswith(".json"):
        return load_table(spec)
    return get_table(spec)


@dataclass(frozen=True)
class Energy:
    """A layerwise estimate, pJ, split by term."""

    mac_pj: float
    ac_pj: float
    other_pj: float

    @property
    def total_pj(self) -> float:
        return self.mac_pj + self.ac_pj + self.other_pj


def layerwise_energy(
    macs: float, acs: float, other_adds: float, other_mults: float, table: EnergyTable
) -> Energy:
    """``macs x e_mac``, ``acs x e_ac`` and ``other_adds x e_add + other_mults x e_mult`` (pJ)."""
    return Energy(macs * table.e_mac, acs * table.e_ac, other_adds * table.e_add + other_mults * table.e_mult)


def paper_energy(
    flops: float, table: EnergyTable, *, spiking: bool, num_steps: int = 1, density: float = 1.0
) -> float:
    """The appendix formula, pJ: ``flops x e_mac`` (ANN) or ``flops x e_ac x T x density`` (SNN).

    ``flops``: dense MACs of one time step (see the module docstring); ``density`` in [0, 1].
    """
    if not spiking:
        return flops * table.e_mac
    if num_steps < 1:
        raise SpikeprofError(f"num_steps must be >= 1, got {num_steps}")
    if not 0.0 <= density <= 1.0:
        raise SpikeprofError(f"density must be in [0, 1], got {density}")
    return flops * table.e_ac * num_steps * density


def per_episode(per_decision_pj: float, decisions: int, episodes: int) -> float:
    """Energy per episode from energy per decision and the mean episode length in decisions."""
    if episodes < 1:
        raise SpikeprofError(f"episodes must be >= 1, got {episodes}")
    return per_decision_pj * decisions / episodes
