"""Named estimators, ranges and break-even density, hand-derived on a spike-driven Linear layer."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import profile
from spikeprof.profiler.energy import TABLES, layerwise_energy
from spikeprof.profiler.energy.breakeven import ann_energy, breakeven, snn_energy
from spikeprof.profiler.energy.estimators import ESTIMATORS, estimate, get_estimator, ratio
from spikeprof.profiler.energy.hardware import PROFILES, HardwareProfile
from spikeprof.profiler.energy.models import Context
from spikeprof.profiler.energy.ranges import Range

FP32 = TABLES["fp32"]
K, N, T = 4, 3, 2  # in features, out features, time steps (rows of the input)


def _spike_linear():
    lin = nn.Linear(K, N, bias=False)
    lin.steps_per_call = T  # its two rows are T = 2 time steps of one input (time-batched)
    x = torch.tensor([[1.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 0.0]])  # T = 2 steps of one input, nnz = 3
    with torch.no_grad(), profile(lin) as prof:
        lin(x)
    return prof.result()


def test_compute_and_paper_match_todays_formulas():
    res = _spike_linear()
    layer = res.layer("(root)")
    e = layerwise_energy(layer.macs, layer.acs, layer.other_adds, layer.other_mults, FP32)
    assert estimate("compute", res).total.central == pytest.approx(e.total_pj)
    assert estimate("compute", res).components["ac"] == Range.exact(3 * N * 0.9)
    # no neurons here: the paper formula's ANN branch, all dense MACs x E_MAC (an ANN has no T)
    paper = estimate("paper", res, num_steps=T).total
    assert paper.is_exact and paper.central == pytest.approx(K * N * T * 4.6)


def test_unknown_estimator_is_one_line_with_choices():
    with pytest.raises(SpikeprofError, match="valid choices: paper, compute, memory") as err:
        get_estimator("nope")
    assert "\n" not in str(err.value)
    with pytest.raises(SpikeprofError, match="dataflow"):
        estimate("memory", _spike_linear())


def test_single_constant_model_range_is_the_constants_range_times_the_count():
    res = _spike_linear()
    synop = Range(20.0, 25.0, 40.0)
    user = HardwareProfile("bench", "test", synaptic_op=synop, neuron_update=None,
                           neuron_update_inactive=None, spike_routed=None, spike_hop=None)
    est = estimate("hardware", res, hardware=user)
    assert est.total == synop * (3 * N)  # 9 ACs, no neurons, no spikes routed
    assert est.total == Range(180.0, 225.0, 360.0)
    assert estimate("hardware:truenorth", res).total == Range.exact(26.0 * 9)


def test_ratio_takes_opposite_ends_and_per_divides():
    res = _spike_linear()
    loihi = estimate("hardware:loihi", res)  # 9 synops x 23.6 .. 47.2 pJ
    exact = estimate("hardware:truenorth", res)
    r = ratio(loihi, exact)
    assert (r.low, r.central, r.high) == pytest.approx((23.6 / 26, 23.6 / 26, 47.2 / 26))
    assert loihi.per(3).total.high == pytest.approx(9 * 47.2 / 3)


def test_memory_charges_bytes_at_the_placed_level():
    res = _spike_linear()
    est = estimate("memory", res, dataflow="event")
    ev = res.layer("(root)").traffic["event"]
    # 48 parameter bytes and 56 activation bytes (32 in, 24 out) per call: both in the 8 KiB SRAM,
    # 10 pJ per 64-bit word. The event rule's reads are random 4-byte accesses (a weight per AC, an
    # accumulator read and write per AC): each costs one whole word (Horowitz), not half of one.
    assert est.components["weights"].central == pytest.approx(ev.weights / 4 * 10)  # 9 reads
    assert est.components["state"].central == pytest.approx(ev.state / 4 * 10)  # 18 accesses
    assert est.components["weights"].high == pytest.approx(ev.weights / 4 * 13.9143, rel=1e-4)


def test_breakeven_compute_closed_form():
    """Spiking Linear K -> N over T steps, B = 1: input numel = K T, dense MACs = K N T, mean fan-out N.

    E_snn(d) = (d K T) x N x e_ac (no fixed part); E_ann = (K N T / T) x e_mac = K N e_mac.
    d* = K N e_mac / (T K N e_ac) = e_mac / (T e_ac) = 4.6 / (2 x 0.9).
    """
    rows = breakeven(_spike_linear(), num_steps=T, estimators=["compute"])
    layer = next(r for r in rows if r.layer == "(root)")
    assert layer.breakeven == pytest.approx(4.6 / (T * 0.9))
    assert layer.density == pytest.approx(3 / (K * T))
    assert layer.verdict == "always wins (d* >= 1)"


def test_breakeven_truenorth_closed_form_and_identity():
    """TrueNorth charges 26 pJ per synaptic event only: E_snn(d) = d K T N x 26, E_ann = K N x 26
    (MACs as synops), so d* = 1 / T = 0.5; and E_snn(d*) = E_ann numerically."""
    res = _spike_linear()
    rows = breakeven(res, num_steps=T, estimators=["hardware:truenorth"])
    row = next(r for r in rows if r.layer == "(root)")
    assert row.breakeven == pytest.approx(1 / T)
    assert row.verdict == "breaks even"
    for name in ("compute", "hardware:truenorth", "hardware:loihi", "simple"):
        info = ESTIMATORS[name]
        ctx = Context(FP32, T).derive(res)
        layer = res.layer("(root)")
        d = next(r for r in breakeven(res, num_steps=T, estimators=[name]) if r.layer == "(root)").breakeven
        assert snn_energy(info, layer, ctx, d).central == pytest.approx(ann_energy(info, layer, ctx).central)
    info = ESTIMATORS["memory"]
    ctx = Context(FP32, T, "event").derive(res)
    d = next(r for r in breakeven(res, num_steps=T, estimators=["memory"])
             if r.layer == "(root)" and r.dataflow == "event").breakeven
    assert snn_energy(info, layer, ctx, d).central == pytest.approx(ann_energy(info, layer, ctx).central)


def test_hardware_flags_macs_as_a_lower_bound():
    lin = nn.Linear(K, N, bias=False)
    with torch.no_grad(), profile(lin) as prof:
        lin(torch.rand(1, K) + 0.1)
    est = estimate("hardware:loihi", prof.result())
    assert est.counts["macs_as_synaptic_ops"] == K * N and "lower bound" in est.notes[0]
    assert set(PROFILES) >= {"loihi", "truenorth", "spinnaker2"}


def test_parameter_bytes_are_each_modules_own_parameters():
    from spikeprof.profiler.energy.models import parameter_bytes

    net = nn.Sequential(nn.Linear(K, N), nn.ReLU(), nn.Linear(N, 2, bias=False))
    sizes = parameter_bytes(net)
    assert sizes["0"] == (K * N + N) * 4 and sizes["2"] == N * 2 * 4
    assert sizes.get("(root)", 0) == 0 and "1" not in {k for k, v in sizes.items() if v}


def test_simple_reads_weights_for_weight_ops_but_not_for_attention_products():
    # one nn.MultiheadAttention row: projections read weights, Q K^T and A V multiply two activations
    torch.manual_seed(0)
    L, E = 3, 4  # tokens, embedding
    mha = nn.MultiheadAttention(E, num_heads=1, bias=False)
    x = torch.randn(L, 1, E)
    with torch.no_grad(), profile(mha) as prof:
        mha(x, x, x, need_weights=False)
    res = prof.result()
    layer = res.layer("(root)")
    projections = L * E * 3 * E + L * E * E  # in_proj (q, k, v) + out_proj MACs = 192
    products = 2 * L * L * E  # Q K^T and A V = 72
    assert layer.macs == projections + products
    parts = estimate("simple", res).components
    assert parts["parameters"].central == pytest.approx(24.96 * 4 * projections)
