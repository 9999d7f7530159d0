"""Ratios with shared constants: one value of each constant for both nets (profiler.energy.shared)."""

from __future__ import annotations

import snntorch as snn
import torch
from torch import nn

from spikeprof import profile_model
from spikeprof.profiler.energy.estimators import estimate
from spikeprof.profiler.energy.hardware import HardwareProfile
from spikeprof.profiler.energy.models import Context
from spikeprof.profiler.energy.ranges import Range
from spikeprof.profiler.energy.shared import constants, pinned, shared_ratio


def _results():
    torch.manual_seed(0)
    ann = nn.Sequential(nn.Linear(40, 30), nn.ReLU(), nn.Linear(30, 4))
    spiking = nn.Sequential(nn.Linear(40, 30), snn.Leaky(beta=0.9, init_hidden=True), nn.Linear(30, 4))
    x = torch.rand(4, 3, 40)
    return (profile_model(spiking, x),
            profile_model(ann, x[0], time_layout="static", drive="sequence"))


def _total(name, snn_result, ann_result):
    def total(snn_ctx, ann_ctx):
        return (estimate(name, snn_result, context=snn_ctx).total,
                estimate(name, ann_result, context=ann_ctx).total)
    return total


def test_one_shared_constant_cancels_in_the_ratio_closed_form():
    snn_result, ann_result = _results()
    synop = Range(20.0, 25.0, 40.0)
    chip = HardwareProfile("one", "test", synaptic_op=synop, neuron_update=None, neuron_update_inactive=None,
                           spike_routed=None, spike_hop=None)
    ctx = Context(hardware=chip)
    shared = shared_ratio(ctx.derive(snn_result), ctx.derive(ann_result), _total("hardware", snn_result,
                                                                                 ann_result))
    ops = [r.total("acs") + r.total("macs") for r in (snn_result, ann_result)]
    assert shared == Range.exact(ops[0] / ops[1])  # E = ops x c for both: c cancels
    independent = estimate("hardware", snn_result, context=ctx).total.ratio(
        estimate("hardware", ann_result, context=ctx).total)
    assert independent.low == ops[0] / ops[1] * 20 / 40 and independent.high == ops[0] / ops[1] * 40 / 20


def test_shared_ranges_are_never_wider_than_independent_ones_and_pin_everywhere():
    snn_result, ann_result = _results()
    for dataflow in ("dense", "event"):
        ctx = Context(dataflow=dataflow)
        s_ctx, a_ctx = ctx.derive(snn_result), ctx.derive(ann_result)
        total = _total("memory", snn_result, ann_result)
        shared = shared_ratio(s_ctx, a_ctx, total)
        s, a = total(s_ctx, a_ctx)
        independent = s.ratio(a)
        assert independent.low <= shared.low <= shared.central <= shared.high <= independent.high
        assert shared.central == independent.central
        assert shared.high - shared.low < independent.high - independent.low
        ends = {key: value.high for key, value in constants(s_ctx).items()}
        assert ends  # the memory levels' word energies
        s_pinned, a_pinned = total(pinned(s_ctx, ends), pinned(a_ctx, ends))
        assert s_pinned.is_exact and a_pinned.is_exact  # every constant used was pinned
        assert shared.low <= s_pinned.central / a_pinned.central <= shared.high
