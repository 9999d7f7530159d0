"""Named energy estimators: pJ as Ranges (central, low, high), per layer and for the whole net.

``estimate(name, result, ...)`` gives an ``Estimate``: totals over the profiled run (every forward);
``Estimate.per(result.forwards)`` is per decision. Every figure is a ``Range`` by interval arithmetic
over the constants' ranges (``ranges``); ``ratio(snn, ann)`` is the SNN/ANN ratio as a Range.

=====================  ==================================================  ==============================
estimator              formula (totals, pJ)                                components
=====================  ==================================================  ==============================
paper                  SNN: dense_macs / T x E_AC x T x global density;    compute
                       ANN: dense_macs / T x E_MAC (the appendix)
paper:worst            paper at the worst neuron layer's spike density     compute
                       (the paper's worked example: 17 %, T = 5)
compute                macs x e_mac + acs x e_ac + other adds / mults      mac, ac, other
memory (dataflow)      compute + traffic bytes x pJ/byte of the memory     compute, weights, activations,
                       level that holds the datum; weights under a reuse   state, spikes
                       policy (call | step | stationary); random event
                       accesses one 64-bit word each
hardware:<profile>     synaptic ops (ACs + MACs) x synop + neuron updates  synaptic, neuron, routing
                       (active / inactive) + spikes routed (0 hops)
simple                 SpikingJelly 2.0 estimate_simple_energy: MAC x 4.6  mac, ac, parameters, state
                       + AC x 0.9 + 24.96 pJ/byte x (weights per use +
                       neuron state read and write)
lemaire                Lemaire et al. 2022 as SpikingJelly 2.0's           ops, addressing, inputs,
                       estimate_lemaire_energy runs it: int32 ops +        outputs, parameters,
                       addressing + 32-bit words x pJ/byte of the array's  potentials
                       size; per conv input event C_out/g x k^2 weight
                       and membrane accesses (its approximation)
lemaire-exact          lemaire with the exact event fan-outs (the          as lemaire
                       counter's ACs) and attention products
=====================  ==================================================  ==============================

Sources: each ``EstimatorInfo.sources``; the formulas in :mod:`models` and :mod:`lemaire`; the weight
reuse policies (``estimate(..., reuse=)``, ``memory`` only) in :mod:`reuse`. ``ALIASES``: other names
of an estimator (``paper:global`` is ``paper``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from spikeprof.errors import SpikeprofError
from spikeprof.profiler.energy import constants, lemaire, models
from spikeprof.profiler.energy.hardware import PROFILES, HardwareProfile
from spikeprof.profiler.energy.models import Context
from spikeprof.profiler.energy.ranges import Range
from spikeprof.profiler.energy.reuse import DEFAULT_REUSE, check_reuse
from spikeprof.profiler.energy.tables import DEFAULT_TABLE, TABLES, EnergyTable
from spikeprof.profiler.result import ProfileResult

LayerModel = Callable[..., tuple[models.Components, models.Counts]]


@dataclass(frozen=True)
class Estimate:
    """One estimator's energy of one profiled run, pJ: ``components`` (totals), ``layers`` (per layer)."""

    estimator: str
    dataflow: str | None
    components: Mapping[str, Range]
    layers: Mapping[str, Mapping[str, Range]] = field(default_factory=dict)
    counts: Mapping[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    def __str__(self) -> str:
        """The total and each component in uJ, central [low, high]: what ``print(estimate)`` shows."""
        def uj(r: Range) -> str:
            return str(r * 1e-6)

        flow = f", {self.dataflow} dataflow" if self.dataflow else ""
        parts = "; ".join(f"{name} {uj(value)}" for name, value in self.components.items())
        return f"{self.estimator}{flow}: {uj(self.total)} uJ ({parts})"

    @property
    def total(self) -> Range:
        """All components together, pJ."""
        return Range.sum(self.components.values())

    def layer_total(self, name: str) -> Range:
        return Range.sum(self.layers[name].values())

    def per(self, n: int) -> Estimate:
        """Every figure divided by ``n`` (e.g. decisions: pJ per decision); counts too."""
        if n < 1:
            raise SpikeprofError(f"per(n) needs n >= 1, got {n}")
        scale = 1 / n
        return Estimate(
            self.estimator, self.dataflow, {k: v * scale for k, v in self.components.items()},
            {name: {k: v * scale for k, v in parts.items()} for name, parts in self.layers.items()},
            {k: v * scale for k, v in self.counts.items()}, self.notes,
        )


@dataclass(frozen=True)
class EstimatorInfo:
    """A registered estimator: its per-layer ``function`` and what it counts, with sources."""

    name: str
    function: LayerModel
    includes: str
    excludes: str
    sources: str
    needs_dataflow: bool = False
    uses_reuse: bool = False  # the weight-reuse policy applies (``reuse``)
    profile: HardwareProfile | None = None  # a built-in chip's figures (``hardware:NAME``)


def _hardware(profile: HardwareProfile) -> LayerModel:
    """A built-in chip: its own figures, unless the context carries that chip's figures (pinned ones:
    ``energy.shared``)."""
    def layer_model(layer, ctx):  # noqa: ANN001, ANN202 - the LayerModel signature
        return models.hardware_layer(layer, ctx, ctx.hardware or profile)
    return layer_model


HW_INCLUDES = ("synaptic ops (ACs, plus MACs charged as synaptic ops: a lower bound where MACs > 0), "
               "neuron updates (active = spiking neuron-steps, inactive = the rest), spikes routed (0 hops)")
HW_EXCLUDES = "hops between cores (mapping), off-chip memory, I/O, host; see the profile's own excludes"
_COMPUTE_EXCLUDES = "memory traffic, addressing, static power"
_LEMAIRE_EXCLUDES = ("norms, pooling, encoders, elementwise ops, routing between cores, leakage / static "
                     "power, DRAM (arrays above 1 MiB cost as 1 MiB, centrally)")
_LEMAIRE_SOURCES = (f"{constants.LEMAIRE}; {constants.SJ_LEMAIRE} (spikingjelly 2.0.0 "
                    f"op_counter/analytical_energy.py); {constants.QUALIA} (ranges); {constants.HOROWITZ}")

ESTIMATORS: dict[str, EstimatorInfo] = {
    "paper": EstimatorInfo(
        "paper", models.paper_layer,
        "the seed paper's appendix: FLOPs = dense MACs / T; SNN FLOPs x E_AC x T x global density, "
        "ANN FLOPs x E_MAC",
        "everything else: other ops, value-aware counts, memory; one global density", constants.HOROWITZ),
    "compute": EstimatorInfo(
        "compute", models.compute_layer,
        "value-aware MACs x e_mac, ACs x e_ac, other adds / mults x e_add / e_mult (layers.csv's "
        "layerwise energy)",
        _COMPUTE_EXCLUDES, constants.HOROWITZ),
    "memory": EstimatorInfo(
        "memory", models.memory_layer,
        "compute + traffic bytes (weights, activations, state, routed spikes) x pJ/byte of the memory level "
        "that holds the datum (weights by parameter bytes, read per the reuse policy: once per call by "
        "default; activations by footprint per call; event accumulators by one step's outputs); random "
        "event accesses (reads per AC, accumulator read / write, routed spikes) one 64-bit word each",
        "norm / elementwise traffic, caches and reuse beyond the dataflow's and the policy's, leakage, "
        "moves between levels",
        f"{constants.HOROWITZ}; {constants.SJ_LEMAIRE}; {constants.QUALIA}", needs_dataflow=True,
        uses_reuse=True),
    "simple": EstimatorInfo(
        "simple", models.simple_layer,
        "MACs x e_mac + ACs x e_ac + 24.96 pJ/byte x (weights read per use, no reuse, in layers with "
        "parameters; neuron state read + written per neuron-step)",
        "bias reads per output (SJ charges them), inputs, outputs, routing, norm / attention traffic",
        f"{constants.SJ_SIMPLE} (spikingjelly 2.0.0 op_counter/simple_energy.py); {constants.HOROWITZ}"),
    "lemaire": EstimatorInfo(
        "lemaire", lemaire.lemaire_layer,
        "Lemaire's formulas as SpikingJelly runs them: MACs / ACs (int32), addressing, spike events read "
        "from / written to the FIFO, dense inputs and outputs, weights and biases, membrane potentials "
        "(per event and per neuron-step), each access at the pJ/byte of its array's size; per conv input "
        "event C_out/g x k^2 weights and membranes, C_out/g x ceil(k/s)^2 ACs (the paper's approximation)",
        _LEMAIRE_EXCLUDES + "; attention products (no formula in the paper)", _LEMAIRE_SOURCES),
    "lemaire-exact": EstimatorInfo(
        "lemaire-exact", lemaire.lemaire_exact_layer,
        "lemaire with exact event fan-outs (the counter's ACs per event: weights read, membranes "
        "read + written), ternary -1 events, attention products (the other operand read and the "
        "accumulator read + written per AC)",
        _LEMAIRE_EXCLUDES, _LEMAIRE_SOURCES),
}
ESTIMATORS["paper:worst"] = EstimatorInfo(  # after the first ones: the choices list starts as before
    "paper:worst", models.paper_worst_layer,
    "the seed paper's worked example: as paper, at the worst (highest) spike density of any neuron "
    "layer (17 %, T = 5: 0.9 x 5 x 0.17 = 0.765 pJ per op)",
    "everything else: other ops, value-aware counts, memory; one density", constants.HOROWITZ)
for _name in PROFILES:
    _profile = PROFILES[_name]
    ESTIMATORS[f"hardware:{_name}"] = EstimatorInfo(
        f"hardware:{_name}", _hardware(_profile), HW_INCLUDES, f"{HW_EXCLUDES}; {_profile.excludes}",
        _profile.source, profile=_profile)
HARDWARE = EstimatorInfo("hardware", models.hardware_layer, HW_INCLUDES, HW_EXCLUDES, "the given profile")
ALIASES = {"paper:global": "paper"}  # another name of a registered estimator


def get_estimator(name: str) -> EstimatorInfo:
    """A registered estimator by name or alias (``hardware`` alone: the profile passed to ``estimate``)."""
    if name == "hardware":
        return HARDWARE
    name = ALIASES.get(name, name)
    if name not in ESTIMATORS:
        raise SpikeprofError(f"unknown estimator {name!r}; valid choices: {', '.join(ESTIMATORS)}, hardware")
    return ESTIMATORS[name]


def estimate(
    name: str,
    result: ProfileResult,
    *,
    table: EnergyTable = TABLES[DEFAULT_TABLE],
    num_steps: int = 1,
    dataflow: str | None = None,
    hardware: HardwareProfile | None = None,
    param_bytes: Mapping[str, int] | None = None,
    context: Context | None = None,
    reuse: str = DEFAULT_REUSE,
) -> Estimate:
    """Estimator ``name`` on ``result``: totals over the run, per layer, pJ as Ranges.

    ``num_steps``: T of the net (``paper``); ``dataflow``: ``dense`` / ``event`` (``memory``: required);
    ``hardware``: a profile (``hardware``); ``param_bytes``: ``models.parameter_bytes(model)``
    (``memory``'s weight placement); ``reuse``: the weight-reuse policy (``memory``: ``call``, the
    default, ``step`` or ``stationary``; see ``reuse``). ``context``: a ready ``Context`` instead of those.
    """
    info = get_estimator(name)
    check_reuse(reuse)
    if info.needs_dataflow and dataflow is None and (context is None or context.dataflow is None):
        raise SpikeprofError(f"estimator {name} needs a dataflow: dense or event")
    flow = dataflow if info.needs_dataflow else None
    ctx = context or Context(table, num_steps, flow, hardware, param_bytes, reuse=reuse)
    ctx = ctx.derive(result)
    layers: dict[str, dict[str, Range]] = {}
    counts: dict[str, float] = {}
    for layer in result.layers:
        parts, layer_counts = info.function(layer, ctx)
        layers[layer.name] = parts
        for key, value in layer_counts.items():
            counts[key] = counts.get(key, 0) + value
    names = list(next(iter(layers.values()), {}))
    components = {key: Range.sum(parts[key] for parts in layers.values()) for key in names}
    notes = []
    if counts.get("macs_as_synaptic_ops"):
        macs = counts["macs_as_synaptic_ops"]
        notes.append(f"lower bound: {macs:.0f} MACs charged as one synaptic op each")
    return Estimate(info.name, ctx.dataflow if info.needs_dataflow else None, components, layers, counts,
                    tuple(notes))


def ratio(snn: Estimate, ann: Estimate) -> Range:
    """SNN / ANN energy: low = snn.low / ann.high, central = centrals' ratio, high = snn.high / ann.low."""
    return snn.total.ratio(ann.total)
