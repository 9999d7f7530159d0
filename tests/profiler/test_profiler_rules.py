"""The rule registries (ops and modules), the sequence check, and the membrane costs of other neurons."""

from __future__ import annotations

import warnings

import pytest
import snntorch as snn
import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.nets.neurons import BinaryLeaky
from spikeprof.profiler import optable, profile, rules


@torch.library.custom_op("spikeprof_test::gain", mutates_args=())
def gain(x: torch.Tensor, factor: float) -> torch.Tensor:
    return x * factor


class Gain(nn.Module):
    def forward(self, x):
        return torch.ops.spikeprof_test.gain(x, 3.0)


def _run(model, x, **kwargs):
    with torch.no_grad(), profile(model, sequence="forward", **kwargs) as prof:
        model(x)
    return prof.result()


def test_builtin_table_is_keyed_by_aten_packets_with_in_place_variants():
    table = optable.builtin_rules()
    aten = torch.ops.aten
    assert table[aten.mm] is rules.MATMUL and table[aten.addmm] is rules.ADDMM
    assert table[aten.add] is table[aten.add_] and table[aten.add].column == rules.ELEMENTWISE
    assert table[aten.view] is rules.FREE and table[aten.relu_] is table[aten.relu]


def test_a_custom_op_is_unclassified_without_a_rule_and_counted_with_one():
    model = nn.Sequential(Gain())
    x = torch.ones(3, 4)
    result = _run(model, x)
    assert [(u.layer, u.op, u.calls) for u in result.unclassified] == [("0", "spikeprof_test.gain", 1)]
    # One multiply by a scalar per element: 12 scale ops, by a rule object or by a callable.
    cost = rules.ElementCost(rules.SCALE, 0, 1)
    for rule in (cost, lambda args, kwargs, out: {"scale": (0, out.numel())}):
        for op in (torch.ops.spikeprof_test.gain, torch.ops.spikeprof_test.gain.default):
            result = _run(model, x, extra_rules={op: rule})
            assert result.unclassified == ()
            layer = result.layer("0")
            assert (layer.scale_ops, layer.other_mults, layer.other_adds) == (12, 12, 0)


@torch.library.custom_op("spikeprof_test::matmul", mutates_args=())
def my_matmul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return a @ b


def test_a_custom_product_rule_counts_macs_and_acs():
    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.w = nn.Parameter(torch.randn(4, 5))

        def forward(self, x):
            return torch.ops.spikeprof_test.matmul(x, self.w)

    spikes = torch.tensor([[1.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])  # 3 spikes, fan-out 5 each
    layer = _run(Net(), spikes, extra_rules={torch.ops.spikeprof_test.matmul: rules.MATMUL}).layer("(root)")
    assert (layer.dense_macs, layer.macs, layer.acs) == (2 * 4 * 5, 0, 15)


def test_overriding_a_built_in_rule_changes_exactly_that_count():
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(4, 3), nn.ReLU(), nn.Linear(3, 2))
    x = torch.randn(2, 4)
    base = _run(model, x)
    new = _run(model, x, extra_rules={torch.ops.aten.relu: rules.ElementCost(rules.ELEMENTWISE, 2, 0)})
    assert base.layer("1").elementwise_ops == 6 and new.layer("1").elementwise_ops == 12
    assert new.layer("1").other_adds == 12
    assert [vars(a) for a in base.layers if a.name != "1"] == [vars(b) for b in new.layers if b.name != "1"]
    free = _run(model, x, extra_rules={torch.ops.aten.relu: rules.FREE})
    assert [layer.name for layer in free.layers] == ["0", "2"]  # ReLU did no counted work


def test_a_packet_rule_also_covers_its_in_place_variant():
    torch.manual_seed(0)
    model = nn.Sequential(nn.Linear(4, 3), nn.ReLU(inplace=True), nn.Linear(3, 2))
    x = torch.randn(2, 4)
    assert _run(model, x).layer("1").elementwise_ops == 6  # aten.relu_: 1 add per output
    doubled = _run(model, x, extra_rules={torch.ops.aten.relu: rules.ElementCost(rules.ELEMENTWISE, 2, 0)})
    assert doubled.layer("1").elementwise_ops == 12
    only_out_of_place = _run(
        model, x, extra_rules={torch.ops.aten.relu.default: rules.ElementCost(rules.ELEMENTWISE, 2, 0)}
    )
    assert only_out_of_place.layer("1").elementwise_ops == 6  # one overload: relu_ keeps its rule


