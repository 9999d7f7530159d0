"""Energy estimates from operation counts and memory traffic, in picojoules (pJ).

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
line or as a JSON file ``{"e_mac": 4.6, "e_ac": 0.9}``. These two estimates leave memory traffic
out (the ``memory`` and ``hardware`` estimators below add it), and compute-only figures flatter
spiking nets: counting memory too, SNNs beat equivalent quantised
ANNs only below roughly 6 % spike rate at T = 5 (Yan et al. 2024, arXiv 2409.08290).

Two compute-only estimates (the named estimators `compute` and `paper` build on them):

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

The package (every figure in pJ; every constant with its source in its docstring or ``source``):

* ``tables``: the Horowitz tables above and user tables (``EnergyTable``, ``resolve_table``).
* ``compute``: the two compute-only estimates above (``layerwise_energy``, ``paper_energy``).
* ``ranges``: ``Range(low, central, high)``, interval arithmetic on non-negative quantities.
* ``constants``: named ``Constant`` records: Horowitz compute and memory, qualia's SRAM formula,
  SpikingJelly's per-byte figure.
* ``memory``: the memory hierarchy (SRAM 8 KiB / 32 KiB / 1 MiB, DRAM), ``place``, ``access_energy``.
* ``hardware``: per-event hardware profiles (Loihi, TrueNorth, SpiNNaker 1 and 2), user profiles
  (JSON), ``profile_energy``.
* ``models`` / ``estimators``: the named estimators (``paper``, ``compute``, ``memory`` per dataflow,
  ``hardware:<profile>``, ``simple``, ``lemaire``, ``lemaire-exact``) per layer and net, as Ranges;
  ``ratio``. ``lemaire``: Lemaire et al.'s analytical model (as SpikingJelly 2.0 runs it).
* ``breakeven``: the input spike density at which a spiking layer's energy equals its ANN's.
* ``catalog``: what ``spikeprof energy-models`` lists.

Which estimators a report shows is the application's choice (``spikeprof profile --energy-model``).
"""

from spikeprof.profiler.energy.compute import Energy, layerwise_energy, paper_energy, per_episode
from spikeprof.profiler.energy.tables import (
    DEFAULT_TABLE,
    TABLES,
    EnergyTable,
    get_table,
    load_table,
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
