"""Memory traffic in bytes per category under the dense and event dataflows, hand-derived on tiny nets."""

from __future__ import annotations

import numpy as np
import pytest
import snntorch as snn
import torch
from gymnasium import spaces
from test_profiler_counts import _conv_acs_reference  # the one brute-force reference
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.nets import SPIKING_VARIANTS, build
from spikeprof.nets.neurons import BinaryLeaky
from spikeprof.profiler import ADDRESS_BYTES, Traffic, profile

F32 = 4  # bytes per float32 element


def _run(model: nn.Module, *inputs, **kwargs):
    with torch.no_grad(), profile(model, **kwargs) as prof:
        model(*inputs)
    return prof.result()


def test_linear_on_binary_spikes_dense_and_event_bytes():
    lin = nn.Linear(4, 3)  # bias
    x = torch.tensor([[1.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 0.0]])  # nnz = 3
    layer = _run(lin, x).layer("(root)")
    assert layer.acs == 3 * 3
    assert layer.traffic["dense"] == Traffic(weights=12 * F32 + 3 * F32, inputs=8 * F32, outputs=6 * F32)
    # event: each spike reads its 3 weights and read-modify-writes 3 accumulators; bias once per step.
    assert layer.traffic["event"] == Traffic(weights=3 * 3 * F32 + 3 * F32, state=2 * 3 * 3 * F32)


def test_ternary_input_counts_its_minus_one_events():
    lin = nn.Linear(4, 3, bias=False)
    x = torch.tensor([[1.0, -1.0, 0.0, -1.0], [0.0, 0.0, -1.0, 0.0]])  # 1 event of +1, 3 of -1
    event = _run(lin, x).layer("(root)").traffic["event"]
    assert event == Traffic(weights=4 * 3 * F32, state=2 * 4 * 3 * F32)
    assert event.fallback_ops == 0 and event.total == 3 * 4 * 3 * F32


def test_real_valued_input_falls_back_to_dense_under_event_and_is_flagged():
    lin = nn.Linear(4, 3)
    x = torch.tensor([[0.5, 0.0, 1.0, 0.0], [0.0, 0.0, 2.0, 0.0]])  # two magnitudes: not spikes
    layer = _run(lin, x).layer("(root)")
    dense, event = layer.traffic["dense"], layer.traffic["event"]
    assert event.fallback_ops == 1 and dense.fallback_ops == 0
    assert (event.weights, event.inputs, event.outputs, event.state) == (
        dense.weights,
        dense.inputs,
        dense.outputs,
        0,
    )
    assert dense.weights == (12 + 3) * F32 and dense.inputs == 8 * F32


def _conv_acs_brute_force(x: torch.Tensor, conv: nn.Conv2d) -> int:
    """The op-count tests' brute force (every output window and tap reading a non-zero input)."""
    return _conv_acs_reference(x, conv.weight.shape, conv.stride[0], conv.padding[0], conv.dilation[0],
                               conv.groups)


def test_strided_padded_conv_event_bytes_are_the_exact_fan_out():
    # 3x3, stride 2, padding 1 on 5x5: a spike at (0, 0) is read by 1 window, one at (1, 1) by 2 x 2;
    # 2 output channels -> ACs = 2 * (1 + 4) = 10.
    conv = nn.Conv2d(1, 2, 3, stride=2, padding=1, bias=False)
    x = torch.zeros(1, 1, 5, 5)
    x[0, 0, 0, 0] = x[0, 0, 1, 1] = 1.0
    layer = _run(conv, x).layer("(root)")
    assert layer.traffic["event"] == Traffic(weights=10 * F32, state=2 * 10 * F32)
    assert layer.traffic["dense"] == Traffic(weights=2 * 9 * F32, inputs=25 * F32, outputs=2 * 3 * 3 * F32)


def test_strided_padded_conv_on_a_random_pattern_matches_brute_force():
    conv = nn.Conv2d(3, 4, 3, stride=2, padding=1)  # bias
    x = (torch.rand(2, 3, 7, 6, generator=torch.Generator().manual_seed(3)) < 0.3).float()
    acs = _conv_acs_brute_force(x, conv)
    layer = _run(conv, x).layer("(root)")
    assert layer.acs == acs > 0
    assert layer.traffic["event"] == Traffic(weights=acs * F32 + 4 * F32, state=2 * acs * F32)
    out = 2 * 4 * 4 * 3  # batch x channels x 4 x 3 positions
    assert layer.traffic["dense"] == Traffic(
        weights=(4 * 3 * 9 + 4) * F32, inputs=x.numel() * F32, outputs=out * F32
    )


def test_product_of_two_spike_activations_reads_per_coincidence():
    class QK(nn.Module):
        def forward(self, q, k):
            return torch.bmm(q, k.transpose(1, 2))

    gen = torch.Generator().manual_seed(0)
    q = (torch.rand(2, 3, 4, generator=gen) < 0.5).float()
    k = (torch.rand(2, 5, 4, generator=gen) < 0.5).float()
    coincidences = int(torch.einsum("bmd,bnd->", q, k))  # (b, m, n, d) with both non-zero
    layer = _run(QK(), q, k).layer("(root)")
    assert layer.acs == coincidences > 0
    assert layer.traffic["dense"] == Traffic(inputs=(q.numel() + k.numel()) * F32, outputs=2 * 3 * 5 * F32)
    assert layer.traffic["event"] == Traffic(weights=coincidences * F32, state=2 * coincidences * F32)


