"""A faster ``Road.neighbour_vehicles`` for highway-env, returning exactly what the original does.

highway-env finds a vehicle's leader and follower by projecting *every* vehicle onto the lane
(``lane.local_coordinates`` and ``lane.on_lane``, two small numpy calls each). Its IDM / MOBIL
drivers ask about 130 times per policy step, so at the ``cpu`` preset (21 vehicles) this search
alone took a third of a highway step.

:func:`neighbour_vehicles` projects all vehicles in one cheap pass of Python float arithmetic and
uses it only to *prune*: a vehicle whose approximate coordinates leave no doubt (off the lane, or
clearly not the nearest one ahead or behind, by more than a rounding bound) is dropped; every
vehicle still in doubt is decided with the original ``lane.local_coordinates`` / ``lane.on_lane``
calls, in the original order and with the original comparisons (ties included). So the result is
the original's whatever rounding numpy's 2-vector ``dot`` uses on the machine. Covered case: a
:class:`~highway_env.road.lane.StraightLane` (the class itself, not a subclass) without
``neighbour_vehicles_connected_lanes`` (highway); anything else (the roundabout's circular and
sine lanes) calls the original.

:func:`install` patches ``highway_env.road.road.Road`` (``spikeprof.sim.envs.make_env`` calls it);
``SPIKEPROF_FAST_SIM=0`` leaves highway-env untouched.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from spikeprof.sim.patching import Patch

__all__ = ["PATCH", "install", "installed", "neighbour_vehicles", "uninstall"]

# Relative bound on |plain - np.dot| for the coordinates of a 2-vector (both are within a few ulps of
# the exact value); far above double rounding (2**-52 ~ 2.2e-16), far below any distance that matters.
_REL_TOL = 1e-9



def neighbour_vehicles(road: Any, vehicle: Any, lane_index: Any = None) -> tuple[Any, Any]:
    """``(front, rear)`` vehicle of ``vehicle`` on ``lane_index`` (default its own lane), or None;
    the same objects highway-env's ``Road.neighbour_vehicles`` returns."""
    from highway_env.road.lane import StraightLane

    lane_index = lane_index or vehicle.lane_index
    if not lane_index:
        return None, None
    lane = road.network.get_lane(lane_index)
    if type(lane) is not StraightLane or road.neighbour_vehicles_connected_lanes:
        original = PATCH.original("neighbour_vehicles") or type(road).neighbour_vehicles
        return original(road, vehicle, lane_index)
    s = lane.local_coordinates(vehicle.position)[0]

    # Approximate coordinates in Python floats (for ~20 vehicles cheaper than numpy arrays).
    sx, sy = lane.start.tolist()
    d0, d1 = lane.direction.tolist()
    n0, n1 = lane.direction_lateral.tolist()
    # on_lane(margin=1): |lat| <= width / 2 + 1 and -VEHICLE_LENGTH <= lon < length + VEHICLE_LENGTH
    half = lane.width_at(0.0) / 2 + 1
    lo, hi = -lane.VEHICLE_LENGTH, lane.length + lane.VEHICLE_LENGTH
    landmark = _landmark_class() if road.objects else ()
    candidates = []  # (vehicle, approximate lon, its error bound, surely on the lane)
    for v in road.vehicles + road.objects:
        if v is vehicle or (landmark and isinstance(v, landmark)):
            continue
        x, y = v.position.tolist()
        dx, dy = x - sx, y - sy
        tol = _REL_TOL * (1.0 + abs(dx) + abs(dy))
        lat = abs(dx * n0 + dy * n1)
        if lat > half + tol:
            continue
        lon = dx * d0 + dy * d1
        if lon < lo - tol or lon >= hi + tol:
            continue
        candidates.append((v, lon, tol, lat <= half - tol and lo + tol <= lon < hi - tol))

    # No vehicle surely on the lane and surely ahead (behind) is nearer than ``front`` (``rear``),
    # so the leader is one whose lon may reach it; the others cannot be the answer.
    front = min((lon + tol for _, lon, tol, sure in candidates if sure and lon >= s + tol), default=np.inf)
    rear = max((lon - tol for _, lon, tol, sure in candidates if sure and lon < s - tol), default=-np.inf)

    # The original loop over the survivors, in order: exact coordinates, exact comparisons.
    s_front = s_rear = None
    v_front = v_rear = None
    for v, lon, tol, _ in candidates:
        if not (s - tol <= lon <= front + tol or rear - tol <= lon < s + tol):
            continue
        s_v, lat_v = lane.local_coordinates(v.position)
        if not lane.on_lane(v.position, s_v, lat_v, margin=1):
            continue
        if s <= s_v and (s_front is None or s_v <= s_front):
            s_front, v_front = s_v, v
        if s_v < s and (s_rear is None or s_v > s_rear):
            s_rear, v_rear = s_v, v
    return v_front, v_rear


def _landmark_class() -> type:
    from highway_env.vehicle.objects import Landmark

    return Landmark


def _replacements():
    from highway_env.road.road import Road

    return [(Road, "neighbour_vehicles", neighbour_vehicles)]


#: ``Road.neighbour_vehicles`` made the fast search; ``spikeprof.sim.envs.make_env`` installs it.
PATCH = Patch(_replacements)
install, uninstall, installed = PATCH.install, PATCH.uninstall, PATCH.installed
