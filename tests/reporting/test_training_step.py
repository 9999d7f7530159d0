"""The training-step profile of shipped checkpoints: one real DQN update on real highway rollouts."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch

from spikeprof.profiler import OUTSIDE, PHASES
from spikeprof.profiler.energy import resolve_table
from spikeprof.reporting import training_step
from spikeprof.rl import checkpoint

MODELS = Path(__file__).resolve().parents[2] / "models"
BATCH = 4  # the checkpoints' own batch is 32; a smaller one keeps the test fast


@pytest.fixture(scope="module")
def profiles():
    runs = {}
    for name in ("ann-highway", "ssa-highway"):
        model, info = checkpoint.load(MODELS / f"{name}.pt", map_location="cpu")
        before = {k: v.clone() for k, v in model.state_dict().items()}
        meta = {**info["meta"], "dqn": {**info["meta"]["dqn"], "batch_size": BATCH}}
        prof = training_step.profile_training_step(
            model, name=name, scenario="highway", preset=info["preset"], meta=meta, seed=0
        )
        unchanged = all(torch.equal(v, model.state_dict()[k]) for k, v in before.items())
        runs[name] = (prof, model, unchanged)
    return runs


def test_the_checkpoints_dqn_config_gives_the_batch_and_learning_rate():
    _, info = checkpoint.load(MODELS / "ssa-highway.pt", map_location="cpu")
    cfg, source = training_step.dqn_config(info["meta"], info["preset"])
    assert (cfg.batch_size, cfg.learning_rate, cfg.gamma, source) == (32, 5e-4, 0.8, "checkpoint")
    cfg, source = training_step.dqn_config({}, "paper")
    assert (cfg.batch_size, source) == (64, "preset paper")


@pytest.mark.parametrize("name", ["ann-highway", "ssa-highway"])
def test_a_shipped_checkpoints_update_runs_every_phase_and_leaves_the_model_alone(profiles, name):
    prof, model, unchanged = profiles[name]
    assert unchanged and prof.unclassified == () and prof.batch_size == BATCH
    result = prof.result
    assert [result.phase(p).forwards for p in PHASES] == [1, 1, 0, 0, 0]
    assert all(result.phase(p).layers for p in PHASES)
    assert [lay.name for lay in result.phase("loss").layers] == [OUTSIDE]
    fwd, bwd = result.phase("online_forward"), result.phase("backward")
    # backward: weight gradients of every layer plus input gradients of all but the first convs
    assert fwd.total("dense_macs") < bwd.total("dense_macs") < 2 * fwd.total("dense_macs")
    assert bwd.layer("head.fc1").dense_macs == 2 * fwd.layer("head.fc1").dense_macs
    assert bwd.layer("bev_conv.convs.0").dense_macs == fwd.layer("bev_conv.convs.0").dense_macs
    # Adam, on the module owning each parameter: 5 adds and 8 mults per element, 1 add per tensor
    opt = result.phase("optimizer")
    for module_name, module in model.named_modules():
        params = [p for p in module._parameters.values() if p is not None]
        if params:
            elements = sum(p.numel() for p in params)
            layer = opt.layer(module_name or "(root)")
            assert (layer.other_adds, layer.other_mults) == (5 * elements + len(params), 8 * elements)
    assert OUTSIDE not in [lay.name for lay in opt.layers]


def test_spike_inputs_make_the_weight_gradients_the_forwards_accumulates(profiles):
    ssa = profiles["ssa-highway"][0].result
    fwd, bwd = ssa.phase("online_forward"), ssa.phase("backward")
    # the first conv reads the rate-coded image: its weight gradient meets the same input events
    conv = "bev_conv.convs.0"
    assert fwd.layer(conv).acs > 0 and bwd.layer(conv).acs == fwd.layer(conv).acs
    assert (bwd.layer(conv).macs, fwd.layer(conv).macs) == (0, 0)
    ann = profiles["ann-highway"][0].result
    assert ann.total("acs") == 0 and ann.phase("backward").total("macs") > 0


def test_training_step_csv_and_summary_add_up(profiles, tmp_path):
    table = resolve_table(None)
    runs = [profiles["ann-highway"][0], profiles["ssa-highway"][0]]
    path = training_step.write_training_step(tmp_path, runs, table)
    rows = list(csv.DictReader(path.open()))
    assert tuple(rows[0]) == training_step.COLUMNS
    for row in rows:
        pj = float(row["macs"]) * table.e_mac + float(row["acs"]) * table.e_ac
        pj += float(row["other_adds"]) * table.e_add + float(row["other_mults"]) * table.e_mult
        assert float(row["energy_pj"]) == pytest.approx(pj)
    summary = training_step.training_step_summary(runs, table)
    for name in ("ann-highway", "ssa-highway"):
        mine = {row["phase"]: row for row in summary if row["model"] == name}
        assert list(mine) == [*PHASES, training_step.UPDATE]
        total = sum(float(row["energy_pj"]) for row in rows if row["model"] == name)
        assert mine["update"]["energy_pj"] == pytest.approx(total)
        assert mine["update"]["energy_pj"] == pytest.approx(sum(mine[p]["energy_pj"] for p in PHASES))
    by = {(row["model"], row["phase"]): row for row in summary}
    ann, ssa = by[("ann-highway", "update")], by[("ssa-highway", "update")]
    assert ann["energy_vs_ann"] == 1.0
    assert ssa["energy_vs_ann"] == pytest.approx(ssa["energy_pj"] / ann["energy_pj"])
