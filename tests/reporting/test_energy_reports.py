"""The named energy estimators in the reports: --energy-model, energy.csv, summary ratios, breakeven.csv,
report.md and the gate, on real (untrained) checkpoints over one real highway episode."""

from __future__ import annotations

import copy
import csv
import json

import pytest
from typer.testing import CliRunner

from spikeprof import checkpoint
from spikeprof.cli import app
from spikeprof.cli.profile import DEFAULT_ENERGY_MODELS
from spikeprof.errors import SpikeprofError
from spikeprof.profiler.energy import TABLES
from spikeprof.profiler.energy.breakeven import breakeven
from spikeprof.profiler.energy.estimators import ESTIMATORS
from spikeprof.profiler.energy.models import parameter_bytes
from spikeprof.reporting import baseline, columns
from spikeprof.reporting.energy_models import DEFAULT_SPECS, parse_specs, valid_specs
from spikeprof.reporting.rollouts import profile_rollouts

runner = CliRunner()
SEED, EPISODES = 3, 1
FP32 = TABLES["fp32"]


@pytest.fixture(scope="module")
def checkpoints(untrained_checkpoints):
    """Untrained ann / ssa / ttsa checkpoints for the cpu preset (the session's: real networks, seed 0)."""
    return untrained_checkpoints


@pytest.fixture(scope="module")
def report(untrained_report):
    """One `spikeprof profile` of the three checkpoints with the default estimators and report.md (the
    session's, shared with the profile tests: episodes and seed checked to be this module's)."""
    out, stdout = untrained_report
    run = json.loads((out / "summary.json").read_text())["run"]
    assert (run["seed"], run["episodes"]) == (SEED, EPISODES)
    return out, stdout


@pytest.fixture(scope="module")
def runs(checkpoints):
    """The same profiles in-process (same checkpoints, seed and episodes as the CLI's)."""
    found = {}
    for variant in ("ann", "ssa"):
        model, info = checkpoint.load(checkpoints[variant])
        found[variant] = (profile_rollouts(model, name=variant, scenario="highway", preset="cpu",
                                           episodes=EPISODES, seed=SEED, meta=info["meta"]), model)
    return found


