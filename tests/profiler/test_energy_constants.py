"""Energy constants, ranges, memory hierarchy and hardware profiles: hand-derived numbers (pJ)."""

from __future__ import annotations

import json
import math

import pytest

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import energy
from spikeprof.profiler.energy import constants, hardware, memory
from spikeprof.profiler.energy.ranges import Range, as_range

A, B = Range(1.0, 2.0, 4.0), Range(0.5, 1.0, 2.0)


def test_range_sum_product_and_ratio_bounds():
    assert A + B == Range(1.5, 3.0, 6.0)
    assert A * 3 == 3 * A == Range(3.0, 6.0, 12.0)
    assert A * B == Range(0.5, 2.0, 8.0)  # low x low, central x central, high x high
    assert Range.sum([A, B, 1]) == Range(2.5, 4.0, 7.0)
    assert sum([A, B]) == Range(1.5, 3.0, 6.0)  # builtin sum starts from 0
    assert Range.sum([]) == Range.exact(0.0)
    # ratio: low = a.low / b.high = 1 / 2, central = 2 / 1, high = a.high / b.low = 4 / 0.5
    assert A.ratio(B) == A / B == Range(0.5, 2.0, 8.0)
    assert B.ratio(A) == Range(0.125, 0.5, 2.0)
    with pytest.raises(SpikeprofError, match="unbounded"):
        A.ratio(Range(0.0, 1.0, 2.0))


def test_range_exact_and_validation():
    point = Range.exact(23.6)
    assert (point.low, point.central, point.high) == (23.6, 23.6, 23.6) and point.is_exact
    assert not A.is_exact
    bad_ranges = [(2.0, 1.0, 3.0), (1.0, 3.0, 2.0), (-1.0, 0.0, 1.0), (0.0, 1.0, math.inf),
                  (0.0, math.nan, 1.0), (True, 1.0, 1.0), ("1", 1.0, 1.0)]
    for bad in bad_ranges:
        with pytest.raises(SpikeprofError):
            Range(*bad)
    with pytest.raises(SpikeprofError, match="count must be a finite non-negative"):
        A * -1
    assert as_range(5, "x") == Range.exact(5.0)
    assert as_range({"low": 1, "central": 2, "high": 3}, "x") == Range(1.0, 2.0, 3.0)
    with pytest.raises(SpikeprofError, match="x lacks high"):
        as_range({"low": 1, "central": 2}, "x")


def test_horowitz_constants_are_the_tables_numbers():
    for name, table in energy.TABLES.items():
        assert constants.COMPUTE[f"{name} add"].range == Range.exact(table.e_add)
        assert constants.COMPUTE[f"{name} mult"].range == Range.exact(table.e_mult)
        assert constants.COMPUTE[f"{name} mac"].range == Range.exact(table.e_mac)
    assert constants.COMPUTE["fp32 mac"].central == 4.6 and constants.COMPUTE["int8 add"].central == 0.03
    assert len(constants.COMPUTE) == 12
    for constant in constants.CONSTANTS.values():
        assert constant.source and "pJ" in constant.unit and constant.note


def test_memory_constants_hand_derived():
    # qualia: 1.09e-5 pJ x bits + 13.2 pJ; 8 KiB = 65536 bits -> 0.7143424 + 13.2
    assert constants.qualia_sram_access_pj(8192) == pytest.approx(13.9143424)
    assert constants.qualia_sram_access_pj(32768) == pytest.approx(16.0573696)
    assert constants.qualia_sram_access_pj(1048576) == pytest.approx(104.6358272)
    sram8, sram32, sram1m, dram = (level.word_energy for level in memory.LEVELS)
    assert (sram8.low, sram8.central, sram8.high) == pytest.approx((10.0, 10.0, 13.9143424))
    assert (sram32.low, sram32.central, sram32.high) == pytest.approx((16.0573696, 20.0, 20.0))
    assert (sram1m.low, sram1m.central, sram1m.high) == pytest.approx((100.0, 100.0, 104.6358272))
    assert dram == Range(1300.0, 1950.0, 2600.0)
    assert constants.SJ_SIMPLE_PER_BYTE.range == Range.exact(24.96)
    assert memory.LEVELS[0].byte_energy.central == 1.25  # 10 pJ per 8 bytes


@pytest.mark.parametrize("nbytes, level", [
    (0, "sram 8 KiB"), (8192, "sram 8 KiB"), (8193, "sram 32 KiB"), (32768, "sram 32 KiB"),
    (32769, "sram 1 MiB"), (1048576, "sram 1 MiB"), (1048577, "dram"), (10**12, "dram"),
])
def test_place_picks_the_smallest_level_that_holds_the_datum(nbytes, level):
    assert memory.place(nbytes).name == level


def test_access_energy_counts_64_bit_words():
    sram8 = memory.get_level("sram 8 KiB")
    assert memory.access_energy(9, sram8) == sram8.word_energy * 2  # ceil(9 / 8) = 2 words
    assert memory.access_energy(9, "sram 8 KiB").central == 20.0
    assert memory.access_energy(8, "sram 8 KiB").central == 10.0
    assert memory.access_energy(0, "sram 8 KiB") == Range.exact(0.0)
    assert memory.access_energy(16, "dram") == Range(2600.0, 3900.0, 5200.0)
    with pytest.raises(SpikeprofError, match="non-negative integer"):
        memory.place(-1)
    with pytest.raises(SpikeprofError, match="unknown memory level 'l2'"):
        memory.access_energy(8, "l2")


