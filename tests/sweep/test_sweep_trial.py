"""One trial without Ray (spikeprof.sweep.trial.run_trial): a snapshot that cannot be resumed makes
training start over instead of failing the trial; a failed phase is recorded and its retry skips
what was finished."""

from __future__ import annotations

import dataclasses
import os
import signal

import pytest
from conftest import read_rows

from spikeprof.rl import dqn
from spikeprof.rl.run_folder import prepare_run
from spikeprof.sweep import grid, trial


def _spec(steps: int) -> grid.SweepSpec:
    return grid.make_spec("ann", "0", "highway", "cpu", 1, total_timesteps=steps, learning_starts=5,
                          train_frequency=2, batch_size=4, buffer_size=50, eval_every=10, eval_episodes=1,
                          checkpoint_every=10, num_envs=1, async_envs=False)


def test_a_snapshot_that_cannot_be_resumed_makes_training_start_over(tmp_path):
    spec, cell = _spec(20), grid.Trial("ann", 0)
    folder = grid.trial_folder(tmp_path, cell)
    # An unfinished run of this trial, stopped (Ctrl-C) after its first evaluation at step 10 ...
    run = prepare_run(folder, variant="ann", scenario="highway", preset="cpu", seed=0, resume=False,
                      force=False, **dataclasses.asdict(spec.dqn))

    def stop_after_first_eval(line: str) -> None:
        if line.startswith("eval step"):
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(dqn.Interrupted):
        dqn.train(run, folder, device="cpu", quiet=True, torch_threads=1, log=stop_after_first_eval)
    stopped_at = trial.trained_step(folder)
    assert 10 <= stopped_at < 20
    # ... whose snapshot lost its replay buffer (a worker killed while rewriting it).
    (folder / "replay.npz").unlink()
    status = trial.run_trial(spec, cell, tmp_path)
    assert (status["status"], status["attempts"]) == ("done", 1)
    log = (folder / "trial.log").read_text()
    assert f"resume from step {stopped_at}" in log
    assert "cannot resume" in log and "training starts over" in log
    assert [int(r["step"]) for r in read_rows(folder / "eval.csv")] == [10, 20]  # one fresh run, to the end
    assert trial.trained_step(folder) == 20 and not (folder / "replay.npz").exists()


def test_a_trial_that_fails_at_a_phase_records_it_and_its_retry_skips_the_phases_it_finished(
        tmp_path, monkeypatch):
    spec, cell = _spec(10), grid.Trial("ann", 0)
    profile = trial._profile

    def broken_profile(*args) -> bool:
        raise OSError("disk full")

    monkeypatch.setattr(trial, "_profile", broken_profile)
    with pytest.raises(OSError, match="disk full"):
        trial.run_trial(spec, cell, tmp_path)
    folder = grid.trial_folder(tmp_path, cell)
    status = trial.read_status(folder)
    assert (status["status"], status["phase"], status["error"]) == ("error", "profile", "OSError: disk full")
    assert (folder / "evaluate.csv").exists() and not (folder / "profile").exists()
    assert "OSError: disk full" in (folder / "error.txt").read_text()
    evaluated = (folder / "evaluate.csv").stat().st_mtime_ns
    monkeypatch.setattr(trial, "_profile", profile)
    status = trial.run_trial(spec, cell, tmp_path)  # the retry skips train and evaluate
    assert (status["status"], status["attempts"], status["error"]) == ("done", 2, None)
    assert (folder / "trial.log").read_text().count("start: ann-s0") == 1
    assert (folder / "evaluate.csv").stat().st_mtime_ns == evaluated
    assert (folder / "profile" / "summary.csv").is_file()
