"""``lemaire`` / ``lemaire-exact``: Lemaire et al. 2022's formulas worked by hand on tiny layers.

Constants (SpikingJelly 2.0's port): int32 add 0.1 pJ, MAC = mult + add = 3.1 + 0.1 = 3.2 pJ; every
access is a 32-bit word (4 bytes); pJ per byte of an array of C bytes below 8 KiB: the line from
(0 B, 0) to (8192 B, 10 / 4 pJ), i.e. 2.5 x C / 8192; spike FIFO: 1000 words = 4000 bytes.
SpikingJelly 2.0.0's ``estimate_lemaire_energy`` on the two Linear calls below gives the same totals
(18.6744 and 81.4855 pJ; benchmarks/cross_check_spikingjelly.py runs it on whole nets).
"""

from __future__ import annotations

import pytest
import snntorch as snn
import torch
from torch import nn

from spikeprof.profiler import profile
from spikeprof.profiler.energy import lemaire
from spikeprof.profiler.energy.breakeven import breakeven
from spikeprof.profiler.energy.estimators import ESTIMATORS, estimate
from spikeprof.profiler.energy.ranges import Range

ADD, MAC = 0.1, 3.2
FIFO = 4000  # bytes


def per_byte(capacity: float) -> float:
    """SpikingJelly's pJ per byte below 8 KiB (module docstring)."""
    return 2.5 * capacity / 8192


def _run(module: nn.Module, *inputs: torch.Tensor, **kwargs):
    with torch.no_grad(), profile(module, **kwargs) as prof:
        for x in inputs:
            module(x)
    return prof.result()


def _parts(name: str, result, layer: str = "(root)") -> dict[str, float]:
    return {key: value.central for key, value in estimate(name, result).layers[layer].items()}


def _linear(bias: bool = True) -> nn.Linear:
    torch.manual_seed(0)
    return nn.Linear(4, 3, bias=bias)


def test_lemaire_reproduces_the_worked_example_on_a_spike_linear():
    # 2 rows (batch 2), theta = 3 input events, fan-out F = 3 outputs; 6 outputs; parameters 12 + 3
    # (bias) = 15 words = 60 bytes.
    res = _run(_linear(), torch.tensor([[1.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 0.0]]))
    parts = _parts("lemaire", res)
    assert parts["ops"] == pytest.approx((3 * 3 + 6) * ADD)  # 9 ACs + 6 bias ACs (one per output)
    assert parts["addressing"] == pytest.approx(3 * 3 * ADD)  # one add per target address
    assert parts["inputs"] == pytest.approx(3 * 4 * per_byte(FIFO))  # 3 events read from the FIFO
    assert parts["parameters"] == pytest.approx((9 + 6) * 4 * per_byte(60))  # 9 weights + 6 bias reads
    assert parts["potentials"] == pytest.approx(2 * 9 * 4 * per_byte(6 * 4))  # read + write, 9 targets
    assert parts["outputs"] == 0  # the event layer writes no output (its neuron writes spikes)
    assert sum(parts.values()) == pytest.approx(18.67441, abs=1e-4)
    assert parts == pytest.approx(_parts("lemaire-exact", res))  # a Linear's fan-out is exact already


def test_lemaire_dense_linear_reads_inputs_once_and_a_weight_per_mac():
    res = _run(_linear(), torch.rand(2, 4) + 0.5)  # real-valued: the dense (FNN) formulas
    parts = _parts("lemaire", res)
    assert parts["ops"] == pytest.approx(2 * 4 * 3 * MAC + 6 * ADD)  # 24 MACs + 6 bias ACs
    assert parts["addressing"] == pytest.approx((8 + 6) * ADD)  # inputs + outputs
    assert parts["inputs"] == pytest.approx(8 * 4 * per_byte(32))  # 8 inputs, once, from a 32-byte array
    assert parts["parameters"] == pytest.approx((24 + 6) * 4 * per_byte(60))
    assert parts["outputs"] == pytest.approx(6 * 4 * per_byte(24))  # an ANN writes its outputs
    assert sum(parts.values()) == pytest.approx(81.48554, abs=1e-4)


def _strided_conv():
    torch.manual_seed(0)
    conv = nn.Conv2d(1, 2, 3, stride=3, padding=1)  # 5 x 5 -> 2 x 2; windows cover rows -1..1, 2..4
    x = torch.zeros(1, 1, 5, 5)
    x[0, 0, 0, 0] = x[0, 0, 2, 2] = x[0, 0, 4, 4] = 1.0  # theta = 3 events
    return _run(conv, x)


