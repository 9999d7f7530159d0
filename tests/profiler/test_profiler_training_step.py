"""Exact counts of one training step (forward, loss, backward, optimizer) on tiny hand-made models."""

from __future__ import annotations

import copy

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.nets.neurons import BinaryLeaky, fused_kernels
from spikeprof.profiler import OUTSIDE, PHASES, profile_training


def _step(model, x, target, optimizer=None, *, target_net=None, **profile_kw):
    """One update of ``model`` on MSE(model(x), target) under the profiler, every phase marked."""
    optimizer = optimizer or torch.optim.Adam(model.parameters(), lr=1e-3)
    with profile_training(model, target=target_net, optimizer=optimizer, strict=True, **profile_kw) as prof:
        if target_net is not None:
            with prof.phase("target_forward"), torch.no_grad():
                target = target_net(x).detach() * 0.5
        with prof.phase("online_forward"):
            out = model(x)
        with prof.phase("loss"):
            loss = F.mse_loss(out, target)
        optimizer.zero_grad(set_to_none=True)
        with prof.phase("backward"):
            loss.backward()
        with prof.phase("optimizer"):
            optimizer.step()
    return prof.result()


def _counts(layer):
    return (layer.dense_macs, layer.macs, layer.acs, layer.other_adds, layer.other_mults)


def _two_linears(cls=nn.Linear):
    torch.manual_seed(0)
    return nn.Sequential(cls(4, 6), cls(6, 3))


@pytest.mark.parametrize("input_grad", [False, True])
def test_linear_backward_counts_weight_and_input_gradient_products_exactly(input_grad):
    # x (5, 4) -> fc0 (4 -> 6) -> fc1 (6 -> 3); real values everywhere, so every product is MACs.
    model = _two_linears()
    x = torch.randn(5, 4, requires_grad=input_grad)
    result = _step(model, x, torch.randn(5, 3))
    fwd, bwd = result.phase("online_forward"), result.phase("backward")
    # forward: M x K x N MACs and one bias add per output
    assert _counts(fwd.layer("0")) == (5 * 4 * 6, 120, 0, 30, 0)
    assert _counts(fwd.layer("1")) == (5 * 6 * 3, 90, 0, 15, 0)
    # backward of fc1: grad W = grad^T x (90) + grad input = grad W^T (90): 2 x forward; bias grad:
    # one add per output-gradient element (15).
    assert _counts(bwd.layer("1")) == (180, 180, 0, 15, 0)
    # fc0: its input needs no gradient unless x does: 1 x or 2 x forward; bias grad 30 adds.
    products = 240 if input_grad else 120
    assert _counts(bwd.layer("0")) == (products, products, 0, 30, 0)
    # the loss: mse (2 adds, 1 mult per element) forward, its backward (1 add, 2 mults), both outside
    assert _counts(result.phase("loss").layer(OUTSIDE)) == (0, 0, 0, 30, 15)
    assert _counts(bwd.layer(OUTSIDE)) == (0, 0, 0, 15, 30)
    assert [lay.name for lay in bwd.layers] == ["0", "1", OUTSIDE]


def test_module_rules_neither_double_count_nor_miss_the_backward():
    # nn.Linear / nn.Conv2d are counted on entry by their module rule; a subclass without one takes
    # the aten path. Same weights, same step: every phase must count the same.
    class PlainLinear(nn.Linear):
        pass

    class PlainConv(nn.Conv2d):
        pass

    def net(linear, conv):
        torch.manual_seed(1)
        return nn.Sequential(conv(2, 3, 3, stride=2, padding=1), nn.ReLU(), nn.Flatten(), linear(27, 4))

    x, target = torch.randn(2, 2, 5, 5), torch.randn(2, 4)
    fast = _step(net(nn.Linear, nn.Conv2d), x, target)
    plain = _step(net(PlainLinear, PlainConv), x, target)
    for phase in PHASES:
        assert [(lay.name, _counts(lay)) for lay in fast.phase(phase).layers] == [
            (lay.name, _counts(lay)) for lay in plain.phase(phase).layers
        ]
    assert fast.phase("backward").layer("3").dense_macs == 2 * 2 * 27 * 4


