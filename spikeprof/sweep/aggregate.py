"""A sweep's tables, recomputed from its trial folders (``spikeprof aggregate DIR`` and the end of a sweep).

Files written into the sweep folder (numbers with 10 significant digits, so the same trials give
the same bytes):

- ``sweep.csv``: one row per trial of the grid (:data:`SWEEP_COLUMNS`, then every numeric
  ``energy*`` column of the trials' ``profile/summary.csv``, pJ per decision unless the name says
  ``episode``). Behaviour comes from the trial's ``evaluate.csv`` (greedy episodes), counts and
  energy from ``profile/summary.csv``; ``status`` is done, failed (with ``error``), unfinished,
  pending (never started) or unreadable (a trial file that cannot be read, left out by
  ``--allow-missing``, with ``error``);
- ``aggregate.csv``: per variant and metric, over the seeds of its finished trials: n, mean and
  IQM each with its 95 % stratified bootstrap interval (:mod:`spikeprof.sweep.stats`; empty for
  one seed), std (ddof 1), min, max;
- ``aggregate_layers.csv``: per variant and spiking layer, the layer's spike density (0..1) the
  same way;
- ``compare.csv``: variant B minus variant A (default TTSA minus SSA) per metric over the seeds
  both finished: mean difference, its bootstrap interval of the per-seed differences, whether it
  excludes 0 (one seed: no interval, empty cells), and the exact paired sign-flip permutation
  test's two-sided ``p_value`` beside ``p_min``, the smallest p it can reach at that n (2 / 2^n:
  1/16 = 0.0625 at 5 seeds, so p < 0.05 cannot happen there); columns: :data:`COMPARE`;
- the figures of :mod:`spikeprof.sweep.plots`.

A trial file that exists but cannot be used (not UTF-8, not CSV / JSON, a truncated ``trial.json``,
a finished trial's empty ``eval.csv`` or ``evaluate.csv``) is a one-line SpikeprofError naming the
file, raised before anything is written: a seed is never dropped silently. ``allow_missing=True``
(``spikeprof aggregate --allow-missing``) aggregates the other trials and lists the ones left out
(``SweepTables.left_out``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spikeprof.errors import SpikeprofError
from spikeprof.files import atomic_write_text, csv_text, read_csv, read_json
from spikeprof.reporting.columns import Column, names
from spikeprof.sweep import stats
from spikeprof.sweep.grid import UNKNOWN_VERSION, SweepSpec, Trial, read_spec, trial_folder
from spikeprof.sweep.trial import EVALUATE_CSV, PROFILE, TRIAL_JSON

SWEEP_COLUMNS = (
    "trial", "variant", "seed", "status", "attempts", "error", "steps", "episodes",
    "return_mean", "return_std", "crash_rate", "crash_per_step", "speed_mean", "length_mean",
    "train_eval_return", "density_mean", "density_max", "dense_macs", "macs", "acs", "other_ops",
    "train_s", "evaluate_s", "profile_s", "code_version",
)
_FROM_SUMMARY = ("density_mean", "density_max", "dense_macs", "macs", "acs", "other_ops")
#: What aggregate.csv summarises (then every energy column): behaviour, sparsity, op counts.
METRICS = ("return_mean", "crash_rate", "crash_per_step", "speed_mean", "length_mean", "train_eval_return",
           *_FROM_SUMMARY)
COMPARE_METRICS = ("return_mean", "crash_rate", "density_mean", "density_max")
AGGREGATE_COLUMNS = ("variant", "metric", "n", "seeds", "mean", "mean_ci_low", "mean_ci_high", "iqm",
                     "iqm_ci_low", "iqm_ci_high", "std", "min", "max")
LAYER_COLUMNS = ("variant", "layer", "n", "seeds", "mean", "ci_low", "ci_high", "iqm", "min", "max")
#: compare.csv's columns, each with its meaning (differences are in the metric's own unit).
COMPARE = (
    Column("a", "variant A, the baseline of the comparison"),
    Column("b", "variant B; every difference is B - A"),
    Column("metric", "the sweep.csv column compared"),
    Column("n", "number of seeds both variants finished (the pairs)"),
    Column("seeds", "those seeds, space-separated"),
    Column("mean_a", "mean of A over the paired seeds"),
    Column("mean_b", "mean of B over the paired seeds"),
    Column("difference", "mean over the paired seeds of b[s] - a[s]"),
    Column("ci_low", "lower end of the 95 % stratified bootstrap interval of the per-seed differences "
                     "(empty for one seed)"),
    Column("ci_high", "upper end of that interval (empty for one seed)"),
    Column("excludes_zero", "true when that interval lies entirely above or below 0 (empty for one seed)"),
    Column("p_value", "two-sided p of the exact paired sign-flip permutation test of the per-seed "
                      "differences (all 2^n sign assignments; Monte Carlo above 20 seeds); 1 when every "
                      "difference is 0"),
    Column("p_min", "the smallest p_value attainable at this n, 2 / 2^n (every seed agrees in sign): "
                    "1/16 = 0.0625 at n = 5, so p < 0.05 is impossible with 5 seeds; 1 for one seed; "
                    "1 / (draws + 1) above 20 seeds (Monte Carlo)"),
)
COMPARE_COLUMNS = names(COMPARE)
DEFAULT_PAIR = ("ssa", "ttsa")


@dataclass
class SweepTables:
    """Everything :func:`aggregate` computed (the rows of each CSV) and the files it wrote."""

    spec: SweepSpec
    trials: list[dict[str, Any]]
    energy_columns: list[str]
    aggregate: list[dict[str, Any]]
    layers: list[dict[str, Any]]
    compare: list[dict[str, Any]]
    pair: tuple[str, str] | None
    written: list[Path] = field(default_factory=list)
    #: Trials left out because a file of theirs could not be read (``allow_missing``): name -> why.
    left_out: dict[str, str] = field(default_factory=dict)
    #: The finished trials' ``profile/layers.csv`` rows, by trial name.
    layer_rows: dict[str, list[dict[str, str]]] = field(default_factory=dict)

    def done(self, variant: str | None = None) -> list[dict[str, Any]]:
        """The finished trials' rows (of ``variant``)."""
        return [r for r in self.trials if r["status"] == "done" and variant in (None, r["variant"])]


