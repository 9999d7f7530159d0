"""What a person sees of a running sweep: one line per trial event, and on a terminal a live table.

The table (rich, refreshed once a second) has a row per trial of this run: its status (pending,
running, retrying, done, failed), phase (train, evaluate, profile), training step (the last row
of its ``train.csv``, written at each checkpoint and every 30 s), attempts and time; its header
counts done / running / failed / pending trials and gives an ETA from the training steps still
to go at the rate the sweep has trained so far (evaluation and profiling not included). Off a
terminal (a log, a pipe) only the event lines are printed.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from spikeprof.files import read_csv
from spikeprof.sweep.grid import SweepSpec, Trial, trial_folder
from spikeprof.sweep.trial import read_status


class SweepView:
    """Progress of the trials ``todo`` of ``spec`` in the sweep folder ``out`` (``done_before``:
    how many trials of the grid were already finished). Use as a context manager."""

    def __init__(self, out: Path, spec: SweepSpec, todo: list[Trial], done_before: int,
                 console: Any = None) -> None:
        from rich.console import Console

        self.out, self.spec, self.todo, self.done_before = out, spec, todo, done_before
        self.console = console or Console()
        self.state = {t.name: "pending" for t in todo}
        self.started_at: dict[str, float] = {}
        self.took: dict[str, float] = {}
        self._first_step = {t.name: self._step(t) for t in todo}
        self._t0 = time.monotonic()
        self._lock = threading.Lock()
        self._live: Any = None

    def __enter__(self) -> SweepView:
        if self.console.is_terminal:
            from rich.live import Live

            self._live = Live(get_renderable=self._render, console=self.console, refresh_per_second=1,
                              transient=False)
            self._live.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._live is not None:
            self._live.stop()

    def log(self, message: str) -> None:
        """An event line (above the live table on a terminal)."""
        self.console.print(f"[{time.strftime('%H:%M:%S')}] {message}", markup=False, highlight=False,
                           soft_wrap=True)

    def started(self, name: str) -> None:
        with self._lock:
            self.state[name] = "running"
            self.started_at[name] = time.monotonic()
        attempts = read_status(self._folder(name)).get("attempts")
        self.log(f"started {name}" + (f" (attempt {attempts + 1})" if attempts else ""))

    def errored(self, name: str, error: str, retrying: bool) -> None:
        with self._lock:
            self.state[name] = "retrying" if retrying else "failed"
        self.log(f"{name} failed: {error}" + ("; retrying" if retrying else "; giving up"))

    def completed(self, name: str) -> None:
        with self._lock:
            self.state[name] = "done"
            self.took[name] = took = time.monotonic() - self.started_at.get(name, self._t0)
        self.log(f"finished {name} in {_clock(took)}")

    def counts(self) -> dict[str, int]:
        """Trials of the grid per state (those finished before this run count as done)."""
        with self._lock:
            states = list(self.state.values())
        counts = {s: states.count(s) for s in ("done", "running", "retrying", "failed", "pending")}
        counts["done"] += self.done_before
        return counts

    def eta_s(self) -> float | None:
        """Seconds until training is complete at the rate trained so far (None before any step)."""
        total = self.spec.dqn.total_timesteps
        steps = {t.name: self._step(t) for t in self.todo}
        gained = sum(max(0, steps[n] - self._first_step[n]) for n in steps)
        if gained == 0:
            return None
        left = sum(total - steps[n] for n in steps if self.state[n] not in ("done", "failed"))
        return left * (time.monotonic() - self._t0) / gained

    def _folder(self, name: str) -> Path:
        return trial_folder(self.out, next(t for t in self.todo if t.name == name))

    def _step(self, trial: Trial) -> int:
        """The last step its logs reached (train.csv: finished episodes; eval.csv: evaluations)."""
        folder = trial_folder(self.out, trial)
        rows = [read_csv(folder / name) for name in ("train.csv", "eval.csv")]
        return max((int(r[-1]["step"]) for r in rows if r), default=0)

    def _render(self) -> Any:
        from rich.console import Group
        from rich.table import Table
        from rich.text import Text

        c = self.counts()
        eta = self.eta_s()
        title = (f"sweep {self.out.name}: {c['done']} done, {c['running'] + c['retrying']} running, "
                 f"{c['failed']} failed, {c['pending']} pending of {len(self.spec.trials)}"
                 f"  ETA {_clock(eta) if eta is not None else '-'} (training)")
        table = Table()
        for column in ("trial", "status", "phase", "step", "attempts", "time"):
            table.add_column(column, justify="right" if column in ("step", "attempts", "time") else "left")
        total = self.spec.dqn.total_timesteps
        now = time.monotonic()
        with self._lock:
            rows = [(t.name, self.state[t.name], self.started_at.get(t.name), self.took.get(t.name))
                    for t in self.todo]
        for (name, state, since, took), trial in zip(rows, self.todo, strict=True):
            status = read_status(trial_folder(self.out, trial)) if state != "pending" else {}
            phase = status.get("phase") if state in ("running", "retrying") else ""
            clock = _clock(took) if took is not None else _clock(now - since) if since else ""
            table.add_row(name, state, phase or "", f"{self._step(trial)}/{total}",
                          str(status.get("attempts", "")), clock)
        return Group(Text(title), table)


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"
