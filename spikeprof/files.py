"""The one way spikeprof writes files: atomically (a temporary file in the same folder, then a
rename), so a report, log or checkpoint is either the old file or the whole new one, never half
written; plus the CSV and JSON text every table is written as."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> Path:
    """Call ``write(handle)`` on a temporary binary file next to ``path``, then rename it to ``path``.

    On any error (or Ctrl-C) the temporary file is removed and ``path`` is left as it was.
    The file gets the mode of the file it replaces, or for a new file ``0o666 & ~umask`` (what
    ``open()`` gives; ``mkstemp`` alone would make it 0600). Returns ``path``.
    """
    path = Path(path)
    mode = _new_mode(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        _set_mode(fd, tmp, mode)
        with os.fdopen(fd, "wb") as handle:
            write(handle)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    """The process's umask: read from /proc where Linux has it, else set and restored at once."""
    try:
        with open("/proc/self/status", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _new_mode(path: Path) -> int:
    """The permission bits ``path`` should end with: its own if it exists, else 0666 less the umask."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return 0o666 & ~_umask()


def _set_mode(fd: int, tmp: str, mode: int) -> None:
    if hasattr(os, "fchmod"):
        os.fchmod(fd, mode)
    else:  # pragma: no cover - Windows
        os.chmod(tmp, mode)


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    data = text.encode("utf-8")
    return atomic_write(path, lambda handle: handle.write(data))


def cell(value: Any) -> str:
    """One CSV/Markdown cell: empty for None and NaN, floats with 10 significant digits (so the
    same numbers always give the same bytes), booleans as ``true``/``false``."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.10g}"
    return str(value)


def csv_text(rows: Iterable[dict[str, Any]], columns: Sequence[str]) -> str:
    """CSV text with a header of ``columns`` and one line per row (missing keys are empty cells)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([cell(row.get(column)) for column in columns])
    return buffer.getvalue()


def read_csv(path: str | os.PathLike) -> list[dict[str, str]]:
    """The rows of a CSV file with a header, as dicts of strings; ``[]`` if the file does not exist.

    A file that is not UTF-8 text or not CSV (binary bytes, a NUL, an unreadable file) is a one-line
    SpikeprofError naming it (a ``ValueError``, as UnicodeDecodeError was).
    """
    path = Path(path)
    if not path.exists():
        return []
    with csv_errors(path), open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


@contextlib.contextmanager
def csv_errors(path: Path) -> Iterator[None]:
    """Reading the CSV file ``path`` inside: bytes that are not UTF-8, a CSV error or an unreadable
    file become one-line SpikeprofErrors naming it."""
    from spikeprof.errors import SpikeprofError

    try:
        yield
    except UnicodeDecodeError as exc:
        raise SpikeprofError(f"{path} is not a UTF-8 text CSV file (byte {exc.start}: "
                             f"{exc.reason})") from None
    except csv.Error as exc:
        raise SpikeprofError(f"{path} is not a readable CSV file: {exc}") from None
    except OSError as exc:
        raise SpikeprofError(f"cannot read {path}: {exc.strerror or exc}") from None


def json_text(data: Any) -> str:
    """Indented JSON with a final newline; NaN and infinity are refused (not valid JSON)."""
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def read_json(path: str | os.PathLike, what: str) -> Any:
    """The JSON value in the user file ``path``: the one safe reader of every JSON file a user gives.

    Any failure is a one-line SpikeprofError naming ``what`` (e.g. "energy table") and the file,
    never a traceback: unreadable (missing, a folder, no permission), not UTF-8, invalid JSON, nested
    too deeply for the parser (RecursionError, e.g. 200,000 ``[``), a number too long to convert.
    """
    from spikeprof.errors import SpikeprofError

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SpikeprofError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise SpikeprofError(f"{what} {path} is not UTF-8 text (byte {exc.start}: {exc.reason})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise SpikeprofError(f"{what} {path} is not valid JSON: {exc.msg}, line {exc.lineno}") from None
    except RecursionError:
        raise SpikeprofError(f"{what} {path} is not usable JSON: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SpikeprofError(f"{what} {path} is not usable JSON: {detail}") from None


# -- a folder written as a unit --------------------------------------------------------------------

_STAGE = ".spikeprof-"  # prefix of the sibling folders a unit write stages in: .NAME.spikeprof-PID-new


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale_stages(path: Path) -> None:
    """Remove staging siblings of ``path`` left by writers that are gone (killed mid-write)."""
    import shutil

    prefix = f".{path.name}{_STAGE}"
    for sibling in path.parent.glob(f"{prefix}*"):
        pid = sibling.name[len(prefix):].split("-", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            shutil.rmtree(sibling, ignore_errors=True)


def check_unit_folder(path: Path, owned: Iterable[str]) -> None:
    """Refuse, before any work, an output folder ``write_folder`` could not replace: its parent not
    writable, or it holds sub-folders that are not ``owned`` (a unit write would have to move them)."""
    from spikeprof.errors import SpikeprofError

    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    try:  # a real probe: os.access says yes to root on read-only file systems such as /proc
        os.rmdir(tempfile.mkdtemp(dir=parent, prefix=f".{path.name}{_STAGE}{os.getpid()}-probe"))
    except OSError as exc:
        raise SpikeprofError(f"cannot write into {parent.resolve()} (the report folder's parent): "
                             f"{exc.strerror or exc}") from None
    if path.exists():
        if not path.is_dir():
            raise SpikeprofError(f"--out is a file, not a folder: {path}")
        if not os.access(path, os.R_OK | os.X_OK):
            raise SpikeprofError(f"cannot read {path}")
        owned = set(owned)
        folders = sorted(p.name for p in path.iterdir() if p.is_dir() and p.name not in owned)
        if folders:
            shown = ", ".join(folders[:5]) + (" ..." if len(folders) > 5 else "")
            raise SpikeprofError(f"--out {path} holds folders that are not a report's ({shown}): give an "
                                 "empty or a report folder")


def write_folder(
    path: str | os.PathLike, owned: Iterable[str], write: Callable[[Path], list[Path]]
) -> list[Path]:
    """Write a folder of files as a unit: ``write(stage)`` fills a fresh sibling folder, which then
    replaces ``path`` (two renames), so a reader sees the old folder or the new one, never a mix, and
    a killed write leaves the old folder (or none) and a staging folder the next write removes.

    Files already in ``path`` whose names are not ``owned`` (the writer's own file names) are carried
    into the new folder (hard links, else copies), so a user's notes beside a report survive; owned
    names the new write does not produce are dropped, as are half-written temporaries. The new folder
    gets the old one's permission bits, or ``0o777 & ~umask``. Returns ``write``'s paths, under ``path``.
    """
    import shutil

    path = Path(path)
    owned = set(owned)
    check_unit_folder(path, owned)
    _remove_stale_stages(path)
    tag = f".{path.name}{_STAGE}{os.getpid()}-{os.urandom(3).hex()}"
    stage, old = path.parent / f"{tag}-new", path.parent / f"{tag}-old"
    stage.mkdir()
    try:
        try:
            mode = stat.S_IMODE(os.stat(path).st_mode)
        except OSError:
            mode = 0o777 & ~_umask()
        os.chmod(stage, mode)
        if path.is_dir():
            for entry in path.iterdir():
                if entry.name in owned or not entry.is_file() or entry.name.endswith(".tmp"):
                    continue
                try:
                    os.link(entry, stage / entry.name)
                except OSError:
                    shutil.copy2(entry, stage / entry.name)
        written = write(stage)
        if path.exists():
            os.replace(path, old)
        os.replace(stage, path)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        if old.exists() and not path.exists():
            os.replace(old, path)
        raise
    shutil.rmtree(old, ignore_errors=True)
    return [path / Path(p).name for p in written]
