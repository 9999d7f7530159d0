"""How far a scenario's SNN / ANN energy ratio moves: each constant to its ends, each structural choice
flipped (the rows of a tornado chart).

Constants: every constant both sides of the scenario expose (``shared.constants``: memory levels' pJ
per access, the chip's per-event figures) is set to its low end, then its high end, for both nets at
once, the others at their central values; the bar spans the two ratios. Structural choices: the
scenario with one choice changed at a time (the SNN's platform, the ANN's precision, the SNN's
precision and dataflow on an accelerator, the accelerators' weight reuse, the ANN's buffer), every
alternative evaluated at the central constants; the bar spans the lowest and highest ratio among
the alternatives and the scenario itself. Ratios are per decision, SNN / ANN (x).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from spikeprof.profiler.energy.precision import PRECISIONS
from spikeprof.profiler.energy.reuse import REUSE_POLICIES
from spikeprof.profiler.energy.scenarios import ACCELERATOR, CHIP, PLATFORMS, Net, Scenario, Side
from spikeprof.profiler.energy.shared import constants, pinned

CONSTANT, STRUCTURE = "constant", "structure"
_CHIPS = ("loihi", "loihi-sanafe", "truenorth", "spinnaker2")
_BUFFERS = ("accel45", "accel45-2mib")
_FIELD_WORDS = {"synaptic_op": "synaptic op", "neuron_update": "neuron update",
                "neuron_update_inactive": "inactive neuron update", "spike_routed": "spike routed",
                "spike_hop": "spike hop"}


@dataclass(frozen=True)
class Bar:
    """One row of the tornado: ``name``, ``kind`` (constant or structure), the ratio at each end and
    what that end is (``low_label`` / ``high_label``: a constant's value, an alternative's name)."""

    name: str
    kind: str
    low: float
    high: float
    low_label: str
    high_label: str

    @property
    def span(self) -> float:
        """``high / low`` (how far the ratio moves, as a factor)."""
        return self.high / self.low if self.low > 0 else float("inf")


def _ratio(scenario: Scenario, snn: Net, ann: Net) -> float:
    return snn.energy(scenario.snn).central / ann.energy(scenario.ann).central


def constant_bars(scenario: Scenario, snn: Net, ann: Net) -> list[Bar]:
    """A bar per shared constant: the ratio with it at its low and at its high end in both nets."""
    snn_ctx = scenario.snn.context(snn.num_steps, snn.param_bytes).derive(snn.result)
    ann_ctx = scenario.ann.context(ann.num_steps, ann.param_bytes).derive(ann.result)
    shared = {**constants(ann_ctx), **constants(snn_ctx)}
    bars = []
    for key in sorted(shared):
        ends = []
        for value in (shared[key].low, shared[key].high):
            s = snn.energy(scenario.snn, pinned(snn_ctx, {key: value})).central
            a = ann.energy(scenario.ann, pinned(ann_ctx, {key: value})).central
            ends.append((s / a, value))
        (r0, v0), (r1, v1) = sorted(ends)
        kind, name = key
        label = (f"{name} (pJ per access)" if kind == "level"
                 else f"{scenario.snn.platform.name} {_FIELD_WORDS.get(name, name)} (pJ)")
        bars.append(Bar(label, CONSTANT, r0, r1, f"{v0:.4g}", f"{v1:.4g}"))
    return bars


def alternatives(scenario: Scenario) -> dict[str, list[tuple[str, Scenario]]]:
    """{structural choice: [(alternative's label, the scenario with only that choice changed)]}."""
    snn, ann = scenario.snn, scenario.ann
    found: dict[str, list[tuple[str, Scenario]]] = {}

    def add(choice: str, label: str, new_snn: Side, new_ann: Side) -> None:
        found.setdefault(choice, []).append((label, replace(scenario, snn=new_snn, ann=new_ann)))

    if snn.platform.kind == CHIP:
        for chip in _CHIPS:
            add("the SNN's platform", chip, replace(snn, platform=PLATFORMS[chip]), ann)
        if ann.platform.kind == ACCELERATOR:
            add("the SNN's platform", f"{ann.platform.name} event",
                Side(ann.platform, "event", ann.reuse, ann.precision), ann)
    if ann.platform.kind == ACCELERATOR:
        for name in PRECISIONS:
            add("the ANN's precision", name, snn, replace(ann, precision=PRECISIONS[name]))
        for name in _BUFFERS:
            add("the ANN's buffer", PLATFORMS[name].buffer.name, snn, replace(ann, platform=PLATFORMS[name]))
    if snn.platform.kind == ACCELERATOR:
        for name in PRECISIONS:
            add("the SNN's precision", name, replace(snn, precision=PRECISIONS[name]), ann)
        for flow in ("dense", "event"):
            add("the SNN's dataflow", flow, replace(snn, dataflow=flow), ann)
    if ACCELERATOR in (snn.platform.kind, ann.platform.kind):
        for policy in REUSE_POLICIES:
            def reused(side: Side, policy: str = policy) -> Side:
                return replace(side, reuse=policy) if side.platform.kind == ACCELERATOR else side
            add("the weight reuse", policy, reused(snn), reused(ann))
    return found


def structure_bars(scenario: Scenario, snn: Net, ann: Net) -> list[Bar]:
    """A bar per structural choice: the lowest and highest ratio over its alternatives (central constants)."""
    label = "as in the scenario"
    bars, base = [], (_ratio(scenario, snn, ann), label)
    for choice, options in alternatives(scenario).items():
        ratios = [base, *((_ratio(alt, snn, ann), name) for name, alt in options)]
        # on a tie an alternative names the end rather than the scenario itself
        r0, l0 = min(ratios, key=lambda r: (r[0], r[1] == label))
        r1, l1 = max(ratios, key=lambda r: (r[0], r[1] != label))
        bars.append(Bar(choice, STRUCTURE, r0, r1, l0, l1))
    return bars


def tornado(scenario: Scenario, snn: Net, ann: Net) -> tuple[float, list[Bar]]:
    """(the scenario's central ratio, every bar, widest first)."""
    bars = constant_bars(scenario, snn, ann) + structure_bars(scenario, snn, ann)
    return _ratio(scenario, snn, ann), sorted(bars, key=lambda bar: -bar.span)
