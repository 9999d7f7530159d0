"""Deployment scenarios: where the spiking net runs, where the ANN runs, and how each is priced.

An estimator prices both nets by one rule; a verdict an expert accepts pairs each net with the
platform it would be deployed on. A ``Scenario`` is two ``Side``\\ s (the SNN's and the ANN's), each
a ``Platform`` with the structural choices that decide a verdict: the dataflow (an accelerator's
``dense`` or ``event`` rule), the weight-reuse policy (``reuse``) and the precision (``precision``).
Structural choices are never folded into a range: each combination is its own scenario, and the
ratio's range comes from the constants both sides share (``shared``: one value for both nets).

Platforms (``PLATFORMS``):

================  ===============================================================================
platform          what it prices (estimator) and where the weights live
================  ===============================================================================
accel45           45 nm accelerator (``memory``): SRAM 8 KiB / 32 KiB / 1 MiB, DRAM beyond
accel45-2mib      the same with a 2 MiB global buffer instead of the 1 MiB one (DRAM beyond)
loihi             Loihi, Davies et al. 2018's pre-silicon per-event figures (``hardware:loihi``)
loihi-sanafe      Loihi, SANA-FE's silicon-fitted costs (``hardware:loihi-sanafe``)
truenorth         TrueNorth, Merolla et al. 2014 (``hardware:truenorth``)
spinnaker2        SpiNNaker 2 prototype, Hoeppner et al. 2019 (``hardware:spinnaker2``)
paper             the seed paper's appendix formula (``paper``); ``paper:worst`` its worked example
compute45         45 nm compute only (``compute``): no memory at all
================  ===============================================================================

Built-in scenarios (``SCENARIOS``; ``kind``): each chip against the ANN on the 45 nm accelerator
with a 2 MiB buffer, int8 (bit-matched: the chips' synapses are 8-bit or narrower) and fp32 (the ANN
as trained), and Loihi against the fp32 ANN on a 1 MiB buffer (weights beyond it in DRAM); both nets
on the 2 MiB accelerator (the SNN under the event dataflow, fp32 and int8; both dense); the paper's
formula (global and worst-layer density); and the "same chip" view (the ANN's MACs charged as Loihi
synaptic ops: kept for comparison with the literature, not a deployment).
A user scenario is a JSON file (``load_scenario``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from spikeprof.errors import SpikeprofError, check_choice
from spikeprof.files import read_json
from spikeprof.profiler.energy import constants
from spikeprof.profiler.energy.estimators import Estimate, estimate, get_estimator
from spikeprof.profiler.energy.hardware import PROFILES, HardwareProfile, load_profile
from spikeprof.profiler.energy.memory import LEVELS, MemoryLevel
from spikeprof.profiler.energy.models import Context
from spikeprof.profiler.energy.precision import DEFAULT_PRECISION, PRECISIONS, Precision, get_precision
from spikeprof.profiler.energy.ranges import Range
from spikeprof.profiler.energy.reuse import DEFAULT_REUSE, REUSE_POLICIES
from spikeprof.profiler.energy.shared import shared_ratio
from spikeprof.profiler.result import DATAFLOWS, ProfileResult

ACCELERATOR, CHIP, FORMULA = "accelerator", "chip", "formula"
DEPLOYMENT, SAME_CHIP = "deployment", "same chip"
MAX_STATIC = 1e9  # mW or µs: far above any chip, small enough that their product stays finite
MAX_BUFFER_KIB = 1 << 30  # 1 TiB: far above any on-chip buffer, small enough to stay an exact int


@dataclass(frozen=True)
class Platform:
    """A place a net runs: ``kind`` (accelerator, chip, formula), the registry ``estimator`` that prices
    it, its memory ``levels`` (accelerators: where each datum lives) or its chip ``hardware`` figures."""

    name: str
    kind: str
    estimator: str
    description: str
    levels: tuple[MemoryLevel, ...] = LEVELS
    hardware: HardwareProfile | None = None

    @property
    def buffer(self) -> MemoryLevel | None:
        """The largest on-chip level of an accelerator (None: not an accelerator)."""
        on_chip = [level for level in self.levels if level.capacity_bytes is not None]
        return on_chip[-1] if self.kind == ACCELERATOR and on_chip else None


def _buffer_levels(capacity_bytes: int) -> tuple[MemoryLevel, ...]:
    """The accelerator's levels with its last SRAM replaced by a global buffer of ``capacity_bytes``."""
    if capacity_bytes <= LEVELS[1].capacity_bytes:
        raise SpikeprofError(f"an accelerator buffer must exceed {LEVELS[1].capacity_bytes // 1024} KiB, "
                             f"got {capacity_bytes // 1024} KiB")
    if capacity_bytes == LEVELS[2].capacity_bytes:
        return LEVELS
    c = constants.sram_buffer(capacity_bytes) if capacity_bytes > LEVELS[2].capacity_bytes else None
    if c is None:  # between 32 KiB and 1 MiB: qualia's formula, the 1 MiB figure as the high end
        qualia = constants.qualia_sram_access_pj(capacity_bytes)
        word = Range(qualia, qualia, max(qualia, constants.SRAM_1MIB.central))
        c = constants.Constant(f"sram {capacity_bytes // 1024} KiB", word, "pJ per 64-bit access",
                               constants.QUALIA, "qualia's formula; high: the 1 MiB figure")
    level = MemoryLevel(c.name, capacity_bytes, c.range, c.source, c.note)
    return (LEVELS[0], LEVELS[1], level, LEVELS[3])


