"""`spikeprof profile --model` / `spikeprof check --model`: a user's own model (FILE.py:FACTORY on
INPUTS.pt) through the same report writer and gate as the agents' checkpoints.

Exit codes as ``profile``: 0 success; 1 ``check`` found values beyond tolerance (or NaN / inf
parameters); 2 bad input (the factory file, the inputs, a baseline of the other subject).
"""

from __future__ import annotations

from pathlib import Path

import typer

from spikeprof.cli._common import EXIT_MOVED, check_out_folder, count, fail, gate_moved
from spikeprof.errors import SpikeprofError
from spikeprof.files import check_unit_folder

MODEL_HELP = (
    "Your own model instead of checkpoints: FILE.py:FACTORY, where FACTORY() returns an nn.Module "
    "(repeatable; the file may define run(model, inputs) to drive it). Needs --inputs."
)
INPUTS_HELP = (
    "With --model: a tensor (or a list of tensors, one per batch) saved with torch.save, laid out as "
    "--time-layout says."
)
LAYOUT_HELP = (
    "With --model: time-major [T, B, ...], batch-major [B, T, ...] or static [B, ...] (the same input "
    "every step; the model loops over time itself unless --time-steps is given)."
)


def user_runs(models: list[str], inputs: Path | None, time_layout: str, time_steps: int | None,
              seed: int = 0):
    """``ModelRun`` of every --model on --inputs (bad input: one line, exit 2)."""
    from spikeprof.reporting.user_models import profile_user_model

    if inputs is None:
        raise SpikeprofError("--model needs --inputs (a tensor saved with torch.save)")
    if time_steps is not None and time_steps < 1:
        raise SpikeprofError(f"--time-steps must be >= 1, got {time_steps}")
    runs = [profile_user_model(spec, inputs, time_layout=time_layout, time_steps=time_steps, seed=seed)
            for spec in models]
    names = [run.name for run in runs]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise SpikeprofError(f"--model files must have distinct names; repeated: {', '.join(repeated)}")
    return runs


def check_user_options(checkpoints, models, inputs) -> None:
    if models and checkpoints:
        raise SpikeprofError("give checkpoints or --model, not both")
    if not models and not checkpoints:
        raise SpikeprofError("give checkpoints (.pt) to profile, or --model FILE.py:FACTORY --inputs X.pt")
    if inputs is not None and not models:
        raise SpikeprofError("--inputs only goes with --model")


def profile_user_models(models, inputs, time_layout, time_steps, out, energy_table, e_mac, e_ac,
                        energy_model, formats, seed: int = 0, deployment=(), figures: bool = True) -> None:
    from spikeprof.errors import check_choice
    from spikeprof.profiler.energy import resolve_table
    from spikeprof.profiler.energy.scenarios import select_scenarios
    from spikeprof.reporting.energy_models import parse_specs
    from spikeprof.reporting.report import FORMATS, REPORT_FILES, write_report
    from spikeprof.reporting.user_models import parse_factory

    for fmt in formats:
        check_choice("format", fmt, FORMATS)
    table = resolve_table(energy_table, e_mac, e_ac)
    specs = parse_specs(energy_model)
    scenarios = select_scenarios(list(deployment))
    for spec in models:
        parse_factory(spec)
    if out is None:
        raise SpikeprofError("--model needs --out DIR (the report folder)")
    out = check_out_folder(out)
    check_unit_folder(out, REPORT_FILES)
    runs = user_runs(models, inputs, time_layout, time_steps, seed)
    warn_stepped_ann(runs)
    run_info = {"models": list(models), "inputs": str(inputs), "time_layout": time_layout,
                "time_steps": time_steps, "seed": seed}
    warn_nonfinite(runs)
    written = write_report(out, runs, table, formats=formats, run_info=run_info, energy_models=specs,
                           scenarios=scenarios, figures=figures)
    from spikeprof.reporting.console import print_summary  # the agents' console table, shared

    print_summary(written.summary)
    typer.echo(f"wrote {len(written)} files to {out}")


