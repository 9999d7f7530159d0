"""Shared pieces of the sweep tests: a tiny but real trial configuration, one local Ray instance for
the session, and the CLI in this process or in a subprocess.

The sweeps run the real command (``spikeprof sweep``) on a real local Ray instance with 2 CPUs, with
real highway-env trials: a few dozen training steps, in-process environments, one or two greedy
episodes evaluated and profiled. The command runs in this process (:func:`invoke`, on the session's
Ray: :func:`local_ray`) unless a test needs its own process (Ctrl-C of a process group).
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

HERE = Path(__file__).resolve().parent
# Small but real: cpu preset, updates every 2 steps after 20, the final evaluation only.
TINY = ["--env", "highway", "--preset", "cpu", "--learning-starts", "20", "--train-frequency", "2",
        "--batch-size", "8", "--buffer-size", "100", "--eval-every", "1000", "--eval-episodes", "1",
        "--num-envs", "1", "--no-workers", "--cpus", "2"]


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