def test_bad_extra_rules_are_clear_errors():
    with pytest.raises(SpikeprofError, match="extra_rules keys must be ops"):
        profile(nn.ReLU(), extra_rules={"relu": rules.FREE})
    with pytest.raises(SpikeprofError, match="a counting rule must be"):
        profile(nn.ReLU(), extra_rules={torch.ops.aten.relu: 3})
    with pytest.raises(SpikeprofError, match="column must be one of"):
        rules.ElementCost("flops", 1, 0)


def _hand_stepped(**kwargs):
    net = nn.Sequential(nn.Linear(2, 2), snn.Leaky(beta=0.5, init_hidden=True))
    with torch.no_grad(), profile(net, **kwargs) as prof:
        for _ in range(3):
            net(torch.ones(1, 2))
    return prof.result()


def test_a_hand_stepped_model_under_the_default_sequence_warns():
    with pytest.warns(UserWarning, match=r'sequence="manual".*new_sequence\(\)'):
        result = _hand_stepped()
    assert [s.t for s in result.layer("1").steps] == [0]  # what the warning is about


def test_no_warning_with_an_explicit_sequence_or_a_net_that_loops_inside_forward():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _hand_stepped(sequence="forward")
        _hand_stepped(sequence="manual")
        # A neuron that runs T = 2 steps per call: one call per forward is right.
        net = nn.Sequential(nn.Linear(2, 2), BinaryLeaky(steps_per_call=2))
        with torch.no_grad(), profile(net):
            for _ in range(3):
                net(torch.ones(4, 2))
        # One forward only.
        with torch.no_grad(), profile(net):
            net(torch.ones(4, 2))


class Loop(nn.Module):
    """One neuron over T = 2 steps of a constant current, inside forward."""

    def __init__(self, neuron: nn.Module):
        super().__init__()
        self.lif = neuron

    def forward(self, current):
        return torch.stack([self.lif(current)[0] for _ in range(2)])


CURRENT = torch.tensor([[2.0, 0.0, 0.5]])  # 3 neurons, threshold 1


def test_snn_synaptic_charges_its_synaptic_current():
    # syn = 0.5 syn + I, mem = 0.5 mem + syn - reset. t=0: mem = [2, 0, 0.5] -> spikes [1, 0, 0];
    # t=1: syn = [3, 0, 0.75], mem = [1 + 3 - 1, 0, 0.25 + 0.75] = [3, 0, 1.0] -> [1, 0, 0] (not > 1).
    layer = _run(Loop(snn.Synaptic(alpha=0.5, beta=0.5)), CURRENT).layer("lif")
    assert (layer.spikes_pos, layer.neuron_steps) == (2, 2)
    # Per neuron-step 2 mults + 2 adds + 1 compare; 1 add per spike.
    assert layer.neuron_ops == 3 * 2 * (2 + 2 + 1) + 2
    assert (layer.other_mults, layer.other_adds) == (3 * 2 * 2, 3 * 2 * 3 + 2)


def test_snn_rleaky_all_to_all_counts_its_recurrent_linear_once_with_the_spike_rule():
    neuron = snn.RLeaky(beta=0.5, linear_features=3)
    with torch.no_grad():
        neuron.recurrent.weight.copy_(torch.tensor([[0.1, 0.4, 0.7], [0.2, 0.5, 0.8], [0.3, 0.6, 0.9]]))
        neuron.recurrent.bias.zero_()
    # t=0: spk_prev = 0, mem = I = [2, 0, 0.5] -> [1, 0, 0]; t=1: mem = 0.5 mem + I + W[:, 0] - reset
    # = [1 + 2 + 0.1 - 1, 0.2, 0.25 + 0.5 + 0.3] = [2.1, 0.2, 1.05] -> [1, 0, 1]: 3 spikes.
    result = _run(Loop(neuron), CURRENT)
    lif, rec = result.layer("lif"), result.layer("lif.recurrent")
    assert lif.spikes_pos == 3
    assert lif.neuron_ops == 3 * 2 * (2 + 1 + 1) + 3  # leak, input and recurrent adds, compare; resets
    assert (lif.synaptic_ops, lif.dense_macs) == (0, 0)
    # The recurrent product: 2 calls of (1 x 3) @ (3 x 3); its input is the last spikes (0, then 1).
    assert (rec.synaptic_ops, rec.dense_macs, rec.macs, rec.acs) == (2, 18, 0, 1 * 3)
    assert rec.elementwise_ops == 2 * 3  # the bias adds
    assert result.total("synaptic_ops") == 2


