"""The energy estimators a report uses (``--energy-model``) and their estimates, pJ per decision.

A selection is a list of **specs**, spelled as the engine's registry
(``spikeprof.profiler.energy.estimators.ESTIMATORS``) spells its estimators, with the dataflow
after a colon for an estimator that needs one: ``paper``, ``compute``, ``memory:event``,
``memory:dense``, ``hardware:loihi``, ``simple``, ... (``valid_specs()`` lists them from the
registry), or ``hardware:FILE.json`` for a user hardware profile (``hardware.load_profile``). A
memory-traffic estimator takes its weight-reuse policy after an ``@`` (``REUSE_SEPARATOR``):
``memory:event@step``, ``memory:dense@stationary``; none, or ``@call``, is the default ``call`` (weights
read once per call; the spec is then written without the suffix: ``memory:event``). ``paper:global``
is another name of ``paper`` (the global density); ``paper:worst`` is the paper's worked example (the
worst neuron layer's density).
The spec is the estimator's one name in every report file: the ``estimator`` column of
``energy.csv`` / ``breakeven.csv``, the ``energy_pj[SPEC]`` columns of ``summary.csv``, the figures
and ``report.md``.

Default (``DEFAULT_SPECS``): ``paper`` and ``compute`` (compute only), ``memory:event`` (compute +
memory traffic, a neuromorphic core's event dataflow) and ``hardware:loihi`` (per-event chip
figures). An ANN under ``memory:event`` is charged by the same rules: none of its synaptic ops has
a spike input, so each falls back to the dense rule (``Traffic.fallback_ops``) and the ANN's
figure is its dense-accelerator figure (equal to ``memory:dense``); the report says so.

``ModelEnergy`` holds one run under one spec, per decision: the engine's ``Estimate`` (per layer
and component, Ranges) and, for spiking neuron layers, the split of each layer's figure over its
time steps t (``step_components``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace

from spikeprof.errors import SpikeprofError
from spikeprof.profiler.energy import EnergyTable
from spikeprof.profiler.energy.estimators import (
    ALIASES,
    ESTIMATORS,
    Estimate,
    EstimatorInfo,
    estimate,
    get_estimator,
)
from spikeprof.profiler.energy.hardware import HardwareProfile, load_profile
from spikeprof.profiler.energy.models import Context
from spikeprof.profiler.energy.ranges import Range
from spikeprof.profiler.energy.reuse import DEFAULT_REUSE, REUSE_POLICIES, check_reuse
from spikeprof.profiler.result import DATAFLOWS, LayerProfile, StepProfile
from spikeprof.reporting.rollouts import RolloutProfile

SEPARATOR = ":"
REUSE_SEPARATOR = "@"
DEFAULT_SPECS = ("paper", "compute", "memory:event", "hardware:loihi")
HARDWARE = "hardware"  # the registry's estimator for a given (user) profile
_USER_PROFILE = f"{HARDWARE}{SEPARATOR}FILE.json"
_CLOSE = 1e-9  # relative tolerance of the per-step split's check


@dataclass(frozen=True)
class EnergyModel:
    """One selected estimator: its ``spec`` (the name everywhere in the reports), the registry
    ``estimator`` it runs, its ``dataflow`` (None: does not apply), a user ``hardware`` profile and the
    weight-``reuse`` policy of a memory-traffic estimator (``reuse.REUSE_POLICIES``)."""

    spec: str
    estimator: str
    dataflow: str | None = None
    hardware: HardwareProfile | None = None
    reuse: str = DEFAULT_REUSE

    @property
    def info(self) -> EstimatorInfo:
        return get_estimator(self.estimator)


def valid_specs() -> list[str]:
    """Every spec the registry offers (estimators needing a dataflow once per dataflow, then those
    with a weight-reuse policy once per policy other than the default)."""
    specs, reused = [], []
    for name, info in ESTIMATORS.items():
        flows = [f"{name}{SEPARATOR}{flow}" for flow in DATAFLOWS] if info.needs_dataflow else [name]
        specs += flows
        if info.uses_reuse:
            reused += [f"{spec}{REUSE_SEPARATOR}{policy}" for spec in flows for policy in REUSE_POLICIES
                       if policy != DEFAULT_REUSE]
    return specs + reused


def _with_reuse(spec: str, policy: str) -> EnergyModel:
    """``spec@policy`` (see the module docstring)."""
    model = parse_spec(spec)
    if not model.info.uses_reuse:
        users = [name for name, info in ESTIMATORS.items() if info.uses_reuse]
        raise SpikeprofError(f"energy model {spec!r} takes no weight reuse policy "
                             f"({REUSE_SEPARATOR}{policy}); only {', '.join(users)} does")
    check_reuse(policy)
    label = spec if policy == DEFAULT_REUSE else f"{spec}{REUSE_SEPARATOR}{policy}"
    return replace(model, spec=label, reuse=policy)


def parse_spec(text: str) -> EnergyModel:
    """One spec (see the module docstring); anything else is a one-line SpikeprofError with the choices."""
    spec = text.strip()
    if REUSE_SEPARATOR in spec and not spec.endswith(".json"):
        base, _, policy = spec.rpartition(REUSE_SEPARATOR)
        return _with_reuse(base.strip(), policy.strip())
    spec = ALIASES.get(spec, spec)
    name, _, flow = spec.rpartition(SEPARATOR)
    if spec in ESTIMATORS and not ESTIMATORS[spec].needs_dataflow:
        return EnergyModel(spec, spec)
    if name in ESTIMATORS and ESTIMATORS[name].needs_dataflow and flow in DATAFLOWS:
        return EnergyModel(spec, name, flow)
    if spec.startswith(HARDWARE + SEPARATOR) and spec.endswith(".json"):
        profile = load_profile(spec.removeprefix(HARDWARE + SEPARATOR))
        label = f"{HARDWARE}{SEPARATOR}{profile.name}"
        if label in ESTIMATORS:
            raise SpikeprofError(f"user hardware profile {spec!r} is named {profile.name!r} like a built-in "
                                 "profile; give it another name")
        return EnergyModel(label, HARDWARE, None, profile)
    hint = ""
    if spec in ESTIMATORS:  # an estimator that needs a dataflow, given without one
        hint = f" ({spec} needs a dataflow: {', '.join(f'{spec}{SEPARATOR}{f}' for f in DATAFLOWS)})"
    choices = ", ".join([*valid_specs(), _USER_PROFILE])
    raise SpikeprofError(f"unknown energy model {spec!r}{hint}; valid choices: {choices}")


def parse_specs(values: Iterable[str] | None) -> tuple[EnergyModel, ...]:
    """The models of ``--energy-model`` values (each a spec or a comma list); none given: the default.

    Duplicates are dropped (first kept); an empty name is an error.
    """
    texts = [part for value in (values or ()) for part in value.split(",")]
    if not texts:
        texts = list(DEFAULT_SPECS)
    models: dict[str, EnergyModel] = {}
    for text in texts:
        if not text.strip():
            raise SpikeprofError("empty energy model name in --energy-model (e.g. 'paper,,compute')")
        model = parse_spec(text)
        models.setdefault(model.spec, model)
    return tuple(models.values())


def context(run: RolloutProfile, model: EnergyModel, table: EnergyTable) -> Context:
    """The context ``estimate`` derives for ``run`` under ``model`` (per-net facts filled in)."""
    flow = model.dataflow if model.info.needs_dataflow else None
    return Context(table, run.num_steps, flow, model.hardware, run.param_bytes,
                   reuse=model.reuse).derive(run.result)


@dataclass(frozen=True)
class ModelEnergy:
    """``run`` under ``model``, pJ per decision: ``estimate`` (layers and components as Ranges) and
    ``step_components`` {neuron layer: ((t, {component: Range}), ...)} where the split over t holds."""

    run: RolloutProfile
    model: EnergyModel
    estimate: Estimate
    step_components: Mapping[str, tuple[tuple[int, dict[str, Range]], ...]] = field(default_factory=dict)

    @property
    def total(self) -> Range:
        """All components of the whole net, pJ per decision."""
        return self.estimate.total


def step_layer(layer: LayerProfile, step: StepProfile) -> LayerProfile:
    """Neuron ``layer`` at time step ``step.t`` alone: its outputs, spikes and traffic at t.

    Other ops are split by the engine's membrane rule: a cost per neuron-step (so shared in
    proportion to the outputs at t) plus the layer's reset per non-zero output at t
    (``LayerProfile.reset_per_spike``).
    """
    share = step.neuron_outputs / layer.neuron_outputs if layer.neuron_outputs else 0.0
    spikes, spikes_t = layer.spikes_pos + layer.spikes_neg, step.spikes_pos + step.spikes_neg
    reset_adds, reset_mults = layer.reset_per_spike
    adds = max(layer.other_adds - reset_adds * spikes, 0) * share + reset_adds * spikes_t
    mults = max(layer.other_mults - reset_mults * spikes, 0) * share + reset_mults * spikes_t
    return replace(
        layer, neuron_outputs=step.neuron_outputs, spikes_pos=step.spikes_pos, spikes_neg=step.spikes_neg,
        events=step.events, other_adds=adds, other_mults=mults, neuron_ops=layer.neuron_ops * share,
        steps=(step,), traffic=dict(step.traffic),
    )


def _close(a: Range, b: Range) -> bool:
    return all(abs(getattr(a, e) - getattr(b, e)) <= _CLOSE * max(abs(getattr(b, e)), 1.0)
               for e in ("low", "central", "high"))


def _split_steps(info: EstimatorInfo, ctx: Context, layer: LayerProfile, whole: Mapping[str, Range],
                 decisions: int) -> tuple[tuple[int, dict[str, Range]], ...]:
    """The layer's components per t, per decision; () when they do not add up to ``whole`` (the layer's
    figure, per decision) for every component, so a row per t is only written where it is exact."""
    scale = 1 / decisions
    parts = []
    for step in layer.steps:
        components, _ = info.function(step_layer(layer, step), ctx)
        parts.append((step.t, {name: value * scale for name, value in components.items()}))
    for name, value in whole.items():
        if not _close(Range.sum(p.get(name, Range.exact(0.0)) for _, p in parts), value):
            return ()
    return tuple(parts)


def model_energy(run: RolloutProfile, model: EnergyModel, table: EnergyTable) -> ModelEnergy:
    """``run`` under ``model``: the engine's estimate per decision and the per-step split."""
    info = model.info
    total = estimate(model.estimator, run.result, table=table, num_steps=run.num_steps,
                     dataflow=model.dataflow, hardware=model.hardware, param_bytes=run.param_bytes,
                     reuse=model.reuse)
    per = total.per(run.decisions)
    ctx = context(run, model, table)
    steps = {}
    for layer in run.result.neuron_layers:
        split = _split_steps(info, ctx, layer, per.layers[layer.name], run.decisions)
        if split:
            steps[layer.name] = split
    return ModelEnergy(run, model, per, steps)


