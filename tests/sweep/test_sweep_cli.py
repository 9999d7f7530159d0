"""`spikeprof sweep` and `spikeprof aggregate`: a real 2 x 2 sweep, its rerun, its numbers, bad input."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from conftest import ARGS, EPISODES, HELD, SEEDS, STEPS, VARIANTS, by_key, invoke, read_rows, snapshot

from spikeprof.errors import SpikeprofError
from spikeprof.sweep import runner

SWEEP_FILES = ("sweep.json", "sweep.csv", "aggregate.csv", "aggregate_layers.csv", "compare.csv",
               "return_crash.png", "density_per_layer.png", "energy_vs_return.png")
TRIAL_FILES = ("config.json", "model.pt", "trainer_state.pt", "train.csv", "eval.csv", "evaluate.csv",
               "trial.json", "trial.log", "checkpoints/step_0000020.pt", "checkpoints/step_0000040.pt",
               "profile/layers.csv", "profile/timesteps.csv", "profile/summary.csv", "profile/summary.json",
               "profile/report.md")


@pytest.fixture(scope="module")
def sweep(tiny_sweep):
    """The session's sweep once finished (its seed-0 trials were stopped by Ctrl-C in a first run):
    ``(folder, the finishing run's result)``."""
    return tiny_sweep.out, tiny_sweep.result


def test_a_sweep_writes_every_file_for_every_trial(sweep):
    out, result = sweep
    for name in SWEEP_FILES:
        assert (out / name).stat().st_size > 0, name
    for name in SWEEP_FILES[-3:]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for variant in VARIANTS:
        for seed in SEEDS:
            trial = out / "trials" / f"{variant}-s{seed}"
            for name in TRIAL_FILES:
                assert (trial / name).is_file(), f"{trial.name}/{name}"
            assert not (trial / "replay.npz").exists()  # deleted once training is complete
            status = json.loads((trial / "trial.json").read_text())
            attempts = 2 if trial.name in HELD else 1  # the held ones: stopped by Ctrl-C, then resumed
            assert (status["status"], status["attempts"], status["error"]) == ("done", attempts, None)
            assert int(read_rows(trial / "eval.csv")[-1]["step"]) == STEPS
            assert len(read_rows(trial / "evaluate.csv")) == EPISODES
            config = json.loads((trial / "config.json").read_text())
            assert (config["variant"], config["seed"]) == (variant, seed)
            assert config["dqn"]["total_timesteps"] == STEPS
    rows = read_rows(out / "sweep.csv")
    assert [(r["trial"], r["status"]) for r in rows] == [
        ("ssa-s0", "done"), ("ttsa-s0", "done"), ("ssa-s1", "done"), ("ttsa-s1", "done")]
    assert "ttsa - ssa return_mean (seeds 0 1)" in result.stdout


def test_rerunning_a_finished_sweep_does_nothing_and_says_so(sweep, monkeypatch):
    out, _ = sweep
    before = snapshot(out)

    def no_ray(*args):
        raise SpikeprofError("Ray was started")

    monkeypatch.setattr(runner, "connect", no_ray)
    result = invoke(*ARGS, "--out", str(out))
    assert result.exit_code == 0, result.stdout + result.stderr
    assert f"nothing to do: all 4 trials of {out} are finished" in result.stdout
    assert snapshot(out) == before  # no trial run, nothing written


def test_aggregated_numbers_equal_a_hand_computation_from_the_trial_csvs(sweep):
    out, _ = sweep
    per_trial = {}
    for variant in VARIANTS:
        for seed in SEEDS:
            trial = out / "trials" / f"{variant}-s{seed}"
            episodes = read_rows(trial / "evaluate.csv")
            summary = read_rows(trial / "profile" / "summary.csv")[0]
            returns = [float(e["return"]) for e in episodes]
            per_trial[variant, seed] = {
                "return_mean": sum(returns) / len(returns),
                "crash_rate": sum(int(e["crashed"]) for e in episodes) / len(episodes),
                "density_mean": float(summary["density_mean"]), "energy_pj": float(summary["energy_pj"]),
            }
            # The profiled rollouts are the evaluated ones (same seeds, same greedy policy).
            assert float(summary["return_mean"]) == pytest.approx(per_trial[variant, seed]["return_mean"])
    sweep_rows = by_key(read_rows(out / "sweep.csv"), "variant", "seed")
    aggregate = by_key(read_rows(out / "aggregate.csv"), "variant", "metric")
    for variant in VARIANTS:
        for metric in ("return_mean", "crash_rate", "density_mean", "energy_pj"):
            a, b = (per_trial[variant, s][metric] for s in SEEDS)
            for s, value in zip(SEEDS, (a, b), strict=True):
                assert float(sweep_rows[variant, str(s)][metric]) == pytest.approx(value, rel=1e-9)
            row = aggregate[variant, metric]
            assert (row["n"], row["seeds"]) == ("2", "0 1")
            # Two seeds: mean = IQM = (a + b) / 2; the 95 % interval is [min, max] (each all-one-seed
            # resample has probability 1/4); std (ddof 1) = |a - b| / sqrt(2).
            for key, want in [("mean", (a + b) / 2), ("iqm", (a + b) / 2),
                              ("mean_ci_low", min(a, b)), ("mean_ci_high", max(a, b)),
                              ("iqm_ci_low", min(a, b)), ("iqm_ci_high", max(a, b)),
                              ("std", abs(a - b) / np.sqrt(2))]:
                assert float(row[key]) == pytest.approx(want, rel=1e-9, abs=1e-12), (variant, metric, key)
    compare = by_key(read_rows(out / "compare.csv"), "metric")
    for metric in ("return_mean", "density_mean", "energy_pj"):
        diffs = [per_trial["ttsa", s][metric] - per_trial["ssa", s][metric] for s in SEEDS]
        row = compare[(metric,)]
        assert (row["a"], row["b"], row["n"]) == ("ssa", "ttsa", "2")
        assert float(row["difference"]) == pytest.approx(np.mean(diffs), rel=1e-9)
        assert float(row["ci_low"]) == pytest.approx(min(diffs), rel=1e-9)
        assert float(row["ci_high"]) == pytest.approx(max(diffs), rel=1e-9)
        assert row["excludes_zero"] == ("true" if min(diffs) > 0 or max(diffs) < 0 else "false")


def test_layer_densities_are_aggregated_per_layer_across_seeds(sweep):
    out, _ = sweep
    layers = by_key(read_rows(out / "aggregate_layers.csv"), "variant", "layer")
    for variant in VARIANTS:
        per_seed = [by_key(read_rows(out / "trials" / f"{variant}-s{s}" / "profile" / "layers.csv"), "layer")
                    for s in SEEDS]
        spiking = [name for (name,), row in per_seed[0].items() if row["density"]]
        assert spiking and {k[1] for k in layers if k[0] == variant} == set(spiking)
        for name in spiking:
            a, b = (float(p[(name,)]["density"]) for p in per_seed)
            row = layers[variant, name]
            assert float(row["mean"]) == pytest.approx((a + b) / 2, rel=1e-9)
            assert (float(row["ci_low"]), float(row["ci_high"])) == pytest.approx((min(a, b), max(a, b)))


def test_aggregate_recomputes_the_same_bytes_from_the_trial_folders(sweep, tmp_path):
    out, _ = sweep
    copy = tmp_path / "copy"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("*.pt", ".tune"))
    written = {name: (copy / name).read_bytes() for name in SWEEP_FILES[1:]}
    for name in written:
        (copy / name).unlink()
    result = invoke("aggregate", str(copy))
    assert result.exit_code == 0, result.stderr
    assert {name: (copy / name).read_bytes() for name in written} == written
    result = invoke("aggregate", str(copy), "--compare", "ttsa,ssa")
    assert result.exit_code == 0, result.stderr
    row = by_key(read_rows(copy / "compare.csv"), "metric")[("return_mean",)]
    flipped = by_key(read_rows(out / "compare.csv"), "metric")[("return_mean",)]
    assert float(row["difference"]) == pytest.approx(-float(flipped["difference"]))


