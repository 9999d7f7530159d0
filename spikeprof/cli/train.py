"""`spikeprof train` (DQN training, :mod:`spikeprof.rl.dqn`) and `spikeprof evaluate` (greedy rollouts)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from spikeprof.cli._common import check_out_file, user_errors
from spikeprof.cli.options import dataclass_options
from spikeprof.errors import SpikeprofError, check_seed
from spikeprof.rl.config import DQN_PRESETS, DQNConfig

POLICIES = ("greedy", "idle", "random")


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command()(train)
    app.command()(evaluate)


# Extra names of DQNConfig options: ``--steps`` (the README's name of --total-timesteps) and
# ``--workers/--no-workers`` (the older name of --async-envs/--no-async-envs).
CONFIG_ALIASES = {"total_timesteps": ("--steps",), "async_envs": ("--workers/--no-workers",)}


@dataclass_options(DQNConfig, DQN_PRESETS, CONFIG_ALIASES)
def train(
    out: Path = typer.Option(..., "--out", help="Run folder (created; refused if it holds a run)."),
    variant: str | None = typer.Option(None, help="ann | ssa | ttsa | dqn-4frame | dqn-1frame (new runs)."),
    env: str | None = typer.Option(None, help="highway | roundabout (default: highway)"),
    preset: str | None = typer.Option(None, help="paper | cpu: simulation, images, DQN (default: cpu)"),
    seed: int | None = typer.Option(None, help="Seed of the run (default: 0)"),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its checkpoint."),
    force: bool = typer.Option(False, "--force", help="Replace the run in --out."),
    device: str = typer.Option("auto", help="auto | cpu | cuda (auto: cuda when present)."),
    quiet: bool = typer.Option(False, "--quiet", help="No progress bar: one log line per evaluation."),
    **hyper: Any,
) -> None:
    """Train a DQN agent; writes config.json, model.pt, checkpoints/, train.csv and eval.csv to --out.

    Every DQN hyperparameter has its option (default: the preset's value).
    """
    with user_errors():
        from spikeprof.rl import dqn
        from spikeprof.rl.device import resolve_device
        from spikeprof.rl.run_folder import prepare_run

        if seed is not None:
            check_seed(seed, "--seed")
        if not resume:
            env = env or "highway"
            preset = preset or "cpu"
        spec = prepare_run(out, variant=variant, scenario=env, preset=preset, seed=seed, resume=resume,
                           force=force, **hyper)
        resolve_device(device)
        try:
            dqn.train(spec, out, resume=resume, device=device, quiet=quiet, log=typer.echo)
        except dqn.Interrupted as stopped:
            typer.echo(str(stopped).capitalize(), err=True)
            raise typer.Exit(130) from None


def evaluate(
    checkpoint: Path | None = typer.Argument(None, help="Checkpoint (.pt); omit for --policy idle/random.",
                                             metavar="CHECKPOINT"),
    env: str | None = typer.Option(None, help="highway | roundabout (default: checkpoint's, else highway)"),
    preset: str | None = typer.Option(None, help="paper | cpu (default: the checkpoint's, else cpu)"),
    episodes: int = typer.Option(20, help="Episodes; episode i resets with seed + i."),
    seed: int = typer.Option(0, help="Seed of the first episode."),
    policy: str = typer.Option("greedy", help="greedy (needs CHECKPOINT) | idle | random"),
    cross_env: bool = typer.Option(False, "--cross-env", help="Deliberately evaluate on another scenario."),
    device: str = typer.Option("auto", help="auto | cpu | cuda"),
    out: Path | None = typer.Option(None, "--out", help="CSV file of per-episode rows."),
) -> None:
    """Greedy rollouts of a checkpoint (or the idle / random baselines): per-episode rows and a summary."""
    with user_errors():
        from spikeprof.errors import check_choice, check_positive
        from spikeprof.sim.presets import PRESETS, SCENARIOS

        check_choice("policy", policy, POLICIES)
        check_positive("episodes", episodes)
        check_seed(seed, "--seed")
        if out is not None:
            check_out_file(out)
        if env is not None:
            check_choice("env", env, SCENARIOS)
        if preset is not None:
            check_choice("preset", preset, PRESETS)

        from spikeprof.rl import rollout

        if policy == "greedy":
            if checkpoint is None:
                raise SpikeprofError("--policy greedy needs a CHECKPOINT (or use --policy idle / random)")
            from spikeprof.rl import checkpoint as ckpt
            from spikeprof.rl.device import resolve_device

            dev = resolve_device(device)
            model, info = ckpt.load(checkpoint, map_location=str(dev))
            trained_on = info["scenario"]
            if env is not None and env != trained_on and not cross_env:
                raise SpikeprofError(f"{checkpoint} was trained on {trained_on!r}, not {env!r}; "
                                     f"pass --cross-env to evaluate it there deliberately")
            if preset is not None and preset != info["preset"]:
                raise SpikeprofError(f"{checkpoint} was trained with preset {info['preset']!r} "
                                     f"(its input sizes), not {preset!r}")
            env, preset = env or trained_on, info["preset"]
            agent = rollout.greedy_policy(model, str(dev), seed=seed)
            label = f"{checkpoint} ({info['variant']}, step {info['meta'].get('steps', '?')})"
        else:
            if checkpoint is not None:
                raise SpikeprofError(f"--policy {policy} takes no CHECKPOINT")
            env, preset = env or "highway", preset or "cpu"
            agent = rollout.idle_policy() if policy == "idle" else rollout.random_policy(seed)
            label = f"{policy} policy"

        stats = rollout.run_episodes(agent, env, preset, episodes, seed, progress=True)
        rows = [s.as_row() for s in stats]
        _print_episodes(rows)
        summary = rollout.summarize(stats)
        typer.echo(f"{label} on {env} ({preset} preset), seeds {seed}..{seed + episodes - 1}: "
                   f"return {summary['return_mean']:.2f} +- {summary['return_std']:.2f}, "
                   f"crashes {summary['crash_per_episode']:.2f}/episode "
                   f"({summary['crash_per_step']:.4f}/step), "
                   f"speed {summary['speed_mean']:.2f} m/s, length {summary['length_mean']:.1f}")
        if out is not None:
            from spikeprof.files import atomic_write_text

            atomic_write_text(out, rollout.episodes_csv(stats))
            typer.echo(f"wrote {out}")


def _print_episodes(rows: list[dict]) -> None:
    typer.echo("episode  seed    return  length  crashed  mean_speed")
    for r in rows:
        typer.echo(f"{r['episode']:>7}  {r['seed']:>4}  {r['return']:>8.3f}  {r['length']:>6}  "
                   f"{int(r['crashed']):>7}  {r['mean_speed']:>10.2f}")
