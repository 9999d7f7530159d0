"""The fast leader/follower search returns exactly highway-env's own answer."""

from __future__ import annotations

import numpy as np
import pytest
from highway_env.road.lane import StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle

from spikeprof.sim import neighbours


@pytest.fixture
def original(highway_env_original):
    return highway_env_original(neighbours, "neighbour_vehicles")


def _road(lanes: int = 3, angle: float = 0.0) -> Road:
    net = RoadNetwork()
    d = np.array([np.cos(angle), np.sin(angle)])
    n = np.array([-d[1], d[0]])
    for i in range(lanes):
        start = 7.0 * d + 4.0 * i * n + np.array([3.1, -2.7])
        net.add_lane("a", "b", StraightLane(start, start + 500.0 * d))
    return Road(network=net, np_random=np.random.default_rng(0))


def _place(road: Road, lane_id: int, lon: float, lat: float = 0.0) -> Vehicle:
    lane = road.network.get_lane(("a", "b", lane_id))
    v = Vehicle(road, lane.position(lon, lat))
    road.vehicles.append(v)
    return v


def test_boundary_positions_and_ties_give_the_original_answer(original):
    # Vehicles exactly at the on-lane limits (|lat| = width / 2 + 1, lon = -5 and length + 5),
    # at the ego's own lon, and tied with each other: every rounding and tie rule is exercised.
    road = _road(angle=0.3)
    lane = road.network.get_lane(("a", "b", 1))
    ego = _place(road, 1, 100.0)
    for lon in (100.0, 130.0, 130.0, 70.0, 70.0, -5.0, lane.length + 5.0, lane.length + 4.999):
        _place(road, 1, lon)
    for lat in (3.0, -3.0, 3.0000001, 2.9999999):
        _place(road, 1, 120.0, lat)
        _place(road, 1, 80.0, lat)
    for lane_id in (0, 1, 2):
        for v in road.vehicles:
            idx = ("a", "b", lane_id)
            fast = neighbours.neighbour_vehicles(road, v, idx)
            slow = original(road, v, idx)
            assert fast[0] is slow[0] and fast[1] is slow[1]
    front, rear = neighbours.neighbour_vehicles(road, ego)
    assert front is not None and rear is not None  # the case is not vacuous


def test_random_roads_give_the_original_answer(original):
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(30):
        road = _road(angle=float(rng.uniform(-np.pi, np.pi)))
        for _ in range(int(rng.integers(1, 25))):
            _place(road, int(rng.integers(0, 3)), float(rng.uniform(-20, 520)), float(rng.normal(0, 2)))
        for v in road.vehicles:
            for lane_id in (0, 1, 2):
                fast = neighbours.neighbour_vehicles(road, v, ("a", "b", lane_id))
                slow = original(road, v, ("a", "b", lane_id))
                assert fast[0] is slow[0] and fast[1] is slow[1]
                checked += 1
    assert checked > 500