def resolve_pair(spec: SweepSpec, pair: str | None) -> tuple[str, str] | None:
    """``"ssa,ttsa"`` -> ``("ssa", "ttsa")`` (both must be in the sweep); None: SSA vs TTSA when both are."""
    if pair is None:
        return DEFAULT_PAIR if set(DEFAULT_PAIR) <= set(spec.variants) else None
    names = tuple(p.strip() for p in pair.split(","))
    if len(names) != 2 or names[0] == names[1] or not all(names):
        raise SpikeprofError(f"--compare takes two different variants as A,B (e.g. ssa,ttsa), got {pair!r}")
    missing = [n for n in names if n not in spec.variants]
    if missing:
        raise SpikeprofError(f"--compare {pair}: {', '.join(missing)} not in the sweep's variants "
                             f"({', '.join(spec.variants)})")
    return names  # type: ignore[return-value]


def read_trial_status(folder: Path) -> dict[str, Any]:
    """The trial's ``trial.json``; ``{}`` when absent (never started). One that exists but is not a
    JSON object (truncated, binary, ...) is a SpikeprofError naming it."""
    path = folder / TRIAL_JSON
    if not path.exists():
        return {}
    status = read_json(path, "trial status")
    if not isinstance(status, dict) or not isinstance(status.get("status", ""), str):
        raise SpikeprofError(f"trial status {path} is not a JSON object with a string status")
    return status


def _rows(path: Path, what: str) -> list[dict[str, str]]:
    """A finished trial's CSV: its rows; a missing or empty file is a SpikeprofError naming it."""
    rows = read_csv(path)
    if not rows:
        state = "does not exist" if not path.exists() else "has no rows"
        raise SpikeprofError(f"{path} {state} ({what}) although the trial is done")
    return rows


def _cells(path: Path, line: int, parse: Any, row: dict[str, str]) -> Any:
    """``parse(row)``; a missing column or a cell that is not a number: SpikeprofError naming the line."""
    try:
        return parse(row)
    except (KeyError, TypeError, ValueError) as exc:
        detail = f"{type(exc).__name__}: {exc}"
        raise SpikeprofError(f"{path}, line {line}: not a readable row ({detail})") from None


def _read_layers(path: Path) -> list[dict[str, str]]:
    """A finished trial's ``profile/layers.csv``; a density cell that is not a number: SpikeprofError."""
    rows = read_csv(path)
    for line, row in enumerate(rows, start=2):
        if row.get("density") not in (None, "") and _number(row["density"]) is None:
            raise SpikeprofError(f"{path}, line {line}: density {row['density']!r} is not a number")
    return rows