def test_builtin_profiles_hold_the_notes_figures():
    loihi, tn = hardware.get_profile("loihi"), hardware.get_profile("truenorth")
    sp2, sp1 = hardware.get_profile("spinnaker2"), hardware.get_profile("spinnaker1")
    assert loihi.synaptic_op == Range(23.6, 23.6, 47.2)  # the minimum; high = 2x (assumption)
    assert (loihi.neuron_update, loihi.neuron_update_inactive) == (Range.exact(81.0), Range.exact(52.0))
    assert (loihi.spike_routed, loihi.spike_hop) == (Range.exact(1.7), Range.exact(3.5))
    assert "minimum" in loihi.ranges_note and "assumption" in loihi.ranges_note and "Davies" in loihi.source
    assert tn.synaptic_op == Range.exact(26.0) and tn.neuron_update is None and "static power" in tn.includes
    assert (sp2.synaptic_op, sp2.neuron_update) == (Range.exact(450.0), Range.exact(2190.0))
    assert (sp1.synaptic_op, sp1.neuron_update) == (Range.exact(13300.0), Range.exact(26000.0))
    sanafe = hardware.get_profile("loihi-sanafe")  # SANA-FE's silicon fit (the notes' figures)
    assert (sanafe.synaptic_op, sanafe.neuron_update) == (Range.exact(35.5), Range.exact(72.8))
    assert (sanafe.neuron_update_inactive, sanafe.spike_routed) == (Range.exact(51.2), Range.exact(76.8))
    assert "SANA-FE" in sanafe.source
    choices = "valid choices: loihi, loihi-sanafe, truenorth, spinnaker2, spinnaker1"
    with pytest.raises(SpikeprofError, match=choices):
        hardware.get_profile("loihi2")


def test_profile_energy_linear_model():
    loihi = hardware.get_profile("loihi")
    # 100 x 23.6 + 10 x 81 + 5 x 52 + 20 x 1.7 + 3 x 3.5 = 2360 + 810 + 260 + 34 + 10.5
    e = hardware.profile_energy(loihi, 100, 10, 5, 20, hops=3)
    assert (e.low, e.central, e.high) == pytest.approx((3474.5, 3474.5, 5834.5))
    # SpiNNaker 2 has one neuron figure: inactive updates cost the same 2190 pJ
    assert hardware.profile_energy(hardware.get_profile("spinnaker2"), 0, 1, 1, 0) == Range.exact(4380.0)
    # TrueNorth's 26 pJ includes everything else: neuron updates, spikes and hops are charged 0
    assert hardware.profile_energy(hardware.get_profile("truenorth"), 10, 5, 5, 5, 5) == Range.exact(260.0)
    with pytest.raises(SpikeprofError, match="hops must be a finite non-negative"):
        hardware.profile_energy(loihi, 1, 0, 0, 0, hops=-1)


def _write(tmp_path, data, name="myhw.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


GOOD = {"source": "my bench, 2025", "synaptic_op": {"low": 20, "central": 25, "high": 40},
        "neuron_update": 50, "spike_routed": None}


def test_a_single_constant_model_has_exactly_the_constants_range(tmp_path):
    profile = hardware.load_profile(_write(tmp_path, GOOD))
    assert profile.name == "myhw" and profile.synaptic_op == Range(20.0, 25.0, 40.0)
    assert profile.neuron_update == Range.exact(50.0) and profile.spike_routed is None
    assert hardware.profile_energy(profile, 1, 0, 0, 0) == profile.synaptic_op
    assert hardware.profile_energy(profile, 1000, 0, 0, 0) == Range(20000.0, 25000.0, 40000.0)
    loihi = hardware.get_profile("loihi")
    assert hardware.profile_energy(loihi, 1, 0, 0, 0) == loihi.synaptic_op


@pytest.mark.parametrize("change, message", [
    ({"synaptic_op": "drop"}, "lacks field synaptic_op"),
    ({"source": "drop"}, "lacks field source"),
    ({"neuron_update": -1}, "field neuron_update must be a finite non-negative number, got -1"),
    ({"synaptic_op": "abc"}, "field synaptic_op must be a number, got 'abc'"),
    ({"synaptic_op": None}, "field synaptic_op must be a number, got None"),
    ({"e_mac": 4.6}, "unknown field e_mac"),
    ({"spike_hop": {"low": 3, "central": 2, "high": 4}}, "field spike_hop: range must satisfy low <="),
    ({"spike_hop": {"low": 3, "high": 4}}, "field spike_hop lacks central"),
    ({"source": ""}, "field source must be a non-empty string"),
])
def test_bad_user_profiles_are_one_line_errors_naming_field_and_file(tmp_path, change, message):
    data = dict(GOOD)
    for key, value in change.items():
        if value == "drop":
            del data[key]
        else:
            data[key] = value
    path = _write(tmp_path, data)
    with pytest.raises(SpikeprofError, match=message) as info:
        hardware.load_profile(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_unreadable_user_profiles(tmp_path):
    with pytest.raises(SpikeprofError, match="cannot read hardware profile"):
        hardware.load_profile(tmp_path / "absent.json")
    (tmp_path / "bad.json").write_text("{oops")
    with pytest.raises(SpikeprofError, match="is not valid JSON"):
        hardware.load_profile(tmp_path / "bad.json")
    with pytest.raises(SpikeprofError, match="must be a JSON object"):
        hardware.load_profile(_write(tmp_path, [1, 2]))


def test_profile_field_lists_cover_the_dataclass():
    from dataclasses import fields

    names = {f.name for f in fields(hardware.HardwareProfile)}
    assert set(hardware.RANGE_FIELDS) | set(hardware.TEXT_FIELDS) == names
    assert set(hardware.REQUIRED) <= names
