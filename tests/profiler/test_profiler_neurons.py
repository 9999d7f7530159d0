"""Spike statistics of the profiler: ternary densities, time steps, neuron detection."""

from __future__ import annotations

import pytest
import snntorch as snn
import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.nets.neurons import BinaryLeaky, TernaryLeaky, reset_neurons
from spikeprof.profiler import profile


class FixedTernary(nn.Module):
    """A neuron of our kind that emits a fixed ternary pattern."""

    spike_kind = "ternary"

    def __init__(self, pattern):
        super().__init__()
        self.pattern = torch.tensor(pattern)

    def forward(self, x):
        return self.pattern.clone(), x


def test_ternary_density_counts_minus_one_spikes():
    model = FixedTernary([1.0, -1.0, 1.0, -1.0, 0.0, 0.0])  # mean() would be 0
    with torch.no_grad(), profile(model) as prof:
        model(torch.zeros(6))
    layer = prof.result().layer("(root)")
    assert (layer.spikes_pos, layer.spikes_neg, layer.neuron_outputs) == (2, 2, 6)
    assert layer.density == pytest.approx(4 / 6)
    assert (layer.pos_rate, layer.neg_rate) == (pytest.approx(2 / 6), pytest.approx(2 / 6))
    # Membrane updates of a ternary neuron: 1 mult + 1 add + 2 compares each, 1 reset per spike.
    assert layer.neuron_ops == 6 * 4 + 4


class TernaryNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.tsn = TernaryLeaky(beta=0.5, threshold_pos=1.0, threshold_neg=-4.0)

    def forward(self, current, num_steps=2):
        self.tsn.reset_mem()
        return torch.stack([self.tsn(current)[0] for _ in range(num_steps)])


def test_ternary_leaky_positive_and_negative_spikes_per_step():
    model = TernaryNet()
    # Currents: +2 fires +1 at both steps; -5 fires -1 at t=0 (mem -5 <= -4), then mem
    # 0.5 * -5 - 5 + 4 = -3.5: silent at t=1; 0.5 never fires.
    with torch.no_grad(), profile(model) as prof:
        model(torch.tensor([2.0, -5.0, 0.5]))
    steps = prof.result().layer("tsn").steps
    assert [(s.t, s.spikes_pos, s.spikes_neg) for s in steps] == [(0, 1, 1), (1, 1, 0)]
    assert steps[0].density == pytest.approx(2 / 3) and steps[0].neg_rate == pytest.approx(1 / 3)


def test_time_index_restarts_at_every_forward_by_default():
    model = TernaryNet()
    with torch.no_grad(), profile(model) as prof:
        for _ in range(3):
            model(torch.tensor([2.0, 0.0]), num_steps=2)
    result = prof.result()
    steps = result.layer("tsn").steps
    assert result.forwards == 3
    assert [(s.t, s.neuron_outputs, s.spikes_pos) for s in steps] == [(0, 6, 3), (1, 6, 3)]


def test_manual_sequences_for_a_user_time_loop():
    net = nn.Sequential(nn.Linear(2, 2, bias=False), snn.Leaky(beta=0.5, init_hidden=True))
    with torch.no_grad():
        net[0].weight.copy_(torch.eye(2) * 2)
    x = torch.tensor([[0.75, 0.0]])  # current 1.5: spikes at every step
    with torch.no_grad(), profile(net, sequence="manual") as prof:
        for _ in range(2):  # two sequences of T = 3 root calls each
            prof.new_sequence()
            reset_neurons(net)
            for _ in range(3):
                net(x)
    steps = prof.result().layer("1").steps
    # Per step: 2 sequences x 2 neurons = 4 outputs, neuron 0 fires in both.
    assert [(s.t, s.neuron_outputs, s.spikes_pos) for s in steps] == [(0, 4, 2), (1, 4, 2), (2, 4, 2)]


def test_bad_spike_kind_is_refused_with_the_valid_choices():
    class Odd(nn.Module):
        spike_kind = "quaternary"

        def forward(self, x):
            return x

    with pytest.raises(SpikeprofError, match="valid choices: binary, ternary"):
        profile(nn.Sequential(Odd()))


