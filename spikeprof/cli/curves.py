"""`spikeprof curves`: training curves (return, crashes, speed, spike density vs step) of run folders.

Exit codes: 0 success; 2 bad input (a folder that is not a run, a missing output parent,
non-positive episodes, an unreadable checkpoint).
"""

from __future__ import annotations

from pathlib import Path

import typer

from spikeprof.cli._common import check_out_folder, user_errors


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command()(curves)


def curves(
    run_dirs: list[Path] = typer.Argument(..., help="Run folders written by `spikeprof train` (read only).",
                                          metavar="RUN_DIR"),
    out: Path = typer.Option(..., "--out", help="Output folder (created, with its parents)."),
    density_episodes: int = typer.Option(
        3, "--density-episodes", help="Greedy episodes per checkpoint for the spike density."
    ),
    seed: int = typer.Option(0, help="Seed of the first density episode (environment and rate encoder)."),
    device: str = typer.Option("cpu", help="cpu | cuda"),
) -> None:
    """Plot return/crashes/speed (from eval.csv) and spike density (profiled checkpoints) vs training step."""
    with user_errors():
        from spikeprof.errors import check_seed
        from spikeprof.reporting.curves import collect, write_curves
        from spikeprof.rl.device import EXPLICIT_DEVICES, resolve_device

        check_seed(seed, "--seed")
        resolve_device(device, EXPLICIT_DEVICES)
        out = check_out_folder(out)
        runs = collect(run_dirs, episodes=density_episodes, seed=seed, device=device,
                       log=lambda line: typer.echo(line, err=True))
        out.mkdir(exist_ok=True)
        seeds = f"seed {seed}" if density_episodes == 1 else f"seeds {seed}..{seed + density_episodes - 1}"
        note = (f"density: each checkpoint profiled over {density_episodes} greedy episode"
                f"{'s' * (density_episodes != 1)} ({seeds})")
        written = write_curves(out, runs, density_note=note)
        for run in runs:
            typer.echo(f"{run.name} ({run.variant}): {len(run.evals)} evaluations, "
                       f"{len(run.density)} checkpoints profiled")
        typer.echo(f"wrote {len(written)} files to {out}")