def rows(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def by_model(path) -> dict[str, dict]:
    return {row["model"]: row for row in rows(path)}


def test_the_default_is_paper_compute_memory_event_and_loihi_and_names_come_from_the_registry():
    assert DEFAULT_SPECS == ("paper", "compute", "memory:event", "hardware:loihi")
    assert DEFAULT_ENERGY_MODELS == ",".join(DEFAULT_SPECS)  # what --help says
    assert [m.spec for m in parse_specs(None)] == list(DEFAULT_SPECS)
    specs = valid_specs()
    assert "memory:event" in specs and "memory:dense" in specs and "memory" not in specs
    for name in ESTIMATORS:  # every registered estimator is selectable (lemaire too, once registered)
        assert name in specs or f"{name}:event" in specs
    assert [m.spec for m in parse_specs(specs)] == specs  # and each listed name parses back to itself
    models = parse_specs(["compute,memory:dense", "compute", " hardware:truenorth "])
    assert [(m.spec, m.estimator, m.dataflow) for m in models] == [
        ("compute", "compute", None), ("memory:dense", "memory", "dense"),
        ("hardware:truenorth", "hardware:truenorth", None)]


def test_a_user_hardware_profile_is_selected_by_its_file(tmp_path):
    path = tmp_path / "bench.json"
    path.write_text(json.dumps({"source": "my bench", "synaptic_op": 25, "neuron_update": 50,
                                "spike_routed": None}))
    (model,) = parse_specs([f"hardware:{path}"])
    assert (model.spec, model.estimator) == ("hardware:bench", "hardware")
    assert model.hardware.synaptic_op.central == 25
    clash = tmp_path / "loihi.json"
    clash.write_text(path.read_text())
    with pytest.raises(SpikeprofError, match="like a built-in"):
        parse_specs([f"hardware:{clash}"])


@pytest.mark.parametrize(("value", "message"), [
    ("nope", "unknown energy model 'nope'; valid choices: paper, compute, memory:dense, memory:event"),
    ("memory", "memory needs a dataflow: memory:dense, memory:event"),
    ("memory:sideways", "unknown energy model 'memory:sideways'"),
    ("hardware", "unknown energy model 'hardware'"),
    ("paper,,compute", "empty energy model name"),
    ("hardware:missing.json", "missing.json"),
])
def test_a_bad_energy_model_is_one_line_exit_2_and_writes_nothing(tmp_path, checkpoints, value, message):
    out = tmp_path / "r"
    args = [str(checkpoints["ann"]), "--out", str(out), "--energy-model", value]
    result = runner.invoke(app, ["profile", *args])
    assert result.exit_code == 2, result.output
    assert result.stderr.startswith("Error: ") and message in result.stderr and result.stderr.count("\n") == 1
    assert "profiling" not in result.output and not out.exists()


def test_selected_estimators_are_exactly_the_reports_estimators(tmp_path, checkpoints):
    out = tmp_path / "r"
    args = [str(checkpoints["ann"]), str(checkpoints["ssa"]), "--episodes", "1", "--out", str(out),
            "--energy-model", "hardware:truenorth,memory:dense", "--energy-model", "simple", "--no-figures"]
    result = runner.invoke(app, ["profile", *args])
    assert result.exit_code == 0, result.output
    chosen = ["hardware:truenorth", "memory:dense", "simple"]
    assert list(rows(out / "summary.csv")[0]) == list(columns.names(columns.summary_table(chosen)))
    assert list(dict.fromkeys(r["estimator"] for r in rows(out / "energy.csv"))) == chosen
    assert {r["estimator"] for r in rows(out / "breakeven.csv")} == set(chosen)
    assert {r["dataflow"] for r in rows(out / "energy.csv") if r["estimator"] == "memory:dense"} == {"dense"}
    document = json.loads((out / "summary.json").read_text())
    assert [d["spec"] for d in document["energy_models"]] == chosen
    for spec in chosen:  # the printed table has a column per estimator, with the ratio's range
        assert spec in result.stdout
    assert "x [" in result.stdout


def test_energy_csv_rows_sum_to_the_summary_totals(report):
    out, _ = report
    summary = by_model(out / "summary.csv")
    totals: dict[tuple, list[float]] = {}
    for row in rows(out / "energy.csv"):
        side = "net" if row["layer"] == "(net)" else "layers"
        acc = totals.setdefault((row["model"], row["estimator"], side), [0.0, 0.0, 0.0])
        for i, column in enumerate(("pJ", "low", "high")):
            acc[i] += float(row[column])
        assert row["t"] == "" or row["layer"] != "(net)"
    assert {(m, s) for m, s, _ in totals} == {(m, s) for m in summary for s in DEFAULT_SPECS}
    for (model, spec, _side), (pj, low, high) in totals.items():
        row = summary[model]
        assert pj == pytest.approx(float(row[f"energy_pj[{spec}]"]), rel=1e-8)
        assert low == pytest.approx(float(row[f"energy_pj_low[{spec}]"]), rel=1e-8)
        assert high == pytest.approx(float(row[f"energy_pj_high[{spec}]"]), rel=1e-8)
    # the existing compute-only columns keep their values: compute = layerwise, paper = the appendix
    for row in summary.values():
        assert float(row["energy_pj[compute]"]) == pytest.approx(float(row["energy_pj"]), rel=1e-9)
        assert float(row["energy_pj[paper]"]) == pytest.approx(float(row["energy_pj_paper"]), rel=1e-9)


def test_ratio_columns_share_constants_inside_the_independent_bounds(report):
    out, printed = report
    summary = by_model(out / "summary.csv")
    ann = summary["ann"]
    for spec in DEFAULT_SPECS:
        assert [ann[f"vs_ann{end}[{spec}]"] for end in ("", "_low", "_high")] == ["1", "1", "1"]
        for model in ("ssa", "ttsa"):
            row = summary[model]
            energy = {end: float(row[f"energy_pj{end}[{spec}]"]) for end in ("", "_low", "_high")}
            base = {end: float(ann[f"energy_pj{end}[{spec}]"]) for end in ("", "_low", "_high")}
            ratio = {end: float(row[f"vs_ann{end}[{spec}]"]) for end in ("", "_low", "_high")}
            assert ratio[""] == pytest.approx(energy[""] / base[""], rel=1e-8)
            # one value per shared constant for both nets: never wider than each net's ends apart
            assert energy["_low"] / base["_high"] * (1 - 1e-9) <= ratio["_low"] <= ratio[""]
            assert ratio[""] <= ratio["_high"] <= energy["_high"] / base["_low"] * (1 + 1e-9)
    shared_high = float(summary["ttsa"]["vs_ann_high[hardware:loihi]"])
    free = (float(summary["ttsa"]["energy_pj_high[hardware:loihi]"])
            / float(ann["energy_pj_low[hardware:loihi]"]))
    assert shared_high < 0.9 * free  # the synaptic op's range cancels when both nets share it
    loihi = [float(summary["ssa"][f"vs_ann{end}[hardware:loihi]"]) for end in ("", "_low", "_high")]
    shown = f"{loihi[0]:.2f}x [{loihi[1]:.2f}, {loihi[2]:.2f}]"
    assert shown in printed  # e.g. 2.40x [1.20, 4.67]: the printed table gives every ratio's range


def test_a_neuron_layers_time_steps_split_its_compute_energy_by_the_membrane_rule(report):
    out, _ = report
    layer = next(r for r in rows(out / "layers.csv") if r["model"] == "ssa" and r["spike_kind"] == "binary")
    steps = {int(r["t"]): float(r["density"]) for r in rows(out / "timesteps.csv")
             if r["model"] == "ssa" and r["layer"] == layer["layer"]}
    energy = {int(r["t"]): float(r["pJ"]) for r in rows(out / "energy.csv") if r["model"] == "ssa"
              and r["layer"] == layer["layer"] and r["estimator"] == "compute" and r["component"] == "other"}
    n = float(layer["neurons"])  # outputs per step; one decision runs each step once
    assert sorted(energy) == sorted(steps) == list(range(5))
    for t, density in steps.items():
        # binary Leaky: 1 integrate add + 1 threshold compare + 1 leak multiply per neuron-step, 1 reset add
        # per spike
        assert energy[t] == pytest.approx((2 * n + density * n) * 0.9 + n * 3.7, rel=1e-7)
    assert sum(energy.values()) == pytest.approx(float(layer["energy_other_pj"]), rel=1e-8)


def test_breakeven_csv_is_the_engines_breakeven_for_the_same_run(report, runs):
    out, _ = report
    run, model = runs["ssa"]
    found = breakeven(run.result, num_steps=run.num_steps, estimators=["memory"],
                      param_bytes=parameter_bytes(model))
    engine = {row.layer: row for row in found if row.dataflow == "event"}
    written = {r["layer"]: r for r in rows(out / "breakeven.csv")
               if r["model"] == "ssa" and r["estimator"] == "memory:event" and r["versus"] == "counterpart"}
    assert set(written) == set(engine) and "(net)" in written
    for layer, row in engine.items():
        assert float(written[layer]["breakeven"]) == pytest.approx(row.breakeven, rel=1e-8)
        assert float(written[layer]["breakeven_low"]) == pytest.approx(row.low, rel=1e-8)
        assert float(written[layer]["breakeven_high"]) == pytest.approx(row.high, rel=1e-8)
        assert float(written[layer]["density"]) == pytest.approx(row.density, rel=1e-8)
        assert written[layer]["verdict"] == row.verdict
        assert float(written[layer]["snn_pj"]) == pytest.approx(row.snn_pj.central / run.decisions, rel=1e-8)
    assert not [r for r in rows(out / "breakeven.csv") if r["model"] == "ann"]  # spiking models only


def test_the_whole_net_breaks_even_between_its_no_spike_floor_and_the_measured_point(report, runs):
    out, _ = report
    run, _ = runs["ssa"]
    ann_run, _ = runs["ann"]
    res, n = run.result, run.decisions
    spikes = sum(lay.spikes_pos + lay.spikes_neg for lay in res.neuron_layers)
    # compute with no spikes: the MACs and other ops stay, the ACs and the 1 reset add per spike go
    floor = (res.total("macs") * 4.6 + res.total("other_adds") * 0.9 + res.total("other_mults") * 3.7
             - spikes * 0.9) / n
    row = next(r for r in rows(out / "breakeven.csv") if r["model"] == "ssa" and r["estimator"] == "compute"
               and r["layer"] == "(whole net)")
    assert row["versus"] == "ann"
    assert float(row["floor_pj"]) == pytest.approx(floor, rel=1e-8)
    measured = by_model(out / "summary.csv")["ssa"]
    ann = (ann_run.result.total("macs") * 4.6 + ann_run.result.total("other_adds") * 0.9
           + ann_run.result.total("other_mults") * 3.7) / ann_run.decisions
    assert float(row["ann_pj"]) == pytest.approx(ann, rel=1e-8)
    assert float(row["snn_pj"]) == pytest.approx(float(measured["energy_pj"]), rel=1e-8)
    d = float(row["density"])
    star = d * (ann - floor) / (float(measured["energy_pj"]) - floor)
    assert float(row["breakeven"]) == pytest.approx(star, rel=1e-7)
    verdict = "never wins (d* <= 0)" if star <= 0 else "always wins (d* >= 1)" if star >= 1 else "breaks even"
    assert row["verdict"] == verdict


def test_report_md_has_the_energy_section_with_ranges_notes_and_sources(report):
    out, _ = report
    text = (out / "report.md").read_text()
    section = text[text.index("## Energy by estimator"):text.index("## Layers")]
    for spec in DEFAULT_SPECS:
        assert f"| {spec} |" in section and f"**{spec}**" in section
    assert "Davies et al." in section and "Horowitz" in section  # the constants' sources
    assert "lower bound:" in section and "MACs charged as one synaptic op" in section  # hardware's note
    assert "all fall back to the dense rule" in section  # the ANN under the event dataflow
    assert "dense fallback (real-valued inputs" in section  # the spiking nets' real-valued layers
    assert "## Break-even input spike density" in section and "(whole net)" in section


def test_the_gate_records_the_estimators_and_fails_when_an_energy_moves(tmp_path, runs):
    profiled = [runs["ssa"][0]]
    path = tmp_path / "baseline.json"
    chosen = parse_specs(["compute", "memory:event"])
    baseline.write_baseline(path, profiled, FP32, seed=SEED, episodes=EPISODES, env=None,
                            energy_models=chosen)
    base = baseline.read_baseline(path)
    assert [m.spec for m in base.energy_models] == ["compute", "memory:event"]
    assert baseline.compare(base, profiled, 0.0) == []
    document = json.loads(path.read_text())
    assert document["format_version"] == baseline.FORMAT_VERSION
    assert document["energy_models"] == ["compute", "memory:event"]
    moved = copy.deepcopy(document)
    moved["models"]["ssa"]["global"]["energy_pj[memory:event]"] *= 1.06  # beyond rtol 0.05
    path.write_text(json.dumps(moved))
    changes = baseline.compare(baseline.read_baseline(path), profiled, 0.05)
    assert [(c.model, c.layer, c.metric) for c in changes] == [("ssa", "", "energy_pj[memory:event]")]
    assert changes[0].relative == pytest.approx(1 / 1.06 - 1)
    moved["models"]["ssa"]["global"]["energy_pj[memory:event]"] /= 1.06 * 1.04  # within rtol
    path.write_text(json.dumps(moved))
    assert baseline.compare(baseline.read_baseline(path), profiled, 0.05) == []


def test_a_format_1_baseline_still_gates_its_values_and_a_bad_estimator_name_is_corrupt(tmp_path, runs):
    profiled = [runs["ssa"][0]]
    path = tmp_path / "baseline.json"
    baseline.write_baseline(path, profiled, FP32, seed=SEED, episodes=EPISODES, env=None)
    document = json.loads(path.read_text())
    old = {k: v for k, v in document.items() if k != "energy_models"}
    old["format_version"] = 1
    for model in old["models"].values():
        model["global"] = {k: v for k, v in model["global"].items() if k in columns.SUMMARY_GATED}
    path.write_text(json.dumps(old))
    base = baseline.read_baseline(path)
    assert base.energy_models == () and baseline.compare(base, profiled, 0.0) == []
    old["models"]["ssa"]["global"]["energy_pj"] *= 2
    path.write_text(json.dumps(old))
    assert [c.metric for c in baseline.compare(baseline.read_baseline(path), profiled, 0.05)] == ["energy_pj"]
    path.write_text(json.dumps({**document, "energy_models": ["memory"]}))
    with pytest.raises(SpikeprofError, match="is corrupt: energy_models: .*needs a dataflow"):
        baseline.read_baseline(path)


def test_check_takes_energy_models_only_with_write_baseline(tmp_path, checkpoints):
    path = tmp_path / "b.json"
    ssa = str(checkpoints["ssa"])
    args = ["--baseline", str(path), "--write-baseline", "--episodes", "1", "--energy-model", "memory:dense"]
    written = runner.invoke(app, ["check", ssa, *args])
    assert written.exit_code == 0, written.output
    assert "energy models memory:dense" in written.stdout
    assert json.loads(path.read_text())["energy_models"] == ["memory:dense"]
    passed = runner.invoke(app, ["check", ssa, "--baseline", str(path)])
    assert passed.exit_code == 0 and "energy models memory:dense" in passed.stdout, passed.output
    refused = runner.invoke(app, ["check", ssa, "--baseline", str(path), "--energy-model", "paper"])
    assert refused.exit_code == 2 and "--energy-model: only with --write-baseline" in refused.stderr