def test_snntorch_neuron_without_spike_kind_is_binary_and_plain_modules_are_not_neurons():
    net = nn.Sequential(nn.Linear(2, 2), snn.Leaky(beta=0.9, init_hidden=True), nn.ReLU())
    with torch.no_grad(), profile(net) as prof:
        net(torch.rand(1, 2))
    result = prof.result()
    assert result.layer("1").spike_kind == "binary"
    assert [layer.name for layer in result.neuron_layers] == ["1"]
    assert result.layer("2").elementwise_ops == 2  # ReLU is arithmetic, not a neuron


def test_neuron_counts_survive_many_calls_across_folds():
    model = TernaryNet()
    with torch.no_grad(), profile(model) as prof:
        for _ in range(1500):  # 3000 neuron calls: more than one fold of device records
            model(torch.tensor([2.0, -5.0, 0.0, 0.0]), num_steps=2)
    steps = prof.result().layer("tsn").steps
    assert [(s.spikes_pos, s.spikes_neg, s.neuron_outputs) for s in steps] == [
        (1500, 1500, 6000),
        (1500, 0, 6000),
    ]


class TimeLoop(nn.Module):
    """One BinaryLeaky over T steps of a time-batched current: per-step calls or one multi-step call."""

    def __init__(self, multistep: bool, num_steps: int = 4):
        super().__init__()
        self.multistep, self.num_steps = multistep, num_steps
        self.fc = nn.Linear(3, 6)
        self.lif = BinaryLeaky(beta=0.8, threshold=0.6, steps_per_call=num_steps if multistep else 1)

    def forward(self, x):
        current = self.fc(x.repeat(self.num_steps, 1))
        if self.multistep:
            return self.lif(current)[0]
        return torch.cat([self.lif(step)[0] for step in current.split(x.shape[0])])


def test_multi_step_neuron_call_profiles_like_one_call_per_step():
    torch.manual_seed(0)
    per_step, multistep = TimeLoop(False), TimeLoop(True)
    multistep.load_state_dict(per_step.state_dict())
    x = torch.randn(5, 3) * 2
    layers = []
    for model in (per_step, multistep):
        with torch.no_grad(), profile(model) as prof:
            model(x)
            model(x)
        layers.append(prof.result().layer("lif"))
    a, b = layers
    assert (a.calls, b.calls) == (8, 2) and a.neuron_steps == b.neuron_steps == 8
    assert [vars(s) for s in a.steps] == [vars(s) for s in b.steps] and len(a.steps) == 4
    assert a.neurons == b.neurons == 5 * 6 and 0 < a.density < 1
    assert (a.spikes_pos, a.neuron_ops) == (b.spikes_pos, b.neuron_ops)


def test_multi_step_neuron_returning_the_wrong_shape_is_a_clear_error():
    class Broken(BinaryLeaky):
        def forward(self, input_, mem=None):
            return torch.zeros(3, 2), None  # 3 rows cannot hold 2 steps of the same size

    model = nn.Sequential(Broken(steps_per_call=2))
    with torch.no_grad(), profile(model), pytest.raises(SpikeprofError, match="steps=2"):
        model(torch.zeros(4, 2))


def test_any_module_with_steps_per_call_is_read_at_every_call():
    class Stacked(nn.Module):
        """A user's neuron of its own: emits a fixed pattern for ``steps_per_call`` steps of 2 neurons."""

        spike_kind = "binary"

        def __init__(self):
            super().__init__()
            self.steps_per_call = 3

        def forward(self, x):
            return torch.tensor([[1.0, 0.0], [1.0, 1.0], [0.0, 0.0]][: self.steps_per_call])

    model = nn.Sequential(Stacked())
    with torch.no_grad(), profile(model) as prof:
        model(torch.zeros(1))
        model[0].steps_per_call = 1  # changed between calls: the next call is one step
        model(torch.zeros(1))
    layer = prof.result().layer("0")
    assert layer.calls == 2 and layer.neuron_steps == 4
    assert [(s.t, s.neuron_outputs, s.spikes_pos) for s in layer.steps] == [(0, 4, 2), (1, 2, 2), (2, 2, 0)]

