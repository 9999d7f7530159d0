"""`spikeprof profile` (per-layer densities, op counts, energy over greedy rollouts) and `spikeprof check`.

Exit codes: 0 success; 1 ``check`` found values beyond tolerance, or profiling failed; 2 bad
input (missing/corrupt checkpoint or baseline, unknown choice, a model or layer absent from the
baseline).
"""

from __future__ import annotations

from pathlib import Path

import typer

from spikeprof.cli._common import EXIT_MOVED, check_out_folder, count, fail, gate_moved, user_errors
from spikeprof.cli.user_model import (
    INPUTS_HELP,
    LAYOUT_HELP,
    MODEL_HELP,
    check_user_models,
    check_user_options,
    profile_user_models,
    refuse_nonfinite,
    warn_nonfinite,
)
from spikeprof.errors import SpikeprofError
from spikeprof.files import check_unit_folder


def register(app: typer.Typer) -> None:
    """Add this module's commands to ``app``."""
    app.command()(profile)
    app.command()(check)


_TABLE_HELP = "Energy table: fp32 | fp16 | int32 | int8 | FILE.json (default: fp32)"
#: The default of --energy-model, as ``reporting.energy_models.DEFAULT_SPECS`` has it (a test checks).
DEFAULT_ENERGY_MODELS = "paper,compute,memory:event,hardware:loihi"
_ENERGY_HELP = (
    "Energy estimators NAME[,NAME] (repeatable), as `spikeprof energy-models` lists them: e.g. paper, "
    "compute, memory:event, memory:dense, hardware:loihi, simple, or hardware:FILE.json for a user "
    f"profile (default: {DEFAULT_ENERGY_MODELS})"
)


def _check_device(device: str) -> None:
    """Refuse an unknown device, or cuda without CUDA, before any checkpoint is read."""
    from spikeprof.rl.device import EXPLICIT_DEVICES, resolve_device

    resolve_device(device, EXPLICIT_DEVICES)


def _load_models(checkpoints: list[Path], env: str | None, device: str):
    """Load every checkpoint; ``(name, model, info, scenario)`` each, ``scenario`` = ``env`` or its own."""
    from spikeprof.errors import check_choice
    from spikeprof.rl import checkpoint
    from spikeprof.sim.presets import SCENARIOS

    if env is not None:
        check_choice("env", env, SCENARIOS)
    names = [path.stem for path in checkpoints]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise SpikeprofError(f"checkpoints must have distinct file names; repeated: {', '.join(duplicates)}")
    loaded = []
    for path in checkpoints:
        model, info = checkpoint.load(path, map_location=device)
        scenario = env or info["scenario"]
        if scenario != info["scenario"]:
            typer.echo(
                f"warning: {path.name} was trained on {info['scenario']}; profiling it on {scenario}",
                err=True,
            )
        loaded.append((path.stem, model, info, scenario))
    return loaded


_OVERLAP_HELP = (
    "Count in a second process while the environment steps (the same counts; the actions are checked "
    "to agree); --no-overlap: in this process. Default: overlap on the CPU with 2+ cores."
)


def _profile_all(loaded, episodes: int, seed: int, device: str, progress: bool, overlap: bool | None = None):
    from spikeprof.reporting.rollouts import profile_rollouts

    runs = []
    for name, model, info, scenario in loaded:
        if progress:
            typer.echo(f"profiling {name} ({info['variant']}) on {scenario}, {episodes} episodes", err=True)
        runs.append(
            profile_rollouts(
                model,
                name=name,
                scenario=scenario,
                preset=info["preset"],
                episodes=episodes,
                seed=seed,
                device=device,
                progress=progress,
                meta=info["meta"],
                overlap=overlap,
            )
        )
    return runs


_DEPLOYMENT_HELP = ("Deployment scenarios of verdict.csv NAME[,NAME] or FILE.json (repeatable), as "
                    "`spikeprof energy-models` lists them: e.g. loihi/accel-int8, "
                    "accel-event/accel-dense-fp32; default: every built-in one; none: no scenario.")


