"""Neurons, rate encoding and state reset."""

from __future__ import annotations

import math

import pytest
import snntorch as snn
import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.nets.encoding import BernoulliRateEncoder, seed_encoders
from spikeprof.nets.neurons import (
    DEFAULT_BETA,
    BinaryLeaky,
    TernaryLeaky,
    atan_surrogate_grad,
    reset_neurons,
    step_over_time,
)


def run(neuron: nn.Module, currents: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    spikes, mems = [], []
    for current in currents:
        spk, mem = neuron(current)
        spikes.append(spk)
        mems.append(mem)
    return torch.stack(spikes), torch.stack(mems)


def ternary_reference(currents: list[float], beta: float, th_pos: float, th_neg: float):
    """Plain-Python ternary LIF: one membrane, reset by the threshold of the side that fired."""
    mem, last, spikes, mems = 0.0, 0, [], []
    for current in currents:
        reset = th_pos if last == 1 else th_neg if last == -1 else 0.0
        mem = beta * mem + current - reset
        last = 1 if mem >= th_pos else -1 if mem <= th_neg else 0
        spikes.append(last)
        mems.append(mem)
    return spikes, mems


def test_ternary_lif_exact_trace_on_hand_written_currents():
    # beta = 0.5 and dyadic currents: every membrane value is exact in float32.
    currents = torch.tensor([1.5, 0.0, -5.0, 0.0, -3.0, 2.0, 0.8203125, -3.5])
    spikes, mems = run(TernaryLeaky(beta=0.5), currents)
    # t0 +1 (1.5); t1 1.5/2-1 = -0.25; t2 -5.125 -> -1; t3 -2.5625+4 = 1.4375 -> +1 (reset by -4 side);
    # t4 0.71875-3-1; t5 +2; t6 exactly 1.0 -> +1 (inclusive); t7 exactly -4.0 -> -1 (inclusive).
    assert spikes.tolist() == [1, 0, -1, 1, 0, 0, 1, -1]
    assert mems.tolist() == [1.5, -0.25, -5.125, 1.4375, -3.28125, 0.359375, 1.0, -4.0]


def test_ternary_lif_matches_reference_with_paper_thresholds():
    gen = torch.Generator().manual_seed(3)
    currents = torch.randn(40, generator=gen) * 3
    spikes, mems = run(TernaryLeaky(), currents)
    ref_spikes, ref_mems = ternary_reference(currents.tolist(), DEFAULT_BETA, 1.0, -4.0)
    assert spikes.tolist() == ref_spikes
    assert torch.allclose(mems, torch.tensor(ref_mems), atol=1e-5)
    assert {1, -1} <= set(ref_spikes)  # both sides exercised


def test_ternary_thresholds_are_constructor_arguments():
    # Currents that fire +1 / -1 under thresholds (+2, -1) but not under the defaults (+1, -4) and back.
    currents = torch.tensor([2.0, -2.0, 0.0])
    custom, custom_mem = run(TernaryLeaky(beta=0.5, threshold_pos=2.0, threshold_neg=-1.0), currents)
    # t0 2.0 -> +1; t1 1.0 - 2.0 - 2 (reset +2) = -3.0 -> -1; t2 -1.5 + 1 (reset -1) = -0.5 -> 0
    assert custom.tolist() == [1, -1, 0]
    assert custom_mem.tolist() == [2.0, -3.0, -0.5]
    default, _ = run(TernaryLeaky(beta=0.5), torch.tensor([0.9, -3.9]))
    assert default.tolist() == [0, 0]


def test_ternary_gradient_flows_through_both_sides():
    mem_values = torch.tensor([0.9, -3.9, -1.5, 20.0])  # near +1, near -4, between, far above
    current = mem_values.clone().requires_grad_(True)
    spk, _ = TernaryLeaky()(current)  # first step: mem == current
    spk.sum().backward()
    expected = atan_surrogate_grad(mem_values - 1.0) + atan_surrogate_grad(mem_values + 4.0)
    assert torch.allclose(current.grad, expected)
    assert current.grad[0] > 0.5 and current.grad[1] > 0.5  # each threshold's own bump
    assert current.grad[3] < 0.01


def test_binary_leaky_matches_stock_snntorch_leaky():
    gen = torch.Generator().manual_seed(0)
    currents = torch.rand(12, 64, generator=gen) * 1.5
    ours = BinaryLeaky(beta=DEFAULT_BETA, threshold=1.0)
    stock = snn.Leaky(beta=DEFAULT_BETA, threshold=1.0, reset_mechanism="subtract")
    x1 = currents.clone().requires_grad_(True)
    x2 = currents.clone().requires_grad_(True)
    s1, m1 = run(ours, x1)
    s2, m2 = run(stock, x2)
    assert torch.equal(s1, s2)
    assert s1.sum() > 50  # the comparison is not vacuous
    assert torch.allclose(m1, m2, atol=1e-6)
    weights = torch.randn(12, 64, generator=gen)
    (s1 * weights).sum().backward()
    (s2 * weights).sum().backward()
    assert torch.allclose(x1.grad, x2.grad, atol=1e-5)


def test_inplace_binary_leaky_gives_the_same_spikes_and_gradients():
    gen = torch.Generator().manual_seed(1)
    currents = torch.rand(6, 100, generator=gen) * 2
    results = []
    for inplace in (False, True):
        x = currents.clone().requires_grad_(True)
        neuron = BinaryLeaky(inplace=inplace)
        spikes = [neuron(x[t] * 1.0)[0] for t in range(6)]  # fresh temporaries, as the attention passes
        torch.stack(spikes).sum().backward()
        results.append((torch.stack(spikes), x.grad))
    assert torch.equal(results[0][0], results[1][0])
    assert torch.allclose(results[0][1], results[1][1])


def test_spike_alphabets():
    x = torch.randn(8, 1000) * 4
    binary, _ = run(BinaryLeaky(), x)
    ternary, _ = run(TernaryLeaky(), x)
    assert set(binary.unique().tolist()) == {0.0, 1.0}
    assert set(ternary.unique().tolist()) == {-1.0, 0.0, 1.0}


def test_proposition_2_negative_alignment_lost_by_binary_kept_by_ternary():
    # q^T k > 0 driven by negative-negative dimensions (Proposition 2 of the paper).
    q = torch.tensor([-2.5, -2.5, 0.9])
    k = torch.tensor([-2.5, -2.5, -0.9])
    assert float(q @ k) > 0
    T = 5

    def score(neuron_cls) -> float:
        nq, nk = neuron_cls(), neuron_cls()
        return sum(float(nq(q)[0] @ nk(k)[0]) for _ in range(T))

    assert score(BinaryLeaky) == 0.0
    assert score(TernaryLeaky) > 0.0


def test_reset_neurons_reaches_nested_neurons_only_of_that_model():
    class Inner(nn.Module):
        def __init__(self):
            super().__init__()
            self.lif = BinaryLeaky()
            self.tsn = TernaryLeaky()
            self.stock = snn.Leaky(beta=0.5)

    model = nn.Sequential(nn.Linear(2, 2), nn.Sequential(Inner()))
    other = Inner()
    x = torch.full((3,), 0.7)
    for neuron in (*model[1][0].children(), *other.children()):
        neuron(x)
        neuron(x)
    assert reset_neurons(model) == 3
    for neuron in model[1][0].children():
        assert neuron.mem.numel() == 0
        spk, mem = neuron(x)  # starts again from zero: the first step's membrane is the input
        assert torch.equal(mem, x)
    for neuron in other.children():
        assert neuron.mem.numel() == 3 and not torch.equal(neuron.mem, x)


def test_step_over_time_calls_a_per_step_neuron_once_per_step_in_order():
    neuron = snn.Leaky(beta=1.0, threshold=100.0)
    seen = []
    neuron.register_forward_hook(lambda mod, args, out: seen.append(args[0].clone()))
    T, B = 4, 3
    current = torch.arange(T * B * 2, dtype=torch.float32).view(T * B, 2)
    step_over_time(neuron, current, T)
    assert len(seen) == T
    for t in range(T):
        assert torch.equal(seen[t], current[t * B : (t + 1) * B])


@pytest.mark.parametrize(
    "make",
    [
        lambda steps=1: BinaryLeaky(beta=0.7, threshold=0.5, steps_per_call=steps),
        lambda steps=1: TernaryLeaky(beta=0.7, steps_per_call=steps),
    ],
    ids=["binary", "ternary"],
)
def test_multi_step_call_equals_one_call_per_step(make):
    T, B = 5, 3
    current = torch.randn(T * B, 4, generator=torch.Generator().manual_seed(0)) * 2
    stepwise, multistep = make(), make(T)
    expected = torch.cat([stepwise(step)[0] for step in current.split(B)])
    spikes, mem = multistep(current)
    assert torch.equal(spikes, expected) and expected.abs().sum() > 0
    assert torch.equal(mem, stepwise.mem)
    assert torch.equal(step_over_time(make(T), current, T), expected)  # one call
    assert torch.equal(step_over_time(make(), current, T), expected)  # T calls
    with pytest.raises(ValueError, match="not a multiple of num_steps"):
        make(4)(current)
    with pytest.raises(SpikeprofError, match="steps_per_call=4 steps per call, not 1 or 5"):
        step_over_time(make(4), current, T)
    with pytest.raises(SpikeprofError, match="steps_per_call must be a positive int"):
        make(0)


def test_step_over_time_makes_one_call_of_a_neuron_with_steps_per_call_T():
    neuron = BinaryLeaky(beta=0.5, steps_per_call=3)
    calls = []
    neuron.register_forward_hook(lambda mod, args, out: calls.append(args[0].shape))
    spikes = step_over_time(neuron, torch.full((6, 2), 2.0), 3)
    assert calls == [(6, 2)] and spikes.shape == (6, 2) and spikes.sum() == 12


def test_explicit_membrane_recomputes_the_reset_for_both_neurons():
    # mem 1.5 was over threshold: the next step subtracts the threshold (reset by the last spike).
    binary, ternary = BinaryLeaky(beta=0.5, threshold=1.0), TernaryLeaky(beta=0.5)
    spk, mem = binary(torch.tensor([0.2]), torch.tensor([1.5]))
    torch.testing.assert_close(mem, torch.tensor([0.2 + 0.75 - 1.0]))
    spk, mem = ternary(torch.tensor([0.0, 0.0]), torch.tensor([1.5, -5.0]))
    torch.testing.assert_close(mem, torch.tensor([0.75 - 1.0, -2.5 + 4.0]))


def test_binary_leaky_state_dict_keys_are_snn_leakys():
    assert set(BinaryLeaky(steps_per_call=5).state_dict()) == set(snn.Leaky(beta=0.5).state_dict())


def test_rate_encoder_is_reproducible_from_a_seed_and_has_the_right_rate():
    enc = BernoulliRateEncoder(num_steps=5)
    x = torch.tensor([0.0, 0.25, 0.5, 1.0]).repeat(2000, 1)
    enc.seed(7)
    a = enc(x)
    torch.manual_seed(123)  # the global RNG does not matter once seeded
    enc.seed(7)
    b = enc(x)
    enc.seed(8)
    c = enc(x)
    assert a.shape == (5 * 2000, 4)
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert set(a.unique().tolist()) <= {0.0, 1.0}
    rates = a.mean(0)
    assert rates[0] == 0 and rates[3] == 1
    assert abs(rates[1] - 0.25) < 0.01 and abs(rates[2] - 0.5) < 0.01


def test_rate_encoder_on_raw_uint8_images_fires_with_probability_x_over_255():
    enc = BernoulliRateEncoder(num_steps=5)
    image = torch.tensor([0, 51, 128, 255], dtype=torch.uint8).repeat(3000, 1)
    enc.seed(1)
    a = enc(image)
    enc.seed(1)
    assert torch.equal(a, enc(image))
    assert a.dtype == torch.float32 and a.shape == (5 * 3000, 4)
    rates = a.mean(0)
    assert rates[0] == 0 and rates[3] == 1
    assert abs(rates[1] - 51 / 255) < 0.01 and abs(rates[2] - 128 / 255) < 0.01
    # Steps are independent draws, not copies of one.
    steps = a.view(5, 3000, 4)
    assert not torch.equal(steps[0], steps[1])


def test_seed_encoders_finds_nested_encoders():
    model = nn.Sequential(nn.Sequential(BernoulliRateEncoder(3)), BernoulliRateEncoder(2))
    assert seed_encoders(model, 5) == 2
    assert seed_encoders(nn.Linear(2, 2), 5) == 0


def test_default_beta_is_from_tau_m_2():
    assert DEFAULT_BETA == pytest.approx(math.exp(-0.5))


def test_binary_leaky_uses_the_threshold_and_beta_it_loads():
    source = BinaryLeaky(beta=0.5, threshold=0.5)
    neuron = BinaryLeaky(beta=0.9, threshold=1.0)
    neuron.load_state_dict(source.state_dict())
    current = torch.full((1, 3), 0.6)
    spk, mem = neuron(current)
    assert spk.tolist() == [[1.0, 1.0, 1.0]]  # 0.6 >= 0.5: fires with the loaded threshold
    spk, mem = neuron(current)  # 0.5 * 0.6 + 0.6 - 0.5 (reset) = 0.4 with the loaded beta
    torch.testing.assert_close(mem, torch.full((1, 3), 0.4))


def test_binary_leaky_refuses_state_it_cannot_represent():
    state = BinaryLeaky().state_dict()
    state["graded_spikes_factor"] = torch.tensor(2.0)
    with pytest.raises(RuntimeError, match="unit spikes and reset by subtraction only"):
        BinaryLeaky().load_state_dict(state)