def accelerator(name: str, buffer_bytes: int) -> Platform:
    """A 45 nm accelerator with a global buffer of ``buffer_bytes`` (SRAM 8 / 32 KiB below, DRAM beyond)."""
    levels = _buffer_levels(buffer_bytes)
    return Platform(name, ACCELERATOR, "memory",
                    f"45 nm accelerator, {levels[2].name} buffer, DRAM beyond", levels)


def _chip(name: str) -> Platform:
    profile = PROFILES[name]
    return Platform(name, CHIP, f"hardware:{name}", f"{name} (per-event figures: {profile.source})",
                    hardware=profile)


PLATFORMS: dict[str, Platform] = {
    "accel45": accelerator("accel45", LEVELS[2].capacity_bytes),
    "accel45-2mib": accelerator("accel45-2mib", 2 * 1024 * constants.KIB),
    **{name: _chip(name) for name in ("loihi", "loihi-sanafe", "truenorth", "spinnaker2")},
    "paper": Platform("paper", FORMULA, "paper", "the seed paper's formula (global spike density)"),
    "paper:worst": Platform("paper:worst", FORMULA, "paper:worst",
                            "the seed paper's formula at the densest neuron layer"),
    "compute45": Platform("compute45", FORMULA, "compute", "45 nm compute only (no memory)"),
}


@dataclass(frozen=True)
class Side:
    """One net's deployment: ``platform``, its ``dataflow`` (accelerators: dense or event), the weight
    ``reuse`` policy (accelerators) and the ``precision`` (accelerators and formulas; a chip has its own
    fixed formats, so its side's precision is the chip's and is not applied).

    Static power, off by default (no built-in platform has a sourced figure): ``static_mw`` (mW while
    the net runs) x ``step_us`` (µs per time step) x T time steps per decision, its own component:
    ``static_mw x step_us x T x 1e3`` pJ per decision (1 mW x 1 µs = 1000 pJ).
    """

    platform: Platform
    dataflow: str | None = None
    reuse: str = DEFAULT_REUSE
    precision: Precision = PRECISIONS[DEFAULT_PRECISION]
    static_mw: float | None = None
    step_us: float | None = None

    def __post_init__(self) -> None:
        if (self.static_mw is None) != (self.step_us is None):
            raise SpikeprofError("static power needs both static_mw and step_us (or neither)")
        if self.platform.kind == ACCELERATOR:
            check_choice("dataflow", self.dataflow or "", DATAFLOWS)
        check_choice("weight reuse policy", self.reuse, REUSE_POLICIES)

    @property
    def precision_name(self) -> str:
        """The precision as reported: ``chip`` for a chip (its own formats)."""
        return "chip" if self.platform.kind == CHIP else self.precision.name

    def describe(self) -> str:
        """The side in words, e.g. ``accel45-2mib (dense, int8, weights once per call)``."""
        p = self.platform
        static = f", static {self.static_mw:g} mW x {self.step_us:g} µs per step" if self.static_mw else ""
        if p.kind == ACCELERATOR:
            return f"{p.name} ({self.dataflow}, {self.precision.name}, weights read per {self.reuse}{static})"
        if p.kind == CHIP:
            return f"{p.name} ({static.removeprefix(', ')})" if static else p.name
        return f"{p.name} ({self.precision.name}{static})"

    def context(self, num_steps: int, param_bytes: Mapping[str, int] | None) -> Context:
        """The estimator context of this side for a net of ``num_steps`` time steps."""
        p = self.platform
        accel = p.kind == ACCELERATOR
        return Context(self.precision.table, num_steps, self.dataflow if accel else None, p.hardware,
                       param_bytes, levels=p.levels, reuse=self.reuse,
                       precision=self.precision if accel else None)

    def energy(self, result: ProfileResult, num_steps: int, param_bytes: Mapping[str, int] | None,
               context: Context | None = None) -> Estimate:
        """The net of ``result`` on this side: totals over the run, pJ (``Estimate.per`` for per decision)."""
        ctx = context if context is not None else self.context(num_steps, param_bytes)
        return estimate(_estimator(self.platform), result, context=ctx)


