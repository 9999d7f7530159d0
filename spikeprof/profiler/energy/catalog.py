"""What ``spikeprof energy-models`` lists: every table, memory level, constant, hardware profile,
precision, platform and deployment scenario.

Plain data (titles, column names, rows of strings, notes), so the CLI only renders it. The named
estimators (``estimators.ESTIMATORS``) are listed from their registry; which of them a report uses
is the application's choice (``spikeprof profile --energy-model``), not listed here.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

from spikeprof.profiler.energy import constants
from spikeprof.profiler.energy.estimators import ESTIMATORS as REGISTRY
from spikeprof.profiler.energy.hardware import PROFILES, HardwareProfile
from spikeprof.profiler.energy.memory import LEVELS
from spikeprof.profiler.energy.precision import PRECISIONS
from spikeprof.profiler.energy.ranges import Range
from spikeprof.profiler.energy.reuse import DEFAULT_REUSE, REUSE_NOTES
from spikeprof.profiler.energy.scenarios import PLATFORMS, SCENARIOS
from spikeprof.profiler.energy.tables import DEFAULT_TABLE, TABLES


@dataclass(frozen=True)
class Section:
    """One listed table: ``title``, ``columns``, ``rows`` (strings), ``notes`` (lines printed below)."""

    title: str
    columns: tuple[str, ...]
    rows: list[tuple[str, ...]]
    notes: list[str] = field(default_factory=list)


def fmt(value: float) -> str:
    """A pJ figure, 6 significant digits, no exponent below 1e6 (``26000``, ``13.9143``)."""
    return format(value, ".6g")


def fmt_span(value: Range | None) -> tuple[str, str]:
    """``(central, "low - high")``; ``("-", "-")`` for no figure."""
    if value is None:
        return "-", "-"
    return fmt(value.central), f"{fmt(value.low)} - {fmt(value.high)}"


def tables_section() -> Section:
    rows = [(name + (" (default)" if name == DEFAULT_TABLE else ""), fmt(t.e_add), fmt(t.e_mult),
             fmt(t.e_mac), fmt(t.e_ac)) for name, t in TABLES.items()]
    return Section("Energy tables, pJ per operation (compute only)", ("table", "add", "mult", "MAC", "AC"),
                   rows, [f"source: {constants.HOROWITZ}; single published figures (no range)"])


def memory_section() -> Section:
    rows = []
    for level in LEVELS:
        capacity = "unbounded" if level.capacity_bytes is None else str(level.capacity_bytes)
        rows.append((level.name, capacity, *fmt_span(level.word_energy), fmt(level.byte_energy.central)))
    notes = [f"{level.name}: {level.note}" for level in LEVELS]
    notes += [f"source: {source}" for source in dict.fromkeys(level.source for level in LEVELS)]
    notes.append("placement: each datum in the smallest level that holds it; "
                 "charged per byte = word energy / 8")
    return Section("Memory levels, pJ per 64-bit access",
                   ("level", "capacity (bytes)", "central", "low - high", "pJ per byte"), rows, notes)


def constants_section() -> Section:
    rows = [(c.name, *fmt_span(c.range), c.unit) for c in constants.OTHER.values()]
    notes = [f"{c.name}: {c.note}; source: {c.source}" for c in constants.OTHER.values()]
    return Section("Other constants", ("constant", "central", "low - high", "unit"), rows, notes)


_LABELS = {"synaptic_op": "synaptic op", "neuron_update": "neuron update (active / only figure)",
           "neuron_update_inactive": "neuron update (inactive)", "spike_routed": "spike routed (core/tile)",
           "spike_hop": "spike per hop"}


def profile_section(profile: HardwareProfile, title: str = "Hardware profile") -> Section:
    rows = []
    for name, value in profile.constants().items():
        if name == "neuron_update_inactive" and value is None and profile.neuron_update is not None:
            rows.append((_LABELS[name], "as active", ""))  # one figure for every update
        else:
            rows.append((_LABELS[name], *fmt_span(value)))
    notes = [f"source: {profile.source}",
             f"includes: {profile.includes or '(not stated)'}",
             f"excludes: {profile.excludes or '(not stated)'}",
             f"ranges: {profile.ranges_note or '(not stated)'}"]
    if any(row[1] == "-" for row in rows):
        notes.append("-: no separate figure in the source (charged 0)")
    columns = ("quantity", "central", "low - high")
    return Section(f"{title} {profile.name}, pJ per event", columns, rows, notes)


def estimators_section() -> Section:
    rows = [(info.name, info.includes, info.excludes) for info in REGISTRY.values()]
    notes = [f"{info.name}: source: {info.sources}" for info in REGISTRY.values()]
    notes.append("memory: per dataflow (dense | event); hardware: also any user profile; all in pJ as ranges")
    notes.append("paper:global: another name of paper (the global density); paper:worst: the worst layer's")
    fifo = constants.LEMAIRE_FIFO.central
    notes.append("lemaire, lemaire-exact: 32-bit words x pJ/byte of the array that holds them: "
                 "SpikingJelly's interpolation of the lemaire sram points in its size (central), the hull "
                 f"with qualia's formula (low - high); spike events read / written at a {fifo:g}-word FIFO "
                 "(SpikingJelly's default, after the paper's experiments)")
    columns = ("estimator", "includes", "excludes")
    return Section("Named estimators (pJ)", columns, rows, notes)


def reuse_section() -> Section:
    """The weight-reuse policies of the memory-traffic pricing (``reuse``)."""
    rows = [(name + (" (default)" if name == DEFAULT_REUSE else ""), note)
            for name, note in REUSE_NOTES.items()]
    notes = ["memory:dense / memory:event take one after an @: memory:event@step, memory:dense@stationary "
             "(none: call); the event rule's weight reads per AC are kept under call and step, dropped "
             "under stationary (a product's other operand, an activation, is read per AC under every one)",
             "lemaire, lemaire-exact: SpikingJelly's model, a weight read per use from the layer's own array "
             "(no policy); hardware:*: weights on chip, i.e. stationary",
             "memory:event: each random event access (a read per AC, an accumulator read or write, a routed "
             "spike) costs one 64-bit word of the level it hits; accumulators placed by one time step's "
             "outputs"]
    return Section("Weight reuse (memory estimators)", ("policy", "weights read"), rows, notes)


def precision_section() -> Section:
    """The precisions of deployment scenarios (``precision``)."""
    rows = [(p.name, str(p.weight_bits), str(p.activation_bits), str(p.membrane_bits), fmt(p.table.e_add),
             fmt(p.table.e_mult), fmt(p.table.e_mac)) for p in PRECISIONS.values()]
    notes = [f"{p.name}: {p.note}" for p in PRECISIONS.values()]
    notes.append("streams and placement scale by bits / 32 (the profile records float32 bytes); a random "
                 "event access stays one 64-bit word; routed spikes are addresses (not scaled); chips: their "
                 "own formats")
    return Section("Precisions (deployment scenarios)", ("precision", "weight bits", "activation bits",
                   "membrane bits", "add pJ", "mult pJ", "MAC pJ"), rows, notes)


def platforms_section() -> Section:
    rows = [(p.name, p.kind, p.estimator, p.description) for p in PLATFORMS.values()]
    notes = [f"{p.name}: {' / '.join(f'{lv.name}' for lv in p.levels)}, " +
             (f"buffer {p.buffer.name}: {p.buffer.note}" if p.buffer is not None else "")
             for p in PLATFORMS.values() if p.kind == "accelerator"]
    return Section("Platforms (deployment scenarios)", ("platform", "kind", "estimator", "what"), rows, notes)


def scenarios_section() -> Section:
    rows = [(s.name, s.kind, s.snn.describe(), s.ann.describe(), s.note) for s in SCENARIOS.values()]
    notes = ["spikeprof profile --deployment NAME[,NAME] or FILE.json (default: all of these; none: no "
             "scenario); verdict.csv has a row per spiking model and scenario, sensitivity.png varies the "
             "first deployment scenario",
             'FILE.json: {"name": .., "snn": {"platform": "loihi"}, "ann": {"platform": "accel45-2mib", '
             '"dataflow": "dense", "precision": "int8", "reuse": "call", "buffer_kib": 4096}, "note": ..}; '
             'a side may be {"hardware": "CHIP.json"} (a user hardware profile); static power, off by '
             'default: "static_mw" and "step_us" on a side (static_mw x step_us x T x 1000 pJ per decision)']
    return Section("Deployment scenarios", ("scenario", "kind", "SNN on", "ANN on", "note"), rows, notes)


def catalog(user_profiles: Iterable[HardwareProfile] = ()) -> list[Section]:
    """Every section, built-ins first, then ``user_profiles``, then the estimators and the weight reuse
    policies."""
    sections = [tables_section(), memory_section(), constants_section()]
    sections += [profile_section(profile) for profile in PROFILES.values()]
    sections += [profile_section(profile, "User profile") for profile in user_profiles]
    sections.append(estimators_section())
    sections.append(reuse_section())
    sections += [precision_section(), platforms_section(), scenarios_section()]
    return sections