def warn_stepped_ann(runs) -> None:
    """An ANN beside an SNN that ran over T > 1 time steps per sample is charged T forwards per sample:
    the energy ratios compare against T copies of it. Say so, with the remedy."""
    if not any(run.variant == "snn" for run in runs):
        return
    for run in runs:
        steps = run.result.forwards  # each call sees every sample of the batch: calls = steps per sample
        if run.variant == "ann" and steps > 1:
            typer.echo(f"warning: {run.name} has no spiking neuron but ran over {steps} time steps per "
                       f"sample (the inputs' time axis), so the ratios compare against {steps} "
                       "forwards of it; for a one-forward ANN baseline define run(model, inputs) in its "
                       "file and call the model once per sample", err=True)


def warn_nonfinite(runs) -> None:
    for run in runs:
        if run.result.nonfinite_layers:
            layers = ", ".join(run.result.nonfinite_layers)
            typer.echo(f"warning: {run.name}: the parameters of {layers} hold NaN or infinite values; its "
                       "densities and counts describe nothing", err=True)


def refuse_nonfinite(runs, writing: bool) -> None:
    """The gate fails (exit 1) on a model with NaN / inf parameters; writing a baseline from one is
    refused (exit 2)."""
    bad = [f"{run.name} ({', '.join(run.result.nonfinite_layers)})" for run in runs
           if run.result.nonfinite_layers]
    if not bad:
        return
    if writing:
        raise SpikeprofError(f"refusing to write a baseline: NaN or infinite parameters in {'; '.join(bad)}")
    raise fail(f"NaN or infinite parameters in {'; '.join(bad)}: the gate fails", code=EXIT_MOVED)


def check_user_models(models, inputs, time_layout, time_steps, baseline, rtol, layer_rtol, write_baseline,
                       energy_table, energy_model, episodes, seed, env) -> None:
    from spikeprof.profiler.energy import resolve_table
    from spikeprof.reporting import baseline as gate
    from spikeprof.reporting.energy_models import parse_specs
    from spikeprof.reporting.user_models import parse_factory

    wrong = [flag for flag, value in (("--episodes", episodes), ("--env", env)) if value is not None]
    if wrong:
        raise SpikeprofError(f"{', '.join(wrong)} do not apply to --model (it profiles its --inputs)")
    if seed is not None and not write_baseline:
        raise SpikeprofError("--seed only goes with --write-baseline; check uses the baseline's")
    for spec in models:
        parse_factory(spec)
    if write_baseline:
        if not baseline.expanduser().resolve().parent.is_dir():
            raise SpikeprofError(f"output folder does not exist: {baseline.expanduser().resolve().parent}")
        table = resolve_table(energy_table)
        specs = parse_specs(energy_model)
        seed = 0 if seed is None else seed
        runs = user_runs(models, inputs, time_layout, time_steps, seed)
        refuse_nonfinite(runs, writing=True)
        gate.write_baseline(baseline, runs, table, seed=seed, episodes=None, env=None, energy_models=specs,
                            subject="models")
        typer.echo(f"wrote baseline {baseline}: {len(runs)} models, per sample, energy models "
                   f"{', '.join(m.spec for m in specs)}")
        return
    if energy_table is not None or energy_model:
        raise SpikeprofError("--energy-table and --energy-model go only with --write-baseline; "
                             "check uses the baseline's")
    base = gate.read_baseline(baseline)
    if base.subject != "models":
        raise SpikeprofError(f"baseline {baseline} gates checkpoints' rollouts, not --model: "
                             "write one with --model ... --write-baseline")
    runs = user_runs(models, inputs, time_layout, time_steps, 0 if base.seed is None else base.seed)
    refuse_nonfinite(runs, writing=False)
    gate_moved(base, runs, rtol, layer_rtol)
    watched = sum(len(base.models[run.name]["layers"]) for run in runs)
    typer.echo(f"OK: {count(len(runs), 'model')}, {count(watched, 'layer')} within rtol {rtol:g} of "
                   f"{baseline}")
