"""The fast closest-lane search returns exactly highway-env's own answer, on its C and numpy paths."""

from __future__ import annotations

import gymnasium as gym
import highway_env  # noqa: F401  (registers the environments)
import numpy as np
import pytest
from highway_env.road.lane import CircularLane, PolyLane, SineLane, StraightLane
from highway_env.road.road import RoadNetwork

from spikeprof.sim import closest_lane

SCENARIOS = ["roundabout-v0", "intersection-v0", "racetrack-v0", "merge-v0", "exit-v0", "u-turn-v0",
             "highway-fast-v0"]


@pytest.fixture
def original(highway_env_original):
    return highway_env_original(closest_lane, "get_closest_lane_index")


@pytest.fixture(params=["native", "numpy"])
def path(request, monkeypatch):
    if request.param == "native":
        if closest_lane._native() is None:
            pytest.skip("no C compiler")
    else:
        monkeypatch.setattr(closest_lane, "_LIB", False)
    return request.param


def _lanes(net: RoadNetwork) -> list:
    return [lane for to_dict in net.graph.values() for lanes in to_dict.values() for lane in lanes]


def _network(env_id: str) -> RoadNetwork:
    env = gym.make(env_id)
    env.reset(seed=0)
    net = env.unwrapped.road.network
    env.close()
    return net


def _assert_same(original, net: RoadNetwork, position, heading) -> None:
    want = original(net, position, heading)
    got = closest_lane.get_closest_lane_index(net, position, heading)
    assert got == want, (position, heading, got, want)


@pytest.mark.parametrize("env_id", SCENARIOS)
def test_random_positions_and_headings_give_the_original_answer(original, path, env_id) -> None:
    net = _network(env_id)
    lanes = _lanes(net)
    rng = np.random.default_rng(1)
    corners = np.array([lane.position(s, 0.0) for lane in lanes for s in (0.0, lane.length)])
    lo, hi = corners.min(0) - 15.0, corners.max(0) + 15.0
    for k in range(600):
        if k % 2:  # on or near a lane, where lanes compete
            lane = lanes[rng.integers(len(lanes))]
            position = lane.position(rng.uniform(-4.0, lane.length + 4.0), rng.uniform(-4.0, 4.0))
            heading = float(lane.heading_at(rng.uniform(0.0, lane.length)) + rng.normal(0.0, 0.3))
        else:  # anywhere on the map, any heading (an unwrapped one included)
            position = rng.uniform(lo, hi)
            heading = float(rng.uniform(-12.0, 12.0))
        _assert_same(original, net, position, None if k % 5 == 0 else heading)


def test_junctions_seams_centres_and_ties_give_the_original_answer(original, path) -> None:
    net = _network("roundabout-v0")
    cases = []
    for lane in _lanes(net):
        for s in (0.0, lane.length, lane.length / 2):
            cases.append((lane.position(s, 0.0), float(lane.heading_at(s))))  # a lane's ends: lanes meet
        if isinstance(lane, CircularLane):
            cases.append((lane.center.copy(), 0.0))  # the centre: no angle
            seam = lane.start_phase + np.pi  # where wrap_to_pi jumps by a full turn
            for offset in (-1e-12, 0.0, 1e-12, 1e-7):
                on_circle = np.array([np.cos(seam + offset), np.sin(seam + offset)])
                cases.append((lane.center + lane.radius * on_circle, float(seam)))
    for position, heading in cases:
        _assert_same(original, net, position, heading)
        _assert_same(original, net, position, None)

    # An arc of more than half a turn: at its seam the original's longitudinal coordinate jumps from
    # inside the arc to a half turn before its start, so the answer flips to the straight lane; the
    # arc near the seam is never pruned on its approximate distance.
    arc = RoadNetwork()
    arc.add_lane("a", "b", CircularLane([0.0, 0.0], 20.0, 0.0, 1.2 * np.pi, clockwise=True))
    arc.add_lane("c", "d", StraightLane([-40.0, 3.0], [0.0, 3.0]))
    table = closest_lane._table(arc)
    answers = set()
    for offset in (-1e-9, -1e-13, -1e-15, 0.0, 1e-15, 1e-13, 1e-9):
        position = 20.0 * np.array([np.cos(np.pi + offset), np.sin(np.pi + offset)])
        _assert_same(original, arc, position, float(np.pi / 2))
        answers.add(original(arc, position, float(np.pi / 2)))
        if abs(offset) < 1e-6:
            assert 0 in table.candidates(*position.tolist(), float(np.pi / 2))
    assert answers == {("a", "b", 0), ("c", "d", 0)}

    # Two copies of one lane tie exactly: the original takes the first in the network's order.
    twin = RoadNetwork()
    twin.add_lane("a", "b", StraightLane([0.0, 0.0], [100.0, 0.0]))
    twin.add_lane("c", "d", StraightLane([0.0, 0.0], [100.0, 0.0]))
    twin.add_lane("a", "b", StraightLane([0.0, 0.0], [100.0, 0.0]))
    for position in ([50.0, 1.0], [-3.0, 0.0], [130.0, -2.0]):
        _assert_same(original, twin, np.array(position), 0.0)
        assert closest_lane.get_closest_lane_index(twin, np.array(position), 0.0) == ("a", "b", 0)


