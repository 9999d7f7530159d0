"""verdict.csv / verdict.png and the one-sentence verdicts, on two tiny nets whose ratio is known."""

from __future__ import annotations

import csv
import json

import snntorch as snn
import torch
from torch import nn

from spikeprof import profile_model
from spikeprof.profiler.energy import resolve_table
from spikeprof.profiler.energy.scenarios import SCENARIOS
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
    estimators = [r for r in rows if r["kind"] == "estimator"]
    assert [r["scenario"] for r in estimators] == [m.spec for m in models]
    assert [r["scenario"] for r in rows if r["kind"] != "estimator"] == list(SCENARIOS)
    for row in estimators:
        spec = row["scenario"]
        known = float(summary["snn"][f"energy_pj[{spec}]"]) / float(summary["ann"][f"energy_pj[{spec}]"])
        assert abs(float(row["ratio"]) - known) <= 1e-6 * known
        assert row["precision"] == "fp32"
    for row in rows:
        assert float(row["ratio_low"]) <= float(row["ratio"]) <= float(row["ratio_high"])
        assert row["verdict"] == verdict_of(float(row["ratio_low"]), float(row["ratio_high"]))
        assert row["baseline"] == "ann"
        uj = float(row["snn_uj"]) / float(row["ann_uj"])
        assert abs(uj - float(row["ratio"])) <= 1e-6 * uj
    reuse = {r["scenario"]: r["weight_reuse"] for r in estimators}
    assert reuse == {"compute": "", "memory:event": "call", "memory:event@step": "step", "hardware:loihi": ""}
    bits = {r["scenario"]: r["precision"] for r in rows}
    assert bits["loihi/accel-int8"] == "chip/int8" and bits["accel-event/accel-dense-int8"] == "int8"
    for name in ("verdict.png", "sensitivity.png"):
        assert (tmp_path / name).read_bytes()[:4] == b"\x89PNG"
    document = json.loads((tmp_path / "summary.json").read_text())
    assert document["verdict"][0].startswith("snn vs ann: of 11 deployment scenarios it ")
    assert "## Verdict" in (tmp_path / "report.md").read_text()


def test_no_verdict_without_an_ann(tmp_path):
    runs = _runs()
    write_report(tmp_path, runs[1:], resolve_table(None))
    assert not (tmp_path / "verdict.csv").exists() and not (tmp_path / "sensitivity.png").exists()


def _row(scenario, ratio, verdict, **structure):
    base = {"the SNN's platform": "loihi", "the ANN's platform": "accel45-2mib",
            "the SNN's precision": "chip", "the ANN's precision": "int8", "the weight reuse": "call"}
    return {"model": "m", "baseline": "a", "scenario": scenario, "kind": "deployment", "ratio": ratio,
            "verdict": verdict, "weight_reuse": "call", "structure": {**base, **structure}}


def test_the_sentence_names_the_one_choice_that_flips_the_verdict():
    rows = [_row("loihi/int8", 2.0, "loses"),
            _row("loihi/fp32", 0.3, "wins", **{"the ANN's precision": "fp32"}),
            _row("truenorth/fp32", 0.5, "wins", **{"the SNN's platform": "truenorth",
                                                    "the ANN's precision": "fp32"}),
            {"model": "m", "baseline": "a", "scenario": "paper", "kind": "formula", "ratio": 0.1,
             "verdict": "wins", "weight_reuse": ""}]
    (line,) = sentences(rows)
    assert line == ("m vs a: of 3 deployment scenarios it saves energy in 2 (loihi/fp32 0.3x, truenorth/fp32 "
                    "0.5x), costs more in 1 (loihi/int8 2x); the verdict flips on the ANN's precision "
                    "(loihi/int8 loses, loihi/fp32 wins); paper 0.1x wins.")


def test_a_scenario_that_never_flips_says_so():
    (line,) = sentences([_row("x", 3.0, "loses"), _row("y", 4.0, "loses", **{"the ANN's precision": "fp32"})])
    assert "costs more in 2 (x 3x, y 4x); no single structural choice among them flips it." in line


def test_a_sensitivity_bar_across_1x_is_named_in_the_sentence():
    (line,) = sentences([_row("x", 3.0, "loses")], {"m": ["the ANN's buffer"]}, "x")
    assert line.endswith("in the sensitivity of x, the ANN's buffer alone can flip it.")


def test_a_report_without_figures_writes_the_same_tables_and_no_png(tmp_path):
    runs = _runs()
    write_report(tmp_path / "full", runs, resolve_table(None))
    written = write_report(tmp_path / "bare", runs, resolve_table(None), figures=False)
    assert not [p for p in written if p.suffix == ".png"] and not list((tmp_path / "bare").glob("*.png"))
    for name in ("layers.csv", "summary.csv", "verdict.csv", "breakeven.csv", "report.md"):
        assert (tmp_path / "bare" / name).read_bytes() == (tmp_path / "full" / name).read_bytes(), name
