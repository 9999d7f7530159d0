"""verdict.csv / verdict.png and the one-sentence verdicts, on two tiny nets whose ratio is known."""

from __future__ import annotations

import csv
import json

import snntorch as snn
import torch
from torch import nn

from spikeprof import profile_model
from spikeprof.profiler.energy import resolve_table
from spikeprof.reporting.energy_models import parse_specs
from spikeprof.reporting.energy_verdict import sentences, verdict_of
from spikeprof.reporting.report import write_report
from spikeprof.reporting.user_models import model_run


def test_a_verdict_is_wins_loses_or_depends_by_where_the_range_lies():
    assert verdict_of(0.2, 0.9) == "wins" and verdict_of(1.1, 3.0) == "loses"
    assert verdict_of(0.6, 2.2) == "depends" and verdict_of(1.0, 1.0) == "depends"


def _runs():
    torch.manual_seed(0)
    ann = nn.Sequential(nn.Linear(40, 30), nn.ReLU(), nn.Linear(30, 4))
    snn_net = nn.Sequential(nn.Linear(40, 30), snn.Leaky(beta=0.9, init_hidden=True), nn.Linear(30, 4))
    x = torch.rand(4, 3, 40)
    return [model_run("ann", ann, profile_model(ann, x[0], time_layout="static", drive="sequence")),
            model_run("snn", snn_net, profile_model(snn_net, x))]


def test_verdict_rows_carry_the_reports_own_ratios(tmp_path):
    runs = _runs()
    assert [r.variant for r in runs] == ["ann", "snn"]
    models = parse_specs(["compute", "memory:event", "memory:event@step", "hardware:loihi"])
    write_report(tmp_path, runs, resolve_table(None), energy_models=models)
    rows = list(csv.DictReader((tmp_path / "verdict.csv").open()))
    summary = {row["model"]: row for row in csv.DictReader((tmp_path / "summary.csv").open())}
    assert [r["scenario"] for r in rows] == [m.spec for m in models]
    for row in rows:
        spec = row["scenario"]
        known = float(summary["snn"][f"energy_pj[{spec}]"]) / float(summary["ann"][f"energy_pj[{spec}]"])
        assert abs(float(row["ratio"]) - known) <= 1e-6 * known
        assert float(row["ratio_low"]) <= float(row["ratio"]) <= float(row["ratio_high"])
        assert row["verdict"] == verdict_of(float(row["ratio_low"]), float(row["ratio_high"]))
        assert row["baseline"] == "ann" and row["precision"] == "fp32"
    reuse = {r["scenario"]: r["weight_reuse"] for r in rows}
    assert reuse == {"compute": "", "memory:event": "call", "memory:event@step": "step", "hardware:loihi": ""}
    assert (tmp_path / "verdict.png").read_bytes()[:4] == b"\x89PNG"
    document = json.loads((tmp_path / "summary.json").read_text())
    assert document["verdict"][0].startswith("snn vs ann: ")
    assert "## Verdict" in (tmp_path / "report.md").read_text()


def test_no_verdict_without_an_ann_and_sentences_name_each_estimator(tmp_path):
    runs = _runs()
    write_report(tmp_path, runs[1:], resolve_table(None))
    assert not (tmp_path / "verdict.csv").exists()
    rows = [{"model": "m", "baseline": "a", "scenario": s, "ratio": r, "verdict": v, "weight_reuse": w}
            for s, r, v, w in (("paper", 0.1, "wins", ""), ("memory:event", 1.2, "depends", "call"),
                               ("memory:event@step", 5.0, "loses", "step"))]
    (line,) = sentences(rows)
    assert line == ("m vs a: saves energy under paper (0.1x); depends on the constants under memory:event "
                    "(1.2x); costs more under memory:event@step (5x); the memory estimators' verdict flips "
                    "with the weight-reuse policy.")
