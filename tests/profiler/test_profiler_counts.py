"""Exact integer op counts of the profiler on tiny hand-made models."""

from __future__ import annotations

import itertools

import pytest
import snntorch as snn
import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import profile


class LinearLifLinear(nn.Module):
    """fc1 (about 2 x identity, no bias) -> snn.Leaky (init_hidden=False) over T steps -> fc2."""

    def __init__(self, num_steps: int = 3):
        super().__init__()
        self.num_steps = num_steps
        self.fc1 = nn.Linear(4, 4, bias=False)
        self.lif = snn.Leaky(beta=0.5, threshold=1.0)
        self.fc2 = nn.Linear(4, 2)
        with torch.no_grad():
            self.fc1.weight.copy_(2 * torch.eye(4))
            self.fc1.weight[3, 2] = 0.7  # reads an input that is always 0; makes the weight non-spike
            self.fc2.weight.fill_(0.5)
            self.fc2.bias.fill_(0.25)

    def forward(self, x):
        mem = self.lif.init_leaky()
        outs = []
        for _ in range(self.num_steps):
            spk, mem = self.lif(self.fc1(x), mem)
            outs.append(self.fc2(spk))
        return torch.stack(outs)


def test_linear_lif_linear_counts_are_exact():
    # Currents 2 x (x / 2): sample 0 gets [2.0, 0.6, 0.0, -1.0], sample 1 gets [1.5, 0, 0, 0].
    # LIF, beta 0.5, threshold 1, subtract reset (by last step's spike):
    #   2.0: mem 2, 2, 2 -> spikes at t = 0, 1, 2; 0.6: mem 0.6, 0.9, 1.05 -> spike at t = 2
    #   1.5: mem 1.5, 1.25, 1.125 -> spikes at t = 0, 1, 2.      => per step 2, 2, 3 spikes of 8.
    x = torch.tensor([[2.0, 0.6, 0.0, -1.0], [1.5, 0.0, 0.0, 0.0]]) / 2
    model = LinearLifLinear(num_steps=3).eval()
    with torch.no_grad(), profile(model) as prof:
        model(x)
    result = prof.result()
    assert result.forwards == 1
    fc1, lif, fc2 = result.layer("fc1"), result.layer("lif"), result.layer("fc2")

    # fc1: real input, real weights -> all MACs: T x B x in x out.
    assert (fc1.dense_macs, fc1.macs, fc1.acs) == (3 * 2 * 4 * 4, 96, 0)
    assert fc1.input_nnz == 3 * 4 and fc1.input_numel == 3 * 8  # 4 non-zero inputs per step
    # LIF: spikes per step and membrane updates (3 ops per neuron-step + 1 reset per spike).
    assert lif.spike_kind == "binary" and lif.calls == 3
    assert [(s.t, s.spikes_pos, s.spikes_neg, s.neuron_outputs) for s in lif.steps] == [
        (0, 2, 0, 8),
        (1, 2, 0, 8),
        (2, 3, 0, 8),
    ]
    assert lif.density == pytest.approx(7 / 24)
    assert lif.neuron_ops == 24 * 3 + 7
    assert lif.dense_macs == 0 and lif.elementwise_ops == 0  # its own tensor ops are not double counted
    # fc2: spike input -> ACs = nnz x fan-out (2 outputs), no MACs; bias adds are elementwise.
    assert (fc2.dense_macs, fc2.macs, fc2.acs) == (3 * 2 * 4 * 2, 0, 7 * 2)
    assert fc2.input_density == pytest.approx(7 / 24)
    assert fc2.elementwise_ops == 3 * 2 * 2
    assert result.total("acs") == 14 and result.unclassified == ()


def _conv_acs_reference(x: torch.Tensor, weight_shape, stride, padding, dilation, groups) -> int:
    """Brute force: for every output window and tap, count reads of a non-zero, in-bounds input."""
    n, c_in, h, w = x.shape
    c_out, c_per_group, kh, kw = weight_shape
    oh = (h + 2 * padding - dilation * (kh - 1) - 1) // stride + 1
    ow = (w + 2 * padding - dilation * (kw - 1) - 1) // stride + 1
    outs_per_group = c_out // groups
    total = 0
    for b, oc, i, j in itertools.product(range(n), range(c_out), range(oh), range(ow)):
        group = oc // outs_per_group
        for ci, ki, kj in itertools.product(range(c_per_group), range(kh), range(kw)):
            r, s = i * stride - padding + ki * dilation, j * stride - padding + kj * dilation
            if 0 <= r < h and 0 <= s < w and x[b, group * c_per_group + ci, r, s] != 0:
                total += 1
    return total