def test_snn_rleaky_one_to_one_charges_only_the_recurrent_add():
    # V = 0.5: t=0 spikes [1, 0, 0]; t=1: mem = [1 + 2 + 0.5 - 1, 0, 0.75] -> [1, 0, 0]: 2 spikes.
    result = _run(Loop(snn.RLeaky(beta=0.5, V=0.5, all_to_all=False)), CURRENT)
    assert [layer.name for layer in result.layers] == ["lif"]  # V * spk: no row, no multiply
    assert result.layer("lif").neuron_ops == 3 * 2 * 4 + 2


def test_every_op_the_table_names_exists_on_the_pinned_torch_and_none_is_listed_twice(monkeypatch):
    from spikeprof.errors import SpikeprofError
    from spikeprof.profiler import optable

    names = [name for group, _ in optable.GROUPS for name in group.split()]
    assert [n for n in names if optable._packet(n) is None] == []  # a misspelled name would be skipped
    assert len(names) == len(set(names))
    doubled = (*optable.GROUPS, ("mm", optable.rules.FREE))
    monkeypatch.setattr(optable, "GROUPS", doubled)
    monkeypatch.setattr(optable, "_BUILTIN", None)
    with pytest.raises(SpikeprofError, match="lists aten.mm twice"):
        optable.builtin_rules()


TALLY_CALLS: list[int] = []


@torch.library.custom_op("spikeprof_test::tally", mutates_args=())
def tally(x: torch.Tensor) -> torch.Tensor:
    TALLY_CALLS.append(1)
    return x * 2


class Tally(nn.Module):
    def forward(self, x):
        return torch.ops.spikeprof_test.tally(x)


def _seen_out(args, kwargs, out):
    assert torch.equal(out, args[0] * 2)  # the counter is handed the op's own output
    return {"elementwise": (out.numel(), 0)}


@pytest.mark.parametrize(
    "rule",
    [None, rules.FREE, rules.ElementCost(rules.ELEMENTWISE, 1, 0), rules.ScaleOrElementwise(), _seen_out],
    ids=["unclassified", "free", "element-cost", "scale-or-elementwise", "callable"],
)
def test_the_dispatch_mode_runs_each_op_once_whatever_its_rule(rule):
    extra = None if rule is None else {torch.ops.spikeprof_test.tally: rule}
    TALLY_CALLS.clear()
    result = _run(nn.Sequential(Tally()), torch.ones(2, 3), extra_rules=extra)
    assert len(TALLY_CALLS) == 1
    counted = 0 if rule in (None, rules.FREE) else 6
    assert result.total("elementwise_ops") + result.total("scale_ops") == counted


def test_strict_mode_refuses_an_op_without_a_rule_before_it_runs():
    TALLY_CALLS.clear()
    with pytest.raises(SpikeprofError, match="spikeprof_test.tally in layer '0' has no counting rule"):
        _run(nn.Sequential(Tally()), torch.ones(2, 3), strict=True)
    assert TALLY_CALLS == []


def test_a_rule_object_must_offer_a_counter():
    class RunsTheOpItself:  # a rule written against a handler that ran ``func``: refused, not miscounted
        def handler(self, ctx, func):
            return lambda func, args, kwargs, layer: func(*args, **kwargs)

    with pytest.raises(SpikeprofError, match="a counting rule must be a rule object"):
        profile(nn.Sequential(Tally()), extra_rules={torch.ops.spikeprof_test.tally: RunsTheOpItself()})
