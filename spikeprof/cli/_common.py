"""Shared CLI plumbing: turn user errors into one line on stderr and exit code 2."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path

import typer

from spikeprof.errors import SpikeprofError

EXIT_BAD_INPUT = 2
EXIT_MOVED = 1  # ``check``: a watched value moved (or the gate could not run)


def count(n: int, word: str) -> str:
    """``1 model``, ``8 models``: a count with its noun."""
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def fail(message: str, code: int = EXIT_BAD_INPUT) -> typer.Exit:
    """Print ``Error: message`` on stderr and return the Exit to raise."""
    typer.echo(f"Error: {message}", err=True)
    return typer.Exit(code)


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Run a command body; a SpikeprofError becomes one line on stderr and exit 2."""
    try:
        yield
    except SpikeprofError as exc:
        raise fail(str(exc)) from None
    except KeyboardInterrupt:
        typer.echo("Interrupted.", err=True)
        sys.exit(130)


def gate_moved(base, runs, rtol: float, layer_rtol: float | None) -> None:
    """Compare ``runs`` with the baseline ``base``; print what moved and exit 1 if anything did."""
    from spikeprof.reporting import baseline as gate

    changes = gate.compare(base, runs, rtol, layer_rtol)
    if changes:
        typer.echo(gate.format_changes(changes, rtol, layer_rtol))
        raise typer.Exit(EXIT_MOVED)


def check_out_file(path: Path) -> Path:
    """Refuse, before any work, an output file path whose folder does not exist or cannot be written,
    or that names a folder (one-line error, no traceback)."""
    import os

    parent = path.expanduser().resolve().parent
    if not parent.is_dir():
        raise SpikeprofError(f"output folder does not exist: {parent}")
    if path.expanduser().is_dir():
        raise SpikeprofError(f"--out {path} is a folder; give a file name")
    if not os.access(parent, os.W_OK) or parent.is_relative_to("/proc") or parent.is_relative_to("/sys"):
        raise SpikeprofError(f"cannot write into {parent}")
    return path


def check_out_folder(path: Path) -> Path:
    """Refuse an output folder that is a file or whose parent cannot be made (a missing parent is
    created, as ``mkdir -p``: ``--out runs/NAME`` works in a fresh clone); return it expanded."""
    path = path.expanduser()
    parent = path.parent.resolve()
    if not parent.is_dir():
        if parent.exists():
            raise SpikeprofError(f"output folder's parent is a file: {parent}")
        try:  # mkdir -p, as a user of --out runs/NAME expects
            parent.mkdir(parents=True)
        except OSError as exc:
            raise SpikeprofError(f"cannot create {parent}: {exc.strerror or exc}") from None
    if path.exists() and not path.is_dir():
        raise SpikeprofError(f"--out is a file, not a folder: {path}")
    return path
