"""`spikeprof sweep` (variants x seeds on Ray Tune: train, evaluate, profile each) and `spikeprof aggregate`.

Exit codes: 0 every trial finished; 1 some trial failed (named on stderr); 2 bad input; 130
interrupted (rerun the same command to continue).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from spikeprof.cli._common import check_out_folder, user_errors
from spikeprof.cli.options import dataclass_options
from spikeprof.cli.train import CONFIG_ALIASES
from spikeprof.rl.config import DQN_PRESETS, DQNConfig
from spikeprof.sweep.grid import MAX_TRIALS

EXIT_FAILED = 1
EXIT_INTERRUPTED = 130
#: The comparisons printed (compare.csv has every energy estimator too).
PRINTED_COMPARISONS = ("return_mean", "crash_rate", "density_mean", "density_max", "energy_pj")


_MIXED_HELP = ("Accept trials trained by another code version (trial.json's code_version: a hash of the "
               "training sources and library versions); default: refused, exit 2.")


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command()(sweep)
    app.command()(aggregate)


_COMPARE_HELP = "Paired comparison A,B: B - A per seed (default: ssa,ttsa when both are in the sweep)."


@dataclass_options(DQNConfig, DQN_PRESETS, CONFIG_ALIASES)
def sweep(
    variants: str = typer.Option(..., "--variants", help="Comma-separated variants, e.g. ann,ssa,ttsa."),
    seeds: str = typer.Option(..., "--seeds", help="Training seeds: 0-4, 0,2,5 or 0-2,7. A sweep has at "
                                                    f"most {MAX_TRIALS} trials (variants x seeds)."),
    out: Path = typer.Option(..., "--out", help="Sweep folder (created; a rerun continues it)."),
    env: str = typer.Option("highway", help="highway | roundabout"),
    preset: str = typer.Option("cpu", help="paper | cpu: simulation, images, DQN"),
    episodes: int = typer.Option(20, help="Greedy episodes evaluated and profiled per trial."),
    episode_seed: int = typer.Option(0, "--episode-seed", help="Episode i resets with this seed + i."),
    address: str | None = typer.Option(None, help="Ray cluster to join (HOST:PORT, auto, ray://HOST:PORT); "
                                                  "default: a local Ray instance."),
    cpus: int | None = typer.Option(None, help="CPUs of the local Ray instance (default: all)."),
    cpus_per_trial: int = typer.Option(1, "--cpus-per-trial", help="CPUs each trial reserves."),
    max_failures: int = typer.Option(1, "--max-failures", help="Retries of a trial that raised or lost "
                                                               "its worker."),
    compare: str | None = typer.Option(None, "--compare", help=_COMPARE_HELP),
    allow_mixed_versions: bool = typer.Option(False, "--allow-mixed-versions", help=_MIXED_HELP),
    **hyper: Any,
) -> None:
    """Train, evaluate and profile every variant x seed on Ray Tune; tables and plots in --out.

    Every DQN hyperparameter has its option (default: the preset's value).

    Rerun the same command to continue: finished trials are skipped, unfinished ones resume.
    """
    with user_errors():
        from spikeprof.sweep.grid import make_spec
        from spikeprof.sweep.runner import run_sweep

        spec = make_spec(variants, seeds, env, preset, episodes, episode_seed, **hyper)
        out = check_out_folder(out)
        outcome, tables = run_sweep(out, spec, address=address, cpus=cpus, cpus_per_trial=cpus_per_trial,
                                    max_failures=max_failures, pair=compare, log=typer.echo,
                                    allow_mixed=allow_mixed_versions)
        if tables is not None:
            _print_tables(tables)
        if outcome.interrupted:
            typer.echo(f"interrupted: {len(outcome.unfinished)} trials unfinished "
                       f"({', '.join(outcome.unfinished)}); rerun the same command to continue", err=True)
            raise typer.Exit(EXIT_INTERRUPTED)
        if outcome.failed:
            for name, error in outcome.failed.items():
                typer.echo(f"failed: {name}: {error}", err=True)
            typer.echo(f"{len(outcome.failed)} trials failed: {', '.join(outcome.failed)} "
                       f"(details in {out}/trials/<trial>/error.txt); rerun to retry them", err=True)
            raise typer.Exit(EXIT_FAILED)


def aggregate(
    folder: Path = typer.Argument(..., help="Sweep folder (holds sweep.json and trials/).", metavar="FOLDER"),
    compare: str | None = typer.Option(None, "--compare", help=_COMPARE_HELP),
    allow_missing: bool = typer.Option(
        False, "--allow-missing",
        help="Leave out trials whose files cannot be read (named on stderr) and aggregate the rest "
             "(default: a trial that cannot be read is an error, exit 2, and nothing is written)."),
    allow_mixed_versions: bool = typer.Option(False, "--allow-mixed-versions", help=_MIXED_HELP),
) -> None:
    """Recompute sweep.csv, aggregate.csv, aggregate_layers.csv, compare.csv and the plots from the
    trial folders."""
    with user_errors():
        from spikeprof.sweep.aggregate import aggregate as run_aggregate

        tables = run_aggregate(folder, compare, allow_missing=allow_missing,
                               allow_mixed=allow_mixed_versions)
        for name, why in tables.left_out.items():
            typer.echo(f"left out: {name}: {why}", err=True)
        if tables.left_out:
            typer.echo(f"{len(tables.left_out)} trials left out (--allow-missing): "
                       f"{', '.join(tables.left_out)}", err=True)
        _print_tables(tables)
        typer.echo(f"wrote {len(tables.written)} files to {folder}")


def _interval(row: dict | None, scale: float = 1.0, digits: int = 2) -> str:
    if row is None:
        return "-"
    if row["mean_ci_low"] is None:
        return f"{row['mean'] * scale:.{digits}f} (1 seed)"
    return (f"{row['mean'] * scale:.{digits}f} [{row['mean_ci_low'] * scale:.{digits}f}, "
            f"{row['mean_ci_high'] * scale:.{digits}f}]")


def _print_tables(tables: Any) -> None:
    """Per variant: mean [95 % CI] over seeds; then the paired comparison."""
    from rich.console import Console
    from rich.table import Table

    def get(variant: str, metric: str) -> dict | None:
        return next((r for r in tables.aggregate if r["variant"] == variant and r["metric"] == metric), None)

    spec = tables.spec
    table = Table(title=f"{spec.scenario}, {spec.preset} preset, {spec.dqn.total_timesteps} steps: "
                        "mean [95 % bootstrap CI] over seeds")
    for column in ("variant", "seeds done", "return", "return IQM", "crash rate", "density %", "energy uJ"):
        table.add_column(column, justify="left" if column == "variant" else "right")
    for variant in spec.variants:
        done = tables.done(variant)
        ret = get(variant, "return_mean")
        table.add_row(variant, f"{len(done)}/{len(spec.seeds)}", _interval(ret),
                      f"{ret['iqm']:.2f}" if ret else "-", _interval(get(variant, "crash_rate")),
                      _interval(get(variant, "density_mean"), 100),
                      _interval(get(variant, "energy_pj"), 1e-6, 3))
    console = Console()
    if not console.is_terminal:  # rich would wrap a pipe or log at 80 columns
        console = Console(width=160)
    console.print(table)
    for row in (r for r in tables.compare if r["metric"] in PRINTED_COMPARISONS):
        if row["excludes_zero"] is None:
            typer.echo(f"{row['b']} - {row['a']} {row['metric']} (seed {row['seeds']}): "
                       f"{row['difference']:.4g}, one seed: no interval")
            continue
        verdict = "excludes 0" if row["excludes_zero"] else "includes 0"
        typer.echo(f"{row['b']} - {row['a']} {row['metric']} (seeds {row['seeds']}): {row['difference']:.4g} "
                   f"[{row['ci_low']:.4g}, {row['ci_high']:.4g}], {verdict}")
    if any(1 < row["n"] <= 3 for row in tables.compare):
        typer.echo("note: with 3 seeds or fewer a 95 % bootstrap interval is the range of the seeds' values")
    if tables.pair and not tables.compare:
        typer.echo(f"{tables.pair[1]} - {tables.pair[0]}: no seed finished for both")
