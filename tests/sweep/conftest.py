"""Shared pieces of the sweep tests: a tiny but real trial configuration and the CLI in a subprocess.

The sweeps run the real command (``spikeprof sweep``) in its own process, on a real local Ray
instance with 2 CPUs, with real highway-env trials: a few hundred training steps, in-process
environments, 2 greedy episodes evaluated and profiled.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

# Small but real: cpu preset, updates every 2 steps after 40, one checkpoint half-way.
TINY = ["--env", "highway", "--preset", "cpu", "--learning-starts", "40", "--train-frequency", "2",
        "--batch-size", "8", "--buffer-size", "500", "--eval-every", "1000", "--eval-episodes", "1",
        "--num-envs", "1", "--no-workers", "--episodes", "2", "--cpus", "2"]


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
