"""SpikingJelly, norse and sinabs models written as their tutorials write them, profiled with no user
code: neurons recognised, per-step densities, MACs / ACs and membrane costs against forward hooks.

The frameworks are test-only installs (``pip install --no-deps``, see README); each test skips
when its framework is absent, and CI installs all three.
"""

from __future__ import annotations

import warnings

import pytest
import torch
from frameworks_truth import Recorded, dense_macs, step_densities, synaptic_acs
from torch import nn

from spikeprof import profile_model

B, T = 4, 5


def _inputs(*shape, scale=2.0, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(*shape, generator=g) * scale


# ---------------------------------------------------------------- SpikingJelly 2.0


def _sj_csnn(step_mode: str):
    sj = pytest.importorskip("spikingjelly.activation_based")
    from spikingjelly.activation_based import functional, layer, neuron, surrogate

    torch.manual_seed(0)
    net = nn.Sequential(
        layer.Conv2d(1, 6, 3, padding=1, bias=False),
        layer.BatchNorm2d(6),
        neuron.IFNode(surrogate_function=surrogate.ATan()),
        layer.MaxPool2d(2),
        layer.Conv2d(6, 8, 3, padding=1, bias=False),
        neuron.LIFNode(tau=2.0, surrogate_function=surrogate.ATan()),
        layer.Flatten(),
        layer.Linear(8 * 4 * 4, 10, bias=False),
        neuron.LIFNode(tau=2.0, v_reset=None),
    ).eval()
    functional.set_step_mode(net, step_mode)
    return sj, net


def test_spikingjelly_multi_step_csnn_gets_exact_per_step_densities_and_acs():
    sj, net = _sj_csnn("m")
    x = _inputs(T, B, 1, 8, 8)
    rec = Recorded(net, (sj.neuron.BaseNode,))
    net(x)
    rec.remove()
    sj.functional.reset_net(net)
    result = profile_model(net, x)
    assert result.samples == B
    assert [lay.name for lay in result.neuron_layers] == ["2", "5", "8"]
    for name, outs in rec.outputs.items():
        (out,) = outs  # one multi-step call, [T, B, ...]
        layer = result.layer(name)
        assert layer.spike_kind == "binary" and layer.neuron_steps == T
        assert [s.density for s in layer.steps] == pytest.approx(step_densities(list(out)), abs=0)
        assert layer.neuron_outputs == out.numel()
    for name, inputs in rec.inputs.items():
        (x_in,) = inputs
        module = rec.modules[name]
        layer = result.layer(name)
        if name == "0":  # real-valued input: dense MACs
            assert layer.macs == dense_macs(module, x_in.flatten(0, 1)) and layer.acs == 0
        else:
            flat = x_in.flatten(0, 1) if x_in.dim() == 5 else x_in
            assert layer.acs == synaptic_acs(module, flat) and layer.macs == 0
    # IF: V = V + X, 1 add, plus 1 compare; a hard reset is a select (no op per spike).
    if_layer = result.layer("2")
    assert (if_layer.other_adds, if_layer.other_mults) == (2 * if_layer.neuron_outputs, 0)
    # LIF, v_reset=None: H = V + (X - V) / tau (2 adds, 1 mult) + 1 compare, soft reset 1 add per spike.
    lif = result.layer("8")
    fired = lif.spikes_pos
    assert (lif.other_adds, lif.other_mults) == (3 * lif.neuron_outputs + fired, lif.neuron_outputs)


def test_spikingjelly_single_step_net_is_stepped_and_counts_as_the_multi_step_one():
    _, multi = _sj_csnn("m")
    _, single = _sj_csnn("s")
    single.load_state_dict(multi.state_dict())
    x = _inputs(T, B, 1, 8, 8)
    a, b = profile_model(multi, x), profile_model(single, x)
    assert a.forwards == 1 and b.forwards == T  # whole vs one call per step
    for la, lb in zip(a.layers, b.layers, strict=True):
        assert (la.name, la.macs, la.acs, la.spikes_pos, la.other_adds) == (lb.name, lb.macs, lb.acs,
                                                                            lb.spikes_pos, lb.other_adds)
        assert [s.density for s in la.steps] == [s.density for s in lb.steps]


def test_spikingjelly_ternary_node_is_ternary():
    sj = pytest.importorskip("spikingjelly.activation_based")
    from spikingjelly.activation_based import functional, layer, neuron

    torch.manual_seed(0)
    net = nn.Sequential(layer.Linear(12, 16), neuron.TernaryIFNode(), layer.Linear(16, 3)).eval()
    functional.set_step_mode(net, "m")
    x = torch.randn(T, B, 12) * 2
    result = profile_model(net, x)
    node = result.layer("1")
    assert node.spike_kind == "ternary" and node.spikes_neg > 0 and node.spikes_pos > 0
    rec = Recorded(net, (sj.neuron.BaseNode,))
    functional.reset_net(net)
    net(x)
    rec.remove()
    (out,) = rec.outputs["1"]
    assert node.spikes_neg == int((out < 0).sum()) and node.spikes_pos == int((out > 0).sum())
    # a -1 is one accumulate (a subtraction): ACs = non-zeros x fan-out
    assert result.layer("2").acs == int((out != 0).sum()) * 3


# ---------------------------------------------------------------- norse


class NorseCellNet(nn.Module):
    """norse's tutorial pattern: LIFCell in a user loop over a time-major input, state passed along."""

    def __init__(self):
        super().__init__()
        import norse.torch as norse

        self.fc1 = nn.Linear(20, 16)
        self.lif1 = norse.LIFCell()
        self.fc2 = nn.Linear(16, 4)
        self.out = norse.LICell()  # a leaky integrator: a voltage, not spikes

    def forward(self, x):
        s1 = s2 = None
        voltages = []
        for x_t in x:
            z, s1 = self.lif1(self.fc1(x_t), s1)
            v, s2 = self.out(self.fc2(z), s2)
            voltages.append(v)
        return torch.stack(voltages)


def test_norse_cell_loop_is_recognised_and_taken_whole():
    pytest.importorskip("norse.torch")
    import norse.torch as norse

    torch.manual_seed(0)
    net = NorseCellNet()
    x = _inputs(T, B, 20, scale=30.0)
    rec = Recorded(net, (norse.LIFCell,))
    net(x)
    rec.remove()
    result = profile_model(net, x)
    assert result.forwards == 1  # the forward loops over time itself: called once
    assert [lay.name for lay in result.neuron_layers] == ["lif1"]
    lif = result.layer("lif1")
    assert [s.density for s in lif.steps] == pytest.approx(step_densities(rec.outputs["lif1"]), abs=0)
    assert 0 < lif.density < 1
    # current-based LIF as norse writes it: 5 adds, 2 mults, 1 compare; hard reset: a select
    assert (lif.other_adds, lif.other_mults) == (6 * lif.neuron_outputs, 2 * lif.neuron_outputs)
    assert lif.neuron_model.startswith("LIF (norse")
    z = torch.cat(rec.outputs["lif1"])
    assert result.layer("fc2").acs == int(z.sum()) * 4 and result.layer("fc2").macs == 0


def test_norse_lif_sequence_module_is_time_major():
    pytest.importorskip("norse.torch")
    import norse.torch as norse

    torch.manual_seed(0)
    net = norse.SequentialState(
        norse.Lift(nn.Conv2d(1, 4, 3, padding=1)), norse.LIF(), norse.Lift(nn.Flatten()),
        norse.Lift(nn.Linear(4 * 6 * 6, 5)), norse.LIF(),
    )
    x = _inputs(T, B, 1, 6, 6, scale=40.0)
    rec = Recorded(net, (norse.LIF,))
    net(x)
    rec.remove()
    result = profile_model(net, x)
    assert [lay.name for lay in result.neuron_layers] == ["1", "4"]
    for name in ("1", "4"):
        (out,) = rec.outputs[name]
        layer = result.layer(name)
        assert layer.neuron_steps == T
        assert [s.density for s in layer.steps] == pytest.approx(step_densities(list(out)), abs=0)
    (spikes,) = rec.outputs["1"]
    assert result.layer("3.lifted_module").acs == int(spikes.sum()) * 5


class NorseRecurrentNet(nn.Module):
    """A recurrent spiking layer as norse writes it: the cell holds its input and recurrent weights."""

    def __init__(self, sequence: bool):
        super().__init__()
        import norse.torch as norse

        self.sequence = sequence
        self.fc1 = nn.Linear(20, 16)
        self.rec = norse.LIFRecurrent(16, 12) if sequence else norse.LIFRecurrentCell(16, 12)
        self.fc2 = nn.Linear(12, 4)

    def forward(self, x):
        if self.sequence:
            z, _ = self.rec(self.fc1(x))
            return self.fc2(z)
        state, outs = None, []
        for x_t in x:
            z, state = self.rec(self.fc1(x_t), state)
            outs.append(self.fc2(z))
        return torch.stack(outs)


@pytest.mark.parametrize("sequence", [False, True], ids=["cell-loop", "sequence"])
def test_norse_recurrent_layer_is_a_neuron_whose_input_and_recurrent_weights_are_synapses(sequence):
    pytest.importorskip("norse.torch")
    import norse.torch as norse

    torch.manual_seed(0)
    net = NorseRecurrentNet(sequence)
    x = _inputs(T, B, 20, scale=30.0)
    rec = Recorded(net, (norse.LIFRecurrentCell, norse.LIFRecurrent))
    net(x)
    rec.remove()
    z = torch.cat(rec.outputs["rec"]).reshape(T, B, 12)  # one [T, B, 12] call or T [B, 12] calls
    result = profile_model(net, x)
    assert [lay.name for lay in result.neuron_layers] == ["rec"]
    layer = result.layer("rec")
    assert layer.neuron_steps == T and layer.neuron_model.startswith("LIF (norse")
    assert [s.density for s in layer.steps] == pytest.approx(step_densities(list(z)), abs=0)
    # Inside the cell: W_in x_t (x_t real-valued: T*B*16*12 MACs) and W_rec z_{t-1} (spikes: one
    # accumulate per spike of steps 0..T-2 and each of its 12 targets; z_{-1} = 0).
    assert layer.macs == T * B * 16 * 12
    assert layer.acs == int(z[:-1].sum()) * 12 > 0
    # The membrane update is counted once, per neuron (norse's LIF: 5 adds + 1 compare, 2 mults).
    assert (layer.other_adds, layer.other_mults) == (6 * layer.neuron_outputs, 2 * layer.neuron_outputs)
    assert layer.elementwise_ops == 0
    assert result.layer("fc2").acs == int(z.sum()) * 4


# ---------------------------------------------------------------- sinabs


def _sinabs_net(spike_fn=None):
    sl = pytest.importorskip("sinabs.layers")
    import sinabs.activation as sa

    torch.manual_seed(0)
    fn = spike_fn or sa.MultiSpike
    return sl, nn.Sequential(
        nn.Conv2d(1, 4, 3, padding=1, bias=False),
        sl.IAFSqueeze(batch_size=B, spike_fn=fn),
        sl.SumPool2d(2),
        nn.Conv2d(4, 6, 3, padding=1, bias=False),
        sl.IAFSqueeze(batch_size=B, spike_fn=fn),
        nn.Flatten(),
        nn.Linear(6 * 4 * 4, 3, bias=False),
    )


def test_sinabs_squeeze_net_is_batch_major_with_count_spikes_and_value_weighted_acs():
    sl, net = _sinabs_net()
    x = _inputs(B, T, 1, 8, 8, scale=6.0)  # sinabs' order: [B, T, ...]
    rec = Recorded(net, (sl.StatefulLayer,))
    net(x.flatten(0, 1))
    rec.remove()
    result = profile_model(net, x, time_layout="batch-major")
    assert result.samples == B and result.forwards == 1
    for name in ("1", "4"):
        (out,) = rec.outputs[name]  # [B*T, ...], batch-major
        per_step = list(out.reshape(B, T, -1).transpose(0, 1))
        layer = result.layer(name)
        assert layer.spike_kind == "count" and layer.neuron_steps == T
        assert [s.density for s in layer.steps] == pytest.approx(step_densities(per_step), abs=0)
        assert [s.events for s in layer.steps] == [int(s.sum()) for s in per_step]
        assert layer.events == int(out.sum()) > layer.spikes_pos  # some neurons fire 2+ per step
        assert layer.events_per_neuron_step == layer.events / layer.neuron_outputs
    for name in ("3", "6"):  # inputs: sum-pooled counts, then count spikes: value x fan-out
        (x_in,) = rec.inputs[name]
        assert result.layer(name).acs == synaptic_acs(rec.modules[name], x_in)
        assert result.layer(name).macs == 0
        assert result.layer(name).input_nnz == int((x_in != 0).sum())


def test_sinabs_single_spike_is_binary_and_reordered_at_batch_above_one():
    import_spike = pytest.importorskip("sinabs.activation")
    sl, net = _sinabs_net(import_spike.SingleSpike)
    x = _inputs(B, T, 1, 8, 8, scale=6.0)
    rec = Recorded(net, (sl.StatefulLayer,))
    net(x.flatten(0, 1))
    rec.remove()
    result = profile_model(net, x, time_layout="batch-major")
    (out,) = rec.outputs["1"]
    per_step = list(out.reshape(B, T, -1).transpose(0, 1))
    time_major_misread = list(out.reshape(T, B, -1))  # what a time-major split would have said
    layer = result.layer("1")
    assert layer.spike_kind == "binary"
    assert [s.density for s in layer.steps] == pytest.approx(step_densities(per_step), abs=0)
    assert step_densities(per_step) != step_densities(time_major_misread)


# ---------------------------------------------------------------- snnTorch


class SnnTorchTutorial5(nn.Module):
    """snnTorch tutorial 5's net: the forward loops over num_steps on a static input."""

    def __init__(self, num_steps=T):
        super().__init__()
        import snntorch as snn

        self.num_steps = num_steps
        self.fc1, self.lif1 = nn.Linear(30, 20), snn.Leaky(beta=0.95)
        self.fc2, self.lif2 = nn.Linear(20, 5), snn.Leaky(beta=0.95)

    def forward(self, x):
        mem1, mem2 = self.lif1.init_leaky(), self.lif2.init_leaky()
        spikes = []
        for _ in range(self.num_steps):
            spk1, mem1 = self.lif1(self.fc1(x), mem1)
            spk2, mem2 = self.lif2(self.fc2(spk1), mem2)
            spikes.append(spk2)
        return torch.stack(spikes)


def test_snntorch_tutorial_net_on_a_static_input_runs_whole():
    import snntorch as snn

    torch.manual_seed(0)
    net = SnnTorchTutorial5()
    x = _inputs(B, 30, scale=3.0)
    rec = Recorded(net, (snn.SpikingNeuron,))
    net(x)
    rec.remove()
    result = profile_model(net, x, time_layout="static")
    assert result.samples == B and result.forwards == 1
    lif1 = result.layer("lif1")
    assert lif1.neuron_steps == T
    assert [s.density for s in lif1.steps] == pytest.approx(step_densities(rec.outputs["lif1"]), abs=0)
    assert result.layer("fc2").acs == int(torch.cat(rec.outputs["lif1"]).sum()) * 5


def test_no_framework_warning_when_every_neuron_is_recognised():
    _, net = _sj_csnn("m")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        profile_model(net, _inputs(T, 2, 1, 8, 8))
