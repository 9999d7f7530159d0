"""Fused LIF kernels (spikeprof.nets.lif_kernels) against the per-step reference path."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from gymnasium import spaces

from spikeprof.nets import build, native
from spikeprof.nets.encoding import seed_encoders
from spikeprof.nets.lif_kernels import fused_enabled, fused_kernels, set_fused
from spikeprof.nets.neurons import BinaryLeaky, TernaryLeaky, reset_neurons
from spikeprof.profiler import profile
from spikeprof.sim.actions import NUM_ACTIONS

BETAS = (0.6065, 0.9)
SHAPES = ((4,), (3, 5), (2, 3, 4))


def _neurons(beta: float, steps: int, fused: bool):
    yield from (
        BinaryLeaky(beta=beta, threshold=th, inplace=inplace, steps_per_call=steps, fused=fused)
        for th in (0.5, 1.0)
        for inplace in (False, True)
    )
    yield from (
        TernaryLeaky(beta=beta, threshold_pos=pos, threshold_neg=neg, steps_per_call=steps, fused=fused)
        for pos, neg in ((1.0, -4.0), (0.5, -2.0))
    )


def _cases():
    for steps in (1, 2, 5):
        for beta in BETAS:
            for shape in SHAPES:
                yield steps, beta, shape


def _run(neuron, current, grad_spk, grad_mem, calls: int = 2):
    """``calls`` calls continuing the state, then backward of a random linear loss; returns spikes,
    membranes, input gradient and the final state."""
    leaf = current.clone().requires_grad_()
    spikes, mems, loss = [], [], 0
    for _ in range(calls):
        # ``* 1``: a fresh non-leaf per call, so an in-place neuron may build its membrane in it.
        spk, mem = neuron(leaf * 1)
        spikes.append(spk.detach())
        mems.append(mem.detach().clone())
        loss = loss + (spk * grad_spk).sum()
    # The last membrane joins the loss: its gradient runs back through every call's recurrence.
    (loss + (mem * grad_mem).sum()).backward()
    return spikes, mems, leaf.grad, (neuron.mem.detach(), neuron._last_spk.detach())


@pytest.fixture(params=["C", "torch"])
def kernels(request, monkeypatch):
    """The fused path on the C kernels (skipped without a compiler) and on PyTorch ops."""
    if request.param == "torch":
        monkeypatch.setattr(native, "_LIB", None)
    elif native.lib() is None:
        pytest.skip("no C compiler")
    return request.param


@pytest.mark.parametrize(("steps", "beta", "shape"), list(_cases()))
def test_fused_equals_reference_spikes_membranes_and_gradients(steps, beta, shape, kernels):
    gen = torch.Generator().manual_seed(steps * 100 + len(shape))
    batch = 3
    current = torch.randn(steps * batch, *shape, generator=gen) * 2
    grad_spk = torch.randn(current.shape, generator=gen)
    grad_mem = torch.randn(batch, *shape, generator=gen)
    for ref, fused in zip(_neurons(beta, steps, False), _neurons(beta, steps, True), strict=True):
        if getattr(ref, "inplace", False) and steps > 1:
            # The per-step path cannot build T in-place steps in views of one tensor under autograd:
            # compare the in-place fused kernel with the out-of-place reference.
            ref = BinaryLeaky(beta=beta, threshold=ref._threshold, steps_per_call=steps, fused=False)
        expected, got = _run(ref, current, grad_spk, grad_mem), _run(fused, current, grad_spk, grad_mem)
        for exp_spk, got_spk in zip(expected[0], got[0], strict=True):
            assert torch.equal(exp_spk, got_spk), type(fused).__name__
        for exp_mem, got_mem in zip(expected[1], got[1], strict=True):
            assert torch.equal(exp_mem, got_mem)
        torch.testing.assert_close(got[2], expected[2], rtol=1e-5, atol=1e-6)
        assert all(torch.equal(a, b) for a, b in zip(expected[3], got[3], strict=True))
        assert sum(s.abs().sum() for s in expected[0]) > 0  # something fired


def test_in_place_fused_multi_step_equals_the_reference_without_autograd(kernels):
    current = torch.randn(5 * 4, 6, generator=torch.Generator().manual_seed(1)) * 2
    with torch.no_grad():
        ref_spk, ref_mem = BinaryLeaky(inplace=True, steps_per_call=5, fused=False)(current.clone())
        buffer = current.clone()
        spk, mem = BinaryLeaky(inplace=True, steps_per_call=5, fused=True)(buffer)
    assert torch.equal(spk, ref_spk) and torch.equal(mem, ref_mem)
    assert torch.equal(buffer[-4:], mem)  # the trace was built in the input's storage


@pytest.mark.parametrize("make", [BinaryLeaky, TernaryLeaky])
def test_explicit_membrane_and_a_following_per_step_call_continue_identically(make, kernels):
    gen = torch.Generator().manual_seed(2)
    current, start = torch.randn(3 * 2, 4, generator=gen) * 2, torch.randn(2, 4, generator=gen) * 2
    ref, fused = make(steps_per_call=3, fused=False), make(steps_per_call=3, fused=True)
    assert all(torch.equal(a, b) for a, b in zip(ref(current, start), fused(current, start), strict=True))
    for neuron in (ref, fused):
        neuron.steps_per_call, neuron.fused = 1, False  # the per-step path continues the state
    nxt = torch.randn(2, 4, generator=gen)
    assert all(torch.equal(a, b) for a, b in zip(ref(nxt), fused(nxt), strict=True))


def test_switch_and_context_manager():
    assert fused_enabled() is True  # the default
    with fused_kernels(False):
        assert not fused_enabled()
        with fused_kernels(True):
            assert fused_enabled()
            neuron = BinaryLeaky(steps_per_call=2)
            neuron(torch.ones(4))
            assert neuron.mem.grad_fn is None  # no grad needed: the Function ran without a graph
        assert not fused_enabled()
    assert set_fused(False) is True and fused_enabled() is False
    assert set_fused(True) is False and fused_enabled() is True


def _space():
    return spaces.Dict(
        {
            "bev": spaces.Box(0, 255, (1, 64, 64), np.uint8),
            "lidar": spaces.Box(0, 255, (3, 75, 75), np.uint8),
            "bev_stack": spaces.Box(0, 255, (4, 64, 64), np.uint8),
        }
    )


def _batch(model, gen):
    space = _space()
    return {
        k: torch.randint(0, 256, (4, *space[k].shape), generator=gen, dtype=torch.uint8)
        for k in model.input_keys
    }


@pytest.mark.parametrize("variant", ["ttsa", "ssa"])
def test_a_few_adam_steps_give_the_same_losses_on_both_paths(variant):
    losses = {}
    for fused in (False, True):
        torch.manual_seed(0)
        model = build(variant, _space())
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
        gen = torch.Generator().manual_seed(0)
        seed_encoders(model, 0)
        actions = torch.randint(0, NUM_ACTIONS, (4,), generator=gen)
        curve = []
        with fused_kernels(fused):
            for _ in range(3):
                obs, target = _batch(model, gen), torch.rand(4, generator=gen)
                reset_neurons(model)
                q = model(obs).gather(1, actions[:, None])[:, 0]
                loss = torch.nn.functional.smooth_l1_loss(q, target)
                opt.zero_grad()
                loss.backward()
                opt.step()
                curve.append(loss.item())
        losses[fused] = curve
    np.testing.assert_allclose(losses[True], losses[False], rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("variant", ["ttsa", "ssa"])
def test_profiler_counts_are_the_same_on_both_paths(variant):
    torch.manual_seed(0)
    model = build(variant, _space()).eval()
    obs = _batch(model, torch.Generator().manual_seed(3))
    results = []
    for fused in (False, True):
        seed_encoders(model, 0)  # the same input spikes for both paths
        with fused_kernels(fused), torch.no_grad(), profile(model) as prof:
            model(obs)
        results.append(prof.result())
    assert results[0] == results[1]
    assert sum(layer.spikes_pos for layer in results[0].neuron_layers) > 0
