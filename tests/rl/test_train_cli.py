"""`spikeprof train`: a real short cpu-preset run, Ctrl-C + --resume, and bad input."""

from __future__ import annotations

import csv
import json
import os
import signal

import pytest
import torch
from typer.testing import CliRunner

from spikeprof import checkpoint
from spikeprof.cli import app
from spikeprof.rl import dqn

runner = CliRunner()
# Small but real: the cpu preset's highway env, one update per 2 steps after 30, in-process envs.
SHORT = ["--env", "highway", "--preset", "cpu", "--seed", "0", "--learning-starts", "30",
         "--train-frequency", "2", "--eval-every", "40", "--eval-episodes", "1", "--checkpoint-every", "40",
         "--num-envs", "1", "--no-workers", "--quiet", "--device", "cpu"]


def rows(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "ann"
    result = runner.invoke(app, ["train", "--variant", "ann", "--steps", "80", "--out", str(out), *SHORT])
    assert result.exit_code == 0, result.output
    return out


def test_short_run_writes_a_loadable_checkpoint_and_both_logs(finished_run) -> None:
    model, info = checkpoint.load(finished_run / "model.pt")
    assert (info["variant"], info["scenario"], info["preset"]) == ("ann", "highway", "cpu")
    assert info["meta"]["steps"] == 80 and info["meta"]["updates"] == (80 - 30) // 2
    assert not model.training
    q = model({"bev": torch.zeros(1, 1, 64, 64, dtype=torch.uint8),
               "lidar": torch.zeros(1, 3, 75, 75, dtype=torch.uint8)})
    assert q.shape == (1, 5)
    assert sorted(p.name for p in (finished_run / "checkpoints").iterdir()) == [
        "step_0000040.pt", "step_0000080.pt"]
    train = rows(finished_run / "train.csv")
    assert train and list(train[0]) == list(dqn.TRAIN_COLUMNS)
    assert all(1 <= int(r["length"]) <= 30 for r in train)
    assert [int(r["step"]) for r in train] == sorted(int(r["step"]) for r in train)
    assert any(r["loss"] for r in train)  # updates ran and were logged
    evals = rows(finished_run / "eval.csv")
    assert [int(r["step"]) for r in evals] == [40, 80]
    assert list(evals[0]) == list(dqn.EVAL_COLUMNS)
    for r in evals:
        assert 0 < float(r["return_mean"]) <= 30 and 0 <= float(r["crash_per_episode"]) <= 1
        assert float(r["crash_per_step"]) <= float(r["crash_per_episode"])
    config = json.loads((finished_run / "config.json").read_text())
    assert config["variant"] == "ann" and config["dqn"]["total_timesteps"] == 80


def test_evaluate_reads_the_trained_checkpoint(finished_run) -> None:
    ckpt = str(finished_run / "model.pt")
    result = runner.invoke(app, ["evaluate", ckpt, "--episodes", "1", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    assert "return" in result.output and "step 80" in result.output


def test_ctrl_c_checkpoints_and_resume_continues_step_count_and_epsilon(tmp_path) -> None:
    out = tmp_path / "run"
    spec = dqn.prepare_run(out, variant="ann", scenario="highway", preset="cpu", seed=1, resume=False,
                           force=False, steps=100, learning_starts=30, eval_every=40, eval_episodes=1,
                           checkpoint_every=1000, num_envs=1, async_envs=False, train_frequency=2)

    def press_ctrl_c(line: str) -> None:  # the first evaluation (step 40) "presses" Ctrl-C
        if line.startswith("eval step 40"):
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(dqn.Interrupted) as stopped:
        dqn.train(spec, out, device="cpu", quiet=True, log=press_ctrl_c)
    assert stopped.value.step == 40  # stopped at the next step boundary
    state = torch.load(out / "trainer_state.pt", weights_only=True)
    assert (state["step"], state["updates"]) == (40, (40 - 30) // 2)
    assert (out / "checkpoints" / "step_0000040.pt").exists()

    result = runner.invoke(app, ["train", "--out", str(out), "--resume", "--quiet", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    _, info = checkpoint.load(out / "model.pt")
    assert info["meta"]["steps"] == 100 and info["meta"]["updates"] == (100 - 30) // 2  # counted on
    train = rows(out / "train.csv")
    steps = [int(r["step"]) for r in train]
    assert steps == sorted(steps) and steps[-1] > 40
    cfg = spec.dqn
    for r in train:  # epsilon logged at each episode end follows the schedule of the whole run
        assert float(r["epsilon"]) == pytest.approx(cfg.epsilon(int(r["step"]) - 1), abs=1e-4)
    assert [int(r["step"]) for r in rows(out / "eval.csv")] == [40, 80, 100]

    again = runner.invoke(app, ["train", "--out", str(out), "--resume", "--quiet"])
    assert again.exit_code == 2 and "complete" in again.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--variant", "snn"], "unknown variant 'snn'; valid choices: ann, ssa, ttsa"),
        (["--variant", "ann", "--env", "parking"], "unknown env 'parking'; valid choices: highway, round"),
        (["--variant", "ann", "--preset", "gpu"], "unknown preset 'gpu'; valid choices: paper, cpu"),
        (["--variant", "ann", "--steps", "0"], "steps must be positive, got 0"),
        (["--variant", "ann", "--steps", "-5"], "steps must be positive, got -5"),
        (["--variant", "ann", "--device", "tpu"], "unknown device 'tpu'"),
        (["--variant", "ann", "--batch-size", "0"], "batch-size must be positive"),
        (["--env", "highway"], "a new run needs --variant"),
        (["--variant", "ann", "--resume"], "nothing to resume"),
        (["--variant", "ann", "--resume", "--force"], "--resume and --force exclude each other"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, message) -> None:
    out = tmp_path / "run"
    result = runner.invoke(app, ["train", "--out", str(out), *args])
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output
    assert not out.exists() or not any(out.iterdir())


def test_folder_with_a_run_is_refused_and_left_untouched(finished_run) -> None:
    before = {p.name: p.read_bytes() for p in finished_run.iterdir() if p.is_file()}
    result = runner.invoke(app, ["train", "--variant", "ssa", "--steps", "50", "--out", str(finished_run)])
    assert result.exit_code == 2 and "already holds a run" in result.output
    resumed = runner.invoke(app, ["train", "--variant", "ssa", "--out", str(finished_run), "--resume"])
    assert resumed.exit_code == 2 and "variant is 'ann', not 'ssa'" in resumed.output
    assert {p.name: p.read_bytes() for p in finished_run.iterdir() if p.is_file()} == before


def test_force_replaces_a_run(tmp_path) -> None:
    out = tmp_path / "run"
    args = ["train", "--variant", "dqn-1frame", "--out", str(out), *SHORT]
    assert runner.invoke(app, [*args, "--steps", "50"]).exit_code == 0
    assert (out / "checkpoints" / "step_0000040.pt").exists()
    result = runner.invoke(app, [*args, "--steps", "35", "--force"])
    assert result.exit_code == 0, result.output
    _, info = checkpoint.load(out / "model.pt")
    assert info["meta"]["steps"] == 35
    assert not (out / "checkpoints" / "step_0000040.pt").exists()  # nothing left over from the old run