@dataclass(frozen=True)
class EnergyReport:
    """Every run under every selected model, pJ per decision; ``reference``: the ANN run the ratios
    divide by (the first ``ann`` variant profiled, as ``energy_vs_ann``), None without one."""

    models: tuple[EnergyModel, ...]
    table: EnergyTable
    runs: tuple[RolloutProfile, ...]
    energies: Mapping[tuple[str, str], ModelEnergy]
    reference: RolloutProfile | None

    @property
    def unit(self) -> str:
        """What the energies are per: ``"decision"`` (agents' rollouts) or ``"sample"`` (a user's model)."""
        return getattr(self.runs[0], "unit", "decision") if self.runs else "decision"

    def of(self, run: RolloutProfile | str, model: EnergyModel | str) -> ModelEnergy:
        """The energy of ``run`` (or its name) under ``model`` (or its spec)."""
        name = run if isinstance(run, str) else run.name
        return self.energies[(name, model if isinstance(model, str) else model.spec)]

    def shared_ratio(self, run: RolloutProfile, model: EnergyModel) -> Range | None:
        """``run`` / the reference ANN under ``model`` with each shared constant at one value for both
        nets (``energy.shared``: memory levels and hardware figures at every corner); None as ``ratio``."""
        from spikeprof.profiler.energy.shared import shared_ratio

        ref = self.reference
        if ref is None:
            return None
        if run.name == ref.name:
            return Range.exact(1.0)
        # A built-in chip's figures go into the contexts, where they can be pinned.
        chip = replace(model, hardware=model.hardware or model.info.profile)

        def total(snn_ctx, ann_ctx):
            snn = estimate(model.estimator, run.result, context=snn_ctx).total * (1 / run.decisions)
            ann = estimate(model.estimator, ref.result, context=ann_ctx).total * (1 / ref.decisions)
            return snn, ann

        if self.of(ref, model).total.low <= 0:
            return None
        return shared_ratio(context(run, chip, self.table), context(ref, chip, self.table), total)

    def ratio(self, run: RolloutProfile, model: EnergyModel) -> Range | None:
        """``run`` / the reference ANN under ``model`` (interval arithmetic, ``estimators.ratio``): low =
        run's low / ANN's high, high = run's high / ANN's low; exactly 1 for the reference itself; None
        without a reference or when the ANN's energy has a zero end."""
        if self.reference is None:
            return None
        if run.name == self.reference.name:
            return Range.exact(1.0)
        ann = self.of(self.reference, model).total
        if ann.low <= 0:
            return None
        return self.of(run, model).total.ratio(ann)


