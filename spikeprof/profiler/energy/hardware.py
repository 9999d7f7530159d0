"""Per-event hardware profiles of spiking chips, pJ per event, and the linear model on top.

Built-ins (every figure from the source named in its profile; ranges explained in ``ranges_note``):

=============  =========  ===========================  ==================  ==========
profile        synop      neuron update                spike routed        per hop
=============  =========  ===========================  ==================  ==========
loihi          23.6 min   81 active / 52 inactive      1.7 (within tile)   ~3.5
loihi-sanafe   35.5       72.8 active / 51.2 inactive  76.8 (outgoing)     -
truenorth      26         (included in the synop)      (included)          (included)
spinnaker2     ~450       ~2190                        -                   -
spinnaker1     13300      26000                        -                   -
=============  =========  ===========================  ==================  ==========

A field that is ``None`` has no separate figure in the source: ``profile_energy`` charges it 0
(``neuron_update_inactive``: None means the one ``neuron_update`` figure applies to every update), and
the profile's ``includes`` / ``excludes`` say whether that is because the figure already contains
it (TrueNorth) or because it is not modelled (SpiNNaker). A user profile is a JSON file with the
same fields (``load_profile``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from spikeprof.errors import SpikeprofError
from spikeprof.files import read_json
from spikeprof.profiler.energy.ranges import Range, as_range, non_negative
from spikeprof.profiler.energy.tables import MAX_PJ

# Assumption, not a published figure: the high end of a value its source states only as a minimum
# (Loihi's 23.6 pJ synop). 2x the minimum, chosen so the range shows the figure is a floor; give a
# user profile with your own bound if you have a measured one.
MINIMUM_HIGH_FACTOR = 2.0
RANGE_FIELDS = ("synaptic_op", "neuron_update", "neuron_update_inactive", "spike_routed", "spike_hop")
TEXT_FIELDS = ("name", "source", "includes", "excludes", "ranges_note")
REQUIRED = ("source", "synaptic_op", "neuron_update", "spike_routed")  # present; the last two may be null


@dataclass(frozen=True)
class HardwareProfile:
    """A chip's energy per event, each a Range in pJ.

    ``synaptic_op``: per synaptic operation (one spike delivered over one synapse).
    ``neuron_update``: per neuron update (the active one where the source splits active / inactive,
    else the one figure for every update). ``neuron_update_inactive``: per update of a neuron that
    receives no input (None: ``neuron_update`` applies). ``spike_routed``: per spike sent within a
    core / tile. ``spike_hop``: per spike per router hop between cores / tiles. None: no separate
    figure (charged 0; see ``includes`` / ``excludes``).
    """

    name: str
    source: str
    synaptic_op: Range
    neuron_update: Range | None
    neuron_update_inactive: Range | None
    spike_routed: Range | None
    spike_hop: Range | None
    includes: str = ""
    excludes: str = ""
    ranges_note: str = ""

    def constants(self) -> dict[str, Range | None]:
        """The per-event Ranges by field name (pJ per event)."""
        return {name: getattr(self, name) for name in RANGE_FIELDS}


DAVIES = ('Davies et al., "Loihi: a neuromorphic manycore processor with on-chip learning", '
          "IEEE Micro 38(1), 2018, Table 2 (pre-silicon figures)")
MEROLLA = ('Merolla et al., "A million spiking-neuron integrated circuit with a scalable communication '
           'network and interface", Science 345(6197), 2014')
NOT_ESTABLISHED = "spike routing (no figure); whether the figures include static power: not established here"
SANAFE = ("Boyle et al., SANA-FE: simulating advanced neuromorphic architectures for fast exploration "
          "(SLAM-Lab/SANA-FE, arch/loihi.yaml: costs fitted to Loihi silicon measurements)")
HOEPPNER = "Hoeppner et al. 2019, arXiv 1903.08941 (SpiNNaker 2 prototype chip)"

PROFILES: dict[str, HardwareProfile] = {
    "loihi": HardwareProfile(
        "loihi", DAVIES,
        synaptic_op=Range(23.6, 23.6, 23.6 * MINIMUM_HIGH_FACTOR),
        neuron_update=Range.exact(81.0), neuron_update_inactive=Range.exact(52.0),
        spike_routed=Range.exact(1.7), spike_hop=Range.exact(3.5),
        includes="the table's per-operation core energies: synaptic op, neuron update, spike in a tile, hop",
        excludes=("static / leakage power (the table gives per-operation energies), off-chip I/O, host, "
                  "on-chip learning (120 pJ per synaptic learning update, same table); pre-silicon, "
                  "not measured on the chip"),
        ranges_note=(f"synop 23.6 pJ is the published minimum: central = low = 23.6, high = "
                     f"{MINIMUM_HIGH_FACTOR:g} x 23.6 (an assumption, not published); the others single "
                     "figures (hop ~3.5 pJ approximate)"),
    ),
    "loihi-sanafe": HardwareProfile(
        "loihi-sanafe", SANAFE,
        synaptic_op=Range.exact(35.5), neuron_update=Range.exact(72.8),
        neuron_update_inactive=Range.exact(51.2),
        spike_routed=Range.exact(76.8), spike_hop=None,
        includes=("SANA-FE's fitted Loihi costs: synaptic op, neuron update (active / inactive), energy per "
                  "outgoing spike (message generation and routing as fitted)"),
        excludes="static / leakage power, off-chip I/O, host; hops charged inside the per-spike figure",
        ranges_note="single fitted figures: low = central = high (Davies' pre-silicon table: profile loihi)",
    ),
    "truenorth": HardwareProfile(
        "truenorth", MEROLLA,
        synaptic_op=Range.exact(26.0),
        neuron_update=None, neuron_update_inactive=None, spike_routed=None, spike_hop=None,
        includes="the whole chip at its measured operating point, static power included, per synaptic event",
        excludes=("a separate neuron-update or routing cost (inside the 26 pJ); other operating points "
                  "(at lower activity the static share per event grows)"),
        ranges_note="single measured figure: low = central = high",
    ),
    "spinnaker2": HardwareProfile(
        "spinnaker2", HOEPPNER,
        synaptic_op=Range.exact(450.0), neuron_update=Range.exact(2190.0),
        neuron_update_inactive=None, spike_routed=None, spike_hop=None,
        includes="per synaptic op and per neuron update on the prototype's processing elements",
        excludes=NOT_ESTABLISHED,
        ranges_note="approximate (~) single figures: low = central = high (no spread published)",
    ),
    "spinnaker1": HardwareProfile(
        "spinnaker1", f"SpiNNaker 1 figures as given with {HOEPPNER} (primary measurement not cited here)",
        synaptic_op=Range.exact(13300.0), neuron_update=Range.exact(26000.0),
        neuron_update_inactive=None, spike_routed=None, spike_hop=None,
        includes="per synaptic op and per neuron update",
        excludes=NOT_ESTABLISHED,
        ranges_note="single figures: low = central = high",
    ),
}


def get_profile(name: str) -> HardwareProfile:
    """A built-in profile by name (``loihi``, ``truenorth``, ``spinnaker2``, ``spinnaker1``)."""
    if name not in PROFILES:
        raise SpikeprofError(f"unknown hardware profile {name!r}; valid choices: {', '.join(PROFILES)}")
    return PROFILES[name]


def load_profile(path: str | Path) -> HardwareProfile:
    """A user profile from a JSON object with the fields of ``HardwareProfile``.

    Each energy is a number (exact, pJ) or ``{"low": .., "central": .., "high": ..}``; ``null`` for
    "no separate figure". Required: ``source``, ``synaptic_op`` (not null), ``neuron_update``,
    ``spike_routed``; ``name`` defaults to the file's stem. Any problem (unreadable, not JSON, a
    missing, unknown, non-numeric or negative field) is a one-line SpikeprofError naming the field
    and the file. So is a value above ``tables.MAX_PJ`` (1e12 pJ: times a realistic event count it
    would overflow), a ``synaptic_op`` whose low is 0 (the SNN / ANN ratios divide by it), and a name
    of a built-in profile (``loihi``, ...: the reports would mix the two up). This is the one
    validation: ``energy-models --profile`` and ``--energy-model hardware:FILE.json`` both call it.
    """
    path = Path(path)
    data = read_json(path, "hardware profile")
    if not isinstance(data, dict):
        raise SpikeprofError(f"hardware profile {path} must be a JSON object")
    known = RANGE_FIELDS + TEXT_FIELDS
    unknown = sorted(set(data) - set(known))
    if unknown:
        valid = ", ".join(known)
        raise SpikeprofError(f"hardware profile {path}: unknown field {', '.join(unknown)}; valid: {valid}")
    missing = [key for key in REQUIRED if key not in data]
    if missing:
        raise SpikeprofError(f"hardware profile {path} lacks field {', '.join(missing)}")
    values: dict[str, object] = {"name": path.stem}
    for key, value in data.items():
        if key in TEXT_FIELDS:
            if not isinstance(value, str) or (key in ("name", "source") and not value.strip()):
                raise SpikeprofError(f"hardware profile {path}: field {key} must be a non-empty string")
            values[key] = value
        elif value is None and key != "synaptic_op":
            values[key] = None
        else:
            try:
                values[key] = _checked_range(key, value)
            except SpikeprofError as exc:
                raise SpikeprofError(f"hardware profile {path}: {exc}") from None
    if values["name"] in PROFILES:
        source = "its field name" if "name" in data else "its file name; it has no field name"
        raise SpikeprofError(f"hardware profile {path} is named {values['name']!r} ({source}), like a "
                             f"built-in profile ({', '.join(PROFILES)}); set field name to another name")
    for key in RANGE_FIELDS:
        values.setdefault(key, None)
    return HardwareProfile(**values)  # type: ignore[arg-type]


def _checked_range(key: str, value: object) -> Range:
    """A user field's Range: finite, non-negative, at most MAX_PJ; synaptic_op's low above 0."""
    result = as_range(value, f"field {key}")
    if result.high > MAX_PJ:
        raise SpikeprofError(f"field {key} must be at most {MAX_PJ:g} pJ per event, got {result.high:g}")
    if key == "synaptic_op" and not result.low > 0:
        raise SpikeprofError(f"field {key} must be positive (pJ per synaptic op), got {result.low:g}")
    return result


def profile_energy(
    profile: HardwareProfile,
    synaptic_ops: float,
    neuron_updates_active: float,
    neuron_updates_inactive: float,
    spikes_routed: float,
    hops: float = 0,
) -> Range:
    """Energy in pJ of the given event counts on ``profile``: the simple linear model.

    ``synaptic_ops x synaptic_op + active x neuron_update + inactive x neuron_update_inactive
    (or neuron_update where the profile has one figure) + spikes_routed x spike_routed + hops x
    spike_hop``, as a Range (interval arithmetic: see :mod:`ranges`).

    Includes: the per-event dynamic energies the profile gives (and whatever its figures contain,
    e.g. TrueNorth's static power). Excludes: any event with no figure (charged 0), static power
    where the figures omit it, memory outside the chip, I/O, host, learning; mapping effects (how a
    net is split over cores decides ``hops``; the caller counts them).
    """
    counts = {"synaptic_ops": synaptic_ops, "neuron_updates_active": neuron_updates_active,
              "neuron_updates_inactive": neuron_updates_inactive, "spikes_routed": spikes_routed,
              "hops": hops}
    for name, count in counts.items():
        non_negative(count, name)
    inactive = profile.neuron_update_inactive
    if inactive is None:  # one figure for every update
        inactive = profile.neuron_update
    terms = ((synaptic_ops, profile.synaptic_op), (neuron_updates_active, profile.neuron_update),
             (neuron_updates_inactive, inactive), (spikes_routed, profile.spike_routed),
             (hops, profile.spike_hop))
    return Range.sum(each * count for count, each in terms if each is not None)

