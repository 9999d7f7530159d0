"""Fault tolerance of `spikeprof sweep` on a real local Ray: a trial that raises, a worker killed
mid-training, and the rerun that finishes what failed.

One sweep (ann x seeds 0-2) serves the tests: ``SPIKEPROF_SWEEP_FAIL=ann-s2@evaluate`` (the
documented test hook) makes ann-s2 raise at its evaluation phase in every attempt, and the test
kills ann-s1's worker process (SIGKILL) right after its first training checkpoint.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest
from conftest import TINY, read_rows, run_cli, snapshot

STEPS = 300
ARGS = ["sweep", "--variants", "ann", "--seeds", "0-2", "--steps", str(STEPS), "--checkpoint-every", "100",
        "--max-failures", "1", *TINY]


def _status(trial) -> dict:
    return json.loads((trial / "trial.json").read_text())


@pytest.fixture(scope="module")
def faulty_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweeps") / "faulty"
    env = {**os.environ, "SPIKEPROF_SWEEP_FAIL": "ann-s2@evaluate"}
    command = [sys.executable, "-c", "from spikeprof.cli import main; main()", *ARGS, "--out", str(out)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    victim = out / "trials" / "ann-s1"
    deadline = time.monotonic() + 240
    while not (victim / "trainer_state.pt").exists():  # its first checkpoint (step 100) is written
        assert proc.poll() is None and time.monotonic() < deadline, "ann-s1 never checkpointed"
        time.sleep(0.05)
    killed_pid = _status(victim)["pid"]
    os.kill(killed_pid, signal.SIGKILL)
    stdout, stderr = proc.communicate(timeout=300)
    return out, proc.returncode, stdout, stderr, killed_pid


def test_a_trial_that_raises_is_retried_then_recorded_as_failed_while_the_others_finish(faulty_sweep):
    out, code, stdout, stderr, _ = faulty_sweep
    assert code == 1, stdout + stderr
    assert "1 trials failed: ann-s2" in stderr and "failed: ann-s0" not in stderr
    rows = {r["trial"]: r for r in read_rows(out / "sweep.csv")}
    assert [rows[t]["status"] for t in ("ann-s0", "ann-s1", "ann-s2")] == ["done", "done", "failed"]
    failed = rows["ann-s2"]
    assert failed["attempts"] == "2"  # the first try and one retry (--max-failures 1)
    assert failed["error"] == ("InjectedFailure: SPIKEPROF_SWEEP_FAIL asks ann-s2 to fail at its evaluate "
                               "phase")
    assert "InjectedFailure" in (out / "trials" / "ann-s2" / "error.txt").read_text()
    assert failed["return_mean"] == ""  # a failed trial brings no numbers
    aggregate = {r["metric"]: r for r in read_rows(out / "aggregate.csv") if r["variant"] == "ann"}
    assert (aggregate["return_mean"]["n"], aggregate["return_mean"]["seeds"]) == ("2", "0 1")


def test_a_worker_killed_mid_training_is_retried_and_resumes_from_its_checkpoint(faulty_sweep):
    out, _, stdout, _, killed_pid = faulty_sweep
    trial = out / "trials" / "ann-s1"
    status = _status(trial)
    assert (status["status"], status["attempts"]) == ("done", 2) and status["pid"] != killed_pid
    assert "ann-s1 failed: worker lost" in stdout and "retrying" in stdout
    resumed = re.findall(r"resume from step (\d+)", (trial / "trial.log").read_text())
    assert len(resumed) == 1 and int(resumed[0]) in (100, 200)  # not from scratch
    assert int(read_rows(trial / "eval.csv")[-1]["step"]) == STEPS
    assert sorted(p.name for p in (trial / "checkpoints").iterdir()) == [
        "step_0000100.pt", "step_0000200.pt", "step_0000300.pt"]
    assert _status(out / "trials" / "ann-s0")["attempts"] == 1  # the other trial never noticed


def test_a_rerun_retries_only_the_failed_trial_and_skips_its_finished_training(faulty_sweep):
    out, *_ = faulty_sweep
    finished = {t: snapshot(out / "trials" / t) for t in ("ann-s0", "ann-s1")}
    result = run_cli(*ARGS, "--out", str(out))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "3 trials: 2 finished, 1 to run (1 started before: ann-s2)" in result.stdout
    assert {t: snapshot(out / "trials" / t) for t in finished} == finished
    trial = out / "trials" / "ann-s2"
    assert (_status(trial)["status"], _status(trial)["attempts"]) == ("done", 3)
    log = (trial / "trial.log").read_text()
    assert log.count("start: ann-s2") == 1 and "resume" not in log  # trained once, in attempt 1
    assert [r["status"] for r in read_rows(out / "sweep.csv")] == ["done", "done", "done"]
