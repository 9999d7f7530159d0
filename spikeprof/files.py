"""The one way spikeprof writes files: atomically (a temporary file in the same folder, then a
rename), so a report, log or checkpoint is either the old file or the whole new one, never half
written; plus the CSV and JSON text every table is written as."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import IO, Any


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> Path:
    """Call ``write(handle)`` on a temporary binary file next to ``path``, then rename it to ``path``.

    On any error (or Ctrl-C) the temporary file is removed and ``path`` is left as it was.
    Returns ``path``.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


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
    """The rows of a CSV file with a header, as dicts of strings; ``[]`` if the file does not exist."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def json_text(data: Any) -> str:
    """Indented JSON with a final newline; NaN and infinity are refused (not valid JSON)."""
    return json.dumps(data, indent=2, allow_nan=False) + "\n"


def read_json(path: str | os.PathLike, what: str) -> Any:
    """The JSON value in ``path``; an unreadable file or invalid JSON is a one-line SpikeprofError
    naming ``what`` (e.g. "energy table") and the file."""
    from spikeprof.errors import SpikeprofError

    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SpikeprofError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        detail = f"{exc.msg}, line {exc.lineno}" if isinstance(exc, json.JSONDecodeError) else str(exc)
        raise SpikeprofError(f"{what} {path} is not valid JSON: {detail}") from None
