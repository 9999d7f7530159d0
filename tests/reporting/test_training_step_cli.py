"""`spikeprof profile --training-step` on shipped checkpoints: the option writes and prints one update;
without it, nothing of the kind."""

from __future__ import annotations

import csv
from pathlib import Path

from typer.testing import CliRunner

from spikeprof.cli import app

MODELS = Path(__file__).resolve().parents[2] / "models"
runner = CliRunner()


def test_training_step_option_writes_phase_rows_and_prints_the_ratio_to_the_ann(tmp_path):
    out = tmp_path / "report"
    args = [str(MODELS / "ann-highway.pt"), str(MODELS / "ssa-highway.pt"), "--env", "highway",
            "--episodes", "1", "--out", str(out), "--training-step", "--no-figures"]
    result = runner.invoke(app, ["profile", *args])
    assert result.exit_code == 0, result.output
    with open(out / "training_step.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    phases = {(r["model"], r["phase"]) for r in rows}
    for model in ("ann-highway", "ssa-highway"):
        for phase in ("online_forward", "target_forward", "backward", "optimizer"):
            assert (model, phase) in phases

    def phase_macs(model: str, phase: str) -> int:
        return sum(int(r["dense_macs"]) for r in rows if r["model"] == model and r["phase"] == phase)
    # backward = input + weight gradients of every layer but the first's input: above the forward
    assert phase_macs("ann-highway", "backward") > phase_macs("ann-highway", "online_forward")
    assert "one training update of ssa-highway" in result.output


def test_without_the_option_no_training_step_is_written(untrained_report):
    out, printed = untrained_report  # `spikeprof profile` of three checkpoints without --training-step
    assert (out / "summary.csv").is_file() and not (out / "training_step.csv").exists()
    assert "training update" not in printed
