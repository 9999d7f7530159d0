"""The sparsity/energy gate: a baseline file and the comparison ``spikeprof check`` makes against it.

A baseline (JSON, written atomically) records how it was profiled (seed, episodes, scenario
override, energy table, the energy estimators' specs) and, per model, the values the gate watches:

* global: the ``summary.csv`` columns marked ``gated`` in ``spikeprof.reporting.columns``
  (``density_mean``, ``density_max``, ``energy_pj`` (layerwise), ``energy_pj_paper``) and, per
  recorded estimator, its central energy ``energy_pj[SPEC]`` (``columns.estimator_columns``);
* per layer: the gated ``layers.csv`` columns (``density`` of spiking layers, ``energy_pj`` of
  every layer); a value that does not apply (an empty cell) is not recorded;
* the unclassified ops (op names) the profiler reported.

All per decision, energies in pJ (see ``spikeprof.reporting.columns``). A value passes when
``|now - baseline| <= rtol * |baseline|`` (so a baseline of 0 must stay exactly 0).

Format 2 added ``energy_models``; a format-1 baseline (none recorded) is still read and gates the
format-1 values only (``Baseline.energy_models`` is empty; ``check`` says how to refresh it).
Format 3 added ``subject``: ``"rollouts"`` (the agents: seed, episodes, scenario) or ``"models"``
(users' models, ``spikeprof check --model`` and ``spikeprof.testing``: per sample, no seed or
episodes; ``sources`` records each model's factory and inputs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from spikeprof.errors import SpikeprofError
from spikeprof.files import atomic_write_text, json_text, read_json
from spikeprof.profiler import energy
from spikeprof.reporting import columns
from spikeprof.reporting.energy_models import EnergyModel, energy_report, parse_specs
from spikeprof.reporting.energy_tables import summary_energy
from spikeprof.reporting.rollouts import RolloutProfile
from spikeprof.reporting.tables import layer_rows, summary_rows

FORMAT = "spikeprof-baseline"
FORMAT_VERSION = 3  # 2: energy_models; 3: subject (rollouts | models)
SUBJECTS = ("rollouts", "models")
#: The watched values, from the column registry (their order is the order written in the file).
GLOBAL_METRICS = columns.SUMMARY_GATED
LAYER_METRICS = columns.LAYER_GATED


@dataclass(frozen=True)
class Baseline:
    """A parsed baseline file."""

    path: Path
    seed: int | None
    episodes: int | None
    env: str | None
    table: energy.EnergyTable
    models: dict[str, dict[str, Any]]
    energy_models: tuple[EnergyModel, ...] = ()
    subject: str = "rollouts"
    sources: dict[str, Any] | None = None


@dataclass(frozen=True)
class Change:
    """A watched value that moved beyond the tolerance (``layer`` is ``""`` for a global value)."""

    model: str
    layer: str
    metric: str
    baseline: float
    now: float

    @property
    def relative(self) -> float:
        if self.baseline == 0:
            return math.inf if self.now != 0 else 0.0
        return (self.now - self.baseline) / abs(self.baseline)


def _watched(runs: Sequence[RolloutProfile], table: energy.EnergyTable,
             energy_models: Sequence[EnergyModel] = ()) -> dict[str, dict[str, Any]]:
    extra = summary_energy(energy_report(runs, energy_models, table)) if energy_models else {}
    gated = GLOBAL_METRICS + tuple(m for model in energy_models
                                   for m in columns.gated(columns.estimator_columns(model.spec)))
    summary = {row["model"]: {**row, **extra.get(row["model"], {})} for row in summary_rows(runs, table)}
    layers: dict[str, dict[str, dict[str, float]]] = {run.name: {} for run in runs}
    for row in layer_rows(runs, table):
        layers[row["model"]][row["layer"]] = {m: row[m] for m in LAYER_METRICS if row[m] is not None}
    return {
        run.name: {
            "variant": run.variant,
            "global": {m: summary[run.name][m] for m in gated if summary[run.name][m] is not None},
            "layers": layers[run.name],
            "unclassified": sorted({op.op for op in run.result.unclassified}),
        }
        for run in runs
    }


def write_baseline(
    path: Path,
    runs: Sequence[RolloutProfile],
    table: energy.EnergyTable,
    *,
    seed: int | None,
    episodes: int | None,
    env: str | None,
    energy_models: Sequence[EnergyModel] | None = None,
    subject: str = "rollouts",
) -> None:
    """Create or replace the baseline at ``path`` from freshly profiled ``runs``; ``energy_models``: the
    estimators whose central energies it records (None: the default selection). ``subject``:
    ``"models"`` for users' models (``ModelRun``: seed and episodes None)."""
    models = tuple(energy_models) if energy_models is not None else parse_specs(None)
    document = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "subject": subject,
        "seed": seed,
        "episodes": episodes,
        "env": env,
        "energy_table": table.as_dict(),
        "energy_models": [model.spec for model in models],
        "models": _watched(runs, table, models),
    }
    if subject == "models":
        document["sources"] = {run.name: dict(getattr(run, "source", {})) for run in runs}
    atomic_write_text(Path(path), json_text(document))


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def read_baseline(path: Path) -> Baseline:
    """Parse and validate a baseline; any problem is a one-line ``SpikeprofError``."""
    path = Path(path)
    if not path.exists():
        raise SpikeprofError(f"baseline not found: {path} (create it with --write-baseline)")
    data = read_json(path, "baseline")

    def bad(what: str) -> SpikeprofError:
        return SpikeprofError(f"baseline {path} is corrupt: {what}")

    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise bad(f"no {FORMAT!r} marker")
    version = data.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise bad("format_version is missing")
    if version < 1:
        raise bad(f"format_version {version} is not a format (1..{FORMAT_VERSION})")
    if version > FORMAT_VERSION:
        raise SpikeprofError(
            f"baseline {path} has format {version}, newer than this spikeprof reads ({FORMAT_VERSION})"
        )
    subject = data.get("subject", "rollouts")
    if subject not in SUBJECTS:
        raise bad(f"subject is {subject!r}, not one of {', '.join(SUBJECTS)}")
    seed, episodes, env = data.get("seed"), data.get("episodes"), data.get("env")
    if subject == "rollouts":
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise bad("seed is not an integer")
        if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
            raise bad("episodes is not a positive integer")
    elif seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
        raise bad("seed is not an integer")
    sources = data.get("sources")
    if sources is not None and not isinstance(sources, dict):
        raise bad("sources is not an object")
    if env is not None and not isinstance(env, str):
        raise bad("env is not a string")
    table_data = data.get("energy_table")
    if not isinstance(table_data, dict) or not all(
        _number(table_data.get(k)) for k in ("e_mac", "e_ac", "e_add", "e_mult")
    ):
        raise bad("energy_table lacks e_mac, e_ac, e_add or e_mult")
    table = energy.EnergyTable.custom(
        table_data["e_mac"],
        table_data["e_ac"],
        table_data["e_add"],
        table_data["e_mult"],
        name=str(table_data.get("name", "baseline")),
    )
    specs = data.get("energy_models", [])
    if not isinstance(specs, list) or not all(isinstance(spec, str) for spec in specs):
        raise bad("energy_models is not a list of estimator names")
    try:
        energy_models = parse_specs(specs) if specs else ()
    except SpikeprofError as exc:
        raise bad(f"energy_models: {exc}") from None
    models = data.get("models")
    if not isinstance(models, dict) or not models:
        raise bad("no models")
    for name, model in models.items():
        if (
            not isinstance(model, dict)
            or not isinstance(model.get("global"), dict)
            or not isinstance(model.get("layers"), dict)
            or not isinstance(model.get("unclassified"), list)
        ):
            raise bad(f"model {name!r} lacks global, layers or unclassified")
        if not all(isinstance(op, str) for op in model["unclassified"]):
            raise bad(f"model {name!r}: unclassified is not a list of op names")
        values = list(model["global"].values())
        for layer, metrics in model["layers"].items():
            if not isinstance(metrics, dict):
                raise bad(f"layer {layer!r} of model {name!r} is not an object")
            values.extend(metrics.values())
        if not all(_number(v) for v in values):
            raise bad(f"model {name!r} has a value that is not a finite number")
        if not values:
            raise bad(f"model {name!r} gates nothing (no global or per-layer value)")
    return Baseline(path, seed, episodes, env, table, models, energy_models, subject, sources)