def test_strided_padded_conv_facts_and_lemaires_approximation():
    res = _strided_conv()
    group = res.layer("(root)").synapses.event_weights
    # exact: every input position sits in exactly one window per axis -> 1 x 2 channels per event
    assert (group.events, group.acs, group.outputs, group.taps) == (3, 6, 8, 2 * 9)
    assert group.lemaire_weight_uses == 3 * 2 * 9  # C_out x k^2 per event, stride ignored
    assert group.lemaire_acs == 3 * 2 * 1  # C_out x ceil(3 / 3)^2: the same as the exact count here
    parts = _parts("lemaire", res)
    # parameters: 18 weights + 2 biases = 80 bytes; membranes: 8 outputs = 32 bytes
    assert parts["ops"] == pytest.approx((6 + 8) * ADD)  # 6 ACs + 8 bias ACs
    assert parts["addressing"] == pytest.approx(54 * ADD + 2 * 3 * MAC)  # 54 adds + 2 MACs per conv event
    assert parts["parameters"] == pytest.approx((54 + 8) * 4 * per_byte(80))
    assert parts["potentials"] == pytest.approx(2 * 54 * 4 * per_byte(32))


def test_a_dense_conv_reads_an_input_per_mac_and_addresses_its_kernel():
    torch.manual_seed(0)
    res = _run(nn.Conv2d(1, 2, 3, stride=3, padding=1), torch.rand(1, 1, 5, 5) + 0.5)
    parts = _parts("lemaire", res)
    # 8 outputs x 9 taps = 72 MACs (padding included, as counted); 25 inputs (100 bytes)
    assert parts["ops"] == pytest.approx(72 * MAC + 8 * ADD)
    assert parts["addressing"] == pytest.approx((25 + 8 + 2 * 9) * ADD)  # inputs + outputs + C_out x k^2
    assert parts["inputs"] == pytest.approx(72 * 4 * per_byte(100))  # Eq. 3: one input read per MAC
    assert parts["parameters"] == pytest.approx((72 + 8) * 4 * per_byte(80))
    assert parts["outputs"] == pytest.approx(8 * 4 * per_byte(32))


def test_the_approximation_minus_exact_on_a_stride_3_conv_is_the_extra_fan_out():
    res = _strided_conv()
    approx, exact = estimate("lemaire", res).total.central, estimate("lemaire-exact", res).total.central
    # 54 - 6 = 48 extra targets, each one address add, one weight word (80-byte array) and one
    # membrane read + write (32-byte array); ops and the FIFO read are the same
    extra = 48 * (ADD + 4 * per_byte(80) + 2 * 4 * per_byte(32))
    assert approx - exact == pytest.approx(extra)
    assert extra == pytest.approx(13.2375)


def test_a_ternary_input_counts_its_minus_one_events():
    lin = _linear(bias=False)
    ternary = _run(lin, torch.tensor([[1.0, -1.0, 0.0, 1.0]]))
    binary = _run(lin, torch.tensor([[1.0, 0.0, 0.0, 1.0]]))
    for name in ("lemaire", "lemaire-exact"):
        parts = _parts(name, ternary)
        assert parts["inputs"] == pytest.approx(3 * 4 * per_byte(FIFO))  # +1, -1, +1: three events
        assert parts["ops"] == pytest.approx(3 * 3 * ADD)  # a -1 drives accumulates (subtractions)
        assert _parts(name, binary)["inputs"] == pytest.approx(2 * 4 * per_byte(FIFO))


def test_a_single_constant_term_has_exactly_that_constants_range():
    res = _run(_linear(bias=False), torch.tensor([[1.0, -1.0, 0.0, 1.0]]))
    parts = estimate("lemaire", res).layers["(root)"]
    assert parts["ops"] == Range.exact(9 * ADD)  # int32 add: one published figure
    # the FIFO read: 12 bytes at the pJ/byte of a 4000-byte array; SpikingJelly's interpolation is the
    # low end here, qualia's (1.09e-5 x 32000 bits + 13.2) pJ per 32-bit access / 4 the high end
    low = 12 * per_byte(FIFO)
    high = 12 * (1.09e-5 * 32000 + 13.2) / 4
    fifo = parts["inputs"]
    assert (fifo.low, fifo.central, fifo.high) == pytest.approx((low, low, high))
    spread = lemaire.byte_energy(FIFO)
    assert (spread.low, spread.central, spread.high) == pytest.approx((low / 12, low / 12, high / 12))


