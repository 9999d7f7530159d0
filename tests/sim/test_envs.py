"""Real highway-env smoke tests of make_env: spaces, shapes, modalities, determinism, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from spikeprof.errors import SpikeprofError
from spikeprof.sim.envs import SCENARIOS, make_env
from spikeprof.sim.presets import PRESETS, get_preset

# The paper highway preset simulates 50 vehicles at 15 Hz (~0.5 s per step): keep it to 1 step.
STEPS = {("highway", "paper"): 1}


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_reset_and_steps_give_observations_in_the_declared_space(scenario, preset):
    env = make_env(scenario, preset, seed=0)
    settings = get_preset(preset)
    assert (env.scenario, env.preset) == (scenario, preset)
    assert env.action_space.n == 5
    space = env.observation_space
    assert space["bev"].shape == settings.bev_shape and space["lidar"].shape == settings.lidar_shape
    obs, info = env.reset()
    for _ in range(STEPS.get((scenario, preset), 3)):
        assert set(obs) == {"bev", "lidar", "heading", "speed"}
        assert space.contains(obs), {k: (v.dtype, v.shape) for k, v in obs.items()}
        # A rendered road, not a blank frame; the ego footprint at the LiDAR image centre.
        assert obs["bev"].std() > 5
        centre = settings.lidar_crop // 2
        if obs["speed"][0] >= 1:  # the footprint carries v_ego; below 1 m/s it truncates to background
            assert not np.array_equal(obs["lidar"][:, centre, centre], obs["lidar"][:, 0, 0])
        vehicle = env.unwrapped.vehicle
        assert obs["speed"][0] == np.float32(vehicle.speed)
        assert np.isclose(np.cos(obs["heading"][0]), np.cos(vehicle.heading), atol=1e-6)
        obs, reward, terminated, truncated, info = env.step(1)
        assert {"speed", "crashed"} <= set(info)
        if terminated or truncated:
            obs, info = env.reset()
    env.close()


def rollout(seed: int, steps: int, modalities=("bev", "lidar", "heading", "speed")) -> list[dict]:
    env = make_env("highway", "cpu", seed=seed, modalities=modalities)
    obs, _ = env.reset()
    frames = [obs]
    for action in [3, 0, 1, 2][:steps]:
        obs, *_ = env.step(action)
        frames.append(obs)
    return frames


def test_same_seed_gives_the_same_observations_bit_for_bit():
    first, second = rollout(7, 3), rollout(7, 3)
    for a, b in zip(first, second, strict=True):
        for key in a:
            assert a[key].tobytes() == b[key].tobytes(), key


def test_different_seeds_give_different_scenes():
    a, b = rollout(1, 0)[0], rollout(2, 0)[0]
    assert not np.array_equal(a["lidar"], b["lidar"]) or not np.array_equal(a["bev"], b["bev"])


def test_seed_in_make_env_equals_seed_in_reset():
    env = make_env("roundabout", "cpu")
    obs, _ = env.reset(seed=5)
    other = make_env("roundabout", "cpu", seed=5).reset()[0]
    for key in obs:
        assert obs[key].tobytes() == other[key].tobytes(), key


def test_bev_stack_holds_the_last_four_frames_oldest_first():
    frames = rollout(3, 2, modalities=("bev_stack", "bev"))
    reset, first, second = (f["bev_stack"] for f in frames)
    assert reset.shape == (4, 64, 64) and reset.dtype == np.uint8
    assert not reset[:3].any() and reset[3].any()  # nothing older than the reset frame yet
    np.testing.assert_array_equal(first[2], reset[3])
    np.testing.assert_array_equal(second[1:3], first[2:4])
    np.testing.assert_array_equal(second[3], frames[2]["bev"][0])


def test_only_requested_modalities_are_computed():
    env = make_env("highway", "cpu", seed=0, modalities=("heading", "speed"))
    obs, _ = env.reset()
    assert set(obs) == {"heading", "speed"} and set(env.observation_space.spaces) == {"heading", "speed"}
    assert env.unwrapped.observation_type.observation_types == []  # no LiDAR trace
    assert env._viewer is None  # no BEV rendering
    env = make_env("highway", "cpu", seed=0, modalities=("lidar",))
    obs, _ = env.reset()
    assert set(obs) == {"lidar"} and env._viewer is None


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"scenario": "city"}, "unknown scenario 'city'; valid choices: highway, roundabout"),
        ({"scenario": "highway", "preset": "gpu"}, "unknown preset 'gpu'; valid choices: paper, cpu"),
        (
            {"scenario": "highway", "modalities": ("bev", "radar")},
            "unknown modality 'radar'; valid choices: bev",
        ),
        ({"scenario": "highway", "modalities": ()}, "no modalities given; valid choices: bev"),
        ({"scenario": "highway", "seed": -1}, "seed must be a non-negative integer"),
    ],
)
def test_bad_input_raises_a_value_error_naming_the_choices(kwargs, message):
    with pytest.raises(SpikeprofError) as excinfo:
        make_env(**kwargs)
    assert isinstance(excinfo.value, ValueError)
    assert message in str(excinfo.value) and "\n" not in str(excinfo.value)
