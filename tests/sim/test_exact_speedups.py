"""highway-env sped up (``closest_lane``, ``lane_drawing``, ``neighbours``, ``scalar_clip``) plays exactly
the episodes it plays without, and draws the same pictures."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork

from spikeprof.sim import closest_lane, lane_drawing, neighbours, scalar_clip
from spikeprof.sim.envs import make_env

SPEEDUPS = (closest_lane, lane_drawing, neighbours, scalar_clip)

SPECIAL = [0.0, -0.0, 1.0, -1.0, 0.5, -2.5, 1e-300, -1e-300, 3.7, 40.0, np.inf, -np.inf, np.nan]


@pytest.mark.parametrize("cast", [float, np.float64])
def test_clip_of_a_float_is_np_clip_bit_for_bit(cast) -> None:
    bounds = [0, 1, -1, 0.0, -0.0, 0.5, -2.5, 30, np.float64(3.7), np.inf, -np.inf]
    for x, lo, hi in itertools.product(SPECIAL, bounds, bounds):
        want, got = np.clip(cast(x), lo, hi), scalar_clip.clip(cast(x), lo, hi)
        assert type(got) is type(want), (x, lo, hi)
        assert np.asarray(got).tobytes() == np.asarray(want).tobytes(), (x, lo, hi, got, want)


def test_clip_of_ints_arrays_and_other_types_is_np_clip() -> None:
    for x, lo, hi in itertools.product([-3, 0, 2, 7], [0, 1, 5], [0, 4, 6]):
        want, got = np.clip(x, lo, hi), scalar_clip.clip(x, lo, hi)
        assert type(got) is type(want) and got == want, (x, lo, hi)
    arr = np.array([-2.0, 0.3, 9.0])
    np.testing.assert_array_equal(scalar_clip.clip(arr, 0, 1), np.clip(arr, 0, 1))
    others = [(np.float32(2.5), 0, 1), (2.5, np.float32(0), 1), (True, 0, 1), (2.5, None, 1), (3, 0.0, 1.0),
              (2.5, np.nan, 1.0), (5.0, 3.0, 1.0), (2**70, 0, 2**80)]
    for args in others:
        want, got = np.clip(*args), scalar_clip.clip(*args)
        assert type(got) is type(want) and np.asarray(got).tobytes() == np.asarray(want).tobytes(), args
    out = np.empty(3)
    assert scalar_clip.clip(arr, 0, 1, out=out) is out


def _trajectory(scenario: str, steps: int, preset: str = "cpu") -> list[np.ndarray]:
    env = make_env(scenario, preset, seed=3, modalities=("bev", "lidar", "speed", "heading"))
    env.reset()
    rng = np.random.default_rng(3)
    out = []
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(int(rng.integers(5)))
        road = env.unwrapped.road
        state = [v.position for v in road.vehicles] + [[v.speed, v.heading] for v in road.vehicles]
        out.append(np.concatenate([obs["bev"].ravel(), obs["lidar"].ravel(), obs["speed"], obs["heading"],
                                   [reward], np.concatenate(state).astype(np.float64)]))
        if terminated or truncated:
            env.reset()
    env.close()
    return out


@pytest.mark.parametrize(("scenario", "preset", "steps"),
                         [("highway", "cpu", 25), ("roundabout", "cpu", 25), ("roundabout", "paper", 8)])
def test_episodes_are_identical_with_and_without_the_speedups(scenario, preset, steps, monkeypatch) -> None:
    fast = _trajectory(scenario, steps, preset)
    if not all(module.installed() for module in SPEEDUPS):
        pytest.skip("SPIKEPROF_FAST_SIM=0")
    for module in SPEEDUPS:
        module.uninstall()
    monkeypatch.setenv("SPIKEPROF_FAST_SIM", "0")  # make_env must not put them back
    try:
        slow = _trajectory(scenario, steps, preset)
        assert not any(module.installed() for module in SPEEDUPS)
        assert Road.neighbour_vehicles is not neighbours.neighbour_vehicles
        assert RoadNetwork.get_closest_lane_index is not closest_lane.get_closest_lane_index
    finally:
        monkeypatch.delenv("SPIKEPROF_FAST_SIM")
        for module in SPEEDUPS:
            module.install()
    assert len(fast) == len(slow)
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a, b)
