"""Lane markings drawn with the off-screen lanes and stripes culled are the original's, pixel for pixel."""

from __future__ import annotations

import gymnasium as gym
import highway_env  # noqa: F401  (registers the environments)
import numpy as np
import pygame
import pytest
from highway_env.road.graphics import LaneGraphics, RoadGraphics, WorldSurface
from highway_env.road.lane import CircularLane, LineType, PolyLane, SineLane, StraightLane
from highway_env.road.road import Road, RoadNetwork

from spikeprof.sim import lane_drawing

SCENARIOS = ["roundabout-v0", "highway-fast-v0", "intersection-v0", "racetrack-v0", "merge-v0", "exit-v0"]


@pytest.fixture
def patched():
    lane_drawing.install()
    if not lane_drawing.installed():
        pytest.skip("SPIKEPROF_FAST_SIM=0")
    yield
    lane_drawing.install()


def _surface(size: int, scaling: float, origin) -> WorldSurface:
    surface = WorldSurface((size, size), 0, pygame.Surface((size, size)))
    surface.scaling = scaling
    surface.origin = np.asarray(origin, dtype=np.float64)
    return surface


def _pixels(road: Road, surface: WorldSurface, fast: bool) -> np.ndarray:
    if fast:
        lane_drawing.install()
    else:
        lane_drawing.uninstall()
    try:
        RoadGraphics.display(road, surface)
    finally:
        lane_drawing.install()
    return pygame.surfarray.array3d(surface).copy()


def _assert_same_pictures(road: Road, views) -> int:
    """Draw every view both ways; returns how many views showed some marking (the test's reach)."""
    marked = 0
    for size, scaling, origin in views:
        surface = _surface(size, scaling, origin)
        want, got = _pixels(road, surface, fast=False), _pixels(road, surface, fast=True)
        np.testing.assert_array_equal(got, want, err_msg=f"size {size}, scaling {scaling}, origin {origin}")
        marked += bool((want != np.array(WorldSurface.GREY)).any())
    return marked


@pytest.mark.parametrize("env_id", SCENARIOS)
def test_every_view_of_a_scenario_is_drawn_as_the_original_draws_it(patched, env_id) -> None:
    env = gym.make(env_id)
    env.reset(seed=0)
    road = env.unwrapped.road
    env.close()
    lanes = [lane for to_dict in road.network.graph.values() for ls in to_dict.values() for lane in ls]
    rng = np.random.default_rng(4)
    views = []
    for k in range(40):
        lane = lanes[rng.integers(len(lanes))]
        centre = lane.position(rng.uniform(-20.0, lane.length + 20.0), rng.uniform(-15.0, 15.0))
        size, scaling = ((64, 1.0), (128, 2.0), (64, 5.5), (40, 10.0))[k % 4]
        views.append((size, scaling, centre - size / scaling / 2))  # centred as the BEV is
    assert _assert_same_pictures(road, views) >= 20  # most views show markings: the test sees drawing


def test_lanes_and_stripes_at_the_edges_of_the_picture_are_drawn_as_the_original(patched) -> None:
    net = RoadNetwork()
    line = [LineType.CONTINUOUS_LINE, LineType.STRIPED]
    net.add_lane("a", "b", StraightLane([0.0, 0.0], [300.0, 0.0], line_types=line))
    net.add_lane("a", "b", StraightLane([0.0, 4.0], [300.0, 4.0], line_types=[LineType.CONTINUOUS] * 2))
    net.add_lane("b", "c", SineLane([300.0, 0.0], [400.0, 0.0], 3.0, 0.2, 0.1,
                                    line_types=[LineType.CONTINUOUS, LineType.STRIPED]))
    net.add_lane("c", "d", CircularLane([400.0, 30.0], 30.0, -np.pi / 2, np.pi / 3, clockwise=True,
                                        line_types=[LineType.CONTINUOUS, LineType.STRIPED]))
    net.add_lane("d", "e", CircularLane([400.0, 30.0], 26.0, 3.0, -2.5, clockwise=False))
    centre = [(430.0, 60.0), (460.0, 90.0), (500.0, 120.0)]
    left, right = [(x, y + 2.0) for x, y in centre], [(x, y - 2.0) for x, y in centre]
    net.add_lane("e", "f", PolyLane(centre, left, right, line_types=(LineType.CONTINUOUS, LineType.STRIPED)))
    road = Road(network=net)
    views = []
    for size, scaling in ((64, 1.0), (40, 10.0)):  # 1 px and 3 px wide lines
        span = size / scaling
        for x, y in [(150.0, 2.0), (-span - 0.2, 0.0), (300.2, 2.0), (400.0, 60.0), (370.0, 0.0),
                     (440.0, 90.0), (150.0, -span / 2 - 2.3), (150.0, 4.0 + 0.05)]:
            for dx in (-1.0 / scaling, 0.0, 0.37 / scaling):  # the edges, a pixel either side
                views.append((size, scaling, (x + dx - span / 2, y - span / 2)))
                views.append((size, scaling, (x + dx, y)))  # the point at the top-left corner
    # Views where a marking crosses the picture with both ends outside (the CONTINUOUS_LINE), lanes
    # just beyond an edge, the arcs' ends and the PolyLane (never culled).
    assert _assert_same_pictures(road, views) >= 10


def test_a_lane_beyond_the_picture_is_skipped_and_one_inside_is_not(patched) -> None:
    lane = StraightLane([0.0, 0.0], [100.0, 0.0])
    width = max(_surface(64, 1.0, (0, 0)).pix(LaneGraphics.STRIPE_WIDTH), 1)
    assert lane_drawing.off_screen(lane, _surface(64, 1.0, (0.0, 20.0)), width)  # 20 m below, 64 m view
    assert not lane_drawing.off_screen(lane, _surface(64, 1.0, (0.0, -60.0)), width)
    assert not lane_drawing.off_screen(lane, _surface(64, 1.0, (-40.0, -2.0)), width)
    arc = CircularLane([0.0, 0.0], 20.0, 0.0, np.pi / 2)  # the quarter at +x, +y
    assert lane_drawing.off_screen(arc, _surface(64, 1.0, (-90.0, -90.0)), width)
    assert not lane_drawing.off_screen(arc, _surface(64, 1.0, (-10.0, -10.0)), width)
    poly = PolyLane([(0.0, 0.0), (10.0, 0.0)], [(0.0, 2.0), (10.0, 2.0)], [(0.0, -2.0), (10.0, -2.0)])
    assert not lane_drawing.off_screen(poly, _surface(64, 1.0, (500.0, 500.0)), width)  # unknown: drawn


def test_install_patches_highway_env_and_uninstall_restores_it(patched, monkeypatch) -> None:
    assert LaneGraphics.__dict__["display"].__func__ is lane_drawing.display
    lane_drawing.uninstall()
    assert LaneGraphics.__dict__["display"].__func__ is not lane_drawing.display
    assert LaneGraphics.__dict__["draw_stripes"].__func__ is not lane_drawing.draw_stripes
    monkeypatch.setenv("SPIKEPROF_FAST_SIM", "0")
    lane_drawing.install()
    assert not lane_drawing.installed()
    monkeypatch.delenv("SPIKEPROF_FAST_SIM")
    lane_drawing.install()
    assert lane_drawing.installed()
    assert LaneGraphics.__dict__["draw_stripes"].__func__ is lane_drawing.draw_stripes
