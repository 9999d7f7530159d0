"""Ctrl-C during a real sweep: it stops cleanly (exit 130, workers ended, nothing finished lost) and
the same command continues every unfinished trial, the stopped ones from their last training
checkpoint.

The session's sweep (:func:`conftest.tiny_sweep`) is that run: its first run, a terminal's foreground
job with its own Ray, is stopped by SIGINT to its process group while the seed-0 trials train (held
after their first snapshot at step 20) and the seed-1 trials wait for a CPU; the plain command then
finishes all four.
"""

from __future__ import annotations

import re

from conftest import HELD, STEPS, read_rows

ALL = ("ssa-s0", "ttsa-s0", "ssa-s1", "ttsa-s1")


def test_ctrl_c_stops_the_sweep_ends_its_workers_and_keeps_what_ran(tiny_sweep):
    stopped = tiny_sweep.stopped
    assert stopped.returncode == 130, stopped.stdout + stopped.stderr
    assert f"interrupted: 4 trials unfinished ({', '.join(ALL)}); rerun the same command to continue" \
        in stopped.stderr
    for name in HELD:
        assert (stopped.statuses[name]["status"], stopped.statuses[name]["phase"]) == ("interrupted", "train")
        assert not stopped.alive[name]  # the trial's worker was ended with the sweep
    # Started and stopped: unfinished; never started (no CPU was free): pending.
    assert [(r["trial"], r["status"]) for r in stopped.sweep_rows] == [
        (name, "unfinished" if name in HELD else "pending") for name in ALL]


def test_the_same_command_resumes_the_stopped_trials_from_their_checkpoint(tiny_sweep):
    out, result = tiny_sweep.out, tiny_sweep.result
    assert "4 trials: 0 finished, 4 to run (2 started before: ssa-s0, ttsa-s0)" in result.stdout
    for name in ALL:
        log = (out / "trials" / name / "trial.log").read_text()
        assert log.count("start:") == 1, log  # no trial starts its training over
        resumed = ["20"] if name in HELD else []
        assert re.findall(r"resume from step (\d+)", log) == resumed, log
        assert [int(r["step"]) for r in read_rows(out / "trials" / name / "eval.csv")] == [STEPS]
    assert [r["status"] for r in read_rows(out / "sweep.csv")] == ["done"] * 4