def trial_row(spec: SweepSpec, trial: Trial, folder: Path) -> tuple[dict[str, Any], dict[str, float]]:
    """A trial's ``sweep.csv`` row (behaviour and counts only when it is done) and its energy columns.

    A file of a finished trial that cannot be read or holds no rows: SpikeprofError naming it."""
    status = read_trial_status(folder)
    state = status.get("status")
    row: dict[str, Any] = {
        "trial": trial.name, "variant": trial.variant, "seed": trial.seed,
        "status": {"done": "done", "failed": "failed", None: "pending"}.get(state, "unfinished"),
        "attempts": status.get("attempts", 0), "error": status.get("error") if state != "done" else None,
        **{k: status.get(k) for k in ("train_s", "evaluate_s", "profile_s")},
        "code_version": (status.get("code_version") or UNKNOWN_VERSION) if status else None,
    }
    if state != "done":
        return row, {}
    from spikeprof.rl.rollout import EpisodeStats, summarize

    path = folder / EVALUATE_CSV
    episodes = [_cells(path, line, lambda r: EpisodeStats(
        int(r["episode"]), int(r["seed"]), float(r["return"]), int(r["length"]), bool(int(r["crashed"])),
        int(r["crashes"]), float(r["mean_speed"])), r)
        for line, r in enumerate(_rows(path, "the evaluation episodes"), start=2)]
    summary = summarize(episodes)
    row.update(episodes=summary["episodes"], return_mean=summary["return_mean"],
               return_std=summary["return_std"], crash_rate=summary["crash_per_episode"],
               crash_per_step=summary["crash_per_step"], speed_mean=summary["speed_mean"],
               length_mean=summary["length_mean"])
    path = folder / "eval.csv"
    evals = _rows(path, "the training's evaluations")
    row.update(_cells(path, len(evals) + 1, lambda r: {"steps": int(r["step"]),
                                                       "train_eval_return": float(r["return_mean"])},
                      evals[-1]))
    profiled = read_csv(folder / PROFILE / "summary.csv")
    if len(profiled) != 1:
        raise SpikeprofError(f"{folder / PROFILE / 'summary.csv'} should hold one model, "
                             f"holds {len(profiled)}")
    prof = profiled[0]
    row.update({k: _number(prof.get(k)) for k in _FROM_SUMMARY})
    energy = {k: v for k, v in ((k, _number(prof[k])) for k in prof if k.startswith("energy") and
                                k != "energy_vs_ann") if v is not None}
    return row, energy


def aggregate(out: Path, pair: str | None = None, *, write: bool = True,
              allow_missing: bool = False, allow_mixed: bool = False) -> SweepTables:
    """Read every trial folder of the sweep in ``out``, compute the tables and (``write``) write them.

    Every trial file is read before anything is written. One that cannot be read raises a
    SpikeprofError naming it; with ``allow_missing`` that trial is left out instead (status
    ``unreadable`` in ``sweep.csv``, listed in ``SweepTables.left_out``). Finished trials of more than
    one code version (``code_version`` in ``trial.json``) are refused unless ``allow_mixed``.
    """
    spec = read_spec(out)
    chosen = resolve_pair(spec, pair)
    rows, energy_columns = [], []
    left_out: dict[str, str] = {}
    layer_rows: dict[str, list[dict[str, str]]] = {}
    for trial in spec.trials:
        folder = trial_folder(out, trial)
        try:
            row, energy = trial_row(spec, trial, folder)
            if row["status"] == "done":
                layer_rows[trial.name] = _read_layers(folder / PROFILE / "layers.csv")
        except SpikeprofError as exc:
            if not allow_missing:
                raise SpikeprofError(f"trial {trial.name}: {exc} (spikeprof aggregate --allow-missing "
                                     "leaves such trials out)") from None
            left_out[trial.name] = str(exc)
            row, energy = {"trial": trial.name, "variant": trial.variant, "seed": trial.seed,
                           "status": "unreadable", "error": str(exc)}, {}
        energy_columns += [k for k in energy if k not in energy_columns]
        rows.append({**row, **energy})
    versions: dict[str, list[str]] = {}
    for row in rows:
        if row["status"] == "done":
            versions.setdefault(row["code_version"], []).append(row["trial"])
    if len(versions) > 1 and not allow_mixed:
        listed = "; ".join(f"{version}: {', '.join(names)}" for version, names in versions.items())
        raise SpikeprofError(f"{out}: the finished trials come from {len(versions)} code versions "
                             f"({listed}); statistics across them would mix code: retrain the odd ones, "
                             "or pass --allow-mixed-versions")
    tables = SweepTables(spec, rows, energy_columns, [], [], [], chosen, left_out=left_out,
                         layer_rows=layer_rows)
    tables.aggregate = _aggregate_rows(tables)
    tables.layers = _layer_rows(tables)
    tables.compare = _compare_rows(tables) if chosen else []
    if write:
        _write(out, tables)
    return tables


