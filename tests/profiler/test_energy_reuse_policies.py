"""Weight reuse policies, the random-access word rule, accumulators sized by one step, and the paper's
worked example: hand-derived on small layers (issue 23)."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import profile
from spikeprof.profiler.energy.estimators import estimate
from spikeprof.profiler.energy.memory import LEVELS
from spikeprof.profiler.energy.models import Context
from spikeprof.profiler.energy.reuse import REUSE_POLICIES, weight_traffic
from spikeprof.profiler.result import LayerProfile, ProfileResult, StepProfile
from spikeprof.reporting.energy_models import parse_spec, parse_specs, valid_specs

F32 = 4
SRAM_8K = 10.0  # pJ per 64-bit access, central (``memory.LEVELS``)
T, B, K, N = 3, 2, 4, 3


def _run(module: nn.Module, x: torch.Tensor) -> ProfileResult:
    with torch.no_grad(), profile(module) as prof:
        module(x)
    return prof.result()


def _batched_linear(x: torch.Tensor) -> ProfileResult:
    torch.manual_seed(0)
    lin = nn.Linear(K, N)  # 12 weights + 3 biases = 60 bytes, read s = T times per call under step
    lin.steps_per_call = T
    return _run(lin, x)


def _real_input() -> torch.Tensor:
    return torch.linspace(0.1, 2.4, T * B * K).reshape(T * B, K)  # no spikes: the dense rule


def _spike_input() -> torch.Tensor:
    return (torch.rand(T * B, K, generator=torch.Generator().manual_seed(1)) < 0.5).float()


@pytest.mark.parametrize("dataflow", ["dense", "event"])
@pytest.mark.parametrize(("reuse", "times"), [("call", 1), ("step", T), ("stationary", 0)])
def test_a_time_batched_linear_reads_its_weights_once_per_call_per_step_or_never(dataflow, reuse, times):
    res = _batched_linear(_real_input())
    layer = res.layer("(root)")
    params = (K * N + N) * F32
    w = weight_traffic(layer, dataflow, reuse)
    assert (w.stream, w.reads) == (times * params, 0)
    est = estimate("memory", res, dataflow=dataflow, reuse=reuse)
    # 60 bytes of weights live in the 8 KiB SRAM: 10 pJ per 8 bytes streamed
    assert est.components["weights"].central == pytest.approx(times * params * SRAM_8K / 8)
    if reuse == "step":  # the recorded traffic is the per-step one (one profile prices all three)
        assert layer.traffic[dataflow].weights == T * params


def test_the_default_policy_is_call():
    res = _batched_linear(_real_input())
    default = estimate("memory", res, dataflow="dense")
    assert default.components == estimate("memory", res, dataflow="dense", reuse="call").components
    assert Context().reuse == "call"


def test_spike_events_read_one_word_per_access_and_biases_follow_the_policy():
    x = _spike_input()
    nnz = int(x.count_nonzero())
    res = _batched_linear(x)
    layer = res.layer("(root)")
    assert layer.acs == nnz * N
    expected = {"call": N * F32, "step": T * N * F32, "stationary": 0}  # bias bytes
    for reuse in REUSE_POLICIES:
        est = estimate("memory", res, dataflow="event", reuse=reuse)
        reads = 0 if reuse == "stationary" else nnz * N  # one 4-byte weight read per AC
        # a random 4-byte read is one 64-bit access (10 pJ), not half of one (5 pJ)
        weights = reads * SRAM_8K + expected[reuse] * SRAM_8K / 8
        assert est.components["weights"].central == pytest.approx(weights)
        # accumulators: a read and a write per AC, each a word access
        assert est.components["state"].central == pytest.approx(2 * nnz * N * SRAM_8K)


def test_accumulators_are_placed_by_one_time_steps_outputs():
    steps, batch, k, n = 5, 4, 2, 256  # one step's outputs 4 x 256 x 4 = 4 KiB; the call's 20 KiB
    lin = nn.Linear(k, n, bias=False)
    lin.steps_per_call = steps
    x = torch.zeros(steps * batch, k)
    x[::3, 0] = 1.0
    res = _run(lin, x)
    ctx = Context(dataflow="event").derive(res)
    assert ctx.acc_level["(root)"].name == LEVELS[0].name  # 8 KiB: one step's 4096 bytes
    assert ctx.act_level["(root)"].name == LEVELS[1].name  # the call's footprint needs 32 KiB
    layer = res.layer("(root)")
    est = estimate("memory", res, dataflow="event")
    assert est.components["state"].central == pytest.approx(2 * layer.acs * SRAM_8K)


def _neuron(name: str, density: float, outputs: int = 1000) -> LayerProfile:
    spikes = round(density * outputs)
    step = StepProfile(0, outputs, spikes, 0, events=spikes)
    return LayerProfile(name, "LIF", "binary", 1, 1, neuron_outputs=outputs, spikes_pos=spikes,
                        events=spikes, steps=(step,))


def test_the_papers_worked_example_is_0_765_pj_per_op():
    flops = 1000  # dense MACs of one time step
    res = ProfileResult("snn", 1, (
        LayerProfile("fc", "Linear", None, 1, 0, dense_macs=5 * flops),
        _neuron("lif1", 0.17), _neuron("lif2", 0.05),
    ))
    worst = estimate("paper:worst", res, num_steps=5).total
    assert worst.is_exact and worst.central / flops == pytest.approx(0.9 * 5 * 0.17) == pytest.approx(0.765)
    glob = estimate("paper", res, num_steps=5).total.central
    assert glob / flops == pytest.approx(0.9 * 5 * 0.11)  # 220 spikes / 2000 outputs
    assert estimate("paper:global", res, num_steps=5).total.central == glob


@pytest.mark.parametrize(("call", "message"), [
    (lambda: estimate("memory", _batched_linear(_real_input()), dataflow="event", reuse="often"),
     "unknown weight reuse policy 'often'; valid choices: call, step, stationary"),
    (lambda: parse_spec("memory:event@often"), "valid choices: call, step, stationary"),
    (lambda: parse_specs(["compute@step"]), "takes no weight reuse policy (@step); only memory does"),
    (lambda: parse_spec("lemaire@call"), "takes no weight reuse policy"),
    (lambda: parse_spec("paper:nope"), "unknown energy model 'paper:nope'; valid choices: paper, compute"),
    (lambda: estimate("paper:nope", _batched_linear(_real_input())), "unknown estimator 'paper:nope'"),
])
def test_bad_policy_and_estimator_names_are_one_line_errors(call, message):
    with pytest.raises(SpikeprofError) as err:
        call()
    assert message in str(err.value) and "\n" not in str(err.value)


def test_spellings_and_the_listed_names():
    assert parse_spec("memory:event@call") == parse_spec("memory:event")  # the default, one column
    step = parse_spec(" memory:event@step ")
    assert (step.spec, step.estimator, step.dataflow, step.reuse) == ("memory:event@step", "memory", "event",
                                                                      "step")
    assert parse_spec("memory:dense@stationary").reuse == "stationary"
    assert parse_spec("paper:global").spec == "paper"
    names = valid_specs()
    for name in ("memory:event@step", "memory:event@stationary", "memory:dense@step", "paper:worst",
                 "hardware:spinnaker1"):
        assert name in names
    assert parse_spec("hardware:spinnaker1").estimator == "hardware:spinnaker1"  # listed and selectable