def test_steps_per_call_on_a_linear_reads_its_weights_once_per_step():
    T, B = 3, 2
    lin = nn.Linear(4, 3)
    lin.steps_per_call = T
    x = (torch.rand(T * B, 4, generator=torch.Generator().manual_seed(1)) < 0.5).float()
    layer = _run(lin, x).layer("(root)")
    assert layer.traffic["dense"] == Traffic(
        weights=T * (12 + 3) * F32, inputs=T * B * 4 * F32, outputs=T * B * 3 * F32
    )
    nnz = int(x.count_nonzero())
    assert layer.traffic["event"] == Traffic(weights=nnz * 3 * F32 + T * 3 * F32, state=2 * nnz * 3 * F32)
    lin.steps_per_call = 0
    with pytest.raises(SpikeprofError, match="steps_per_call=0"):
        _run(lin, x)


def _neuron_case(kind: str, T: int, B: int, n: int):
    current = torch.rand(T, B, n, generator=torch.Generator().manual_seed(2)) * 2
    if kind == "multi-step":
        neuron = BinaryLeaky(beta=0.5, threshold=1.0, steps_per_call=T)
        return nn.Sequential(neuron), (current.reshape(T * B, n),), {}

    class PerStep(nn.Module):
        def __init__(self):
            super().__init__()
            self.lif = snn.Leaky(beta=0.5, threshold=1.0)

        def forward(self, x):
            mem = self.lif.init_leaky()
            out = []
            for t in range(T):
                spk, mem = self.lif(x[t], mem)
                out.append(spk)
            return torch.stack(out)

    return PerStep(), (current,), {}


@pytest.mark.parametrize("kind", ["multi-step", "per-step"])
@pytest.mark.parametrize("address_bytes", [ADDRESS_BYTES, 2])
def test_neuron_membrane_traffic_is_two_state_bytes_per_neuron_step(kind, address_bytes):
    T, B, n = 4, 2, 5
    model, inputs, _ = _neuron_case(kind, T, B, n)
    result = _run(model, *inputs, address_bytes=address_bytes)
    (layer,) = result.neuron_layers
    spikes = layer.spikes_pos + layer.spikes_neg
    assert 0 < spikes < T * B * n and layer.neuron_steps == T
    assert layer.traffic["dense"] == Traffic(outputs=B * n * T * F32, state=2 * B * n * T * F32)
    assert layer.traffic["event"] == Traffic(state=2 * B * n * T * F32, spikes_routed=spikes * address_bytes)
    assert [s.t for s in layer.steps] == list(range(T))
    for step in layer.steps:
        assert step.traffic["dense"] == Traffic(outputs=B * n * F32, state=2 * B * n * F32)
        routed = (step.spikes_pos + step.spikes_neg) * address_bytes
        assert step.traffic["event"] == Traffic(state=2 * B * n * F32, spikes_routed=routed)
    per_step = result.traffic_per_step("event")
    assert list(per_step) == list(range(T)) and sum(per_step.values(), Traffic()) == result.traffic("event")
    with pytest.raises(SpikeprofError, match="dataflow"):
        result.traffic("sparse")


def _space() -> spaces.Dict:
    return spaces.Dict(
        {
            "bev": spaces.Box(0, 255, (1, 64, 64), np.uint8),
            "lidar": spaces.Box(0, 255, (3, 75, 75), np.uint8),
        }
    )


@pytest.mark.parametrize("variant", SPIKING_VARIANTS)
def test_shipped_spiking_nets_declare_T_on_every_synaptic_layer_and_profile(variant):
    torch.manual_seed(0)
    space = _space()
    model = build(variant, space).eval()
    T = model.num_steps
    gen = torch.Generator().manual_seed(0)
    obs = {
        key: torch.randint(0, 256, (1, *space[key].shape), dtype=torch.uint8, generator=gen)
        for key in ("bev", "lidar")
    }
    stateless = (nn.Linear, nn.Conv2d, nn.LayerNorm, nn.BatchNorm1d)
    declared = [m for m in model.modules() if isinstance(m, stateless)]
    assert declared and all(m.__dict__.get("steps_per_call") == T for m in declared)
    result = _run(model, obs)
    modules = dict(model.named_modules())
    synaptic = [lay for lay in result.layers if lay.synaptic_ops]
    for layer in synaptic:
        module = modules[layer.name if layer.name != "(root)" else ""]
        weights = sum(p.numel() * p.element_size() for p in module.parameters(recurse=False))
        if weights:  # a layer with weights: read once per time step on the dense accelerator
            assert module.steps_per_call == T, layer.name
            assert layer.traffic["dense"].weights == T * weights * layer.calls, layer.name
        event = layer.traffic["event"]
        assert event.fallback_ops <= layer.synaptic_ops and event.total > 0
    # the first convs read the rate-coded image's spikes: all event-driven
    assert result.layer("bev_conv.convs.0").traffic["event"].fallback_ops == 0
    assert set(result.traffic_per_step("event")) == set(range(T))
    assert result.traffic("event").state > 0 and result.traffic("dense").weights > 0


def test_an_activation_added_by_addmm_is_not_read_as_weights():
    class ResidualProduct(nn.Module):
        def __init__(self):
            super().__init__()
            self.weight = nn.Parameter(torch.ones(4, 3))
            self.bias = nn.Parameter(torch.ones(3))

        def forward(self, x, residual):
            return torch.addmm(residual, x, self.weight) + torch.addmm(self.bias, x, self.weight)

    x, residual = torch.rand(2, 4), torch.rand(2, 3)
    dense = _run(ResidualProduct(), x, residual).layer("(root)").traffic["dense"]
    # Two products of one 4 x 3 weight; only the parameter bias (3 floats) adds weight bytes.
    assert dense.weights == (2 * 12 + 3) * F32