def _estimator(platform: Platform) -> str:
    return "hardware" if platform.kind == CHIP else platform.estimator


@dataclass(frozen=True)
class Scenario:
    """A named pairing: the spiking net on ``snn``, the ANN on ``ann``; ``kind`` (deployment, same chip,
    formula) and a ``note`` (why this pairing)."""

    name: str
    snn: Side
    ann: Side
    kind: str = DEPLOYMENT
    note: str = ""

    @property
    def precision(self) -> str:
        """``int8`` when both sides share it, else ``SNN/ANN`` (``chip/int8``)."""
        a, b = self.snn.precision_name, self.ann.precision_name
        return a if a == b else f"{a}/{b}"

    @property
    def weight_reuse(self) -> str:
        """The accelerator sides' reuse policies (empty: no accelerator)."""
        found = [s.reuse for s in (self.snn, self.ann) if s.platform.kind == ACCELERATOR]
        return "/".join(dict.fromkeys(found))


def _side(platform: str, dataflow: str | None = None, precision: str = DEFAULT_PRECISION,
          reuse: str = DEFAULT_REUSE) -> Side:
    return Side(PLATFORMS[platform], dataflow, reuse, PRECISIONS[precision])


def _builtins() -> dict[str, Scenario]:
    found: list[Scenario] = []
    bit_matched = "bit-matched: the chip's synapses are 8-bit or narrower, the ANN int8"
    as_trained = "the ANN as trained (fp32), not bit-matched"
    for chip in ("loihi", "loihi-sanafe", "truenorth", "spinnaker2"):
        for precision, note in (("int8", bit_matched), ("fp32", as_trained)):
            if chip == "loihi-sanafe" and precision == "fp32":
                continue
            found.append(Scenario(f"{chip}/accel-{precision}", _side(chip),
                                  _side("accel45-2mib", "dense", precision), DEPLOYMENT, note))
            if chip == "loihi" and precision == "fp32":  # the one storage assumption, flipped
                found.append(Scenario("loihi/accel-1mib-fp32", _side(chip), _side("accel45", "dense", "fp32"),
                                      DEPLOYMENT, "the ANN as trained on a 1 MiB buffer: weights above 1 MiB "
                                      "read from DRAM"))
    for precision in ("fp32", "int8"):
        found.append(Scenario(f"accel-event/accel-dense-{precision}",
                              _side("accel45-2mib", "event", precision),
                              _side("accel45-2mib", "dense", precision), DEPLOYMENT,
                              "both on the 45 nm accelerator: the SNN under the event dataflow"))
    found.append(Scenario("accel-dense-fp32", _side("accel45-2mib", "dense"), _side("accel45-2mib", "dense"),
                          DEPLOYMENT, "both dense on the 45 nm accelerator (no event skipping)"))
    found.append(Scenario("paper", _side("paper"), _side("paper"), FORMULA,
                          "the seed paper's appendix: E_AC x T x global density vs E_MAC per FLOP"))
    found.append(Scenario("paper:worst", _side("paper:worst"), _side("paper"), FORMULA,
                          "the paper's worked example: the densest layer's density"))
    found.append(Scenario("same-chip:loihi", _side("loihi"), _side("loihi"), SAME_CHIP,
                          "the ANN's MACs charged as Loihi synaptic ops: not a deployment"))
    return {s.name: s for s in found}


SCENARIOS: dict[str, Scenario] = _builtins()


def get_scenario(name: str) -> Scenario:
    """A built-in scenario by name, or a user scenario from ``NAME.json`` (``load_scenario``)."""
    if name.endswith(".json"):
        return load_scenario(name)
    if name not in SCENARIOS:
        valid = ", ".join(SCENARIOS)
        raise SpikeprofError(f"unknown deployment scenario {name!r}; valid choices: {valid} or FILE.json")
    return SCENARIOS[name]


_SIDE_KEYS = ("platform", "dataflow", "precision", "reuse", "buffer_kib", "hardware", "static_mw", "step_us")
_SCENARIO_KEYS = ("name", "snn", "ann", "kind", "note")


