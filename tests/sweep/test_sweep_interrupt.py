"""Ctrl-C during a real sweep: it stops cleanly (exit 130, workers ended, nothing finished lost) and
the same command continues every unfinished trial from its last training checkpoint."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

from conftest import TINY, read_rows, run_cli

STEPS = 1200  # long enough that the interrupt finds both trials still training (400 no longer was:
# with the faster simulation a trial that started first could reach its evaluation before the other
# wrote its first snapshot)
ARGS = ["sweep", "--variants", "ann", "--seeds", "0-1", "--steps", str(STEPS), "--checkpoint-every", "50",
        *TINY]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as handle:  # a zombie is not alive
        return handle.read().split(")")[-1].split()[0] != "Z"


def test_ctrl_c_stops_the_sweep_and_the_same_command_resumes_it(tmp_path):
    out = tmp_path / "stopped"
    command = [sys.executable, "-c", "from spikeprof.cli import main; main()", *ARGS, "--out", str(out)]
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

    result = run_cli(*ARGS, "--out", str(out))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2 trials: 0 finished, 2 to run (2 started before: ann-s0, ann-s1)" in result.stdout
    resumed_any = False
    for trial in trials:
        log = (trial / "trial.log").read_text()
        resumed = re.findall(r"resume from step (\d+)", log)
        # On a loaded machine one trial may have trained to the end before Ctrl-C reached it; then the
        # rerun goes straight on to evaluate. Either way no trial starts its training over.
        assert log.count("start:") == 1, log
        if resumed:
            assert len(resumed) == 1 and 50 <= int(resumed[0]) < STEPS, log
            resumed_any = True
        else:
            assert f"eval step {STEPS}" in log, log  # trained to the end before the interrupt
        assert int(read_rows(trial / "eval.csv")[-1]["step"]) == STEPS
    assert resumed_any  # the interrupt came while at least one trial was still training
    assert [r["status"] for r in read_rows(out / "sweep.csv")] == ["done", "done"]