def test_conv_backward_counts_weight_and_input_gradients_exactly():
    # conv0: 2 -> 3 channels, k 3, stride 2, padding 1 on 5 x 5: 3 x 3 outputs; conv1: 3 -> 2, k 2: 2 x 2.
    torch.manual_seed(2)
    model = nn.Sequential(nn.Conv2d(2, 3, 3, stride=2, padding=1), nn.Conv2d(3, 2, 2))
    result = _step(model, torch.randn(1, 2, 5, 5), torch.randn(1, 2, 2, 2))
    conv0_dense = 1 * 3 * 9 * (2 * 9)  # N x C_out x outputs x fan-in (padding taps included)
    conv1_dense = 1 * 2 * 4 * (3 * 4)
    assert result.phase("online_forward").layer("0").dense_macs == conv0_dense
    bwd = result.phase("backward")
    # conv1: input gradient (transposed conv) + weight gradient, each the forward's MACs; bias:
    # one add per output-gradient element (1 x 2 x 2 x 2).
    assert _counts(bwd.layer("1")) == (2 * conv1_dense, 2 * conv1_dense, 0, 8, 0)
    # conv0: its input needs no gradient: weight gradient only; bias 1 x 3 x 3 x 3 adds.
    assert _counts(bwd.layer("0")) == (conv0_dense, conv0_dense, 0, 27, 0)


def test_spike_input_makes_the_weight_gradient_accumulates():
    # Binary spikes x (4, 5) into a Linear 5 -> 3: forward ACs = nnz(x) x 3. Weight gradient
    # grad^T (3, 4) @ x (4, 5): only x is a spike tensor, so ACs = nnz(x) x 3, the forward's;
    # input gradient grad (4, 3) @ W (3, 5): real, 4 x 3 x 5 MACs.
    x = torch.tensor([[1.0, 0, 0, 1, 0], [0, 0, 0, 0, 0], [1, 1, 1, 0, 0], [0, 0, 0, 0, 1]])
    x.requires_grad_()
    torch.manual_seed(3)
    model = nn.Sequential(nn.Linear(5, 3))
    result = _step(model, x, torch.randn(4, 3))
    nnz = 6
    assert _counts(result.phase("online_forward").layer("0"))[:3] == (60, 0, nnz * 3)
    assert _counts(result.phase("backward").layer("0"))[:3] == (120, 60, nnz * 3)


def test_spike_input_of_a_strided_padded_conv_gives_its_exact_fan_out_in_the_weight_gradient():
    # Conv 1 -> 2 channels, k 3, stride 2, padding 1 on 4 x 4: outputs o in {0, 1} per axis read
    # i = 2 o - 1 + tap, so input rows / columns 0..3 are read by 1, 2, 1, 1 windows. Spikes at
    # (0, 0), (1, 1), (3, 2): 1 x 1 + 2 x 2 + 1 x 1 = 6 (window, input) pairs, x 2 output channels.
    x = torch.zeros(1, 1, 4, 4)
    x[0, 0, 0, 0] = x[0, 0, 1, 1] = x[0, 0, 3, 2] = 1.0
    torch.manual_seed(4)
    model = nn.Sequential(nn.Conv2d(1, 2, 3, stride=2, padding=1))
    result = _step(model, x, torch.randn(1, 2, 2, 2))
    dense = 1 * 2 * 4 * 9
    assert _counts(result.phase("online_forward").layer("0"))[:3] == (dense, 0, 12)
    # weight gradient only (x needs no gradient): the same 12 events, padding taps excluded
    assert _counts(result.phase("backward").layer("0"))[:3] == (dense, 0, 12)


