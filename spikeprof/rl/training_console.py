"""What a person at the terminal sees of a training run and how they stop it: the progress bar,
Ctrl-C (first press: checkpoint and stop at the next step; second press: stop at once), and the
:class:`Interrupted` exception that reports where the run stopped."""

from __future__ import annotations

import signal
from collections.abc import Callable, Sized
from pathlib import Path
from typing import Any

import numpy as np


class Interrupted(Exception):
    """Training stopped on Ctrl-C after writing its checkpoint (``step`` is where it stopped)."""

    def __init__(self, step: int, out: Path) -> None:
        super().__init__(f"interrupted at step {step}; checkpoint written to {out}; continue with --resume")
        self.step = step


class StopFlag:
    """First Ctrl-C asks the loop to stop at the next safe point; a second one interrupts at once."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None

    def __enter__(self) -> StopFlag:
        try:
            self._previous = signal.signal(signal.SIGINT, self._handle)
        except ValueError:  # not the main thread: no handler, Ctrl-C behaves as usual
            self._previous = None
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc: Any) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


class ProgressBar:
    """A rich progress bar of the run (steps, steps/s, epsilon, mean return of the last 20 episodes).

    ``quiet``: no bar, and :attr:`log` is the ``log`` given; otherwise :attr:`log` prints above the bar.
    """

    def __init__(self, quiet: bool, log: Callable[[str], None]) -> None:
        self._progress: Any = None
        self._task: Any = None
        self.log = log
        if not quiet:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._progress = Progress(
                TextColumn("[bold]train[/bold]"), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[rate]:.1f} steps/s  eps {task.fields[eps]:.2f}  "
                           "return {task.fields[ret]}"), TimeRemainingColumn())
            self.log = self._progress.console.print

    def start(self, total: int, step: int, epsilon: float) -> None:
        """Show the bar at ``step`` of ``total`` environment steps."""
        if self._progress is not None:
            self._progress.start()
            self._task = self._progress.add_task("train", total=total, completed=step, rate=0.0, eps=epsilon,
                                                 ret="-")

    def update(self, step: int, rate: float, epsilon: float, recent_returns: Sized) -> None:
        """Move the bar to ``step``; ``rate`` in env steps per second."""
        if self._progress is not None:
            ret = f"{np.mean(recent_returns):.2f}" if len(recent_returns) else "-"
            self._progress.update(self._task, completed=step, rate=rate, eps=epsilon, ret=ret)

    def stop(self) -> None:
        """Remove the bar (the log lines printed above it stay)."""
        if self._progress is not None:
            self._progress.stop()
