"""`spikeprof curves`: CSV rows from real runs' eval.csv, density per spiking checkpoint, bad input."""

from __future__ import annotations

import csv

import pytest
import torch
from typer.testing import CliRunner

from spikeprof import checkpoint
from spikeprof.cli import app
from spikeprof.reporting.curves import CURVE_COLUMNS
from spikeprof.reporting.rollouts import profile_rollouts

runner = CliRunner()
# A real, tiny cpu-preset run: 20 steps, checkpoints and evaluations at 10 and 20, few updates, a small
# replay buffer (the preset's 50,000 transitions would hold GBs in the test process).
SHORT = ["--env", "highway", "--preset", "cpu", "--seed", "0", "--steps", "20", "--learning-starts", "10",
         "--train-frequency", "5", "--batch-size", "4", "--buffer-size", "50", "--eval-every", "10",
         "--eval-episodes", "1", "--checkpoint-every", "10", "--num-envs", "1", "--no-workers", "--quiet",
         "--device", "cpu"]


def rows(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    for variant in ("ttsa", "ann"):
        out = base / f"{variant}-run"
        result = runner.invoke(app, ["train", "--variant", variant, "--out", str(out), *SHORT])
        assert result.exit_code == 0, result.output
    return base / "ttsa-run", base / "ann-run"


def snapshot(folders) -> dict:
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) for f in folders for p in f.rglob("*")}


@pytest.fixture(scope="module")
def curves_out(trained, tmp_path_factory):
    out = tmp_path_factory.mktemp("curves") / "out"
    before = snapshot(trained)
    result = runner.invoke(app, ["curves", *map(str, trained), "--out", str(out), "--density-episodes", "1"])
    assert result.exit_code == 0, result.output
    assert snapshot(trained) == before  # the run folders are only read
    return out


def test_csv_rows_are_the_eval_rows_of_each_run(trained, curves_out) -> None:
    table = rows(curves_out / "training_curves.csv")
    assert table and list(table[0]) == list(CURVE_COLUMNS)
    for folder in trained:
        mine = [r for r in table if r["run"] == folder.name]
        evals = rows(folder / "eval.csv")
        assert [int(r["step"]) for r in mine] == [int(r["step"]) for r in evals] == [10, 20]
        assert {r["variant"] for r in mine} == {folder.name.split("-")[0]}
        for got, want in zip(mine, evals, strict=True):
            for column in ("return_mean", "return_std", "crash_per_episode", "crash_per_step", "speed_mean"):
                assert float(got[column]) == pytest.approx(float(want[column]), rel=1e-9), column


def test_density_is_measured_per_spiking_checkpoint_and_left_empty_for_ann(trained, curves_out) -> None:
    ttsa, ann = trained
    table = rows(curves_out / "training_curves.csv")
    density = {int(r["step"]): r["density_mean"] for r in table if r["run"] == ttsa.name}
    saved = sorted(int(p.stem.split("_")[1]) for p in (ttsa / "checkpoints").glob("step_*.pt"))
    assert sorted(density) == saved == [10, 20]
    assert all(0 < float(d) < 1 for d in density.values())
    assert all(r["density_mean"] == "" for r in table if r["run"] == ann.name)
    # The value is that checkpoint's own profile with the command's seed, not another step's.
    model, info = checkpoint.load(ttsa / "checkpoints" / "step_0000020.pt")
    direct = profile_rollouts(model, name="x", scenario="highway", preset="cpu", episodes=1, seed=0)
    assert float(density[20]) == pytest.approx(direct.result.density, rel=1e-9)


def test_writes_both_figures_atomically(curves_out) -> None:
    names = sorted(p.name for p in curves_out.iterdir())
    assert names == ["training_curves.csv", "training_density.png", "training_return.png"]  # no temp files
    for name in ("training_density.png", "training_return.png"):
        data = (curves_out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["{empty}"], "is not a training run folder: no config.json or eval.csv"),
        (["{missing}"], "run folder not found"),
        (["{ttsa}", "--density-episodes", "0"], "density-episodes must be positive, got 0"),
        (["{ttsa}", "--density-episodes", "-2"], "density-episodes must be positive, got -2"),
        (["{ttsa}", "--seed", "-1"], "--seed must be a non-negative integer, got -1"),
        (["{ttsa}", "{ttsa}"], "run folders must have distinct names; repeated: ttsa-run"),
        (["{ttsa}", "--device", "tpu"], "unknown device 'tpu'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(trained, tmp_path, args, message) -> None:
    (tmp_path / "empty").mkdir()
    out = tmp_path / "out"
    paths = {"empty": tmp_path / "empty", "missing": tmp_path / "nope", "ttsa": trained[0]}
    argv = [a.format(**paths) for a in args]
    result = runner.invoke(app, ["curves", *argv, "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert "Traceback" not in result.output and result.output.count("Error:") == 1
    assert not out.exists()


def test_a_bad_folder_among_good_ones_fails_before_any_profiling(trained, tmp_path) -> None:
    half = tmp_path / "half"
    half.mkdir()
    (half / "eval.csv").write_text((trained[0] / "eval.csv").read_text())  # eval.csv but no config.json
    out = tmp_path / "out"
    result = runner.invoke(app, ["curves", str(trained[0]), str(half), "--out", str(out)])
    assert result.exit_code == 2 and "half is not a training run folder: no config.json" in result.output
    assert "profiling" not in result.output and not out.exists()


def test_out_whose_parent_is_missing_or_that_is_a_file_is_refused(trained, tmp_path) -> None:
    (tmp_path / "file").write_text("x")
    for out, message in ((tmp_path / "file" / "out", "output folder's parent is a file"),
                         (tmp_path / "file", "--out is a file, not a folder")):
        result = runner.invoke(app, ["curves", str(trained[0]), "--out", str(out)])
        assert result.exit_code == 2 and message in result.output
        assert "Traceback" not in result.output


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_device_cuda_without_cuda_is_refused_before_reading_the_runs(tmp_path) -> None:
    out = tmp_path / "out"
    result = runner.invoke(app, ["curves", str(tmp_path / "nope"), "--out", str(out), "--device", "cuda"])
    assert result.exit_code == 2 and "CUDA is not available" in result.output
    assert result.output.count("Error:") == 1 and not out.exists()


def test_curves_reads_only_columns_the_trainer_writes():
    from spikeprof.reporting import curves
    from spikeprof.rl.run_folder import EVAL_COLUMNS

    assert set(curves._EVAL_READ) <= set(EVAL_COLUMNS)
