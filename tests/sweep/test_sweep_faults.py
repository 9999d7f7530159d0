"""Fault tolerance of `spikeprof sweep` on a real local Ray: a trial that raises, a worker killed
mid-training, and the rerun that finishes what failed.

One sweep (ann x seeds 0-1) serves the tests, with two faults injected from the test
(:mod:`trial_hooks`, through the trainable the runner hands to Tune): ann-s1 raises at its
evaluation phase in every attempt, and ann-s0's worker process is SIGKILLed right after its first
training snapshot (step 20), in its first attempt.
"""

from __future__ import annotations

import json
import re

import pytest
import trial_hooks
from conftest import TINY, invoke, read_rows, snapshot

from spikeprof.sweep import trial as sweep_trial

STEPS = 40
ARGS = ["sweep", "--variants", "ann", "--seeds", "0-1", "--steps", str(STEPS), "--checkpoint-every", "20",
        "--episodes", "1", "--max-failures", "1", *TINY]


def _status(trial) -> dict:
    return json.loads((trial / "trial.json").read_text())


@pytest.fixture(scope="module")
def faulty_sweep(tmp_path_factory, local_ray):
    out = tmp_path_factory.mktemp("sweeps") / "faulty"
    trial_hooks.register()
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(sweep_trial, "tune_entry", trial_hooks.wrap(
            sweep_trial.tune_entry, fail={"ann-s1": "evaluate"}, kill={"ann-s0"}))
        result = invoke(*ARGS, "--out", str(out))
    return out, result


def test_a_trial_that_raises_is_retried_then_recorded_as_failed_while_the_others_finish(faulty_sweep):
    out, result = faulty_sweep
    assert result.exit_code == 1, result.stdout + result.stderr
    assert "1 trials failed: ann-s1" in result.stderr and "failed: ann-s0" not in result.stderr
    rows = {r["trial"]: r for r in read_rows(out / "sweep.csv")}
    assert [rows[t]["status"] for t in ("ann-s0", "ann-s1")] == ["done", "failed"]
    failed, message = rows["ann-s1"], trial_hooks.failure_message("ann-s1", "evaluate")
    assert failed["attempts"] == "2"  # the first try and one retry (--max-failures 1)
    assert failed["error"] == f"RuntimeError: {message}"
    assert message in (out / "trials" / "ann-s1" / "error.txt").read_text()
    assert failed["return_mean"] == ""  # a failed trial brings no numbers
    aggregate = {r["metric"]: r for r in read_rows(out / "aggregate.csv") if r["variant"] == "ann"}
    assert (aggregate["return_mean"]["n"], aggregate["return_mean"]["seeds"]) == ("1", "0")


def test_a_worker_killed_mid_training_is_retried_and_resumes_from_its_checkpoint(faulty_sweep):
    out, result = faulty_sweep
    trial = out / "trials" / "ann-s0"
    status, killed = _status(trial), int(trial_hooks.killed_pid_file(out, "ann-s0").read_text())
    assert (status["status"], status["attempts"]) == ("done", 2) and status["pid"] != killed
    assert "ann-s0 failed: worker lost" in result.stdout and "retrying" in result.stdout
    log = (trial / "trial.log").read_text()
    # Trained from scratch once (attempt 1), then resumed from the snapshot it was killed after.
    assert re.findall(r"resume from step (\d+)", log) == ["20"] and log.count("start:") == 1
    assert int(read_rows(trial / "eval.csv")[-1]["step"]) == STEPS
    assert sorted(p.name for p in (trial / "checkpoints").iterdir()) == [
        "step_0000020.pt", "step_0000040.pt"]
    other = (out / "trials" / "ann-s1" / "trial.log").read_text()  # the other trial never noticed:
    assert other.count("start: ann-s1") == 1 and "resume" not in other  # it trained once, unbroken


def test_a_rerun_retries_only_the_failed_trial_and_skips_its_finished_training(faulty_sweep):
    out, _ = faulty_sweep
    finished = snapshot(out / "trials" / "ann-s0")
    result = invoke(*ARGS, "--out", str(out))
    assert result.exit_code == 0, result.stdout + result.stderr
    assert "2 trials: 1 finished, 1 to run (1 started before: ann-s1)" in result.stdout
    assert snapshot(out / "trials" / "ann-s0") == finished
    trial = out / "trials" / "ann-s1"
    assert (_status(trial)["status"], _status(trial)["attempts"]) == ("done", 3)
    log = (trial / "trial.log").read_text()
    assert log.count("start: ann-s1") == 1 and "resume" not in log  # trained once, in attempt 1
    assert [r["status"] for r in read_rows(out / "sweep.csv")] == ["done", "done"]
