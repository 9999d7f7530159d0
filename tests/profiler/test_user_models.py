"""A user's own neurons and layouts: neurons=, time_layout=, count spikes and inputs, warnings,
profile_model's driving and ProfileResult's exports, against ground truth computed by hand."""

from __future__ import annotations

import math
import warnings

import pytest
import torch
from torch import nn

from spikeprof import profile_model
from spikeprof.errors import SpikeprofError
from spikeprof.profiler import frameworks, nonzero, profile

B, T, N = 4, 3, 10


class Threshold(nn.Module):
    """A stateless 'neuron' (spikes = input > 0.5, or the integer part for counts), so every layout's
    ground truth is the input itself."""

    def __init__(self, count: bool = False):
        super().__init__()
        self.count = count

    def forward(self, x):
        return x.floor().clamp(min=0) if self.count else (x > 0.5).float()


def _steps_input(seed=0, scale=1.0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(T, B, N, generator=g) * scale  # time-major ground truth: step t is x[t]


def _truth(x_tm, count=False):
    spikes = x_tm.floor().clamp(min=0) if count else (x_tm > 0.5).float()
    return [int((s != 0).sum()) / s.numel() for s in spikes], [int(s.sum()) for s in spikes]


@pytest.mark.parametrize("layout", ["time-major", "merged-time-major", "batch-major", "merged-batch-major"])
def test_per_step_densities_are_exact_in_every_layout_at_batch_four(layout):
    x_tm = _steps_input()
    neuron = Threshold()
    if layout == "time-major":
        x, time_layout = x_tm, "time-major"  # [T, B, N]
    elif layout == "merged-time-major":
        x, time_layout = x_tm.reshape(T * B, N), "time-major"
        neuron.steps_per_call = T
    elif layout == "batch-major":
        x, time_layout = x_tm.transpose(0, 1).contiguous(), "batch-major"  # [B, T, N]
    else:
        x, time_layout = x_tm.transpose(0, 1).reshape(B * T, N), "batch-major"
        neuron.num_timesteps = T
    with torch.no_grad(), profile(neuron, neurons={Threshold: "binary"}, time_layout=time_layout) as prof:
        neuron(x)
    layer = prof.result().layer("(root)")
    densities, _ = _truth(x_tm)
    assert [s.t for s in layer.steps] == list(range(T))
    assert [s.density for s in layer.steps] == densities
    assert layer.neuron_outputs == T * B * N and layer.neuron_steps == T


def test_a_callable_time_layout_decides_steps_and_order():
    x_tm = _steps_input(1)
    x = x_tm.transpose(0, 1).contiguous()
    neuron = Threshold()
    seen = []

    def layout(module, spikes):
        seen.append(tuple(spikes.shape))
        return spikes.shape[1], "batch-major"

    with torch.no_grad(), profile(neuron, neurons={Threshold: "binary"}, time_layout=layout) as prof:
        neuron(x)
    assert seen == [(B, T, N)]
    assert [s.density for s in prof.result().layer("(root)").steps] == _truth(x_tm)[0]


def test_a_layout_whose_steps_do_not_fit_the_output_is_a_clear_error():
    neuron = Threshold()
    seven = lambda m, s: (7, "time-major")  # noqa: E731
    with torch.no_grad(), profile(neuron, neurons={Threshold: "binary"}, time_layout=seven):
        with pytest.raises(SpikeprofError, match="steps=7"):
            neuron(torch.rand(3, 4))


def test_count_neurons_count_events_as_values_and_density_as_non_zeros():
    x_tm = _steps_input(2, scale=4.0)
    neuron = Threshold(count=True)
    with torch.no_grad(), profile(neuron, neurons={Threshold: "count"}, time_layout="time-major") as prof:
        neuron(x_tm)
    layer = prof.result().layer("(root)")
    densities, events = _truth(x_tm, count=True)
    assert [s.density for s in layer.steps] == densities
    assert [s.events for s in layer.steps] == events
    assert layer.events == sum(events) > layer.spikes_pos
    assert layer.events_per_neuron_step == sum(events) / (T * B * N)


class Net(nn.Module):
    def __init__(self, count=False):
        super().__init__()
        self.fc1 = nn.Linear(N, 8)
        self.act = Threshold(count)
        self.fc2 = nn.Linear(8, 3)

    def forward(self, x):
        return self.fc2(self.act(self.fc1(x)))


@pytest.mark.parametrize("native", [True, False], ids=["C", "torch"])
def test_count_valued_inputs_are_charged_value_times_fan_out_on_both_paths(monkeypatch, native):
    if not native:
        monkeypatch.setattr(nonzero, "count_flagged", lambda x, dims, integers=False: None)
    torch.manual_seed(0)
    fc = nn.Linear(6, 5)
    conv = nn.Conv2d(2, 3, 3, padding=1, stride=2)
    x_lin = torch.randint(0, 4, (7, 6)).float()
    x_conv = torch.randint(0, 3, (2, 2, 6, 6)).float()
    big = torch.randint(0, 3, (40, 2, 32, 32)).float()  # large enough for the "reduced" form
    both = nn.ModuleList([fc, conv])
    with torch.no_grad(), warnings.catch_warnings(), profile(both, count_inputs=True) as prof:
        warnings.simplefilter("ignore")
        fc(x_lin)
        conv(x_conv)
        conv(big)
    result = prof.result()
    assert result.layer("0").acs == int(x_lin.sum()) * 5 and result.layer("0").macs == 0
    assert result.layer("0").input_nnz == int((x_lin != 0).sum())
    ones = torch.ones(3, 2, 3, 3, dtype=torch.float64)
    expected = sum(int(nn.functional.conv2d(x.double(), ones, None, 2, 1).sum()) for x in (x_conv, big))
    assert result.layer("1").acs == expected and result.layer("1").macs == 0
    # a fraction anywhere makes it real-valued: dense MACs
    with torch.no_grad(), warnings.catch_warnings(), profile(fc, count_inputs=True) as prof:
        warnings.simplefilter("ignore")
        fc(x_lin + 0.5 * (torch.arange(6) == 2))
    layer = prof.result().layer("(root)")
    assert layer.acs == 0 and layer.macs == 7 * 6 * 5
    # off by default for a model without count (or sinabs) neurons: integer inputs are real-valued
    with torch.no_grad(), warnings.catch_warnings(), profile(fc) as prof:
        warnings.simplefilter("ignore")
        fc(x_lin)
    assert prof.result().layer("(root)").macs == 7 * 6 * 5


def test_an_unrecognised_neuron_with_spiking_inputs_warns_and_names_the_layers():
    net = Net()
    with torch.no_grad(), profile(net) as prof:
        net(torch.rand(4, N))
    with pytest.warns(UserWarning, match=r"no spiking neuron was recognised in Net.*inputs of fc2"):
        result = prof.result()
    assert not result.neuron_layers
    with torch.no_grad(), profile(net, neurons={Threshold: "binary"}) as prof:
        net(torch.rand(4, N))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert prof.result().layer("act").spike_kind == "binary"


def test_a_binary_neuron_that_emits_counts_warns_once():
    net = Net(count=True)
    with torch.no_grad(), pytest.warns(UserWarning, match="counted as binary but emitted values of several"):
        with profile(net, neurons={Threshold: "binary"}):
            net(torch.rand(4, N) * 50)
            net(torch.rand(4, N) * 50)


def test_the_hand_stepped_warning_names_the_time_layout_fix():
    net = Net()
    with torch.no_grad(), pytest.warns(UserWarning, match='time_layout="time-major"'):
        with profile(net, neurons={Threshold: "binary"}):
            for x in torch.rand(3, 2, N):
                net(x)


def test_bad_overrides_are_clear_errors():
    with pytest.raises(SpikeprofError, match="valid choices: binary, ternary, count"):
        profile(Net(), neurons={Threshold: "spiky"})
    with pytest.raises(SpikeprofError, match="keys must be nn.Module classes"):
        profile(Net(), neurons={"Threshold": "binary"})
    with pytest.raises(SpikeprofError, match="time_layout"):
        profile(Net(), time_layout="sideways")


def test_each_update_model_is_charged_from_its_equation():
    cases = {  # (adds, mults) per neuron-step, thresholds excluded
        frameworks.IF: (1, 0), frameworks.LEAKY: (1, 1), frameworks.CUBA: (2, 2),
        frameworks.NORSE_LIF: (5, 2), frameworks.RLEAKY: (2, 1),
    }
    for model, (adds, mults) in cases.items():
        assert (model.adds, model.mults) == (adds, mults), model.name
    net = Net()
    spec = frameworks.NeuronSpec("binary", frameworks.IF)
    x = torch.rand(6, N)
    with torch.no_grad(), profile(net, neurons={Threshold: spec}) as prof:
        net(x)
    act = prof.result().layer("act")
    # IF: 1 add + 1 compare per neuron-step; subtractive reset: 1 add per spike
    assert act.other_adds == 2 * act.neuron_outputs + act.spikes_pos and act.other_mults == 0
    assert act.neuron_model == "IF"


# ---------------------------------------------------------------- profile_model


class Stepped(nn.Module):
    """A single-step model: an integrate-and-fire neuron with state kept in the module (reset_mem)."""

    spike_kind = "binary"

    def __init__(self):
        super().__init__()
        self.fc = nn.Linear(N, 6)
        self.v = None

    def reset_mem(self):
        self.v = None

    def forward(self, x):
        v = self.fc(x) + (0 if self.v is None else self.v)
        spk = (v > 0.3).float()
        self.v = v - spk
        return spk


def test_profile_model_steps_a_single_step_model_and_resets_state_per_batch():
    torch.manual_seed(0)
    model = Stepped()
    x = torch.rand(T, B, N)
    truth = []
    model.reset_mem()
    with torch.no_grad():
        for x_t in x:
            truth.append(model(x_t))
    model.v = torch.full((B, 6), 100.0)  # stale state: profile_model must reset it
    result = profile_model(model, [x, x])  # two batches, each from a fresh state
    layer = result.layer("(root)")
    assert result.samples == 2 * B and result.forwards == 2 * T
    assert [s.spikes_pos for s in layer.steps] == [2 * int(s.sum()) for s in truth]
    assert result.divisor("sample") == 2 * B and result.divisor("step") == 2 * B * T
    assert result.divisor("forward") == 2 * T and result.divisor("total") == 1


def test_profile_model_batch_major_and_static_inputs_match_time_major():
    torch.manual_seed(0)
    model = Stepped()
    x = torch.rand(T, B, N)
    a = profile_model(model, x)
    b = profile_model(model, x.transpose(0, 1), time_layout="batch-major")
    c = profile_model(model, x[0], time_layout="static", time_steps=T)
    d = profile_model(model, x[0].expand(T, B, N))
    assert a.layers == b.layers
    assert c.layers == d.layers


def test_profile_model_bad_inputs_are_clear_errors():
    model = Stepped()
    with pytest.raises(SpikeprofError, match="needs at least 2 dimensions"):
        profile_model(model, torch.rand(5))
    with pytest.raises(SpikeprofError, match="time_steps is 4"):
        profile_model(model, torch.rand(3, 2, N), time_steps=4)
    with pytest.raises(SpikeprofError, match="valid choices"):
        profile_model(model, torch.rand(3, 2, N), time_layout="diagonal")
    with pytest.raises(SpikeprofError, match="inputs must be a tensor"):
        profile_model(model, "x.pt")
    with pytest.raises(SpikeprofError, match="torch.nn.Module"):
        profile_model(lambda x: x, torch.rand(3, 2, N))


def test_to_frame_to_csv_table_and_repr(tmp_path):
    torch.manual_seed(0)
    result = profile_model(Stepped(), torch.rand(T, B, N))
    frame = result.to_frame()
    row = frame.set_index("layer").loc["(root)"]
    layer = result.layer("(root)")
    assert row["acs"] == layer.acs / B and row["density"] == layer.density
    assert result.to_frame(per="total").set_index("layer").loc["(root)", "macs"] == layer.macs
    steps = result.to_frame("steps")
    assert list(steps["t"]) == list(range(T))
    assert list(steps["density"]) == [s.density for s in layer.steps]
    written = result.to_csv(tmp_path / "out" / "run")  # created with its parents, as the CLI's --out
    assert [p.name for p in written] == ["layers.csv", "timesteps.csv"]
    steps_csv = tmp_path / "out" / "run" / "timesteps.csv"
    assert steps_csv.read_text().splitlines()[0].startswith("layer,t,neuron_outputs")
    with pytest.raises(SpikeprofError, match="is a file, not a folder"):
        result.to_csv(steps_csv)
    text = result.table()
    assert "counts per sample" in text and f"{100 * layer.density:.2f} %" in text
    assert "samples=4" in repr(result) and "Range(" not in repr(result)
    no_samples = profile(Stepped())
    with no_samples:
        Stepped()(torch.rand(2, N))
    bare = no_samples.result()
    with pytest.raises(SpikeprofError, match='per="sample" needs the number of samples'):
        bare.to_frame(per="sample")
    assert math.isclose(bare.divisor(), 1)


def test_an_estimate_prints_readably_in_uj():
    from spikeprof.profiler.energy.estimators import estimate

    torch.manual_seed(0)
    result = profile_model(Stepped(), torch.rand(T, B, N))
    text = str(estimate("memory", result, num_steps=T, dataflow="event"))
    assert text.startswith("memory, event dataflow: ") and " uJ (" in text and "Range(" not in text
    total = estimate("compute", result, num_steps=T).total
    assert str(total).startswith(f"{total.central:.4g}") and "Range(" not in str(total)


def test_the_same_model_and_inputs_give_byte_identical_tables(tmp_path):
    outs = []
    for run in ("a", "b"):
        torch.manual_seed(0)
        model = Stepped()
        (tmp_path / run).mkdir()
        profile_model(model, torch.rand(T, B, N)).to_csv(tmp_path / run)
        outs.append(tmp_path / run)
    for name in ("layers.csv", "timesteps.csv"):
        assert (outs[0] / name).read_bytes() == (outs[1] / name).read_bytes()


def test_stand_in_classes_named_and_placed_like_the_frameworks_are_recognised():
    def standin(package, name, bases=(nn.Module,), **attrs):
        return type(name, bases, {"__module__": package, **attrs})

    base = standin("spikingjelly.activation_based.neuron.base_node", "BaseNode")
    lif = standin("spikingjelly.activation_based.neuron.lif", "LIFNode", (base,))
    ternary = standin("spikingjelly.activation_based.neuron.ternary", "TernaryIFNode", (base,))
    cell = standin("norse.torch.module.snn", "SNNCell")
    li = standin("norse.torch.module.leaky_integrator", "LICell", (cell,))
    stateful = standin("sinabs.layers.stateful_layer", "StatefulLayer")
    iaf = standin("sinabs.layers.iaf", "IAF", (stateful,))
    other = standin("mylib.neurons", "LIFNode")  # the right name in the wrong package
    m = lif()
    m.step_mode, m.v_reset = "m", None
    assert (frameworks.recognise(m).kind, frameworks.recognise(m).framework) == ("binary", "spikingjelly")
    assert frameworks.recognise(m).layout(m, torch.zeros(T, B, N)) == (T, "time-major")
    assert frameworks.recognise(ternary()).kind == "ternary"
    assert frameworks.recognise(li()) is None  # a leaky integrator emits voltages
    spiking = iaf()
    spiking.spike_fn = type("MultiSpike", (), {})
    assert frameworks.recognise(spiking).kind == "count"
    silent = iaf()
    silent.spike_fn = None
    assert frameworks.recognise(silent) is None
    assert frameworks.recognise(other()) is None


class RecurrentThreshold(nn.Module):
    """A user's recurrent neuron: it applies its own recurrent weights to its previous spikes."""

    def __init__(self, n: int = N):
        super().__init__()
        self.w_rec = nn.Parameter(torch.rand(n, n))
        self.z = None

    def forward(self, x):
        drive = x if self.z is None else x + self.z @ self.w_rec.t()
        self.z = (drive > 0.5).float()
        return self.z


def test_a_declared_neuron_with_weights_of_its_own_has_its_products_counted_as_synapses():
    torch.manual_seed(0)
    net = nn.Module()
    net.neuron = RecurrentThreshold()
    net.forward = lambda x: torch.stack([net.neuron(x_t) for x_t in x])  # loops over T itself
    x = _steps_input(scale=0.8)
    with profile(net, neurons={RecurrentThreshold: "binary"}) as prof:
        spikes = net(x)
    layer = prof.result().layer("neuron")
    assert layer.spike_kind == "binary" and layer.neuron_outputs == T * B * N
    # z_{t-1} W_rec^T for t = 1..T-1: one accumulate per spike and target, no MAC
    assert layer.acs == int(spikes[:-1].sum()) * N > 0 and layer.macs == 0
    assert layer.elementwise_ops == 0  # its additions are the membrane update, counted per neuron
    base = type("SNNRecurrentCell", (nn.Module,), {"__module__": "norse.torch.module.snn"})
    standin = type("LIFRecurrentCell", (base,), {"__module__": "norse.torch.module.lif"})
    assert frameworks.recognise(standin()).framework == "norse"
