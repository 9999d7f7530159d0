"""Deployment scenarios, precisions and the sensitivity tornado, hand-derived on tiny nets."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import pytest
import snntorch as snn
import torch
from torch import nn

from spikeprof import profile_model
from spikeprof.errors import SpikeprofError
from spikeprof.profiler.energy.estimators import estimate
from spikeprof.profiler.energy.memory import LEVELS
from spikeprof.profiler.energy.models import Context, parameter_bytes
from spikeprof.profiler.energy.precision import PRECISIONS
from spikeprof.profiler.energy.ranges import Range
from spikeprof.profiler.energy.scenarios import (
    PLATFORMS,
    SCENARIOS,
    Net,
    get_scenario,
    load_scenario,
    scenario_ratio,
    select_scenarios,
)
from spikeprof.profiler.energy.sensitivity import tornado


def _linear(n_in: int, n_out: int):
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(n_in, n_out))
    result = profile_model(net, torch.rand(1, n_in), time_layout="static", drive="sequence")
    return net, result


def test_int8_moves_a_quarter_of_the_fp32_weight_bytes_and_prices_int8_compute():
    net, result = _linear(40, 30)
    weight_bytes = (40 * 30 + 30) * 4  # fp32, one call of one sample
    fp32 = Context(PRECISIONS["fp32"].table, 1, "dense", param_bytes=parameter_bytes(net),
                   precision=PRECISIONS["fp32"])
    int8 = replace(fp32, table=PRECISIONS["int8"].table, precision=PRECISIONS["int8"])
    e32, e8 = (estimate("memory", result, context=c).components for c in (fp32, int8))
    per_byte_8kib = 10.0 / 8  # both copies fit the 8 KiB SRAM: 10 pJ per 64-bit word
    assert e32["weights"].central == pytest.approx(per_byte_8kib * weight_bytes)
    assert e8["weights"].central == pytest.approx(per_byte_8kib * weight_bytes / 4)
    macs = 40 * 30
    assert e8["compute"].central == pytest.approx(macs * 0.23 + 30 * 0.03)  # MACs + bias adds, int8 row
    assert e32["compute"].central == pytest.approx(macs * 4.6 + 30 * 0.9)


def test_int8_weights_fit_a_smaller_memory_than_their_fp32_copy():
    net, result = _linear(100, 100)  # 40,400 fp32 bytes: above 32 KiB; int8 10,100 bytes: below
    base = Context(param_bytes=parameter_bytes(net), dataflow="dense")
    assert base.derive(result).weight_level["0"].name == "sram 1 MiB"
    int8 = replace(base, precision=PRECISIONS["int8"]).derive(result)
    assert int8.weight_level["0"].name == "sram 32 KiB"


def test_int4_is_derived_from_int8_and_says_so():
    int4 = PRECISIONS["int4"]
    assert int4.table.e_add == pytest.approx(0.03 / 2) and int4.table.e_mult == pytest.approx(0.2 / 4)
    assert "not a published figure" in int4.note


def _pair():
    torch.manual_seed(0)
    ann = nn.Sequential(nn.Linear(40, 30), nn.ReLU(), nn.Linear(30, 4))
    spiking = nn.Sequential(nn.Linear(40, 30), snn.Leaky(beta=0.9, init_hidden=True), nn.Linear(30, 4))
    x = torch.rand(4, 3, 40)  # T = 4, 3 samples
    ann_result = profile_model(ann, x[0], time_layout="static", drive="sequence")
    snn_result = profile_model(spiking, x)
    return (Net(snn_result, 4, 3, parameter_bytes(spiking)), Net(ann_result, 1, 3, parameter_bytes(ann)))


def test_a_scenario_prices_each_net_on_its_own_platform():
    snn_net, ann_net = _pair()
    e_snn, e_ann, shared, independent = scenario_ratio(SCENARIOS["loihi/accel-int8"], snn_net, ann_net)
    chip = estimate("hardware:loihi", snn_net.result, num_steps=4).total * (1 / 3)
    levels = PLATFORMS["accel45-2mib"].levels
    ctx = Context(PRECISIONS["int8"].table, 1, "dense", param_bytes=ann_net.param_bytes, levels=levels,
                  precision=PRECISIONS["int8"])
    accel = estimate("memory", ann_net.result, context=ctx).total * (1 / 3)
    assert e_snn == chip and e_ann == accel
    assert shared.central == pytest.approx(chip.central / accel.central)
    assert independent.low <= shared.low <= shared.central <= shared.high <= independent.high


def test_the_shared_range_is_never_wider_than_the_independent_one_in_any_builtin_scenario():
    snn_net, ann_net = _pair()
    for scenario in SCENARIOS.values():
        _, _, shared, independent = scenario_ratio(scenario, snn_net, ann_net)
        tol = 1e-12
        assert independent.low <= shared.low + tol and shared.high <= independent.high + tol, scenario.name


def test_a_tornado_constant_end_equals_the_estimate_with_that_constant_set_there():
    snn_net, ann_net = _pair()
    scenario = SCENARIOS["accel-event/accel-dense-fp32"]
    base, bars = tornado(scenario, snn_net, ann_net)
    bar = next(b for b in bars if b.name == "sram 8 KiB (pJ per access)")
    low = LEVELS[0].word_energy.low
    levels = (replace(LEVELS[0], word_energy=Range.exact(low)), *PLATFORMS["accel45-2mib"].levels[1:])

    def at(side, net):
        ctx = replace(side.context(net.num_steps, net.param_bytes), levels=levels)
        return estimate("memory", net.result, context=ctx).total.central / net.decisions

    by_hand = at(scenario.snn, snn_net) / at(scenario.ann, ann_net)
    assert by_hand in (pytest.approx(bar.low), pytest.approx(bar.high))
    assert bar.low <= base <= bar.high or math.isclose(bar.low, bar.high)


def test_a_tornado_structure_end_is_the_scenario_with_that_choice_changed():
    snn_net, ann_net = _pair()
    _, bars = tornado(SCENARIOS["loihi/accel-int8"], snn_net, ann_net)
    precision = next(b for b in bars if b.name == "the ANN's precision")
    fp32 = scenario_ratio(SCENARIOS["loihi/accel-fp32"], snn_net, ann_net)[2].central
    assert precision.low_label == "fp32" and precision.low == pytest.approx(fp32)  # fp32: the dearest ANN
    chips = next(b for b in bars if b.name == "the SNN's platform")
    assert chips.high_label == "spinnaker2"  # its per-event figures are the dearest


def test_scenario_selection_default_none_and_names():
    assert select_scenarios(None) == tuple(SCENARIOS.values())
    assert select_scenarios(["none"]) == ()
    chosen = select_scenarios(["paper,loihi/accel-int8", "paper"])
    assert [s.name for s in chosen] == ["paper", "loihi/accel-int8"]
    with pytest.raises(SpikeprofError, match="unknown deployment scenario 'highway'"):
        get_scenario("highway")


def _write(tmp_path, document) -> str:
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(document) if not isinstance(document, str) else document)
    return str(path)


def test_a_user_scenario_file_declares_its_buffer(tmp_path):
    path = _write(tmp_path, {"snn": {"platform": "loihi"},
                             "ann": {"platform": "accel45", "dataflow": "dense", "precision": "int8",
                                     "buffer_kib": 4096}})
    scenario = load_scenario(path)
    assert scenario.name == "mine" and scenario.precision == "chip/int8"
    assert scenario.ann.platform.levels[2].capacity_bytes == 4096 * 1024


@pytest.mark.parametrize("document, message", [
    ({"ann": {"platform": "accel45", "dataflow": "dense"}}, "lacks field snn"),
    ({"snn": {"platform": "loihi"}, "ann": {"platform": "accel45", "dataflow": "dense", "buffer_kib": -4}},
     "buffer_kib must be a positive integer"),
    ({"snn": {"platform": "loihi"}, "ann": {"platform": "accel45", "dataflow": "dense", "buffer_kib": "big"}},
     "buffer_kib must be a positive integer"),
    ({"snn": {"platform": "loihi"}, "ann": {"platform": "accel45"}}, "lacks dataflow"),
    ({"snn": {"platform": "tpu"}, "ann": {"platform": "accel45", "dataflow": "dense"}},
     "unknown platform 'tpu'"),
    ({"snn": {"platform": "loihi"}, "ann": {"platform": "accel45", "dataflow": "dense", "precision": "int3"}},
     "unknown precision 'int3'"),
    ({"snn": {"platform": "loihi"}, "ann": {"platform": "accel45", "dataflow": "dense", "reuse": "never"}},
     "unknown weight reuse policy 'never'"),
    ({"snn": {"platform": "loihi", "dataflow": "event"}, "ann": {"platform": "accel45", "dataflow": "dense"}},
     "applies to an accelerator"),
    ({"snn": {"platform": "loihi"}, "ann": {"platform": "accel45", "dataflow": "dense"}, "colour": 1},
     "unknown field colour"),
    ({"name": "paper", "snn": {"platform": "loihi"}, "ann": {"platform": "loihi"}}, "like a built-in"),
    ("[1, 2", "not valid JSON"),
])
def test_a_bad_scenario_file_is_one_line_naming_the_field(tmp_path, document, message):
    with pytest.raises(SpikeprofError, match=message) as info:
        load_scenario(_write(tmp_path, document))
    assert "\n" not in str(info.value)


def test_static_power_is_its_own_term_per_decision_and_off_by_default(tmp_path):
    snn_net, ann_net = _pair()  # T = 4
    base = SCENARIOS["loihi/accel-int8"]
    assert base.snn.static_mw is None and snn_net.static_energy(base.snn) == 0.0
    path = _write(tmp_path, {"snn": {"platform": "loihi", "static_mw": 10, "step_us": 2},
                             "ann": {"platform": "accel45-2mib", "dataflow": "dense", "precision": "int8"}})
    powered = load_scenario(path)
    added = 10 * 2 * 4 * 1e3  # 10 mW x 2 µs per step x T = 4 steps = 80 nJ = 80,000 pJ per decision
    assert snn_net.static_energy(powered.snn) == pytest.approx(added)
    e_base, e_ann, _, _ = scenario_ratio(base, snn_net, ann_net)
    e_powered, e_ann2, _, _ = scenario_ratio(powered, snn_net, ann_net)
    assert e_powered.central - e_base.central == pytest.approx(added) and e_ann2 == e_ann
    assert "static 10 mW x 2 µs per step" in powered.snn.describe()


@pytest.mark.parametrize("side, message", [
    ({"platform": "loihi", "static_mw": 10}, "needs both static_mw and step_us"),
    ({"platform": "loihi", "static_mw": -1, "step_us": 2}, "static_mw must be a positive number"),
    ({"platform": "loihi", "static_mw": "hot", "step_us": 2}, "static_mw must be a positive number"),
])
def test_bad_static_power_fields_are_one_line(tmp_path, side, message):
    document = {"snn": side, "ann": {"platform": "accel45", "dataflow": "dense"}}
    with pytest.raises(SpikeprofError, match=message):
        load_scenario(_write(tmp_path, document))
