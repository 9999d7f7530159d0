"""Numbers published by other tools, reproduced on the same models (sources in
docs/your-model.md, "External checks"); where a definition differs, the test states the difference
instead of tuning spikeprof to it."""

from __future__ import annotations

import snntorch as snn
import torch
from torch import nn

from spikeprof import profile_model
from spikeprof.profiler import profile


def test_neurobench_snn_linear_layer_effective_acs_and_neuron_updates():
    # NeuroBench tests/test_metrics.py: Linear(20, 5, bias=False) + snn.Leaky on ones(5, 10, 20)
    # ([batch, time, features]): effective ACs 1000 and MACs 0 per sample; 5 neurons x 10 steps updates.
    torch.manual_seed(0)
    net = nn.Sequential(nn.Linear(20, 5, bias=False), snn.Leaky(beta=0.9, init_hidden=True, output=True))
    result = profile_model(net, torch.ones(5, 10, 20), time_layout="batch-major")
    frame = result.to_frame().set_index("layer")  # per sample
    assert frame.loc["0", "acs"] == 1000 and frame.loc["0", "macs"] == 0
    assert frame.loc["1", "neuron_outputs"] == 50  # NeuroBench's membrane updates
    # NeuroBench's "neuron ops" (200) charge 4 ops per Leaky update; spikeprof charges the update as
    # written (1 add, 1 multiply) plus 1 compare, and 1 add per emitted spike (the subtractive reset).
    leaky = result.layer("1")
    assert leaky.other_adds + leaky.other_mults == 3 * leaky.neuron_outputs + leaky.spikes_pos


def test_neurobench_ann_synaptic_macs():
    # NeuroBench: Linear(20, 25) -> Sigmoid -> Linear(25, 25) -> ReLU on ones(1, 20) with [:, :10] = 5:
    # 1125 MACs; Conv2d(1, 1, 3) on a 12 x 12 input (one element 4, so not spikes): 900 MACs;
    # Conv1d(5, 1, 5) on length 10: 150 MACs.
    net = nn.Sequential(nn.Linear(20, 25, bias=False), nn.Sigmoid(), nn.Linear(25, 25, bias=False), nn.ReLU())
    x = torch.ones(1, 20)
    x[:, :10] = 5
    with torch.no_grad(), profile(net) as prof:
        net(x)
    result = prof.result()
    assert result.total("macs") == 1125 and result.total("acs") == 0
    for conv, shape, macs in ((nn.Conv2d(1, 1, 3, bias=False), (1, 1, 12, 12), 900),
                              (nn.Conv1d(5, 1, 5, bias=False), (1, 5, 10), 150)):
        x = torch.ones(shape)
        x.view(-1)[0] = 4
        with torch.no_grad(), profile(conv) as prof:
            conv(x)
        assert prof.result().total("macs") == macs and prof.result().total("acs") == 0
        # The same all-ones input is a spike tensor for spikeprof (NeuroBench would call it one too):
        with torch.no_grad(), profile(conv) as prof:
            conv(torch.ones(shape))
        assert prof.result().total("acs") == macs and prof.result().total("macs") == 0


def test_kerasspiking_dense_784_128_connections_and_neurons():
    # KerasSpiking's ModelEnergy docstring: Dense 784 -> 128 has 100,352 connections and 128 neurons.
    net = nn.Sequential(nn.Linear(784, 128, bias=False), snn.Leaky(beta=0.9, init_hidden=True))
    result = profile_model(net, torch.rand(1, 3, 784))  # [T = 1, B = 3, 784]
    frame = result.to_frame().set_index("layer")
    assert frame.loc["0", "dense_macs"] == 100_352
    assert frame.loc["1", "neurons"] == 128 * 3 and frame.loc["1", "neuron_outputs"] == 128


def test_spikformer_mlp_fc1_dense_ops():
    # Spikingformer-8-512's ImageNet energy log: block[7].mlp.fc1 823,689,216 ops = 512 x 2048 x 196 x 4
    # MACs (T = 4, 196 tokens) plus 2048 x 196 x 4 bias adds.
    fc1 = nn.Linear(512, 2048)
    x = torch.randn(4, 196, 512)  # real-valued input: every MAC is dense
    with torch.no_grad(), profile(fc1) as prof:
        fc1(x)
    layer = prof.result().layer("(root)")
    assert layer.dense_macs == 512 * 2048 * 196 * 4 == layer.macs
    assert layer.dense_macs + layer.elementwise_ops == 823_689_216