def _aggregate_rows(tables: SweepTables) -> list[dict[str, Any]]:
    result = []
    for variant in tables.spec.variants:
        done = tables.done(variant)
        for metric in (*METRICS, *tables.energy_columns):
            pairs = [(r["seed"], r[metric]) for r in done if r.get(metric) is not None]
            if pairs:
                result.append({"variant": variant, "metric": metric, **_summary(pairs, tables.spec.scenario)})
    return result


def _summary(pairs: list[tuple[int, float]], scenario: str) -> dict[str, Any]:
    """n, seeds, mean and IQM with their intervals, std, min, max of per-seed values."""
    values = np.array([v for _, v in pairs], dtype=np.float64)
    strata = [scenario] * len(values)
    mean, iq = stats.estimate(values, "mean", strata=strata), stats.estimate(values, "iqm", strata=strata)
    spread = len(values) > 1  # one seed has no interval (empty cells), not a zero-width one
    return {"n": len(values), "seeds": " ".join(str(s) for s, _ in pairs),
            "mean": mean.value, "mean_ci_low": mean.low if spread else None,
            "mean_ci_high": mean.high if spread else None,
            "iqm": iq.value, "iqm_ci_low": iq.low if spread else None,
            "iqm_ci_high": iq.high if spread else None,
            "std": float(values.std(ddof=1)) if spread else None,
            "min": float(values.min()), "max": float(values.max())}


def _layer_rows(tables: SweepTables) -> list[dict[str, Any]]:
    result = []
    for variant in tables.spec.variants:
        per_layer: dict[str, list[tuple[int, float]]] = {}
        for row in tables.done(variant):
            for layer in tables.layer_rows.get(row["trial"], []):
                density = _number(layer.get("density"))
                if density is not None and layer.get("layer") is not None:
                    per_layer.setdefault(layer["layer"], []).append((row["seed"], density))
        for name, pairs in per_layer.items():
            s = _summary(pairs, tables.spec.scenario)
            result.append({"variant": variant, "layer": name, "n": s["n"], "seeds": s["seeds"],
                           "mean": s["mean"], "ci_low": s["mean_ci_low"], "ci_high": s["mean_ci_high"],
                           "iqm": s["iqm"], "min": s["min"], "max": s["max"]})
    return result


def _compare_rows(tables: SweepTables) -> list[dict[str, Any]]:
    a, b = tables.pair
    result = []
    for metric in (*COMPARE_METRICS, *tables.energy_columns):
        by_a = {r["seed"]: r[metric] for r in tables.done(a) if r.get(metric) is not None}
        by_b = {r["seed"]: r[metric] for r in tables.done(b) if r.get(metric) is not None}
        diff = stats.paired_difference(by_a, by_b)
        if diff is None:
            continue
        seeds = sorted(set(by_a) & set(by_b))
        # The same pairs as the interval; p is reported even for one seed (it is 1 = p_min there),
        # so a reader sees that one seed cannot reject anything.
        test = stats.paired_sign_flip(by_a, by_b)
        result.append({"a": a, "b": b, "metric": metric, "n": diff.n, "seeds": " ".join(map(str, seeds)),
                       "mean_a": float(np.mean([by_a[s] for s in seeds])),
                       "mean_b": float(np.mean([by_b[s] for s in seeds])), "difference": diff.value,
                       **({"ci_low": diff.low, "ci_high": diff.high, "excludes_zero": diff.excludes_zero}
                          if diff.n > 1 else {"ci_low": None, "ci_high": None, "excludes_zero": None}),
                       "p_value": test.p_value, "p_min": test.p_min})
    return result


def _write(out: Path, tables: SweepTables) -> None:
    from spikeprof.files import atomic_write
    from spikeprof.sweep import plots

    def text(name: str, content: str) -> None:
        tables.written.append(atomic_write_text(out / name, content))

    text("sweep.csv", csv_text(tables.trials, (*SWEEP_COLUMNS, *tables.energy_columns)))
    text("aggregate.csv", csv_text(tables.aggregate, AGGREGATE_COLUMNS))
    text("aggregate_layers.csv", csv_text(tables.layers, LAYER_COLUMNS))
    if tables.pair:
        text("compare.csv", csv_text(tables.compare, COMPARE_COLUMNS))
    else:
        (out / "compare.csv").unlink(missing_ok=True)
    for name, plot in plots.FIGURES:
        tables.written.append(atomic_write(out / name, lambda handle, plot=plot: plot(handle, tables)))


def _number(text: Any) -> float | None:
    """A CSV cell as a float; empty or non-numeric: None."""
    try:
        return None if text in (None, "") else float(text)
    except ValueError:
        return None
