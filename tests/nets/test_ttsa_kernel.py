"""The native kernels (spikeprof.nets.native, ttsa_kernel) against the reference PyTorch paths."""

from __future__ import annotations

import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from spikeprof.nets import encoding, native, ttsa_kernel
from spikeprof.nets.attention import SpikingCrossAttention, TernaryTemporalAttention
from spikeprof.nets.encoding import BernoulliRateEncoder
from spikeprof.nets.lif_kernels import fused_kernels
from spikeprof.nets.neurons import DEFAULT_BETA, reset_neurons

pytestmark = pytest.mark.skipif(native.lib() is None, reason="no C compiler: the kernels cannot be built")


class OpLog(TorchDispatchMode):
    """Records the aten ops it sees, as an op-counting profiler would."""

    def __init__(self):
        super().__init__()
        self.ops: list[str] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.ops.append(str(func.overloadpacket))
        return func(*args, **(kwargs or {}))


@pytest.fixture
def kernel_calls(monkeypatch):
    calls = []
    apply = ttsa_kernel.TTSAMap.apply

    def spy(*args):
        out = apply(*args)
        calls.append(args[0].shape)
        assert out.abs().sum() > 0  # the attention map fired: the test compares something
        return out

    monkeypatch.setattr(ttsa_kernel.TTSAMap, "apply", spy)
    return calls


def _attention(cls, seed: int, **kw):
    torch.manual_seed(seed)
    module = cls(32, 8, 5, beta=DEFAULT_BETA, **kw)
    for p in module.parameters():
        if p.dim() > 1:  # strong weights: every neuron fires a fair share
            torch.nn.init.normal_(p, std=0.6)
    return module


def _forward_backward(module, xq, xkv, fused: bool):
    xq, xkv = xq.clone().requires_grad_(), xkv.clone().requires_grad_()
    module.zero_grad()
    with fused_kernels(fused):
        reset_neurons(module)
        out = module(xq, xkv)
        (out * torch.linspace(-1, 1, out.numel()).view_as(out)).sum().backward()
    return out.detach(), xq.grad, xkv.grad, [p.grad.clone() for p in module.parameters()]


CASES = [(2, 25, 49, None), (3, 13, 40, 0.5), (1, 16, 32, None)]


@pytest.mark.parametrize(("batch", "nq", "nk", "scale"), CASES)
def test_ttsa_kernel_gives_the_reference_output_bit_for_bit_and_its_gradients(batch, nq, nk, scale,
                                                                               kernel_calls):
    module = _attention(TernaryTemporalAttention, batch, attn_scale=scale)
    gen = torch.Generator().manual_seed(nq)
    xq, xkv = torch.randn(5 * batch, nq, 32, generator=gen), torch.randn(5 * batch, nk, 32, generator=gen)
    ref = _forward_backward(module, xq, xkv, fused=False)
    assert kernel_calls == []
    got = _forward_backward(module, xq, xkv, fused=True)
    assert kernel_calls == [(5 * batch, nq, 32)]
    assert torch.equal(got[0], ref[0])
    for g, r in zip(got[1:3] + tuple(got[3]), ref[1:3] + tuple(ref[3]), strict=True):
        torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-5 * r.abs().max().item())


def _plain_ttsa(q, k, v, beta, th, scale, alpha):
    """The reference recurrence written out with autograd (for the Function's own test)."""
    mem, spk, outs = None, None, []
    for t in range(q.shape[0]):
        score = q[t] @ k[t].transpose(-1, -2) * (scale if scale is not None else 1.0)
        mem = score if mem is None else score + beta * mem - th * spk
        fired = (mem > th).float()
        x = mem - th
        surrogate = (alpha / 2) / (1 + (torch.pi / 2 * alpha * x) ** 2)
        spk = fired.detach()
        outs.append((fired + (mem - mem.detach()) * surrogate.detach()) @ v[t])
    return torch.stack(outs)


def _tokens(heads: torch.Tensor) -> torch.Tensor:
    """``[T, H, N, 4]`` per-head tensors (B = 1) as the nets' tokens ``[T, N, H*4]``."""
    return heads.permute(0, 2, 1, 3).flatten(2)


