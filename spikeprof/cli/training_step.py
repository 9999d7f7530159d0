"""`spikeprof profile --training-step`: one DQN update per model under the profiler, printed per phase.

The counting is ``reporting.training_step``; this module only runs it for the loaded checkpoints,
writes ``training_step.csv`` and prints the phase totals (pJ per update) with their ratio to the ANN.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

_COLUMNS = ("phase", "dense MACs (M)", "MACs (M)", "ACs (M)", "other ops (M)", "energy uJ", "vs ANN")


def profile_training_steps(loaded: list[tuple[str, Any, dict, str]], seed: int, device: str, table: Any,
                           out: Path) -> Path:
    """One update per ``(name, model, info, scenario)``: write ``out/training_step.csv``, print the phases."""
    from rich.console import Console
    from rich.table import Table

    from spikeprof.reporting.training_step import (
        profile_training_step,
        training_step_summary,
        write_training_step,
    )

    profiles = []
    for name, model, info, scenario in loaded:
        typer.echo(f"profiling one training update of {name} ({info['variant']}) on {scenario}", err=True)
        prof = profile_training_step(model, name=name, scenario=scenario, preset=info["preset"],
                                     meta=info["meta"], seed=seed, device=device)
        for line in prof.unclassified:
            typer.echo(f"warning: {name}: op with no counting rule, not counted: {line}", err=True)
        profiles.append(prof)
    path = write_training_step(out, profiles, table)
    summary = training_step_summary(profiles, table)
    console = Console()
    if not console.is_terminal:  # rich would wrap a pipe or log at 80 columns
        console = Console(width=120)
    for prof in profiles:
        title = (f"one training update of {prof.name}: batch {prof.batch_size} ({prof.config_source}), "
                 f"energy table {table.name} (compute only), per update")
        grid = Table(title=title)
        for column in _COLUMNS:
            grid.add_column(column, justify="left" if column == "phase" else "right")
        for row in summary:
            if row["model"] != prof.name:
                continue
            vs_ann = f"{row['energy_vs_ann']:.2f}x" if row["energy_vs_ann"] is not None else "-"
            grid.add_row(row["phase"], f"{row['dense_macs'] / 1e6:.3f}", f"{row['macs'] / 1e6:.3f}",
                         f"{row['acs'] / 1e6:.3f}", f"{row['other_ops'] / 1e6:.3f}",
                         f"{row['energy_pj'] / 1e6:.3f}", vs_ann)
        console.print(grid)
    return path
