"""`spikeprof evaluate` and spikeprof.rl.rollout: determinism under a seed, baselines, bad input."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from spikeprof import checkpoint, nets
from spikeprof.cli import app
from spikeprof.rl import rollout
from spikeprof.sim.actions import IDLE
from spikeprof.sim.envs import make_env

runner = CliRunner()


def rows(path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def ttsa_checkpoint(tmp_path_factory):
    """An untrained TTSA net saved as a highway cpu-preset checkpoint (spiking: its forward is random)."""
    env = make_env("highway", "cpu", modalities=nets.INPUT_KEYS["ttsa"])
    torch.manual_seed(0)
    model = nets.build("ttsa", env.observation_space)
    env.close()
    path = tmp_path_factory.mktemp("ckpt") / "ttsa.pt"
    checkpoint.save(path, model, scenario="highway", preset="cpu", meta={"steps": 0, "seed": 0})
    return path


def test_greedy_policy_is_reproducible_whatever_the_global_rng(ttsa_checkpoint) -> None:
    model, _ = checkpoint.load(ttsa_checkpoint)
    env = make_env("highway", "cpu", seed=3, modalities=model.input_keys)
    obs, _ = env.reset()
    env.close()
    policy = rollout.greedy_policy(model, seed=5)
    first = policy.q_values(obs)
    torch.manual_seed(1234)
    torch.rand(1000)  # other users of the global RNG must not change the policy's spikes
    policy.reset(5)
    np.testing.assert_array_equal(policy.q_values(obs), first)
    policy.reset(6)
    assert not np.array_equal(policy.q_values(obs), first)  # the seed does drive the rate encoder
    policy.release()


def test_evaluate_same_seed_same_numbers(ttsa_checkpoint, tmp_path) -> None:
    outs = [tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"]
    for out, seed in zip(outs, (0, 0, 1), strict=True):
        result = runner.invoke(app, ["evaluate", str(ttsa_checkpoint), "--env", "highway", "--episodes", "2",
                                     "--seed", str(seed), "--out", str(out), "--device", "cpu"])
        assert result.exit_code == 0, result.output
    assert outs[0].read_bytes() == outs[1].read_bytes()
    assert outs[0].read_bytes() != outs[2].read_bytes()
    table = rows(outs[0])
    assert [int(r["seed"]) for r in table] == [0, 1]
    assert list(table[0]) == ["episode", "seed", "return", "length", "crashed", "crashes", "mean_speed"]
    assert "return" in result.output and "+-" in result.output


def test_idle_baseline_always_idles_and_matches_a_plain_highway_env_rollout(tmp_path) -> None:
    out = tmp_path / "idle.csv"
    result = runner.invoke(app, ["evaluate", "--policy", "idle", "--episodes", "2", "--seed", "0",
                                 "--out", str(out)])
    assert result.exit_code == 0, result.output
    table = rows(out)
    # The same episodes played by hand with action IDLE on the same env give the same returns.
    env = make_env("highway", "cpu", modalities=("speed",))
    for r in table:
        env.reset(seed=int(r["seed"]))
        total, steps, done = 0.0, 0, False
        while not done:
            _, reward, terminated, truncated, info = env.step(IDLE)
            total, steps, done = total + reward, steps + 1, terminated or truncated
        assert float(r["return"]) == pytest.approx(total)
        assert int(r["length"]) == steps and int(r["crashed"]) == int(info["crashed"])
    env.close()


def test_random_baseline_runs_and_is_seeded(tmp_path) -> None:
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    for out in (a, b):
        args = ["evaluate", "--policy", "random", "--episodes", "2", "--seed", "4", "--out", str(out)]
        assert runner.invoke(app, args).exit_code == 0
    assert a.read_bytes() == b.read_bytes()
    stats = rollout.run_episodes(rollout.random_policy(), "highway", "cpu", 2, 4)
    assert [round(s.ret, 3) for s in stats] == [round(float(r["return"]), 3) for r in rows(a)]


def test_summary_statistics() -> None:
    stats = [rollout.EpisodeStats(0, 0, 10.0, 10, True, 1, 20.0),
             rollout.EpisodeStats(1, 1, 30.0, 30, False, 0, 30.0)]
    s = rollout.summarize(stats)
    assert s["return_mean"] == 20.0 and s["return_std"] == 10.0
    assert s["crash_per_step"] == pytest.approx(1 / 40) and s["crash_per_episode"] == 0.5
    assert s["speed_mean"] == 25.0 and s["length_mean"] == 20.0


def test_wrong_scenario_is_refused_unless_deliberate(ttsa_checkpoint) -> None:
    result = runner.invoke(app, ["evaluate", str(ttsa_checkpoint), "--env", "roundabout", "--episodes", "1"])
    assert result.exit_code == 2
    assert "trained on 'highway', not 'roundabout'" in result.output and "--cross-env" in result.output
    ok = runner.invoke(app, ["evaluate", str(ttsa_checkpoint), "--env", "roundabout", "--cross-env",
                             "--episodes", "1", "--device", "cpu"])
    assert ok.exit_code == 0, ok.output
    assert "on roundabout" in ok.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--policy", "greedy"], "needs a CHECKPOINT"),
        (["--policy", "smart"], "unknown policy 'smart'; valid choices: greedy, idle, random"),
        (["--policy", "idle", "--episodes", "0"], "episodes must be positive"),
        (["--policy", "idle", "--env", "parking"], "unknown env 'parking'"),
        (["--policy", "idle", "--preset", "gpu"], "unknown preset 'gpu'"),
        (["--policy", "idle", "--out", "/no/such/folder/x.csv"], "output folder does not exist"),
        (["missing.pt"], "checkpoint not found"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, message) -> None:
    result = runner.invoke(app, ["evaluate", *args])
    assert result.exit_code == 2
    assert message in result.output and "Traceback" not in result.output


def test_idle_policy_refuses_a_checkpoint(ttsa_checkpoint) -> None:
    result = runner.invoke(app, ["evaluate", str(ttsa_checkpoint), "--policy", "idle"])
    assert result.exit_code == 2 and "takes no CHECKPOINT" in result.output