def load_scenario(path: str | Path) -> Scenario:
    """A user scenario from a JSON object: ``{"name": .., "snn": SIDE, "ann": SIDE, "note": ..}``.

    A SIDE is ``{"platform": NAME}`` (optionally ``"static_mw"`` and ``"step_us"``, both positive
    numbers: static power x time per step, see ``Side``) with, for an accelerator, ``"dataflow"``
    (dense / event, required), ``"precision"`` (fp32, fp16, int8, int4; default fp32), ``"reuse"``
    (call, step, stationary; default call) and ``"buffer_kib"`` (the global buffer in KiB, a positive
    integer: replaces the platform's); or ``{"hardware": "CHIP.json"}`` for a user chip profile
    (``hardware.load_profile``). Every problem (unreadable, not JSON, a missing, unknown, non-numeric,
    negative or unknown-named field) is a one-line SpikeprofError naming the field and the file.
    ``name`` defaults to the file's stem and must not be a
    built-in scenario's.
    """
    path = Path(path)
    data = read_json(path, "deployment scenario")
    what = f"deployment scenario {path}"
    if not isinstance(data, dict):
        raise SpikeprofError(f"{what} must be a JSON object with fields snn and ann")
    _check_keys(data, _SCENARIO_KEYS, what)
    for key in ("snn", "ann"):
        if key not in data:
            raise SpikeprofError(f"{what} lacks field {key}")
    name = data.get("name", path.stem)
    note = data.get("note", "")
    for key, value in (("name", name), ("note", note)):
        if not isinstance(value, str) or (key == "name" and not value.strip()):
            kind = "non-empty string" if key == "name" else "string"
            raise SpikeprofError(f"{what}: field {key} must be a {kind}")
    if name in SCENARIOS:
        raise SpikeprofError(f"{what} is named {name!r} like a built-in scenario; set field name to another")
    kind = data.get("kind", DEPLOYMENT)
    check_choice(f"kind in {what}", kind if isinstance(kind, str) else repr(kind),
                 (DEPLOYMENT, SAME_CHIP, FORMULA))
    try:
        snn = _load_side(data["snn"], path, "snn")
        ann = _load_side(data["ann"], path, "ann")
    except SpikeprofError as exc:
        raise SpikeprofError(f"{what}: {exc}") from None
    return Scenario(name, snn, ann, kind, note)


def _check_keys(data: dict, valid: tuple[str, ...], what: str) -> None:
    unknown = sorted(set(data) - set(valid))
    if unknown:
        raise SpikeprofError(f"{what}: unknown field {', '.join(unknown)}; valid: {', '.join(valid)}")


def _static(data: dict, key: str) -> dict[str, float]:
    """The side's static power fields, checked: both or neither, positive finite numbers."""
    given = {name: data[name] for name in ("static_mw", "step_us") if name in data}
    if len(given) == 1:
        raise SpikeprofError(f"field {key}: static power needs both static_mw and step_us")
    for name, value in given.items():
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not number or not math.isfinite(value) or value <= 0 or value > MAX_STATIC:
            raise SpikeprofError(f"field {key}.{name} must be a positive number (at most {MAX_STATIC:g}), "
                                 f"got {value!r}")
    return {name: float(value) for name, value in given.items()}