def _global_watched(current: dict[str, Any], base: dict[str, Any]) -> set[str]:
    """The global metrics to compare: all of the baseline's that this run computes (an estimator the
    baseline records but the check did not select is not compared; a NaN value is)."""
    return set(base["global"]) & (set(current["global"]) | set(GLOBAL_METRICS))


def _moved(baseline: float, now: float, rtol: float) -> bool:
    return not abs(now - baseline) <= rtol * abs(baseline)


def compare(baseline: Baseline, runs: Sequence[RolloutProfile], rtol: float,
            layer_rtol: float | None = None) -> list[Change]:
    """Watched values that moved beyond ``rtol`` (per-layer values: beyond ``layer_rtol``, default
    ``rtol``); a model or layer missing on either side is an error."""
    layer_rtol = rtol if layer_rtol is None else layer_rtol
    for name, value in (("rtol", rtol), ("layer_rtol", layer_rtol)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            math.isfinite(value) and value >= 0
        ):
            raise SpikeprofError(f"{name} must be a finite number >= 0, got {value}")
    now = _watched(runs, baseline.table, baseline.energy_models)
    changes = []
    for name, current in now.items():
        if name not in baseline.models:
            known = ", ".join(sorted(baseline.models))
            raise SpikeprofError(f"model {name!r} is not in baseline {baseline.path} (it has: {known})")
        base = baseline.models[name]
        missing = sorted(set(base["layers"]) - set(current["layers"]))
        extra = sorted(set(current["layers"]) - set(base["layers"]))
        if missing or extra:
            parts = ([f"missing now: {', '.join(missing)}"] if missing else []) + (
                [f"not in the baseline: {', '.join(extra)}"] if extra else []
            )
            raise SpikeprofError(
                f"model {name!r} layers differ from baseline {baseline.path}: {'; '.join(parts)}"
            )
        # A value the baseline watches that is missing now (NaN: weights or inputs gone bad) moved.
        for metric, reference in base["global"].items():
            value = current["global"].get(metric, math.nan)
            if metric in _global_watched(current, base) and _moved(reference, value, rtol):
                changes.append(Change(name, "", metric, reference, value))
        for layer, metrics in current["layers"].items():
            for metric, reference in base["layers"][layer].items():
                value = metrics.get(metric, math.nan)
                if _moved(reference, value, layer_rtol):
                    changes.append(Change(name, layer, metric, reference, value))
        if sorted(current["unclassified"]) != sorted(base["unclassified"]):
            changes.append(
                Change(
                    name,
                    "(unclassified ops)",
                    ", ".join(current["unclassified"]) or "none",
                    float(len(base["unclassified"])),
                    float(len(current["unclassified"])),
                )
            )
    return changes


def _percent(relative: float) -> str:
    """A relative change in %, with the digits that show it (``+0.0%`` never hides a move)."""
    if math.isinf(relative):
        return "new"
    value = 100 * relative
    if value == 0:
        return "0%"
    return f"{value:+.1f}%" if abs(value) >= 1 else f"{value:+.2g}%"


def format_changes(changes: Sequence[Change], rtol: float, layer_rtol: float | None = None) -> str:
    """A readable table of what moved: model, layer, metric, baseline, now, change (values with 10
    significant digits, changes with enough to see them)."""
    header = ("model", "layer", "metric", "baseline", "now", "change")
    rows = [header] + [
        (
            c.model,
            c.layer or "(global)",
            c.metric,
            f"{c.baseline:.10g}",
            f"{c.now:.10g}",
            _percent(c.relative),
        )
        for c in changes
    ]
    widths = [max(len(row[i]) for row in rows) for i in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    tolerance = f"rtol {rtol:g}" + (f", layer_rtol {layer_rtol:g}" if layer_rtol not in (None, rtol) else "")
    return f"{len(changes)} value(s) moved beyond {tolerance}:\n" + "\n".join(lines)