def reference_ann(runs: Sequence[RolloutProfile]) -> RolloutProfile | None:
    """The first profiled ``ann`` variant (what ``energy_vs_ann`` divides by)."""
    return next((run for run in runs if run.variant == "ann"), None)


def energy_report(runs: Sequence[RolloutProfile], models: Sequence[EnergyModel],
                  table: EnergyTable) -> EnergyReport:
    """Estimate every run under every model (per decision)."""
    energies = {(run.name, model.spec): model_energy(run, model, table) for run in runs for model in models}
    return EnergyReport(tuple(models), table, tuple(runs), energies, reference_ann(runs))


def notes(energy: ModelEnergy) -> list[str]:
    """What the reader must know about one figure: the estimate's own notes (e.g. a lower bound) and,
    under the event dataflow, which layers fell back to the dense rule (real-valued inputs)."""
    unit = getattr(energy.run, "unit", "decision")
    lines = [line for line in energy.estimate.notes if not line.startswith("lower bound: ")]
    macs = energy.estimate.counts.get("macs_as_synaptic_ops")
    if macs:  # the engine's note counts the whole run; the report speaks per decision / sample
        lines.insert(0, f"lower bound: {macs:,.0f} MACs charged as one synaptic op each (per {unit})")
    if energy.model.dataflow == "event":
        fallback = [layer.name for layer in energy.run.result.layers
                    if layer.traffic.get("event") is not None and layer.traffic["event"].fallback_ops]
        synaptic = [layer.name for layer in energy.run.result.layers if layer.synaptic_ops]
        per = sum(layer.traffic["event"].fallback_ops for layer in energy.run.result.layers
                  if layer.name in fallback) / energy.run.decisions
        if fallback and len(fallback) == len(synaptic):
            lines.append(f"every synaptic layer has real-valued inputs: all fall back to the dense rule "
                         f"({per:g} synaptic ops per {unit}), i.e. the dense-accelerator figure")
        elif fallback:
            lines.append(f"dense fallback (real-valued inputs, {per:g} synaptic ops per {unit}) in layers "
                         + ", ".join(f"'{name}'" for name in fallback))
    return lines
