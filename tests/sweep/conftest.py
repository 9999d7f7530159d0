"""Shared pieces of the sweep tests: a tiny but real trial configuration, one local Ray instance for
the session, the CLI in this process or in a subprocess, and the session's 2 x 2 sweep.

The sweeps run the real command (``spikeprof sweep``) on a real local Ray instance with 2 CPUs, with
real highway-env trials: a few dozen training steps, in-process environments, one or two greedy
episodes evaluated and profiled. The command runs in this process (:func:`invoke`, on the session's
Ray: :func:`local_ray`) unless a test needs its own process (Ctrl-C of a process group).
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from typer.testing import CliRunner

HERE = Path(__file__).resolve().parent
# Small but real: cpu preset, updates every 2 steps after 20, the final evaluation only.
TINY = ["--env", "highway", "--preset", "cpu", "--learning-starts", "20", "--train-frequency", "2",
        "--batch-size", "8", "--buffer-size", "100", "--eval-every", "1000", "--eval-episodes", "1",
        "--num-envs", "1", "--no-workers", "--cpus", "2"]


#: The session's sweep (:func:`tiny_sweep`): ssa and ttsa x seeds 0-1, 40 steps, a snapshot every 20.
VARIANTS, SEEDS, STEPS, EPISODES = ("ssa", "ttsa"), (0, 1), 40, 1
ARGS = ["sweep", "--variants", ",".join(VARIANTS), "--seeds", "0-1", "--steps", str(STEPS),
        "--checkpoint-every", "20", "--episodes", str(EPISODES), *TINY]
#: The trials the first run of :func:`tiny_sweep` holds after their first snapshot, then stops by Ctrl-C.
HELD = ("ssa-s0", "ttsa-s0")
_HOLDING = ("import sys; sys.path.insert(0, sys.argv.pop(1)); import trial_hooks; "
            f"trial_hooks.install(hold={set(HELD)!r}); from spikeprof.cli import main; main()")


@dataclass
class Stopped:
    """The first run of :func:`tiny_sweep`, as Ctrl-C left it: the driver's exit code and output, and
    per held trial its ``trial.json``, its worker's pid and whether that worker still ran once the
    driver had exited; ``sweep_rows``: ``sweep.csv`` then."""

    returncode: int
    stdout: str
    stderr: str
    statuses: dict[str, dict]
    pids: dict[str, int]
    alive: dict[str, bool]
    sweep_rows: list[dict[str, str]]


@dataclass
class TinySweep:
    out: Path
    stopped: Stopped
    result: object  # the rerun's CliRunner result


@pytest.fixture(scope="session")
def tiny_sweep(tmp_path_factory, local_ray) -> TinySweep:
    """The 2 x 2 sweep (:data:`ARGS`), stopped once and finished by the same command.

    First run: in its own process group, as a terminal's foreground job, with its own local Ray; so
    that Ctrl-C finds the seed-0 trials training whatever the machine's load, their training waits
    after its first snapshot (step 20; :mod:`trial_hooks`, installed in that process); once both
    snapshots exist the group gets SIGINT (the seed-1 trials are still waiting for a CPU). Second run:
    the plain command in this process, which resumes the seed-0 trials and runs the seed-1 ones.
    Shared by the sweep tests: read only."""
    out = tmp_path_factory.mktemp("sweeps") / "tiny"
    command = [sys.executable, "-c", _HOLDING, str(HERE), *ARGS, "--out", str(out)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    folders = {name: out / "trials" / name for name in HELD}
    deadline = time.monotonic() + 240
    while not all((f / "trainer_state.pt").exists() for f in folders.values()):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    pids = {name: json.loads((f / "trial.json").read_text())["pid"] for name, f in folders.items()}
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=90)
    stopped = Stopped(proc.returncode, stdout, stderr,
                      {name: json.loads((f / "trial.json").read_text()) for name, f in folders.items()},
                      pids, {name: _alive(pid) for name, pid in pids.items()}, read_rows(out / "sweep.csv"))
    result = invoke(*ARGS, "--out", str(out))
    assert result.exit_code == 0, result.stdout + result.stderr
    return TinySweep(out, stopped, result)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:
        with open(f"/proc/{pid}/stat") as handle:  # a zombie is not alive
            return handle.read().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.fixture(scope="session")
def local_ray():
    """The local Ray instance `spikeprof sweep --cpus 2` starts, started once: the sweeps run in this
    process (:func:`invoke`) use it and leave it running."""
    import ray

    from spikeprof.sweep import runner

    assert runner.connect(None, 2)  # started here: the sweeps do not shut it down
    yield
    ray.shutdown()


def invoke(*args: str):
    """``spikeprof ARGS`` in this process (exit_code, stdout and stderr apart)."""
    from spikeprof.cli import app

    return CliRunner().invoke(app, list(args))


def run_cli(*args: str, env: dict[str, str] | None = None,
            timeout: float = 300) -> subprocess.CompletedProcess:
    """``spikeprof ARGS`` in a fresh process (stdout and stderr captured as text)."""
    return subprocess.run([sys.executable, "-c", "from spikeprof.cli import main; main()", *args],
                          capture_output=True, text=True, timeout=timeout, env={**os.environ, **(env or {})})


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def by_key(rows: list[dict[str, str]], *keys: str) -> dict[tuple[str, ...], dict[str, str]]:
    return {tuple(r[k] for k in keys): r for r in rows}


def snapshot(folder: Path) -> dict[str, tuple[int, bytes]]:
    """Every file under ``folder`` except Ray's own: its modification time and bytes."""
    return {str(p.relative_to(folder)): (p.stat().st_mtime_ns, p.read_bytes())
            for p in sorted(folder.rglob("*")) if p.is_file() and ".tune" not in p.parts}