@pytest.mark.parametrize("scale", [None, 0.5])
def test_ttsa_map_function_matches_the_plain_recurrence(scale):
    gen = torch.Generator().manual_seed(7)
    q = torch.randint(-1, 2, (3, 2, 9, 4), generator=gen).float().requires_grad_()
    k = torch.randint(-1, 2, (3, 2, 21, 4), generator=gen).float().requires_grad_()
    v = torch.randn(3, 2, 21, 4, generator=gen).requires_grad_()
    grad = torch.randn(3, 2, 9, 4, generator=gen)
    got = ttsa_kernel.TTSAMap.apply(_tokens(q), _tokens(k), _tokens(v), 3, 2, 0.6, 1.0, scale, 2.0)
    got_grads = torch.autograd.grad(got, (q, k, v), _tokens(grad))
    want = _plain_ttsa(q, k, v, 0.6, 1.0, scale, 2.0)
    want_grads = torch.autograd.grad(want, (q, k, v), grad)
    assert torch.equal(got, _tokens(want.detach()))
    for g, w in zip(got_grads, want_grads, strict=True):
        torch.testing.assert_close(g, w, rtol=1e-5, atol=1e-5)


def test_ttsa_map_function_refuses_other_layouts():
    with pytest.raises(ValueError, match="needs q"):
        ttsa_kernel.TTSAMap.apply(torch.zeros(2, 3, 8), torch.zeros(2, 5, 8), torch.zeros(2, 5, 8),
                                  2, 1, 0.6, 1.0, None, 2.0)


def test_an_op_counting_dispatch_mode_or_a_hook_sees_the_reference_ops_and_neuron_calls(kernel_calls):
    module = _attention(TernaryTemporalAttention, 0)
    xq, xkv = torch.randn(10, 25, 32), torch.randn(10, 49, 32)
    with torch.no_grad(), fused_kernels(True):
        reset_neurons(module)
        plain = module(xq, xkv)
        assert len(kernel_calls) == 1
        log = OpLog()
        with log:
            reset_neurons(module)
            watched = module(xq, xkv)
        calls = []
        handle = module.attn_lif.register_forward_hook(lambda *_: calls.append(1))
        reset_neurons(module)
        hooked = module(xq, xkv)
        handle.remove()
    assert len(kernel_calls) == 1  # neither the watched nor the hooked forward took the kernel
    assert log.ops.count("aten.bmm") == 10 and calls == [1] * 5  # 2 products and 1 neuron call per step
    assert torch.equal(watched, plain) and torch.equal(hooked, plain)


def test_without_the_kernels_the_reference_path_runs(monkeypatch, kernel_calls):
    module = _attention(TernaryTemporalAttention, 1)
    xq, xkv = torch.randn(10, 25, 32), torch.randn(10, 49, 32)
    with torch.no_grad(), fused_kernels(True):
        reset_neurons(module)
        with_kernels = module(xq, xkv)
        monkeypatch.setattr(native, "_LIB", None)
        reset_neurons(module)
        without = module(xq, xkv)
    assert len(kernel_calls) == 1 and torch.equal(with_kernels, without)


def test_ssa_takes_the_cheap_product_order_with_the_same_output_unless_counted():
    module = _attention(SpikingCrossAttention, 2)
    xq, xkv = torch.randn(10, 25, 32), torch.randn(10, 49, 32)
    ref = _forward_backward(module, xq, xkv, fused=False)
    got = _forward_backward(module, xq, xkv, fused=True)
    assert torch.equal(got[0], ref[0]) and ref[0].sum() > 0
    for g, r in zip(got[1:3] + tuple(got[3]), ref[1:3] + tuple(ref[3]), strict=True):
        torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-5 * r.abs().max().item())
    shapes = []

    class Shapes(OpLog):
        def __torch_dispatch__(self, func, types, args=(), kwargs=None):
            if func.overloadpacket == torch.ops.aten.bmm:
                shapes.append(tuple(args[0].shape))
            return func(*args, **(kwargs or {}))

    with torch.no_grad(), fused_kernels(True), Shapes():
        reset_neurons(module)
        module(xq, xkv)
    assert shapes == [(80, 25, 4), (80, 25, 49)]  # (Q K^T) first, then the [Nq, Nk] map times V


