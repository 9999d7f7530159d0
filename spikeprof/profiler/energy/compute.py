"""Compute-only estimates from operation counts, pJ: ``layerwise`` and the paper's appendix formula."""

from __future__ import annotations

from dataclasses import dataclass

from spikeprof.errors import SpikeprofError
from spikeprof.profiler.energy.tables import EnergyTable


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
