"""`spikeprof train`: a real short cpu-preset run, Ctrl-C + --resume, and bad input."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal
from pathlib import Path

import pytest
import torch
from typer.testing import CliRunner

from spikeprof import checkpoint
from spikeprof.cli import app
from spikeprof.errors import SpikeprofError
from spikeprof.rl import dqn, run_folder
from spikeprof.rl.config import DQNConfig

runner = CliRunner()
REPORTS = Path(__file__).resolve().parents[2] / "reports"
# Run folders made by earlier versions: the DQN baselines' and the sweeps' trials (the shipped MM-DQN runs).
STORED_RUNS = sorted([*REPORTS.glob("runs/*/config.json"), *REPORTS.glob("sweep-*/trials/*/config.json")])
# Small but real: the cpu preset's highway env, one update of 8 per 2 steps after 10, in-process envs.
# (A small buffer: the preset's 50,000 transitions would hold GBs in the test process.)
SHORT = ["--env", "highway", "--preset", "cpu", "--seed", "0", "--learning-starts", "10",
         "--train-frequency", "2", "--batch-size", "8", "--buffer-size", "100", "--eval-every", "20",
         "--eval-episodes", "1", "--checkpoint-every", "20", "--num-envs", "1", "--no-workers", "--quiet",
         "--device", "cpu"]


def rows(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "ann"
    result = runner.invoke(app, ["train", "--variant", "ann", "--steps", "40", "--out", str(out), *SHORT])
    assert result.exit_code == 0, result.output
    return out


def test_short_run_writes_a_loadable_checkpoint_and_both_logs(finished_run) -> None:
    model, info = checkpoint.load(finished_run / "model.pt")
    assert (info["variant"], info["scenario"], info["preset"]) == ("ann", "highway", "cpu")
    assert info["meta"]["steps"] == 40 and info["meta"]["updates"] == (40 - 10) // 2
    assert not model.training
    q = model({"bev": torch.zeros(1, 1, 64, 64, dtype=torch.uint8),
               "lidar": torch.zeros(1, 3, 75, 75, dtype=torch.uint8)})
    assert q.shape == (1, 5)
    assert sorted(p.name for p in (finished_run / "checkpoints").iterdir()) == [
        "step_0000020.pt", "step_0000040.pt"]
    train = rows(finished_run / "train.csv")
    assert train and list(train[0]) == list(run_folder.TRAIN_COLUMNS)
    assert all(1 <= int(r["length"]) <= 30 for r in train)
    assert [int(r["step"]) for r in train] == sorted(int(r["step"]) for r in train)
    assert any(r["loss"] for r in train)  # updates ran and were logged
    evals = rows(finished_run / "eval.csv")
    assert [int(r["step"]) for r in evals] == [20, 40]
    assert list(evals[0]) == list(run_folder.EVAL_COLUMNS)
    for r in evals:
        assert 0 < float(r["return_mean"]) <= 30 and 0 <= float(r["crash_per_episode"]) <= 1
        assert float(r["crash_per_step"]) <= float(r["crash_per_episode"])
    config = json.loads((finished_run / "config.json").read_text())
    assert config["variant"] == "ann" and config["dqn"]["total_timesteps"] == 40


def test_evaluate_reads_the_trained_checkpoint(finished_run) -> None:
    ckpt = str(finished_run / "model.pt")
    result = runner.invoke(app, ["evaluate", ckpt, "--episodes", "1", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    assert "return" in result.output and "step 40" in result.output


def test_ctrl_c_checkpoints_and_resume_continues_step_count_and_epsilon(tmp_path) -> None:
    out = tmp_path / "run"
    spec = run_folder.prepare_run(out, variant="ann", scenario="highway", preset="cpu", seed=1, resume=False,
                           force=False, total_timesteps=50, learning_starts=10, eval_every=20,
                           eval_episodes=1, checkpoint_every=1000, num_envs=1, async_envs=False,
                           train_frequency=2, batch_size=8, buffer_size=100)

    def press_ctrl_c(line: str) -> None:  # the first evaluation (step 20) "presses" Ctrl-C
        if line.startswith("eval step 20"):
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(dqn.Interrupted) as stopped:
        dqn.train(spec, out, device="cpu", quiet=True, log=press_ctrl_c)
    assert stopped.value.step == 20  # stopped at the next step boundary
    state = torch.load(out / "trainer_state.pt", weights_only=True)
    assert (state["step"], state["updates"]) == (20, (20 - 10) // 2)
    assert (out / "checkpoints" / "step_0000020.pt").exists()

    result = runner.invoke(app, ["train", "--out", str(out), "--resume", "--quiet", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    _, info = checkpoint.load(out / "model.pt")
    assert info["meta"]["steps"] == 50 and info["meta"]["updates"] == (50 - 10) // 2  # counted on
    train = rows(out / "train.csv")
    steps = [int(r["step"]) for r in train]
    assert steps == sorted(steps) and steps[-1] > 20
    cfg = spec.dqn
    for r in train:  # epsilon logged at each episode end follows the schedule of the whole run
        assert float(r["epsilon"]) == pytest.approx(cfg.epsilon(int(r["step"]) - 1), abs=1e-4)
    assert [int(r["step"]) for r in rows(out / "eval.csv")] == [20, 40, 50]

    again = runner.invoke(app, ["train", "--out", str(out), "--resume", "--quiet"])
    assert again.exit_code == 2 and "complete" in again.output


def test_the_last_snapshot_is_written_once_and_after_the_final_evaluation(tmp_path, monkeypatch) -> None:
    # A run killed after a snapshot at the last step would look complete without its final eval row.
    events = []
    save, evaluate = dqn.save_checkpoint, dqn.evaluate
    monkeypatch.setattr(dqn, "save_checkpoint", lambda out, spec, learner, state: (
        events.append(("save", state.step)), save(out, spec, learner, state))[1])
    monkeypatch.setattr(dqn, "evaluate", lambda learner, state, *a: (
        events.append(("eval", state.step)), evaluate(learner, state, *a))[1])
    spec = run_folder.prepare_run(tmp_path / "run", variant="ann", scenario="highway", preset="cpu", seed=0,
                                  resume=False, force=False, total_timesteps=30, learning_starts=10,
                                  eval_every=1000, eval_episodes=1, checkpoint_every=10, num_envs=1,
                                  async_envs=False, train_frequency=2, batch_size=8, buffer_size=100)
    dqn.train(spec, tmp_path / "run", device="cpu", quiet=True, log=lambda _: None)
    assert events == [("save", 10), ("save", 20), ("eval", 30), ("save", 30)]


@pytest.mark.parametrize("cut", ["after_trainer_state", "before_trainer_state"])
def test_a_snapshot_cut_short_by_a_kill_still_resumes(tmp_path, cut) -> None:
    import numpy as np

    out = tmp_path / "run"
    spec = run_folder.prepare_run(out, variant="ann", scenario="highway", preset="cpu", seed=1, resume=False,
                                  force=False, total_timesteps=30, learning_starts=10, eval_every=20,
                                  eval_episodes=1, checkpoint_every=1000, num_envs=1, async_envs=False,
                                  train_frequency=2, batch_size=8, buffer_size=100)

    def press_ctrl_c(line: str) -> None:
        if line.startswith("eval step 20"):
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(dqn.Interrupted):
        dqn.train(spec, out, device="cpu", quiet=True, log=press_ctrl_c)
    replay, pending = out / "replay.npz", out / "replay.next.npz"
    assert replay.exists() and not pending.exists()
    if cut == "after_trainer_state":  # killed before the buffer took its final name
        replay.replace(pending)
    else:  # killed after writing the next buffer (a later step), before trainer_state.pt named it
        with np.load(replay) as data:
            arrays = dict(data)
        state = json.loads(str(arrays["state"]))
        arrays["state"] = np.array(json.dumps({**state, "step": 25}))
        with open(pending, "wb") as handle:
            np.savez(handle, **arrays)
    result = runner.invoke(app, ["train", "--out", str(out), "--resume", "--quiet", "--device", "cpu"])
    assert result.exit_code == 0, result.output
    assert not pending.exists()
    _, info = checkpoint.load(out / "model.pt")
    assert info["meta"]["steps"] == 30 and info["meta"]["updates"] == (30 - 10) // 2  # counted on


def _short_spiking_run(out: Path, async_envs: bool) -> dict:
    spec = run_folder.prepare_run(out, variant="ttsa", scenario="highway", preset="cpu", seed=2, resume=False,
                                  force=False, total_timesteps=40, learning_starts=10, train_frequency=2,
                                  eval_every=20, eval_episodes=1, checkpoint_every=1000, num_envs=2,
                                  async_envs=async_envs, batch_size=4, buffer_size=100)
    # One torch thread in both (the default gives the in-process run the workers' cores, and a
    # float sum split over 2 threads rounds differently).
    dqn.train(spec, out, device="cpu", quiet=True, torch_threads=1, log=lambda _: None)
    timing = {"steps_per_s", "wall_s", "eval_s"}
    return {"train": [{k: v for k, v in r.items() if k not in timing} for r in rows(out / "train.csv")],
            "eval": [{k: v for k, v in r.items() if k not in timing} for r in rows(out / "eval.csv")],
            "state": torch.load(out / "trainer_state.pt", weights_only=True)}


def test_worker_processes_with_the_actor_thread_give_the_same_run_as_in_process_envs(tmp_path) -> None:
    # The actor thread acts while the learner updates; the run must not depend on it (nor on timing).
    threaded = _short_spiking_run(tmp_path / "workers", async_envs=True)
    inline = _short_spiking_run(tmp_path / "inline", async_envs=False)
    assert threaded["train"] and threaded["train"] == inline["train"]
    assert [r["step"] for r in threaded["eval"]] == ["20", "40"] and threaded["eval"] == inline["eval"]
    a, b = threaded["state"], inline["state"]
    assert a["updates"] == b["updates"] == (40 - 10) // 2
    for name, tensor in a["q_net"].items():
        assert torch.equal(tensor, b["q_net"][name]), name
    assert len(a["actor_rng"]) == 1 and all(torch.equal(x, y) for x, y in zip(a["actor_rng"], b["actor_rng"],
                                                                               strict=True))
    assert torch.equal(a["torch_rng"], b["torch_rng"]) and a["numpy_rng"] == b["numpy_rng"]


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
    assert runner.invoke(app, [*args, "--steps", "25"]).exit_code == 0
    assert (out / "checkpoints" / "step_0000020.pt").exists()
    result = runner.invoke(app, [*args, "--steps", "15", "--force"])
    assert result.exit_code == 0, result.output
    _, info = checkpoint.load(out / "model.pt")
    assert info["meta"]["steps"] == 15
    assert not (out / "checkpoints" / "step_0000020.pt").exists()  # nothing left over from the old run


def train_options() -> dict[str, object]:
    """The click parameters of `spikeprof train`, by Python name."""
    import typer.main

    command = typer.main.get_command(app).commands["train"]
    return {p.name: p for p in command.params}


def test_every_dqn_config_field_is_an_option_defaulting_to_the_preset() -> None:
    options = train_options()
    for field in dataclasses.fields(DQNConfig):
        assert field.name in options, f"DQNConfig.{field.name} has no `spikeprof train` option"
        param = options[field.name]
        names = param.opts + param.secondary_opts
        assert "--" + field.name.replace("_", "-") in names
        assert param.default is None  # not given: the preset's value
        assert field.metadata["help"] in param.help
    assert "paper 100000, cpu 20000" in options["total_timesteps"].help
    assert {"--steps", "--workers", "--no-workers"} <= set(
        options["total_timesteps"].opts + options["async_envs"].opts + options["async_envs"].secondary_opts)
    for other in ("out", "variant", "env", "preset", "seed", "resume", "force", "device", "quiet"):
        assert other in options


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--steps", "80"], {"total_timesteps": 80}),
        (["--total-timesteps", "90", "--no-workers"], {"total_timesteps": 90, "async_envs": False}),
        (["--workers", "--gamma", "0.5"], {"async_envs": True, "gamma": 0.5}),
        (["--no-async-envs", "--eval-seed", "3"], {"async_envs": False, "eval_seed": 3}),
        ([], {}),
    ],
)
def test_options_reach_the_config_under_their_field_names(tmp_path, monkeypatch, args, expected) -> None:
    seen = {}

    def fake_prepare_run(out, **given):
        seen.update(given)
        raise SpikeprofError("stop here")

    monkeypatch.setattr(run_folder, "prepare_run", fake_prepare_run)
    result = runner.invoke(app, ["train", "--out", str(tmp_path / "run"), "--variant", "ann", *args])
    assert result.exit_code == 2 and "stop here" in result.output
    fields = {f.name for f in dataclasses.fields(DQNConfig)}
    assert {k: v for k, v in seen.items() if k in fields and v is not None} == expected
    assert fields <= set(seen)


def test_seed_and_device_errors_are_one_line(tmp_path) -> None:
    out = tmp_path / "run"
    bad_seed = runner.invoke(app, ["train", "--out", str(out), "--variant", "ann", "--seed", "-1"])
    assert bad_seed.exit_code == 2 and "--seed must be a non-negative integer, got -1" in bad_seed.output
    with pytest.raises(SpikeprofError, match="seed must be a non-negative integer"):
        run_folder.prepare_run(out, variant="ann", scenario="highway", preset="cpu", seed=-2, resume=False,
                               force=False)
    if not torch.cuda.is_available():
        cuda = runner.invoke(app, ["train", "--out", str(out), "--variant", "ann", "--device", "cuda"])
        assert cuda.exit_code == 2 and "CUDA is not available" in cuda.output
        assert "Traceback" not in cuda.output
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("config", STORED_RUNS, ids=lambda p: str(p.parent.relative_to(REPORTS)))
def test_the_config_json_of_the_stored_runs_still_loads(config) -> None:
    data = json.loads(config.read_text())
    spec = run_folder.RunSpec.from_json(data)
    assert spec.to_json()["dqn"] == data["dqn"]  # same fields, same values: a resume would match