def _load_side(data: object, path: Path, key: str) -> Side:
    if not isinstance(data, dict):
        raise SpikeprofError(f"field {key} must be an object such as {{\"platform\": \"loihi\"}}")
    _check_keys(data, _SIDE_KEYS, f"field {key}")
    static = _static(data, key)
    if "hardware" in data:
        if "platform" in data:
            raise SpikeprofError(f"field {key}: give platform or hardware, not both")
        chip = data["hardware"]
        if not isinstance(chip, str) or not chip.endswith(".json"):
            raise SpikeprofError(f"field {key}.hardware must be a CHIP.json path, got {chip!r}")
        chip_path = Path(chip) if Path(chip).is_absolute() else path.parent / chip
        profile = load_profile(chip_path)
        platform = Platform(profile.name, CHIP, "hardware", f"{profile.name} ({profile.source})",
                            hardware=profile)
        return Side(platform, **static)
    if "platform" not in data:
        raise SpikeprofError(f"field {key} lacks platform (one of {', '.join(PLATFORMS)}) or hardware")
    name = data["platform"]
    platform = PLATFORMS.get(name) if isinstance(name, str) else None
    if platform is None:
        valid = ", ".join(PLATFORMS)
        raise SpikeprofError(f"field {key}.platform: unknown platform {name!r}; valid: {valid}")
    if platform.kind != ACCELERATOR:
        extra = sorted(set(data) & {"dataflow", "reuse", "buffer_kib"})
        if extra:
            raise SpikeprofError(f"field {key}: {', '.join(extra)} applies to an accelerator, not {name}")
    if "buffer_kib" in data:
        kib = data["buffer_kib"]
        if isinstance(kib, bool) or not isinstance(kib, int) or not 0 < kib <= MAX_BUFFER_KIB:
            raise SpikeprofError(f"field {key}.buffer_kib must be a positive integer of KiB (at most "
                                 f"{MAX_BUFFER_KIB}), got {kib!r}")
        platform = accelerator(f"accel45-{kib}kib", kib * 1024)
    precision = data.get("precision", DEFAULT_PRECISION)
    reuse = data.get("reuse", DEFAULT_REUSE)
    dataflow = data.get("dataflow")
    for field, value in (("precision", precision), ("reuse", reuse), ("dataflow", dataflow)):
        if value is not None and not isinstance(value, str):
            raise SpikeprofError(f"field {key}.{field} must be a name, got {value!r}")
    if platform.kind == ACCELERATOR and dataflow is None:
        raise SpikeprofError(f"field {key} lacks dataflow (dense or event) for accelerator {name}")
    try:
        return Side(platform, dataflow, reuse, get_precision(precision), **static)
    except SpikeprofError as exc:
        raise SpikeprofError(f"field {key}: {exc}") from None


@dataclass(frozen=True)
class Net:
    """One profiled net as a scenario needs it: the counts, T, decisions (what energies are per) and
    its parameter bytes per layer (where its weights live)."""

    result: ProfileResult
    num_steps: int
    decisions: int
    param_bytes: Mapping[str, int] | None = None

    def energy(self, side: Side, context: Context | None = None) -> Range:
        """Total energy on ``side``, pJ per decision (with the side's static power, if it has one)."""
        est = side.energy(self.result, self.num_steps, self.param_bytes, context)
        total = est.total * (1 / self.decisions)
        return total + self.static_energy(side) if side.static_mw is not None else total

    def static_energy(self, side: Side) -> float:
        """``side``'s static power over one decision's T time steps, pJ (0 without a figure)."""
        if side.static_mw is None or side.step_us is None:
            return 0.0
        return side.static_mw * side.step_us * self.num_steps * 1e3


def scenario_ratio(scenario: Scenario, snn: Net, ann: Net) -> tuple[Range, Range, Range, Range]:
    """``(snn energy, ann energy, shared-constant ratio, independent ratio)`` under ``scenario``: energies
    pJ per decision; the shared ratio pins each constant both sides use to one value (``shared``)."""
    e_snn, e_ann = snn.energy(scenario.snn), ann.energy(scenario.ann)
    if e_ann.low <= 0:
        raise SpikeprofError(f"scenario {scenario.name}: the ANN's energy has a zero end; no ratio")

    def total(snn_ctx: Context, ann_ctx: Context) -> tuple[Range, Range]:
        return snn.energy(scenario.snn, snn_ctx), ann.energy(scenario.ann, ann_ctx)

    snn_ctx = scenario.snn.context(snn.num_steps, snn.param_bytes).derive(snn.result)
    ann_ctx = scenario.ann.context(ann.num_steps, ann.param_bytes).derive(ann.result)
    shared = shared_ratio(snn_ctx, ann_ctx, total)
    return e_snn, e_ann, shared, e_snn.ratio(e_ann)


def estimator_name(side: Side) -> str:
    """The registry estimator that prices ``side`` (checked to exist)."""
    return get_estimator(_estimator(side.platform)).name


def select_scenarios(values: list[str] | tuple[str, ...] | None) -> tuple[Scenario, ...]:
    """The scenarios of ``--deployment`` values (each a name, FILE.json or a comma list; none given: every
    built-in; ``none``: no scenario). Duplicates are dropped (first kept); an empty name is an error."""
    texts = [part.strip() for value in (values or ()) for part in value.split(",")]
    if not texts:
        return tuple(SCENARIOS.values())
    if texts == ["none"]:
        return ()
    chosen: dict[str, Scenario] = {}
    for text in texts:
        if not text:
            raise SpikeprofError("empty scenario name in --deployment (e.g. 'paper,,loihi/accel-int8')")
        scenario = get_scenario(text)
        chosen.setdefault(scenario.name, scenario)
    return tuple(chosen.values())
