"""The rows of the report tables, computed from profiled rollouts (columns: ``reporting.columns``).

Every count and energy is **per decision** (the run's totals divided by its decisions); energy in
pJ (``energy_pj_episode``: pJ per episode). A value that does not apply is ``None`` (an empty
cell in the CSV, ``null`` in JSON).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from spikeprof.profiler import energy
from spikeprof.reporting.columns import COUNT_COLUMNS
from spikeprof.reporting.rollouts import RolloutProfile


def _nan_to_none(value: float) -> float | None:
    # NaN means "not applicable" in the profiler; JSON has no NaN, so both outputs get None.
    return None if isinstance(value, float) and math.isnan(value) else value


def layer_rows(runs: Sequence[RolloutProfile], table: energy.EnergyTable) -> list[dict[str, Any]]:
    """One row per model and layer (``columns.LAYER``), counts per decision and energy in pJ per decision."""
    rows = []
    for run in runs:
        n = run.decisions
        for layer in run.result.layers:
            e = energy.layerwise_energy(layer.macs, layer.acs, layer.other_adds, layer.other_mults, table)
            row: dict[str, Any] = {
                "model": run.name,
                "variant": run.variant,
                "layer": layer.name,
                "kind": layer.kind,
                "spike_kind": layer.spike_kind or "",
                "neurons": _nan_to_none(layer.neurons),
                "density": _nan_to_none(layer.density),
                "pos_rate": _nan_to_none(layer.pos_rate),
                "neg_rate": _nan_to_none(layer.neg_rate),
                "events_per_neuron_step": _nan_to_none(layer.events_per_neuron_step),
                "input_density": _nan_to_none(layer.input_density),
            }
            for column in COUNT_COLUMNS:
                row[column] = getattr(layer, column) / n
            row.update(
                energy_mac_pj=e.mac_pj / n,
                energy_ac_pj=e.ac_pj / n,
                energy_other_pj=e.other_pj / n,
                energy_pj=e.total_pj / n,
            )
            rows.append(row)
    return rows


def timestep_rows(runs: Sequence[RolloutProfile]) -> list[dict[str, Any]]:
    """One row per model, spiking layer and time step (``columns.TIMESTEP``)."""
    return [
        {
            "model": run.name,
            "layer": layer.name,
            "t": step.t,
            "density": step.density,
            "pos_rate": step.pos_rate,
            "neg_rate": step.neg_rate,
            "events_per_neuron_step": step.events_per_neuron_step,
        }
        for run in runs
        for layer in run.result.neuron_layers
        for step in layer.steps
    ]


def summary_rows(runs: Sequence[RolloutProfile], table: energy.EnergyTable) -> list[dict[str, Any]]:
    """One row per model (``columns.SUMMARY``): episode statistics, densities, counts and energy per decision.

    ``energy_pj_paper`` applies the appendix formula with FLOPs = dense MACs of one time step
    (``dense_macs / num_steps``) and the global density (see ``spikeprof.profiler.energy``);
    ``energy_vs_ann`` divides ``energy_pj`` by that of the first ``ann`` model in ``runs``.
    """
    rows = []
    for run in runs:
        n, res, stats = run.decisions, run.result, run.summary
        e = energy.layerwise_energy(
            res.total("macs"), res.total("acs"), res.total("other_adds"), res.total("other_mults"), table
        )
        spiking = bool(res.neuron_layers)
        density = res.density if spiking else math.nan
        dense = res.total("dense_macs") / n
        paper = energy.paper_energy(
            dense / run.num_steps,
            table,
            spiking=spiking,
            num_steps=run.num_steps,
            density=0.0 if math.isnan(density) else density,
        )
        rows.append(
            {
                "model": run.name,
                "variant": run.variant,
                "scenario": run.scenario,
                "preset": run.preset,
                "num_steps": run.num_steps,
                "episodes": len(run.episodes),
                "decisions": n,
                "return_mean": stats["return_mean"],
                "crash_rate": stats["crash_per_episode"],
                "speed_mean": stats["speed_mean"],
                "density_mean": _nan_to_none(density),
                "density_max": _nan_to_none(res.density_max),
                "dense_macs": dense,
                "macs": res.total("macs") / n,
                "acs": res.total("acs") / n,
                "other_ops": res.total("other_ops") / n,
                "energy_mac_pj": e.mac_pj / n,
                "energy_ac_pj": e.ac_pj / n,
                "energy_other_pj": e.other_pj / n,
                "energy_pj": e.total_pj / n,
                "energy_pj_paper": paper,
                "energy_pj_episode": (energy.per_episode(e.total_pj / n, n, len(run.episodes))
                                      if run.episodes else None),
                "energy_vs_ann": None,
                "energy_table": table.name,
                "unclassified_ops": sum(op.calls for op in res.unclassified),
            }
        )
    ann = next((row for row in rows if row["variant"] == "ann"), None)
    if ann is not None and ann["energy_pj"]:
        for row in rows:
            row["energy_vs_ann"] = row["energy_pj"] / ann["energy_pj"]
    return rows
