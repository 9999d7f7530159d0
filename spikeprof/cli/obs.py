"""`spikeprof show-obs`: write one PNG of what the agent sees."""

from __future__ import annotations

from pathlib import Path

import typer

from spikeprof.cli._common import check_out_file, user_errors


def show_obs(
    env: str = typer.Option("highway", "--env", help="Scenario: highway or roundabout."),
    preset: str = typer.Option("cpu", "--preset", help="Preset: paper or cpu."),
    seed: int = typer.Option(0, "--seed", help="Seed of the episode (non-negative)."),
    steps: int = typer.Option(
        3, "--steps", help="IDLE steps to take after reset before the snapshot (>= 1)."
    ),
    out: Path = typer.Option(Path("obs.png"), "--out", help="Output PNG file (its folder must exist)."),
) -> None:
    """Write one PNG with the BEV image, the LiDAR pseudo-image and the ego heading/speed."""
    with user_errors():
        from spikeprof.errors import SpikeprofError, check_choice, check_positive, check_seed
        from spikeprof.sim.presets import PRESETS, SCENARIOS

        check_choice("scenario", env, SCENARIOS)
        check_choice("preset", preset, PRESETS)
        check_positive("--steps", steps)
        check_seed(seed, "--seed")
        if out.suffix.lower() != ".png":
            raise SpikeprofError(f"--out must name a .png file, got {out}")
        check_out_file(out)

        from spikeprof.sim.obs_plot import plot_observation, snapshot

        obs, state = snapshot(env, preset, seed, steps)
        written = plot_observation(obs, env, preset, seed, state, out)
        typer.echo(f"wrote {written}")


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command("show-obs")(show_obs)