def profile(
    checkpoints: list[Path] = typer.Argument(None, help="Checkpoints (.pt) to profile and compare.",
                                             metavar="CHECKPOINT",
                                             show_default=False),
    model: list[str] = typer.Option([], "--model", help=MODEL_HELP, show_default=False),
    inputs: Path | None = typer.Option(None, "--inputs", help=INPUTS_HELP, show_default=False),
    time_layout: str = typer.Option("time-major", "--time-layout", help=LAYOUT_HELP),
    time_steps: int | None = typer.Option(None, "--time-steps", help="With --model: T (checked against "
                                          "the inputs; required for static inputs stepped one by one).",
                                          show_default=False),
    env: str | None = typer.Option(None, help="highway | roundabout (default: each checkpoint's)"),
    episodes: int = typer.Option(20, help="Greedy episodes per model; episode i resets with seed + i."),
    seed: int = typer.Option(0, help="Seed of the first episode (environment and rate encoder)."),
    out: Path | None = typer.Option(
        None,
        "--out",
        help="Report folder, written as a unit (created, with its parents; default: runs/<first "
             "checkpoint's name>)",
    ),
    energy_table: str | None = typer.Option(None, "--energy-table", help=_TABLE_HELP),
    e_mac: float | None = typer.Option(None, "--e-mac", help="User table: pJ per MAC (with --e-ac)."),
    e_ac: float | None = typer.Option(None, "--e-ac", help="User table: pJ per accumulate (with --e-mac)."),
    energy_model: list[str] = typer.Option([], "--energy-model", help=_ENERGY_HELP),
    deployment: list[str] = typer.Option([], "--deployment", help=_DEPLOYMENT_HELP, show_default=False),
    formats: list[str] = typer.Option(
        [], "--format", help="Extra outputs (repeatable): json adds layers.json and timesteps.json (the "
                             "CSVs' rows as JSON); md: report.md, which every report has anyway."),
    figures: bool = typer.Option(True, "--figures/--no-figures", help="Draw the PNGs; --no-figures writes "
                                 "the tables and report.md only (faster, e.g. in CI)."),
    device: str = typer.Option("cpu", help="cpu | cuda"),
    overlap: bool | None = typer.Option(
        None, "--overlap/--no-overlap", help=_OVERLAP_HELP, show_default=False
    ),
    training_step: bool = typer.Option(
        False, "--training-step",
        help="Also count one DQN update per model (forward, backward, Adam step, target forward): "
             "training_step.csv.",
    ),
) -> None:
    """Profile checkpoints over greedy rollouts, or your own model (--model) on its inputs: layers.csv,
    timesteps.csv, summary.csv/json, energy.csv, breakeven.csv, verdict.csv (with an ANN), report.md
    and PNGs."""
    checkpoints = checkpoints or []
    with user_errors():
        check_user_options(checkpoints, model, inputs)
        if model:
            return profile_user_models(model, inputs, time_layout, time_steps, out, energy_table, e_mac,
                                       e_ac, energy_model, formats, seed, deployment, figures)
        from spikeprof.errors import check_choice, check_positive, check_seed
        from spikeprof.profiler.energy import resolve_table
        from spikeprof.profiler.energy.scenarios import select_scenarios
        from spikeprof.reporting.energy_models import parse_specs
        from spikeprof.reporting.report import FORMATS, REPORT_FILES, write_report

        check_positive("episodes", episodes)
        check_seed(seed, "--seed")
        for fmt in formats:
            check_choice("format", fmt, FORMATS)
        if overlap and device != "cpu":
            raise SpikeprofError(f"--overlap counts on the CPU only; with --device {device} leave it out")
        _check_device(device)
        table = resolve_table(energy_table, e_mac, e_ac)
        models = parse_specs(energy_model)
        scenarios = select_scenarios(deployment)
        if out is None:
            extra = f"-and-{len(checkpoints) - 1}-more" if len(checkpoints) > 1 else ""
            out = Path("runs") / f"{checkpoints[0].stem}{extra}"
            out.parent.mkdir(exist_ok=True)
        out = check_out_folder(out)
        check_unit_folder(out, REPORT_FILES)
        loaded = _load_models(checkpoints, env, device)
        runs = _profile_all(loaded, episodes, seed, device, progress=True, overlap=overlap)
        run_info = {
            "seed": seed,
            "episodes": episodes,
            "env": env,
            "checkpoints": [str(p) for p in checkpoints],
        }
        warn_nonfinite(runs)
        written = write_report(out, runs, table, formats=formats, run_info=run_info, energy_models=models,
                               scenarios=scenarios, figures=figures)
        from spikeprof.reporting.console import print_summary

        print_summary(written.summary)
        if training_step:
            from spikeprof.cli.training_step import profile_training_steps

            written.append(profile_training_steps(loaded, seed, device, table, out))
        typer.echo(f"wrote {len(written)} files to {out}")


_GATE, _MODEL, _WRITE = "The gate", "Your own model (instead of checkpoints)", "Writing a baseline"


