"""`spikeprof profile` and `spikeprof check` on real (untrained) checkpoints and the real highway env."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from spikeprof import checkpoint
from spikeprof.cli import app
from spikeprof.reporting import columns
from spikeprof.reporting.energy_models import DEFAULT_SPECS

runner = CliRunner()


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory, untrained_checkpoints):
    """Untrained ann / ssa / ttsa checkpoints for the cpu preset (the session's: real networks, seed 0),
    and the same untrained ANN recorded as trained on the roundabout (both scenarios share the space)."""
    model, _ = checkpoint.load(untrained_checkpoints["ann"])
    roundabout = checkpoint.save(tmp_path_factory.mktemp("ckpt") / "ann-roundabout.pt", model,
                                 scenario="roundabout", preset="cpu", meta={"steps": 0, "seed": 0})
    return {**untrained_checkpoints, "ann_roundabout": roundabout}


def with_thresholds(source, target, threshold: float):
    """Copy of checkpoint ``source`` with every stored neuron threshold set to ``threshold``."""
    payload = torch.load(source, weights_only=True)
    keys = [k for k in payload["state_dict"] if k.endswith(".threshold")]
    assert keys
    for key in keys:
        payload["state_dict"][key] = torch.tensor(threshold)
    target.parent.mkdir(exist_ok=True)
    torch.save(payload, target)
    return target


def read_rows(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_profile_writes_every_report_and_the_same_seed_gives_identical_csvs(tmp_path, checkpoints,
                                                                             untrained_report):
    # Counted in this process (a) or in a worker process beside the rollout (b, the session's report of
    # the same checkpoints, episodes and seed, written with --no-figures): the same tables.
    b, _ = untrained_report
    args = [str(checkpoints[v]) for v in ("ann", "ssa", "ttsa")] + ["--episodes", "1", "--seed", "3"]
    result = runner.invoke(app, ["profile", *args, "--out", str(tmp_path / "a"), "--format", "md",
                                 "--no-overlap"])
    assert result.exit_code == 0, result.output
    for csv_name in ("layers.csv", "timesteps.csv", "summary.csv", "energy.csv", "breakeven.csv"):
        assert (tmp_path / "a" / csv_name).read_bytes() == (b / csv_name).read_bytes()
    for png in ("density_per_layer.png", "energy_per_decision.png", "density_over_time.png", "breakeven.png"):
        assert (tmp_path / "a" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(b.glob("*.png")) and (b / "report.md").is_file()  # --no-figures: the tables only
    assert (tmp_path / "a" / "report.md").is_file()
    assert not [p for p in (tmp_path / "a").iterdir() if p.name.startswith(".")]  # no temp files left

    layers = read_rows(tmp_path / "a" / "layers.csv")
    summary = {row["model"]: row for row in read_rows(tmp_path / "a" / "summary.csv")}
    assert list(layers[0]) == list(columns.LAYER_COLUMNS)
    assert list(read_rows(tmp_path / "a" / "timesteps.csv")[0]) == list(columns.TIMESTEP_COLUMNS)
    default = columns.names(columns.summary_table(DEFAULT_SPECS))
    assert list(read_rows(tmp_path / "a" / "summary.csv")[0]) == list(default)
    markdown = (tmp_path / "a" / "report.md").read_text().splitlines()
    headers = [line for line in markdown if line.startswith("| model |")]
    assert headers == [
        "| " + " | ".join(columns.SUMMARY_MARKDOWN) + " |",
        "| " + " | ".join(columns.LAYER_MARKDOWN) + " |",
    ]
    assert set(summary) == {"ann", "ssa", "ttsa"} and float(summary["ann"]["energy_vs_ann"]) == 1.0
    for model, row in summary.items():
        # Per-decision layer energies add up to the model's energy; ACs only where spikes flow.
        layer_energy = sum(float(r["energy_pj"]) for r in layers if r["model"] == model)
        assert layer_energy == pytest.approx(float(row["energy_pj"]), rel=1e-6)
        assert int(row["unclassified_ops"]) == 0
    assert float(summary["ann"]["acs"]) == 0 and float(summary["ssa"]["acs"]) > 0
    # Paper estimate: FLOPs (dense MACs of one step) x E x T x density; T cancels the per-step split.
    for model, e in (("ann", 4.6), ("ssa", 0.9), ("ttsa", 0.9)):
        row = summary[model]
        density = float(row["density_mean"]) if row["density_mean"] else 1.0
        expected = float(row["dense_macs"]) * e * density
        assert float(row["energy_pj_paper"]) == pytest.approx(expected, rel=1e-8)
    assert summary["ann"]["density_mean"] == "" and 0 < float(summary["ttsa"]["density_mean"]) < 1
    ternary = [r for r in layers if r["model"] == "ttsa" and r["spike_kind"] == "ternary"]
    assert ternary and all(float(r["neg_rate"]) >= 0 for r in ternary)
    document = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert document["run"]["seed"] == 3 and document["energy_table"]["e_mac"] == 4.6


def test_check_passes_on_its_baseline_and_fails_when_a_threshold_changes(tmp_path, checkpoints):
    baseline = tmp_path / "baseline.json"
    ssa = str(checkpoints["ssa"])
    # Roundabout episodes are short; the baseline records the scenario for the later checks.
    written = runner.invoke(
        app,
        [
            "check",
            ssa,
            "--baseline",
            str(baseline),
            "--write-baseline",
            "--episodes",
            "1",
            "--seed",
            "1",
            "--env",
            "roundabout",
        ],
    )
    assert written.exit_code == 0, written.output
    passed = runner.invoke(app, ["check", ssa, "--baseline", str(baseline)])
    assert passed.exit_code == 0, passed.output
    assert passed.stdout.startswith("OK: 1 model, ")

    # Same weights, every binary neuron's threshold 1.0 -> 0.8 in the checkpoint, same model name.
    moved_path = with_thresholds(checkpoints["ssa"], tmp_path / "changed" / "ssa.pt", 0.8)
    moved = runner.invoke(app, ["check", str(moved_path), "--baseline", str(baseline)])
    assert moved.exit_code == 1, moved.output
    lines = moved.stdout.splitlines()
    assert "moved beyond rtol 0.05" in lines[0]
    assert lines[1].split() == ["model", "layer", "metric", "baseline", "now", "change"]
    assert any(line.split()[2:3] == ["density"] for line in lines[3:])  # a per-layer density moved


def test_check_exits_2_on_corrupt_missing_or_mismatched_baselines(tmp_path, checkpoints):
    corrupt = tmp_path / "corrupt.json"
    corrupt.write_text('{"format": "spikeprof-baseline", "format_version": 1, "seed": 0, ')
    cases = [
        (corrupt, "is not valid JSON"),
        (tmp_path / "absent.json", "baseline not found"),
    ]
    for path, message in cases:
        result = runner.invoke(app, ["check", str(checkpoints["ssa"]), "--baseline", str(path)])
        assert result.exit_code == 2 and message in result.stderr and result.stderr.count("\n") == 1
    truncated = tmp_path / "truncated.json"
    truncated.write_text(
        json.dumps(
            {
                "format": "spikeprof-baseline",
                "format_version": 1,
                "seed": 0,
                "episodes": 1,
                "env": None,
                "models": {},
            }
        )
    )
    result = runner.invoke(app, ["check", str(checkpoints["ssa"]), "--baseline", str(truncated)])
    assert result.exit_code == 2 and "corrupt" in result.stderr

    baseline = tmp_path / "ann_only.json"
    assert (
        runner.invoke(
            app,
            [
                "check",
                str(checkpoints["ann"]),
                "--baseline",
                str(baseline),
                "--write-baseline",
                "--episodes",
                "1",
                "--env",
                "roundabout",
            ],
        ).exit_code
        == 0
    )
    other = runner.invoke(app, ["check", str(checkpoints["ssa"]), "--baseline", str(baseline)])
    assert other.exit_code == 2 and "model 'ssa' is not in baseline" in other.stderr
    flags = runner.invoke(app, ["check", str(checkpoints["ann"]), "--baseline", str(baseline), "--seed", "4"])
    assert flags.exit_code == 2 and "only with --write-baseline" in flags.stderr


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--env", "city"], "unknown env 'city'; valid choices: highway, roundabout"),
        (["--episodes", "0"], "episodes must be positive"),
        (["--seed", "-1"], "--seed must be a non-negative integer"),
        (["--format", "xlsx"], "unknown format 'xlsx'; valid choices: csv, json, md"),
        (["--energy-table", "fp64"], "unknown energy table 'fp64'"),
        (["--e-mac", "4.6"], "give both --e-mac and --e-ac"),
        (["--overlap", "--device", "cuda"], "--overlap counts on the CPU only; with --device cuda"),
    ],
)
def test_profile_bad_input_gives_one_line_and_exit_2(tmp_path, checkpoints, extra, message):
    result = runner.invoke(app, ["profile", str(checkpoints["ann"]), "--out", str(tmp_path / "r"), *extra])
    assert result.exit_code == 2, result.output
    assert result.stderr.startswith("Error: ") and message in result.stderr and result.stderr.count("\n") == 1
    assert not (tmp_path / "r").exists()


def test_profile_refuses_missing_checkpoint_and_missing_out_parent(tmp_path, checkpoints):
    missing = runner.invoke(app, ["profile", str(tmp_path / "nope.pt"), "--out", str(tmp_path / "r")])
    assert missing.exit_code == 2 and "checkpoint not found" in missing.stderr
    (tmp_path / "file").write_text("x")
    out = str(tmp_path / "file" / "b")
    under_file = runner.invoke(app, ["profile", str(checkpoints["ann"]), "--out", out])
    assert under_file.exit_code == 2 and "parent is a file" in under_file.stderr


def test_shipped_gate_passes_on_a_shipped_model_and_fails_when_its_threshold_changes(tmp_path):
    # The CI gate itself: the shipped baseline against the shipped checkpoint, then the same
    # checkpoint with its neurons' thresholds changed in the file (same name, same weights).
    repo = Path(__file__).resolve().parents[2]
    shipped, baseline = repo / "models" / "ssa-highway.pt", repo / "reports" / "baseline.json"
    passed = runner.invoke(app, ["check", str(shipped), "--baseline", str(baseline)])
    assert passed.exit_code == 0, passed.output
    changed = with_thresholds(shipped, tmp_path / "models" / "ssa-highway.pt", 0.9)
    moved = runner.invoke(app, ["check", str(changed), "--baseline", str(baseline)])
    assert moved.exit_code == 1, moved.output
    assert any(line.split()[:1] == ["ssa-highway"] for line in moved.stdout.splitlines()[3:])


def test_profile_uses_each_checkpoints_own_scenario_and_warns_on_another(tmp_path, checkpoints):
    # Without --env: the checkpoint's own scenario (roundabout here), and no warning.
    args = [str(checkpoints["ann_roundabout"]), "--episodes", "1"]
    own = runner.invoke(app, ["profile", *args, "--out", str(tmp_path / "own"), "--no-figures"])
    assert own.exit_code == 0, own.output
    assert [row["scenario"] for row in read_rows(tmp_path / "own" / "summary.csv")] == ["roundabout"]
    assert "warning:" not in own.stderr
    # --env roundabout: the highway checkpoint gets one one-line warning, the roundabout one none.
    args = [str(checkpoints["ann"]), str(checkpoints["ann_roundabout"]), "--env", "roundabout"]
    other = runner.invoke(app, ["profile", *args, "--episodes", "1", "--out", str(tmp_path / "other"),
                                     "--no-figures"])
    assert other.exit_code == 0, other.output
    warnings = [line for line in other.stderr.splitlines() if "warning" in line]
    assert warnings == ["warning: ann.pt was trained on highway; profiling it on roundabout"]
    scenarios = [row["scenario"] for row in read_rows(tmp_path / "other" / "summary.csv")]
    assert scenarios == ["roundabout", "roundabout"]


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
@pytest.mark.parametrize("command", ["profile", "check"])
def test_device_cuda_without_cuda_is_one_line_and_exit_2(tmp_path, checkpoints, command):
    target = {"profile": ["--out", str(tmp_path / "r")], "check": ["--baseline", str(tmp_path / "b.json")]}
    extra = target[command]
    result = runner.invoke(app, [command, str(checkpoints["ann"]), *extra, "--device", "cuda"])
    assert result.exit_code == 2, result.output
    assert result.stderr.startswith("Error: ") and result.stderr.count("\n") == 1
    assert "CUDA is not available" in result.stderr
    assert "profiling" not in result.output and not (tmp_path / "r").exists()