@pytest.mark.parametrize("shape", [(4, 3, 15, 15), (1, 1, 7, 9)])
@pytest.mark.parametrize("private", [True, False])
def test_native_rate_encoder_gives_the_reference_spikes_and_leaves_the_same_random_state(shape, private,
                                                                                         monkeypatch):
    assert encoding.native_rng_ok()  # else both runs below would take the reference path
    image = torch.randint(0, 256, shape, dtype=torch.uint8, generator=torch.Generator().manual_seed(4))
    image.view(-1)[:2] = torch.tensor([0, 255], dtype=torch.uint8)
    encoder = BernoulliRateEncoder(5)
    runs = []
    for _ in range(2):
        encoder.seed(11 if private else None)
        torch.manual_seed(11)
        gen = encoder.generator or torch.default_generator
        runs.append((encoder(image), encoder(image[:1]), torch.randint(0, 1 << 30, (3,), generator=gen)))
        monkeypatch.setattr(native, "_LIB", None)  # the second run: torch's random_ and lt
    assert all(torch.equal(a, b) for a, b in zip(*runs, strict=True))
    steps = runs[0][0].view(5, *shape).flatten(1)
    assert steps[:, 0].sum() == 0 and steps[:, 1].sum() == 5  # P = 0 never fires, P = 1 always


def test_kernels_split_across_threads_give_the_same_numbers(monkeypatch):
    from spikeprof.nets import lif_kernels
    from spikeprof.nets.neurons import BinaryLeaky, TernaryLeaky

    gen = torch.Generator().manual_seed(9)
    q = torch.randint(-1, 2, (3 * 2, 20, 12), generator=gen).float().requires_grad_()  # T 3, B 2, H 3
    k = torch.randint(-1, 2, (3 * 2, 33, 12), generator=gen).float().requires_grad_()
    v = torch.randn(3 * 2, 33, 12, generator=gen).requires_grad_()
    current = (torch.randn(3 * 4, 50, generator=gen) * 2).requires_grad_()
    monkeypatch.setattr(lif_kernels, "_GRAIN", 16)  # let even these small calls split
    results = []
    threads = torch.get_num_threads()
    try:
        for n in (1, 3):
            torch.set_num_threads(n)
            out = ttsa_kernel.TTSAMap.apply(q, k, v, 3, 3, 0.6, 1.0, None, 2.0)
            spikes = [make(steps_per_call=3, fused=True)(current)[0] for make in (BinaryLeaky, TernaryLeaky)]
            loss = (out * out).sum() + sum((s * torch.arange(s.numel()).view_as(s)).sum() for s in spikes)
            results.append((out.detach(), *spikes, *torch.autograd.grad(loss, (q, k, v, current))))
    finally:
        torch.set_num_threads(threads)
    assert all(torch.equal(a, b) for a, b in zip(*results, strict=True))


# Each vector branch of the C source, built on this machine: AVX-512 where the CPU has it (the
# default build), AVX2 + FMA, and the portable one-lane-at-a-time code.
BRANCH_FLAGS = {"avx2": ("-mno-avx512f",), "portable": ("-mno-avx512f", "-mno-avx2", "-mno-fma")}


@pytest.fixture(scope="module")
def branch_libs(tmp_path_factory):
    import platform

    if platform.machine() not in ("x86_64", "AMD64"):
        pytest.skip("the vector branches are x86 ones")
    folder = tmp_path_factory.mktemp("kernels")
    return {name: native.build_with(flags, folder / f"{name}.so") for name, flags in BRANCH_FLAGS.items()}


@pytest.mark.parametrize("branch", sorted(BRANCH_FLAGS))
def test_every_vector_branch_gives_the_reference_ttsa_output_and_gradients(branch, branch_libs, monkeypatch,
                                                                          kernel_calls):
    monkeypatch.setattr(native, "_LIB", branch_libs[branch])
    monkeypatch.setattr(native, "_TRIED", True)
    for batch, nq, nk, scale in CASES[:2]:
        module = _attention(TernaryTemporalAttention, batch, attn_scale=scale)
        gen = torch.Generator().manual_seed(nq)
        xq, xkv = torch.randn(5 * batch, nq, 32, generator=gen), torch.randn(5 * batch, nk, 32, generator=gen)
        ref = _forward_backward(module, xq, xkv, fused=False)
        got = _forward_backward(module, xq, xkv, fused=True)
        assert torch.equal(got[0], ref[0])
        for g, r in zip(got[1:3] + tuple(got[3]), ref[1:3] + tuple(ref[3]), strict=True):
            torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-5 * r.abs().max().item())
    assert len(kernel_calls) == 2  # the kernel ran, not the reference path twice