def test_other_lane_classes_and_odd_input_are_decided_by_the_original(original, path) -> None:
    class Shifted(StraightLane):  # a subclass may change the geometry: never approximated
        def local_coordinates(self, position):
            lon, lat = super().local_coordinates(position)
            return lon, lat - 3.0

    net = RoadNetwork()
    net.add_lane("a", "b", StraightLane([0.0, 0.0], [100.0, 0.0]))
    net.add_lane("a", "b", Shifted([0.0, 4.0], [100.0, 4.0]))
    net.add_lane("b", "c", SineLane([100.0, 0.0], [200.0, 0.0], 2.0, 0.1, 0.3))
    centre = [(200.0, 0.0), (230.0, 10.0), (260.0, 30.0)]
    left, right = [(x, y + 2.0) for x, y in centre], [(x, y - 2.0) for x, y in centre]
    net.add_lane("c", "d", PolyLane(centre, left, right))
    rng = np.random.default_rng(2)
    for _ in range(300):
        _assert_same(original, net, rng.uniform([-10.0, -10.0], [270.0, 40.0]), float(rng.uniform(-4, 4)))
    # The subclass lane wins where its shifted geometry says so, which the plain formula would not see.
    assert closest_lane.get_closest_lane_index(net, np.array([50.0, 7.0]), 0.0) == ("a", "b", 1)
    for position, heading in [([np.nan, 0.0], 0.0), ([10.0, 0.0], np.inf), ([1e300, 1e300], 0.0),
                              ([10.0, 1.0], np.float64(0.5)), ((10.0, 1.0), None)]:
        _assert_same(original, net, np.array(position) if isinstance(position, list) else position, heading)


def test_the_table_follows_lanes_added_to_the_network(original, path) -> None:
    net = RoadNetwork()
    net.add_lane("a", "b", StraightLane([0.0, 0.0], [100.0, 0.0]))
    assert closest_lane.get_closest_lane_index(net, np.array([50.0, 20.0]), 0.0) == ("a", "b", 0)
    net.add_lane("a", "b", StraightLane([0.0, 20.0], [100.0, 20.0]))
    assert closest_lane.get_closest_lane_index(net, np.array([50.0, 20.0]), 0.0) == ("a", "b", 1)
    _assert_same(original, net, np.array([50.0, 20.0]), 0.0)


def test_install_patches_highway_env_and_uninstall_restores_it(original, monkeypatch) -> None:
    assert RoadNetwork.get_closest_lane_index is closest_lane.get_closest_lane_index
    closest_lane.uninstall()
    try:
        assert RoadNetwork.get_closest_lane_index is original and not closest_lane.installed()
        monkeypatch.setenv("SPIKEPROF_FAST_SIM", "0")
        closest_lane.install()
        assert not closest_lane.installed()
    finally:
        monkeypatch.delenv("SPIKEPROF_FAST_SIM")
        closest_lane.install()
    assert closest_lane.installed()
