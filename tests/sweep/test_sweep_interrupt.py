"""Ctrl-C during a real sweep: it stops cleanly (exit 130, workers ended, nothing finished lost) and
the same command continues every unfinished trial from its last training checkpoint.

The sweep runs in its own process group, as a terminal's foreground job, with its own local Ray.
So that Ctrl-C finds both trials training whatever the machine's load, each trial's training
waits after its first snapshot (step 20) for the interrupt (:mod:`trial_hooks`, installed in that
process); the rerun is the plain command.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

from conftest import HERE, TINY, invoke, read_rows

STEPS = 40
ARGS = ["sweep", "--variants", "ann", "--seeds", "0-1", "--steps", str(STEPS), "--checkpoint-every", "20",
        "--episodes", "1", *TINY]
HELD = ("import sys; sys.path.insert(0, sys.argv.pop(1)); import trial_hooks; "
        "trial_hooks.install(hold={'ann-s0', 'ann-s1'}); from spikeprof.cli import main; main()")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as handle:  # a zombie is not alive
        return handle.read().split(")")[-1].split()[0] != "Z"


def test_ctrl_c_stops_the_sweep_and_the_same_command_resumes_it(tmp_path, local_ray):
    out = tmp_path / "stopped"
    command = [sys.executable, "-c", HELD, str(HERE), *ARGS, "--out", str(out)]
    # Its own process group, as a terminal's foreground job: Ctrl-C reaches the driver and its children.
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    trials = [out / "trials" / f"ann-s{s}" for s in (0, 1)]
    deadline = time.monotonic() + 240
    while not all((t / "trainer_state.pt").exists() for t in trials):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    pids = [json.loads((t / "trial.json").read_text())["pid"] for t in trials]
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=90)
    assert proc.returncode == 130, stdout + stderr
    assert "interrupted: 2 trials unfinished (ann-s0, ann-s1); rerun the same command to continue" in stderr
    for trial, pid in zip(trials, pids, strict=True):
        status = json.loads((trial / "trial.json").read_text())
        assert (status["status"], status["phase"]) == ("interrupted", "train")
        assert not _alive(pid)  # the trial's worker was ended with the sweep
    assert [r["status"] for r in read_rows(out / "sweep.csv")] == ["unfinished", "unfinished"]

    result = invoke(*ARGS, "--out", str(out))
    assert result.exit_code == 0, result.stdout + result.stderr
    assert "2 trials: 0 finished, 2 to run (2 started before: ann-s0, ann-s1)" in result.stdout
    for trial in trials:
        log = (trial / "trial.log").read_text()
        assert log.count("start:") == 1, log  # no trial starts its training over
        assert re.findall(r"resume from step (\d+)", log) == ["20"], log
        assert [int(r["step"]) for r in read_rows(trial / "eval.csv")] == [STEPS]
    assert [r["status"] for r in read_rows(out / "sweep.csv")] == ["done", "done"]