def check(
    checkpoints: list[Path] = typer.Argument(None, help="Checkpoints (.pt) to check.", show_default=False,
                                             metavar="CHECKPOINT"),
    baseline: Path = typer.Option(..., "--baseline", help="Baseline JSON (see --write-baseline).",
                                  rich_help_panel=_GATE),
    rtol: float = typer.Option(0.05, help="Relative tolerance for every watched density and energy.",
                               rich_help_panel=_GATE),
    layer_rtol: float | None = typer.Option(None, "--layer-rtol", help="Relative tolerance of the "
                                            "per-layer values (default: --rtol).", show_default=False,
                                            rich_help_panel=_GATE),
    device: str = typer.Option("cpu", help="cpu | cuda", rich_help_panel=_GATE),
    model: list[str] = typer.Option([], "--model", help=MODEL_HELP, show_default=False,
                                    rich_help_panel=_MODEL),
    inputs: Path | None = typer.Option(None, "--inputs", help=INPUTS_HELP, show_default=False,
                                       rich_help_panel=_MODEL),
    time_layout: str = typer.Option("time-major", "--time-layout", help=LAYOUT_HELP, rich_help_panel=_MODEL),
    time_steps: int | None = typer.Option(None, "--time-steps", help="With --model: T.", show_default=False,
                                          rich_help_panel=_MODEL),
    write_baseline: bool = typer.Option(False, "--write-baseline", help="Create or refresh the baseline "
                                        "instead of checking.", rich_help_panel=_WRITE),
    episodes: int | None = typer.Option(None, help="Greedy episodes per checkpoint (default: 20)",
                                        show_default=False, rich_help_panel=_WRITE),
    seed: int | None = typer.Option(None, help="Seed of the first episode (default: 0)", show_default=False,
                                    rich_help_panel=_WRITE),
    env: str | None = typer.Option(None, help="Scenario (default: each checkpoint's)", show_default=False,
                                   rich_help_panel=_WRITE),
    energy_table: str | None = typer.Option(None, "--energy-table", help=_TABLE_HELP, show_default=False,
                                            rich_help_panel=_WRITE),
    energy_model: list[str] = typer.Option([], "--energy-model", help="The estimators it records. " +
                                           _ENERGY_HELP, show_default=False, rich_help_panel=_WRITE),
) -> None:
    """CI gate: re-profile checkpoints (the baseline's seed and episodes) or your own model (--model);
    exit 1 if a density or energy moved."""
    import math

    with user_errors():
        from spikeprof.errors import check_positive, check_seed
        from spikeprof.profiler.energy import resolve_table
        from spikeprof.reporting import baseline as gate
        from spikeprof.reporting.energy_models import parse_specs

        for flag, value in (("--rtol", rtol), ("--layer-rtol", layer_rtol)):
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise SpikeprofError(f"{flag} must be a finite number >= 0, got {value}")
        checkpoints = checkpoints or []
        check_user_options(checkpoints, model, inputs)
        _check_device(device)
        if model:
            return check_user_models(model, inputs, time_layout, time_steps, baseline, rtol, layer_rtol,
                                      write_baseline, energy_table, energy_model, episodes, seed, env)
        if write_baseline:
            episodes = 20 if episodes is None else episodes
            seed = 0 if seed is None else seed
            check_positive("episodes", episodes)
            check_seed(seed, "--seed")
            if not baseline.expanduser().resolve().parent.is_dir():
                raise SpikeprofError(
                    f"output folder does not exist: {baseline.expanduser().resolve().parent}"
                )
            table = resolve_table(energy_table)
            models = parse_specs(energy_model)
            runs = _run_gate_profiles(checkpoints, env, episodes, seed, device)
            refuse_nonfinite(runs, writing=True)
            gate.write_baseline(baseline, runs, table, seed=seed, episodes=episodes, env=env,
                                energy_models=models)
            specs = ", ".join(model.spec for model in models)
            typer.echo(f"wrote baseline {baseline}: {len(runs)} models, seed {seed}, {episodes} episodes, "
                       f"energy models {specs}")
            return
        given = [
            flag
            for flag, value in (
                ("--episodes", episodes),
                ("--seed", seed),
                ("--env", env),
                ("--energy-table", energy_table),
                ("--energy-model", energy_model or None),
            )
            if value is not None
        ]
        if given:
            raise SpikeprofError(
                f"{', '.join(given)}: only with --write-baseline; check uses the baseline's"
            )
        base = gate.read_baseline(baseline)
        if base.subject != "rollouts":  # before any rollout
            raise SpikeprofError(
                f"baseline {baseline} gates users' models: check it with --model and --inputs"
            )
        runs = _run_gate_profiles(checkpoints, base.env, base.episodes, base.seed, device)
        refuse_nonfinite(runs, writing=False)
        gate_moved(base, runs, rtol, layer_rtol)
        watched = sum(len(base.models[run.name]["layers"]) for run in runs)
        specs = ", ".join(model.spec for model in base.energy_models)
        energies = (f", energy models {specs}" if specs else " (this baseline records no energy "
                    "estimators: refresh it with --write-baseline to gate them)")
        typer.echo(f"OK: {count(len(runs), 'model')}, {count(watched, 'layer')} within rtol {rtol:g} of "
                   f"{baseline}{energies}")


def _run_gate_profiles(checkpoints, env, episodes, seed, device):
    """Profile for the gate: bad input stays exit 2; any other failure fails the gate (exit 1)."""
    loaded = _load_models(checkpoints, env, device)
    try:
        return _profile_all(loaded, episodes, seed, device, progress=False)
    except SpikeprofError:
        raise
    except Exception as exc:  # noqa: BLE001 - the gate must fail, loudly, on any error
        raise fail(
            f"profiling failed, so the gate fails: {type(exc).__name__}: {exc}", code=EXIT_MOVED
        ) from exc