def _one_line_error(result) -> str:
    """The one ``Error:`` line of a refused command (in-process CliRunner or subprocess result)."""
    code = getattr(result, "exit_code", getattr(result, "returncode", None))
    assert code == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), result.stderr
    return lines[0]


@pytest.mark.parametrize(("change", "said"), [
    (["--variants", "ssa,snn"], "unknown variant 'snn'"),
    (["--seeds", ""], "--seeds"),
    (["--seeds", "4-1"], "is empty"),
    (["--seeds", "a-b"], "--seeds"),
    (["--address", "127.0.0.1:1"], "cannot reach a Ray cluster at 127.0.0.1:1"),
    (["--address", "no-port"], "--address takes HOST:PORT"),
    (["--cpus-per-trial", "3"], "exceeds --cpus 2"),
    (["--compare", "ssa,ann"], "ann not in the sweep"),
])
def test_bad_input_is_a_one_line_error_and_writes_nothing(tmp_path, change, said):
    args = [*ARGS]
    if "--address" in change:  # a cluster has its own CPUs: no --cpus
        del args[args.index("--cpus"):args.index("--cpus") + 2]
    for flag, value in zip(change[::2], change[1::2], strict=True):
        if flag in args:
            args[args.index(flag) + 1] = value
        else:
            args += [flag, value]
    out = tmp_path / "new"
    assert said in _one_line_error(invoke(*args, "--out", str(out)))
    assert not out.exists()