def test_spikingjellys_memory_curve_interpolates_and_is_flat_past_one_mib():
    kib = 1024
    assert lemaire.sj_byte_energy(0) == 0
    assert lemaire.sj_byte_energy(8 * kib) == pytest.approx(2.5)
    assert lemaire.sj_byte_energy(16 * kib) == pytest.approx(2.5 + 2.5 * 8 / 24)  # a third to 32 KiB
    assert lemaire.sj_byte_energy(32 * kib) == pytest.approx(5.0)
    assert lemaire.sj_byte_energy(1024 * kib) == lemaire.sj_byte_energy(4096 * kib) == pytest.approx(25.0)


def test_an_snntorch_neuron_pays_potentials_spikes_resets_and_leaks_per_step():
    lin = nn.Linear(2, 2, bias=False)
    with torch.no_grad():
        lin.weight.copy_(torch.tensor([[2.0, 0.0], [0.0, 0.0]]))
    net = nn.Sequential(lin, snn.Leaky(beta=0.9, init_hidden=True))
    x = torch.tensor([[1.0, 0.0]])
    # neuron 0: current 2 every step, membrane 2, 2.8, 3.52 > 1: 3 spikes; neuron 1 never fires
    res = _run(net, x, x, x, sequence="manual")
    row = res.layer("1")
    assert (row.neuron_outputs, row.spikes_pos) == (2 * 3, 3)
    parts = _parts("lemaire", res, "1")
    assert parts["potentials"] == pytest.approx(2 * 6 * 4 * per_byte(2 * 4))  # read + write, 2 per step
    assert parts["outputs"] == pytest.approx(3 * 4 * per_byte(FIFO))  # spikes to the FIFO
    assert parts["ops"] == pytest.approx(3 * ADD + 6 * MAC)  # reset per spike, leak per neuron-step
    assert _parts("lemaire-exact", res, "1") == pytest.approx(parts)


class _SpikeProduct(nn.Module):
    def forward(self, a):
        b = torch.tensor([[[1.0, 1.0], [0.0, 1.0], [1.0, 0.0]]])
        return a @ b


def test_attention_products_only_in_lemaire_exact():
    a = torch.tensor([[[1.0, 0.0, 1.0], [0.0, 1.0, 0.0]]])  # (1, 2, 3) @ (1, 3, 2), both spikes
    res = _run(_SpikeProduct(), a)
    assert sum(_parts("lemaire", res).values()) == 0  # outside the paper's conv / FC formulas
    parts = _parts("lemaire-exact", res)
    # coincidences: sum_k nnz(col k of A) x nnz(row k of B) = 1 x 2 + 1 x 1 + 1 x 1 = 4 ACs;
    # events 3 + 4 = 7 read from the FIFO; 12 operand elements (48 bytes), 4 outputs (16 bytes)
    assert parts["ops"] == pytest.approx(4 * ADD)
    assert parts["addressing"] == pytest.approx(4 * ADD)
    assert parts["inputs"] == pytest.approx(7 * 4 * per_byte(FIFO) + 4 * 4 * per_byte(48))
    assert parts["potentials"] == pytest.approx(2 * 4 * 4 * per_byte(16))


def test_breakeven_density_of_lemaire_is_the_closed_form():
    lin = _linear(bias=False)
    lin.steps_per_call = 2  # two rows: T = 2 steps of one input
    res = _run(lin, torch.tensor([[1.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 0.0]]))
    # SNN at density 1: 8 events x 3 = 24 ACs and targets; FIFO 8 words; weights 24 words (48-byte
    # array); membranes 48 words (3 outputs per step = 12 bytes); nothing at density 0 (no bias)
    snn_at_1 = (24 * ADD + 24 * ADD + 8 * 4 * per_byte(FIFO) + 24 * 4 * per_byte(48)
                + 48 * 4 * per_byte(12))
    # ANN, one dense step: 12 MACs, 4 + 3 address adds, 4 inputs (16 bytes), 12 weights (48 bytes),
    # 3 outputs written (12 bytes)
    ann = 12 * MAC + 7 * ADD + 4 * 4 * per_byte(16) + 12 * 4 * per_byte(48) + 3 * 4 * per_byte(12)
    row = next(r for r in breakeven(res, num_steps=2, estimators=["lemaire"]) if r.layer == "(root)")
    assert row.breakeven == pytest.approx(ann / snn_at_1)
    assert row.snn_pj.central == pytest.approx(estimate("lemaire", res).total.central)  # at 3 / 8


def test_both_are_registered_with_what_they_count_and_their_sources():
    for name in ("lemaire", "lemaire-exact"):
        info = ESTIMATORS[name]
        assert "Lemaire et al." in info.sources and "analytical_energy.py" in info.sources
        assert "qualia" in info.sources and info.includes and info.excludes
    assert "attention products" in ESTIMATORS["lemaire"].excludes
    assert "attention products" in ESTIMATORS["lemaire-exact"].includes
