"""The weight-reuse policy of a memory estimator reaches every report table: energies and break-even."""

from __future__ import annotations

import torch
from torch import nn

from spikeprof import profile_model
from spikeprof.profiler.energy import resolve_table
from spikeprof.reporting.energy_breakeven import breakeven_rows
from spikeprof.reporting.energy_models import energy_report, parse_specs
from spikeprof.reporting.user_models import model_run

T, B = 5, 2


class Batched(nn.Module):
    """A Linear that runs T time-batched steps in one call ([T*B, ...]) and an IF neuron over them."""

    spike_kind = "binary"

    def __init__(self):
        super().__init__()
        self.fc = nn.Linear(64, 32)
        self.fc.steps_per_call = T
        self.steps_per_call = T

    def forward(self, x):  # x: [T*B, 64] spikes
        return (self.fc(x).cumsum(0) > 0.5).float()


def test_breakeven_rows_follow_each_specs_reuse_policy():
    torch.manual_seed(0)
    net = Batched()
    x = (torch.rand(T * B, 64) < 0.2).float()
    result = profile_model(net, x, time_layout="static")
    run = model_run("batched", net, result)
    specs = ["memory:dense", "memory:dense@step", "memory:event", "memory:event@step"]
    report = energy_report([run], parse_specs(specs), resolve_table(None))
    rows = {(r["estimator"], r["layer"]): r for r in breakeven_rows(report)}
    call, step = rows[("memory:dense", "fc")], rows[("memory:dense@step", "fc")]
    # The spiking layer reads its 40 KB of weights T = 5 times per call under @step, once under call;
    # its dense counterpart runs one step per decision either way.
    assert step["snn_pj"] > 3 * call["snn_pj"] and step["ann_pj"] == call["ann_pj"]
    assert step["breakeven"] < call["breakeven"]
    # event dataflow: a weight per AC either way, the bias once per step under @step
    assert rows[("memory:event@step", "fc")]["snn_pj"] > rows[("memory:event", "fc")]["snn_pj"]
    total = {m.spec: report.of(run, m).total.central for m in report.models}
    assert total["memory:dense@step"] > 3 * total["memory:dense"]