def test_conv_with_padding_and_stride_counts_hand_computed_case():
    # 3x3 kernel, stride 2, padding 1 on 5x5: a spike at (0, 0) is read by 1 x 1 windows, one
    # at (1, 1) by 2 x 2 windows; 2 output channels -> ACs = 2 * (1 + 4) = 10.
    conv = nn.Conv2d(1, 2, 3, stride=2, padding=1, bias=False)
    x = torch.zeros(1, 1, 5, 5)
    x[0, 0, 0, 0] = x[0, 0, 1, 1] = 1.0
    with torch.no_grad(), profile(conv) as prof:
        conv(x)
    layer = prof.result().layer("(root)")
    assert (layer.dense_macs, layer.macs, layer.acs) == (2 * 3 * 3 * 9, 0, 10)
    assert layer.input_nnz == 2 and layer.input_numel == 25


@pytest.mark.parametrize(
    ("c_in", "c_out", "k", "stride", "padding", "dilation", "groups"),
    [(3, 4, 3, 2, 1, 1, 1), (4, 6, 3, 1, 2, 2, 2), (2, 2, 5, 3, 0, 1, 1)],
)
def test_conv_acs_match_brute_force_for_ternary_input(c_in, c_out, k, stride, padding, dilation, groups):
    gen = torch.Generator().manual_seed(1)
    x = torch.randint(-1, 2, (2, c_in, 9, 8), generator=gen).float()  # ternary, with -1s
    conv = nn.Conv2d(c_in, c_out, k, stride=stride, padding=padding, dilation=dilation, groups=groups)
    with torch.no_grad(), profile(conv) as prof:
        out = conv(x)
    layer = prof.result().layer("(root)")
    expected = _conv_acs_reference(x, conv.weight.shape, stride, padding, dilation, groups)
    assert layer.acs == expected and layer.macs == 0
    assert layer.dense_macs == out.numel() * (c_in // groups) * k * k
    assert layer.elementwise_ops == out.numel()  # bias adds


def test_conv_on_real_input_is_all_macs():
    conv = nn.Conv2d(2, 3, 3, padding=1)
    with torch.no_grad(), profile(conv) as prof:
        conv(torch.rand(1, 2, 6, 6) + 0.1)
    layer = prof.result().layer("(root)")
    assert layer.acs == 0 and layer.macs == layer.dense_macs == 3 * 36 * 2 * 9


class Product(nn.Module):
    def forward(self, a, b):
        return a @ b


def test_binary_times_binary_matmul_counts_coincidences():
    a = torch.tensor([[1.0, 0.0, 1.0], [1.0, 1.0, 0.0]])
    b = torch.tensor([[1.0, 1.0], [0.0, 1.0], [1.0, 0.0]])
    # Non-zeros per inner index: A columns (2, 1, 1), B rows (2, 1, 1) -> 4 + 1 + 1 coincidences.
    model = Product()
    with torch.no_grad(), profile(model) as prof:
        model(a, b)
    layer = prof.result().layer("(root)")
    assert (layer.dense_macs, layer.macs, layer.acs) == (12, 0, 6)
    assert layer.input_nnz == 4 + 4 and layer.input_numel == 12


def test_batched_binary_attention_scores_count_coincidences_per_head():
    gen = torch.Generator().manual_seed(0)
    q = (torch.rand(2, 3, 5, 4, generator=gen) < 0.4).float()  # (B, H, L, d)
    k = (torch.rand(2, 3, 6, 4, generator=gen) < 0.4).float()
    model = Product()
    with torch.no_grad(), profile(model) as prof:
        model(q, k.transpose(-2, -1))
    layer = prof.result().layer("(root)")
    expected = int(torch.einsum("bhld,bhsd->", q, k).item())  # pairs with q_ld = k_sd = 1
    assert layer.acs == expected and layer.macs == 0 and layer.dense_macs == 2 * 3 * 5 * 6 * 4


def test_ternary_times_real_matmul_counts_accumulates_for_minus_one_too():
    t = torch.tensor([[1.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # 3 non-zeros, two of them -1
    w = torch.tensor([[0.5, 1.5, 2.0, 3.0], [1.0, 2.0, 3.0, 4.0], [0.1, 0.2, 0.3, 0.4]])
    model = Product()
    with torch.no_grad(), profile(model) as prof:
        model(t, w)
        model(w.T, t.T)  # real (4x3) @ ternary (3x2): nnz 3 x 4 rows of the real operand
    layer = prof.result().layer("(root)")
    assert layer.dense_macs == 24 + 24 and layer.macs == 0 and layer.acs == 3 * 4 + 3 * 4


def test_real_times_real_matmul_is_all_macs_and_einsum_is_seen():
    gen = torch.Generator().manual_seed(0)
    a, b = torch.rand(2, 3, 4, generator=gen) + 0.5, torch.rand(2, 4, 5, generator=gen) + 0.5

    class Einsum(nn.Module):
        def forward(self, a, b):
            return torch.einsum("bij,bjk->bik", a, b)

    model = Einsum()
    with torch.no_grad(), profile(model) as prof:
        model(a, b)
    layer = prof.result().layer("(root)")
    assert layer.macs == layer.dense_macs == 2 * 3 * 4 * 5 and layer.acs == 0


class SharedTwice(nn.Module):
    def __init__(self):
        super().__init__()
        self.fc = nn.Linear(3, 3)
        self.alias = self.fc  # the same module under a second name
        self.lif = snn.Leaky(beta=0.5, init_hidden=True)

    def forward(self, x):
        h = self.lif(self.fc(x))
        return self.lif(self.alias(h))


def test_shared_module_called_twice_sums_both_calls_under_one_name():
    model = SharedTwice()
    with torch.no_grad():
        model.fc.weight.copy_(torch.tensor([[2.0, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 3.0]]))
        model.fc.bias.zero_()
    x = torch.tensor([[2.0, 1.5, 0.0]])
    with torch.no_grad(), profile(model) as prof:
        model(x)
    result = prof.result()
    assert "alias" not in [layer.name for layer in result.layers]
    fc, lif = result.layer("fc"), result.layer("lif")
    assert fc.calls == 2 and fc.dense_macs == 2 * 9
    # First call: real input -> 9 MACs, currents (4, 0.75, 0) -> spikes (1, 0, 0).
    # Second call: spike input (1, 0, 0) -> 1 non-zero x 3 outputs = 3 ACs.
    assert (fc.macs, fc.acs) == (9, 3)
    assert [(s.t, s.spikes_pos) for s in lif.steps] == [(0, 1), (1, 1)]  # the 2nd call is step 1


def test_counts_are_exact_integers_beyond_float32_precision():
    spikes = torch.ones(4096, 4096)  # 2^24 ones: float32 sums stop being exact here
    w = torch.full((4096, 3), 0.5)
    model = Product()
    with torch.no_grad(), profile(model) as prof:
        model(spikes, w)
        real = torch.linspace(0.5, 1.5, 4096).unsqueeze(1)
        model(real, torch.tensor([[1.0, 2.0, 3.0]]))  # a small dense product: both operands are inputs
    layer = prof.result().layer("(root)")
    assert layer.acs == 4096 * 4096 * 3
    assert layer.macs == 4096 * 3
    assert isinstance(layer.acs, int) and layer.input_nnz == (4096 * 4096 + 4096 * 3) + (4096 + 3)


def test_binary_weights_times_real_input_count_weight_side_accumulates():
    fc = nn.Linear(3, 2, bias=False)
    with torch.no_grad():
        fc.weight.copy_(torch.tensor([[1.0, 0.0, 1.0], [0.0, 0.0, 1.0]]))  # binary weights, 3 non-zeros
    with torch.no_grad(), profile(fc) as prof:
        fc(torch.tensor([[0.3, 0.7, 1.9], [0.2, 0.4, 0.6]]))
    layer = prof.result().layer("(root)")
    assert (layer.macs, layer.acs) == (0, 3 * 2)  # each non-zero weight used once per sample
    assert layer.input_numel == 6  # the weight is not an input


def test_ops_outside_the_model_forward_are_not_counted():
    fc = nn.Linear(3, 3)
    with torch.no_grad(), profile(fc) as prof:
        x = torch.rand(2, 3) @ torch.rand(3, 3)  # the caller's own arithmetic
        fc(x).argmax()
    result = prof.result()
    assert result.total("dense_macs") == 2 * 3 * 3 and result.forwards == 1


def test_unclassified_op_is_reported_and_strict_mode_raises():
    class Odd(nn.Module):
        def forward(self, x):
            return torch.special.bessel_j0(x)  # no counting rule, not decomposable

    model = Odd()
    with torch.no_grad(), profile(model) as prof:
        model(torch.rand(4))
    (op,) = prof.result().unclassified
    assert (op.layer, op.calls) == ("(root)", 1) and "bessel_j0" in op.op
    with pytest.raises(SpikeprofError, match="bessel_j0"), torch.no_grad(), profile(model, strict=True):
        model(torch.rand(4))


def test_profiler_rejects_bad_arguments():
    with pytest.raises(SpikeprofError, match="valid choices: forward, manual"):
        profile(nn.Linear(2, 2), sequence="steps")
    with pytest.raises(SpikeprofError, match="torch.nn.Module"):
        profile(lambda x: x)


def test_transposed_conv_acs_count_only_outputs_inside_the_crop():
    gen = torch.Generator().manual_seed(2)
    x = (torch.rand(1, 2, 5, 6, generator=gen) < 0.5).float()
    deconv = nn.ConvTranspose2d(2, 3, 3, stride=2, padding=1, output_padding=1, bias=False)
    with torch.no_grad(), profile(deconv) as prof:
        out = deconv(x)
    layer = prof.result().layer("(root)")
    # Reference: scatter every spike through an all-ones kernel; each output counts its reads.
    ones = torch.ones_like(deconv.weight)
    reference = torch.nn.functional.conv_transpose2d(x, ones, stride=2, padding=1, output_padding=1)
    assert layer.acs == int(reference.sum().item()) and layer.macs == 0
    assert layer.dense_macs == x.numel() * 3 * 9 and out.shape[-2:] == (10, 12)


def test_binary_weights_and_binary_input_conv_counts_coincidences():
    gen = torch.Generator().manual_seed(4)
    conv = nn.Conv2d(2, 3, 3, padding=1, bias=False)
    with torch.no_grad():
        conv.weight.copy_((torch.rand(conv.weight.shape, generator=gen) < 0.5).float())
    x = (torch.rand(1, 2, 6, 6, generator=gen) < 0.5).float()
    with torch.no_grad(), profile(conv) as prof:
        out = conv(x)
    layer = prof.result().layer("(root)")
    assert layer.acs == int(out.sum().item()) and layer.macs == 0  # products of 0/1 values


def test_matrix_vector_and_dot_products_are_counted_per_operand():
    class VectorOps(nn.Module):
        def forward(self, a, v, w):
            return torch.mv(a, v), torch.dot(v, w)

    a = torch.tensor([[0.5, 1.5, 2.5], [1.0, 2.0, 3.0]])  # real (2x3)
    v = torch.tensor([1.0, 0.0, 1.0])  # binary, 2 non-zeros
    w = torch.tensor([1.0, 1.0, 0.0])  # binary: v and w coincide at index 0 only
    model = VectorOps()
    with torch.no_grad(), profile(model) as prof:
        model(a, v, w)
    layer = prof.result().layer("(root)")
    assert layer.dense_macs == 6 + 3
    assert (layer.macs, layer.acs) == (0, 2 * 2 + 1)  # mv: nnz(v) x 2 rows; dot: 1 coincidence


def test_backward_pass_is_not_counted_as_forward_work():
    x = torch.tensor([[2.0, 0.6, 0.0, -1.0], [1.5, 0.0, 0.0, 0.0]]) / 2
    model = LinearLifLinear(num_steps=3)
    with torch.no_grad(), profile(model) as prof:
        model(x)
    forward_only = prof.result()
    with profile(model) as prof:
        model(x).sum().backward()  # surrogate-gradient backward through the LIF
    with_backward = prof.result()
    assert model.fc1.weight.grad is not None
    for column in ("dense_macs", "macs", "acs", "other_ops", "neuron_outputs"):
        assert with_backward.total(column) == forward_only.total(column), column


def test_profiler_leaves_modules_as_they_were_also_after_an_error():
    model = LinearLifLinear(num_steps=2).eval()
    custom = model.fc2.forward  # an instance-level forward of the user's own must come back
    model.fc2.forward = lambda x: custom(x) * 2
    own_fc2 = model.fc2.forward
    with torch.no_grad(), pytest.raises(RuntimeError), profile(model):
        model(torch.zeros(1, 5))  # wrong width: fc1 raises inside the profiled forward
    assert "forward" not in model.__dict__ and "forward" not in model.fc1.__dict__
    assert model.fc2.forward is own_fc2
    with torch.no_grad(), profile(model) as prof:  # and it profiles again from a clean state
        model(torch.ones(1, 4))
    result = prof.result()
    assert result.forwards == 1 and result.layer("fc1").calls == 2


def test_user_hooks_still_run_and_a_pre_hook_changed_input_is_what_is_counted():
    fc = nn.Linear(3, 2, bias=False)
    seen = []
    fc.register_forward_pre_hook(lambda m, args: (torch.zeros_like(args[0]),))  # every input -> 0
    fc.register_forward_hook(lambda m, args, out: seen.append(out.shape))
    model = nn.Sequential(fc).eval()
    with torch.no_grad(), profile(model) as prof:
        model(torch.ones(4, 3))
    layer = prof.result().layer("0")
    assert seen == [torch.Size([4, 2])]
    # The Linear read the hook's all-zero input: a spike tensor with no events -> 0 ACs, 0 MACs.
    assert (layer.dense_macs, layer.macs, layer.acs, layer.input_nnz) == (4 * 3 * 2, 0, 0, 0)


def _spike_pattern(kind: str, shape: tuple[int, int]) -> torch.Tensor:
    gen = torch.Generator().manual_seed(1)
    mask = torch.rand(shape, generator=gen) < 0.3
    signs = torch.where(torch.rand(shape, generator=gen) < 0.5, -1.0, 1.0)
    x = mask * signs * 0.3  # {0, +-0.3}: scaled ternary spikes
    if kind == "almost":
        x[0, 0] = torch.nextafter(torch.tensor(0.3), torch.tensor(0.0))  # one value 1 ulp below c
    elif kind == "nan":
        x[0, 0] = float("nan")
    elif kind == "inf_only":
        x = torch.where(mask, float("inf"), 0.0)  # {0, inf}: one magnitude, but not a finite spike
    elif kind == "zero":
        x = torch.zeros(shape)
    return x


@pytest.mark.parametrize("rows", [4, 64])  # 4 x 1024 is a deferred copy, 64 x 1024 reduced at once
@pytest.mark.parametrize("kind", ["spikes", "almost", "nan", "inf_only", "zero"])
def test_spike_operand_test_is_exact_for_small_and_large_operands(kind, rows):
    x = _spike_pattern(kind, (rows, 1024))
    model = nn.Sequential(nn.Linear(1024, 3, bias=False))
    with torch.no_grad(), profile(model) as prof:
        model(x)
    layer = prof.result().layer("0")
    dense = rows * 1024 * 3
    assert layer.dense_macs == dense
    nnz = int(torch.count_nonzero(x))
    if kind in ("spikes", "zero"):
        assert (layer.macs, layer.acs) == (0, nnz * 3)
    else:
        assert (layer.macs, layer.acs) == (dense, 0)
    if kind != "nan":  # a NaN input counts as a zero in input_nnz (sign(NaN) is 0)
        assert layer.input_nnz == nnz


def _without_fields(layer, *names):
    return {k: v for k, v in vars(layer).items() if k not in names}


def _leaf_cases():
    from spikeprof.nets.attention import TokenBatchNorm
    from spikeprof.nets.encoding import BernoulliRateEncoder

    spikes = (torch.rand(6, 4, 9, 9, generator=torch.Generator().manual_seed(0)) < 0.3).float()
    real = torch.randn(6, 4, 9, 9, generator=torch.Generator().manual_seed(1))
    running = nn.BatchNorm2d(4)
    running.running_mean.uniform_(-1, 1)
    return [
        ("linear-bias-real", nn.Linear(9, 5), real),
        ("linear-nobias-spikes", nn.Linear(9, 5, bias=False), spikes),
        ("conv-pad-stride-spikes", nn.Conv2d(4, 6, 3, stride=2, padding=1), spikes),
        ("conv-groups-real", nn.Conv2d(4, 8, 3, groups=2, dilation=2), real),
        ("conv1d-spikes", nn.Conv1d(4, 3, 2), spikes.flatten(2)),
        ("layer-norm", nn.LayerNorm(9), real),
        ("batch-norm-running-stats", running, real),
        ("batch-norm-batch-stats", nn.BatchNorm2d(4, track_running_stats=False), real),
        ("token-batch-norm", TokenBatchNorm(9), real),
        ("rate-encoder-uint8", BernoulliRateEncoder(5), (real.abs() * 60).clamp(max=255).to(torch.uint8)),
        ("rate-encoder-float", BernoulliRateEncoder(3), torch.rand(2, 3, 4)),
    ]


@pytest.mark.parametrize("case", _leaf_cases(), ids=lambda c: c[0])
def test_entry_time_leaf_counts_equal_the_aten_path(case, monkeypatch):
    from spikeprof.profiler.dispatch import CountingMode
    from spikeprof.reporting.net_rules import MODULE_RULES

    taken = []
    enter_leaf = CountingMode.enter_leaf

    def spy(self, *args):
        taken.append(enter_leaf(self, *args))
        return taken[-1]

    monkeypatch.setattr(CountingMode, "enter_leaf", spy)
    _, module, x = case
    module.eval()
    # A plain subclass has no module rule (rules are by exact class): the aten path counts it.
    aten_cls = type("AtenPath" + type(module).__name__, (type(module),), {})
    twin = aten_cls.__new__(aten_cls)
    twin.__dict__.update(module.__dict__)
    results = []
    for m in (module, twin):
        model = nn.Sequential(m)
        with torch.no_grad(), profile(model, module_rules=MODULE_RULES) as prof:
            model(x)
        results.append(prof.result().layer("0"))
    fast, aten = results
    assert taken == [True]  # the fast path counted the first, the twin never asked for it
    assert _without_fields(fast, "kind") == _without_fields(aten, "kind")
    assert fast.synaptic_ops + fast.other_ops > 0  # something was counted


def test_spikeprof_nets_carry_no_profiler_bookkeeping():
    from spikeprof.nets.attention import TokenBatchNorm
    from spikeprof.nets.encoding import BernoulliRateEncoder
    from spikeprof.nets.neurons import BinaryLeaky, TernaryLeaky

    for cls in (TokenBatchNorm, BernoulliRateEncoder, BinaryLeaky, TernaryLeaky):
        assert not [name for name in dir(cls) if name.startswith("spikeprof")], cls


def test_a_bad_module_rule_is_a_clear_error():
    with pytest.raises(SpikeprofError, match="module rule for Linear must be"):
        profile(nn.Sequential(nn.Linear(2, 2)), module_rules={nn.Linear: "batch_norm"})
    with pytest.raises(SpikeprofError, match="module_rules keys must be nn.Module classes"):
        profile(nn.Sequential(nn.Linear(2, 2)), module_rules={"Linear": lambda m, x: None})


def test_custom_module_rule_needs_a_module_without_children():
    class WithChild(nn.Module):
        def __init__(self):
            super().__init__()
            self.fc = nn.Linear(2, 2)

        def forward(self, x):
            return self.fc(x) * 2

    with pytest.raises(SpikeprofError, match="has child modules"):
        profile(nn.Sequential(WithChild()), module_rules={WithChild: lambda m, x: {"scale": (0, x.numel())}})


def test_custom_module_rule_counts_on_entry_and_none_takes_the_aten_path():
    class Double(nn.Module):
        def forward(self, x):
            return x * 2

    x = torch.ones(3, 4)
    counts = []
    for rule in (lambda m, x: {"scale": (0, 5 * x.numel())}, lambda m, x: None):
        model = nn.Sequential(Double())
        with torch.no_grad(), profile(model, module_rules={Double: rule}) as prof:
            model(x)
        counts.append(prof.result().layer("0").scale_ops)
    assert counts == [5 * 12, 12]  # the rule's count; declined: the aten mul by a scalar, 1 per element
    with pytest.raises(SpikeprofError, match="returned column 'flops'"):
        model = nn.Sequential(Double())
        with torch.no_grad(), profile(model, module_rules={Double: lambda m, x: {"flops": (1, 1)}}):
            model(x)