def test_an_out_holding_another_sweep_is_refused_and_left_untouched(sweep):
    out, _ = sweep
    before = snapshot(out)
    args = [*ARGS]
    args[args.index("--seeds") + 1] = "1-2"
    assert "holds a sweep with seeds [0, 1]; a rerun may add seeds, not drop 0" in _one_line_error(
        invoke(*args, "--out", str(out)))
    args = [*ARGS]
    args[args.index("--steps") + 1] = "80"
    assert "(dqn total_timesteps 40, not 80)" in _one_line_error(invoke(*args, "--out", str(out)))
    assert snapshot(out) == before


def test_aggregate_of_a_folder_that_is_no_sweep_is_a_one_line_error(tmp_path):
    assert "is not a sweep folder" in _one_line_error(invoke("aggregate", str(tmp_path)))


def test_a_trial_trains_the_weights_that_train_makes_with_the_same_settings(sweep, tmp_path):
    # The trial runs rl.dqn.train as `spikeprof train` does; torch threads: cpus-per-trial (1) minus
    # environment workers (none), at least 1 -- the results depend on the thread count.
    import torch

    from spikeprof.rl import dqn
    from spikeprof.rl.run_folder import prepare_run

    out, _ = sweep
    spec = prepare_run(tmp_path / "ttsa", variant="ttsa", scenario="highway", preset="cpu", seed=1,
                       resume=False, force=False, total_timesteps=STEPS, learning_starts=20,
                       train_frequency=2, batch_size=8, buffer_size=100, eval_every=1000, eval_episodes=1,
                       num_envs=1, async_envs=False, checkpoint_every=20)
    dqn.train(spec, tmp_path / "ttsa", device="cpu", quiet=True, torch_threads=1, log=lambda line: None)
    alone = torch.load(tmp_path / "ttsa" / "model.pt", weights_only=True)["state_dict"]
    in_sweep = torch.load(out / "trials" / "ttsa-s1" / "model.pt", weights_only=True)["state_dict"]
    assert alone.keys() == in_sweep.keys()
    assert all(torch.equal(alone[k], in_sweep[k]) for k in alone)
