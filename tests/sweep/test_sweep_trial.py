"""One trial without Ray (spikeprof.sweep.trial.run_trial): a snapshot that cannot be resumed makes
training start over instead of failing the trial; the failure hook names a trial and a phase."""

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
    return grid.make_spec("ann", "0", "highway", "cpu", 1, total_timesteps=steps, learning_starts=10,
                          train_frequency=2, batch_size=4, buffer_size=200, eval_every=20, eval_episodes=1,
                          checkpoint_every=20, num_envs=1, async_envs=False)


def test_a_snapshot_that_cannot_be_resumed_makes_training_start_over(tmp_path):
    spec, cell = _spec(40), grid.Trial("ann", 0)
    folder = grid.trial_folder(tmp_path, cell)
    # An unfinished run of this trial, stopped (Ctrl-C) after its first evaluation at step 20 ...
    run = prepare_run(folder, variant="ann", scenario="highway", preset="cpu", seed=0, resume=False,
                      force=False, **dataclasses.asdict(spec.dqn))

    def stop_after_first_eval(line: str) -> None:
        if line.startswith("eval step"):
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(dqn.Interrupted):
        dqn.train(run, folder, device="cpu", quiet=True, torch_threads=1, log=stop_after_first_eval)
    stopped_at = trial.trained_step(folder)
    assert 20 <= stopped_at < 40
    # ... whose snapshot lost its replay buffer (a worker killed while rewriting it).
    (folder / "replay.npz").unlink()
    status = trial.run_trial(spec, cell, tmp_path)
    assert (status["status"], status["attempts"]) == ("done", 1)
    log = (folder / "trial.log").read_text()
    assert f"resume from step {stopped_at}" in log
    assert "cannot resume" in log and "training starts over" in log
    assert [int(r["step"]) for r in read_rows(folder / "eval.csv")] == [20, 40]  # one fresh run, to the end
    assert trial.trained_step(folder) == 40 and not (folder / "replay.npz").exists()


def test_the_failure_hook_fails_only_the_named_trial_at_the_named_phase(tmp_path, monkeypatch):
    spec = _spec(20)
    monkeypatch.setenv(trial.FAIL_VARIABLE, "ann-s1, ann-s0@profile")
    with pytest.raises(trial.InjectedFailure, match="ann-s0 to fail at its profile phase"):
        trial.run_trial(spec, grid.Trial("ann", 0), tmp_path)
    folder = grid.trial_folder(tmp_path, grid.Trial("ann", 0))
    status = trial.read_status(folder)
    assert (status["status"], status["phase"]) == ("error", "profile")
    assert (folder / "evaluate.csv").exists() and not (folder / "profile").exists()
    assert "InjectedFailure" in (folder / "error.txt").read_text()
    monkeypatch.delenv(trial.FAIL_VARIABLE)
    status = trial.run_trial(spec, grid.Trial("ann", 0), tmp_path)  # the retry skips train and evaluate
    assert (status["status"], status["attempts"]) == ("done", 2)
    assert (folder / "trial.log").read_text().count("start: ann-s0") == 1
