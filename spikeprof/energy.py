"""Public path kept for users and scripts: the energy models live in ``spikeprof.profiler.energy``."""

from spikeprof.profiler.energy import (
    DEFAULT_TABLE,
    TABLES,
    Energy,
    EnergyTable,
    get_table,
    layerwise_energy,
    load_table,
    paper_energy,
    per_episode,
    resolve_table,
)

__all__ = [
    "DEFAULT_TABLE",
    "TABLES",
    "Energy",
    "EnergyTable",
    "get_table",
    "layerwise_energy",
    "load_table",
    "paper_energy",
    "per_episode",
    "resolve_table",
]
