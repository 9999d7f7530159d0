"""`spikeprof energy-models`: list energy tables, memory levels, constants, hardware profiles, estimators.

Exit codes: 0 success; 2 bad input (an unreadable or invalid ``--profile`` file).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from spikeprof.cli._common import user_errors

if TYPE_CHECKING:
    from rich.console import Console

    from spikeprof.profiler.energy.catalog import Section


def energy_models(
    profile: list[Path] = typer.Option(
        [], "--profile", help="A user hardware profile (JSON) to validate and list; repeatable."
    ),
) -> None:
    """List every energy table, memory level, constant and hardware profile (pJ, with sources and ranges)."""
    with user_errors():
        from spikeprof.profiler.energy.catalog import catalog
        from spikeprof.profiler.energy.hardware import load_profile

        users = [load_profile(path) for path in profile]
        sections = list(catalog(users))
        sections.append(_selection())
    width = _terminal_width()
    if width is None:  # a log or a file, no terminal anywhere: plain aligned text, a note per line
        typer.echo(_plain(sections))
        return
    from rich.console import Console

    _print_rich(Console(width=width, highlight=False), sections)


def _terminal_width() -> int | None:
    """The width to wrap to: ``COLUMNS``, else the terminal's that stdout, stderr or stdin is on (so
    ``spikeprof energy-models | less`` wraps too); None: no terminal at all."""
    columns = os.environ.get("COLUMNS", "")
    if columns.isdigit() and int(columns) > 0:
        return int(columns)
    for fd in (1, 2, 0):
        try:
            return os.get_terminal_size(fd).columns
        except OSError:
            continue
    return None


def _selection() -> Section:
    """How `spikeprof profile --energy-model` names the estimators."""
    from spikeprof.profiler.energy.catalog import Section
    from spikeprof.reporting.energy_models import DEFAULT_SPECS, valid_specs

    return Section("Selecting estimators in reports (spikeprof profile / check --energy-model)", (), [], [
        f"names: {', '.join(valid_specs())}, hardware:FILE.json (a user profile)",
        f"default: {','.join(DEFAULT_SPECS)}",
        "every report file names an estimator this way (energy.csv, breakeven.csv, summary.csv "
        "energy_pj[NAME] / vs_ann[NAME], the figures, report.md); compute-only figures (layerwise "
        "energy_pj, energy_pj_paper) are in layers.csv / summary.csv",
        "an ANN under memory:event has no spike inputs: every synaptic op falls back to the dense rule, "
        "so it is charged as on a dense accelerator (equal to memory:dense)",
    ])


def _plain(sections: list[Section]) -> str:
    """The sections as aligned plain text: title, underline, columns, notes."""
    lines: list[str] = []
    for section in sections:
        lines += [section.title, "=" * len(section.title)]
        if section.columns:
            grid = [section.columns, *section.rows]
            widths = [max(len(row[i]) for row in grid) for i in range(len(section.columns))]
            for row in grid:
                cells = (cell.ljust(width) for cell, width in zip(row, widths, strict=True))
                lines.append("  ".join(cells).rstrip())
        lines += [f"  {note}" for note in section.notes]
        lines.append("")
    return "\n".join(lines).rstrip()


def _print_rich(console: Console, sections: list[Section]) -> None:
    """The sections as rich tables, each note below its table, all wrapped to the console's width (the
    terminal's; a pipe or a log: ``COLUMNS``, else 80): a long note wraps under its own indent."""
    from rich.padding import Padding
    from rich.table import Table
    from rich.text import Text

    for section in sections:
        if section.columns:
            table = Table(title=section.title, title_justify="left", title_style="bold")
            for i, column in enumerate(section.columns):
                table.add_column(column, justify="left" if i == 0 else "right", overflow="fold")
            for row in section.rows:
                table.add_row(*row)
            console.print(table)
        else:
            console.print(Text(section.title, style="bold"))
        for note in section.notes:
            console.print(Padding(Text(note), (0, 0, 0, 2), expand=False))
        console.print()


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command("energy-models")(energy_models)