@pytest.mark.parametrize("path", [{"foreach": False}, {"foreach": True}, {"fused": True}])
def test_adam_counts_its_elementwise_ops_per_parameter_element(path):
    # torch.optim.adam, defaults (no weight decay, no amsgrad), per parameter tensor: step += 1
    # (1 add); exp_avg.lerp_(grad, 1 - beta1) (2 adds, 1 mult); exp_avg_sq.mul_(beta2) (1 scale)
    # .addcmul_(grad, grad, value=1 - beta2) (1 add, 2 mults); sqrt (1 mult); / bias_correction2_sqrt
    # (1 scale); + eps (1 add); param.addcdiv_(exp_avg, denom, value=-step_size) (1 add, 2 mults):
    # per element 5 adds, 8 mults (2 of them scale), per tensor 1 add. fc0: 24 + 6 elements in
    # 2 tensors; fc1: 18 + 3 in 2.
    model = _two_linears()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3, **path)
    before = [p.detach().clone() for p in model.parameters()]
    result = _step(model, torch.randn(5, 4), torch.randn(5, 3), optimizer)
    opt = result.phase("optimizer")
    for name, elements, tensors in (("0", 30, 2), ("1", 21, 2)):
        layer = opt.layer(name)
        assert (layer.other_adds, layer.other_mults) == (5 * elements + tensors, 8 * elements)
        assert layer.scale_ops == 2 * elements
    assert [lay.name for lay in opt.layers] == ["0", "1"]  # nothing outside a parameter's module
    assert all(not torch.equal(a, b) for a, b in zip(before, model.parameters(), strict=True))


def test_adam_ops_go_to_their_own_parameters_module_when_freed_memory_is_reused():
    # torch's one-tensor-at-a-time Adam frees each parameter's sqrt / denom temporaries, and the next
    # (smaller) parameter's temporaries reuse that memory: an owner looked up by address alone
    # would charge them to the previous layer. Each layer: 13 ops per element, 1 per tensor.
    torch.manual_seed(7)
    sizes = [64, 48, 32, 24, 16, 8, 4]
    model = nn.Sequential(*[nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True)])
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3, foreach=False)
    result = _step(model, torch.randn(5, 64), torch.randn(5, 4), optimizer).phase("optimizer")
    expected = {str(i): 13 * sum(p.numel() for p in layer.parameters()) + 2 for i, layer in enumerate(model)}
    assert {lay.name: lay.other_ops for lay in result.layers} == expected


class Block(nn.Module):
    """A parent with its own ops before (x * 3) and after (tanh) its child."""

    def __init__(self):
        super().__init__()
        self.fc = nn.Linear(3, 3)

    def forward(self, x):
        return self.fc(x * 3.0).tanh()


def test_backward_ops_are_attributed_to_the_module_whose_forward_made_them():
    torch.manual_seed(5)
    model = nn.Sequential(Block(), nn.Linear(3, 2))
    x = torch.randn(4, 3, requires_grad=True)
    result = _step(model, x, torch.randn(4, 2), target_net=copy.deepcopy(model))
    bwd = result.phase("backward")
    block, fc = bwd.layer("0"), bwd.layer("0.fc")
    # the parent's own gradients: tanh_backward (1 add, 2 mults per element), grad x 3 (a scale)
    assert (block.dense_macs, block.elementwise_ops, block.scale_ops) == (0, 12 * 3, 12)
    # the child's: weight and input gradients 2 x 36 MACs, bias grad 12 adds
    assert (fc.dense_macs, fc.elementwise_ops) == (72, 12)
    assert [r.forwards for r in result.phases.values()] == [1, 1, 0, 0, 0]
    # the target net's modules count on the online net's rows; its TD arithmetic (x 0.5) outside
    target = result.phase("target_forward")
    assert [lay.name for lay in target.layers] == ["0", "0.fc", "1", OUTSIDE]
    assert target.layer("0.fc").calls == 1 and target.layer(OUTSIDE).scale_ops == 8


