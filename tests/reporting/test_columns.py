"""The column registry: the CSVs, report.md and the `check` gate all read their columns from it."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
import torch

import spikeprof
from spikeprof import nets
from spikeprof.profiler import energy
from spikeprof.reporting import baseline, columns
from spikeprof.reporting.energy_models import DEFAULT_SPECS
from spikeprof.reporting.rollouts import profile_rollouts
from spikeprof.reporting.tables import layer_rows, summary_rows, timestep_rows


@pytest.fixture(scope="module")
def runs():
    """One untrained ssa model profiled over one (short) roundabout episode."""
    space = spikeprof.make_env("roundabout", preset="cpu", seed=0).observation_space
    torch.manual_seed(0)
    model = nets.build("ssa", space)
    return [profile_rollouts(model, name="ssa", scenario="roundabout", preset="cpu", episodes=1, seed=1)]


def test_every_table_declares_each_column_once_with_a_doc():
    for table in (columns.LAYER, columns.TIMESTEP, columns.SUMMARY, columns.ENERGY, columns.BREAKEVEN,
                  columns.summary_table(DEFAULT_SPECS)):
        names = columns.names(table)
        assert len(set(names)) == len(names)
        assert all(column.doc for column in table)
    assert not columns.gated(columns.TIMESTEP)  # the gate does not watch single time steps
    assert not columns.gated(columns.ENERGY) and not columns.gated(columns.BREAKEVEN)


def _estimator_gated(specs):
    return tuple(name for spec in specs for name in columns.gated(columns.estimator_columns(spec)))


def test_the_gate_watches_densities_and_energies_and_the_shipped_baseline_holds_just_those():
    # Which columns the gate watches is a decision, written out here once.
    assert columns.SUMMARY_GATED == ("density_mean", "density_max", "energy_pj", "energy_pj_paper")
    assert columns.LAYER_GATED == ("density", "energy_pj")
    # of each selected estimator, the central energy only (its range and ratio are not gated)
    assert _estimator_gated(["memory:event"]) == ("energy_pj[memory:event]",)
    shipped = json.loads((Path(__file__).resolve().parents[2] / "reports" / "baseline.json").read_text())
    watched = columns.SUMMARY_GATED + _estimator_gated(shipped.get("energy_models", []))
    for model in shipped["models"].values():
        assert set(model["global"]) <= set(watched)
        assert all(set(metrics) <= set(columns.LAYER_GATED) for metrics in model["layers"].values())


def test_rows_have_exactly_the_registry_columns(runs):
    table = energy.get_table("fp32")
    assert all(list(row) == list(columns.LAYER_COLUMNS) for row in layer_rows(runs, table))
    assert all(list(row) == list(columns.TIMESTEP_COLUMNS) for row in timestep_rows(runs))
    assert all(list(row) == list(columns.SUMMARY_COLUMNS) for row in summary_rows(runs, table))


def _moved(path, document, keys, metric):
    """Write a copy of ``document`` with one watched value changed by +50% (+1, so a 0 moves too)."""
    values = copy.deepcopy(document)["models"]["ssa"]
    document = {**document, "models": {"ssa": values}}
    for key in keys:
        values = values[key]
    values[metric] = values[metric] * 1.5 + 1.0
    path.write_text(json.dumps(document))
    return baseline.read_baseline(path)


def test_a_value_moved_in_any_gated_column_fails_compare(tmp_path, runs):
    path = tmp_path / "baseline.json"
    baseline.write_baseline(path, runs, energy.get_table("fp32"), seed=1, episodes=1, env="roundabout")
    assert baseline.compare(baseline.read_baseline(path), runs, 0.0) == []
    document = json.loads(path.read_text())
    model = document["models"]["ssa"]
    gated = columns.SUMMARY_GATED + _estimator_gated(DEFAULT_SPECS)
    assert list(model["global"]) == list(gated)
    assert all(set(metrics) <= set(columns.LAYER_GATED) for metrics in model["layers"].values())

    for metric in gated:
        base = _moved(tmp_path / "moved.json", document, ("global",), metric)
        changes = baseline.compare(base, runs, 0.05)
        assert [(c.model, c.layer, c.metric) for c in changes] == [("ssa", "", metric)]
    for metric in columns.LAYER_GATED:
        layer = next(name for name, metrics in model["layers"].items() if metric in metrics)
        base = _moved(tmp_path / "moved.json", document, ("layers", layer), metric)
        changes = baseline.compare(base, runs, 0.05)
        assert [(c.model, c.layer, c.metric) for c in changes] == [("ssa", layer, metric)]