def test_lif_backward_counts_the_surrogate_and_the_recurrence_on_both_neuron_paths():
    # T = 3 steps of 4 x 2 neurons. Per neuron-step the arctangent surrogate: mem - th (1 add),
    # 1 + c (mem - th)^2 (addcmul with c != 1: 1 add, 2 mults), grad / that (1 mult); per step but
    # the last the membrane recurrence g[t] += beta g[t + 1] (1 add, 1 mult: the fused kernel's
    # add with alpha; the per-step graph's beta x grad and the engine's gradient sum).
    class Spikes(nn.Module):
        def __init__(self, fused):
            super().__init__()
            self.lif = BinaryLeaky(steps_per_call=3, fused=fused)

        def forward(self, current):
            return self.lif(current)[0]

    def run(fused):
        torch.manual_seed(6)
        model = nn.Sequential(nn.Linear(3, 2), Spikes(fused))
        x = torch.randn(12, 3)
        with fused_kernels(fused):
            return _step(model, x, torch.rand(12, 2)).phase("backward").layer("1.lif")

    neurons = 4 * 2
    expected = (neurons * (3 * 2 + 2 * 1), neurons * (3 * 3 + 2 * 1))
    for fused in (False, True):
        lif = run(fused)
        assert (lif.other_adds, lif.other_mults, lif.dense_macs) == (*expected, 0)


def test_fused_attention_backward_counts_five_products():
    # flop_counter's convention: scores recomputed, dP = dO V^T, dV = P^T dO, dQ = dS K, dK = dS^T Q;
    # L = 2 queries, S = 3 keys, E = 4: 5 x 24 dense MACs; softmax 2 per score + 1 per dO element
    # (adds and mults each), 2 scalings per score.
    class Attention(nn.Module):
        def forward(self, q, k, v):
            return torch.ops.aten._scaled_dot_product_flash_attention_for_cpu(q, k, v, 0.0)[0]

    model = Attention()
    q, k, v = (torch.randn(1, 1, n, 4, requires_grad=True) for n in (2, 3, 3))
    with profile_training(model, strict=True) as prof:
        with prof.phase("online_forward"):
            out = model(q, k, v)
        with prof.phase("backward"):
            (out**2).sum().backward()  # a real-valued output gradient (that of sum() is all ones: spikes)
    layer = prof.result().phase("backward").layer("(root)")
    assert (layer.dense_macs, layer.macs, layer.synaptic_ops) == (120, 120, 5)
    assert (layer.softmax_ops, layer.scale_ops) == (2 * (2 * 6 + 8), 12)


def test_phases_are_checked_and_ops_outside_every_phase_are_not_counted():
    model = _two_linears()
    with profile_training(model) as prof:
        model(torch.randn(2, 4))  # no phase: not counted
        with pytest.raises(SpikeprofError, match="valid choices"):
            with prof.phase("warmup"):
                pass
        with prof.phase("loss"), pytest.raises(SpikeprofError, match="phases do not nest"):
            with prof.phase("backward"):
                pass
    result = prof.result()
    assert all(r.layers == () and r.forwards == 0 for r in result.phases.values())
    with pytest.raises(SpikeprofError, match="inside the profiler"):
        with prof.phase("loss"):
            pass


@pytest.mark.parametrize("kind", ["forward", "training"])
def test_both_profilers_are_one_session_entered_once_and_left_as_found(kind):
    from spikeprof.profiler import profile
    from spikeprof.profiler.session import ProfilingSession

    model = _two_linears()
    prof = profile(model) if kind == "forward" else profile_training(model)
    assert isinstance(prof, ProfilingSession)
    fastpath = torch.backends.mha.get_fastpath_enabled()
    with prof:
        assert not torch.backends.mha.get_fastpath_enabled()  # MHA's fused op would hide its products
        assert all("forward" in m.__dict__ for m in model.modules())
        with pytest.raises(SpikeprofError, match="already active"):
            prof.__enter__()
    assert torch.backends.mha.get_fastpath_enabled() == fastpath
    assert not any("forward" in m.__dict__ for m in model.modules())
