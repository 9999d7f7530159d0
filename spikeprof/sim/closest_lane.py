"""A faster ``RoadNetwork.get_closest_lane_index`` for highway-env, returning exactly what the original does.

Every vehicle asks highway-env for its closest lane after every simulation step
(``Vehicle.on_state_update``), and the original answers by calling
``lane.distance_with_heading`` (a few small numpy calls) on *every* lane of the network. The
roundabout has 32 lanes and 15 simulation steps per decision, so at the ``cpu`` preset this search
alone took half of a roundabout step.

:func:`get_closest_lane_index` computes the same distance for all lanes at once, from each lane
class's geometry packed in one array (one C pass, ``closest_lane.c``; numpy arrays where no C
compiler is found), with a bound on its rounding error, and uses it only to *prune*: a lane whose
distance, less its bound, exceeds the smallest distance plus its bound cannot be the closest.
Whatever survives is decided by the original ``lane.distance_with_heading`` calls and
``np.argmin``'s rule (the first smallest, in the network's order), so ties and the answer are the
original's whatever rounding the C library or numpy's vector functions use on the machine; usually
one lane survives and needs no exact call. A lane the pass cannot bound is always decided the original
way: a circular lane whose angle lies near the ``wrap_to_pi`` seam (where its longitudinal
coordinate jumps by a full turn) or whose centre is the position itself, any lane class other
than highway-env's ``StraightLane``, ``SineLane`` and ``CircularLane`` (subclasses included), and
any non-finite value. A position that is not a finite 2-vector, or a heading that is not a finite
number, goes to the original.

The packed geometry is built once per network and rebuilt when its lanes change (the identity of every
lane, in order, is compared on each call); a lane's geometry is assumed not to be edited in place
after it was added, as highway-env's own code never does.

:func:`install` patches ``highway_env.road.road.RoadNetwork`` (``spikeprof.sim.envs.make_env``
calls it); ``SPIKEPROF_FAST_SIM=0`` leaves highway-env untouched.
"""

from __future__ import annotations

import ctypes
import math
from typing import Any

import numpy as np

from spikeprof import cbuild
from spikeprof.sim.patching import Patch

__all__ = ["PATCH", "LaneTable", "get_closest_lane_index", "install", "installed", "uninstall"]

# Relative bound on |array formula - highway-env's scalar calls| for one lane's distance: both are
# within a few ulps (2**-52 ~ 2.2e-16) per operation of the exact value, and the bound scales with
# the magnitudes involved; far above rounding, far below any distance that decides a lane.
_REL_TOL = 1e-9
# A circular lane within this angle (rad) of the wrap_to_pi seam, or this close (m, relative to its
# radius) to its centre, is decided by the exact calls.
_SEAM = 1e-6
_PI, _TWO_PI = np.pi, 2 * np.pi


def _wrap(x: np.ndarray) -> np.ndarray:
    """highway-env's ``wrap_to_pi`` on an array."""
    return ((x + _PI) % _TWO_PI) - _PI


# The packed geometry, one row of PARAMS doubles per lane (closest_lane.c reads the same layout):
# kind 0 (StraightLane / SineLane): start x, y, direction 0, 1, lateral direction 0, 1, length, heading,
#   amplitude, pulsation, phase (0 for a StraightLane), scale;
# kind 1 (CircularLane): centre x, y, radius, start phase, direction, length, scale;
# kind 2: any other lane (always decided exactly).
PARAMS = 13
STRAIGHT, CIRCULAR, OTHER = 0, 1, 2


class LaneTable:
    """A network's lanes in the order the original search visits them and their geometry, packed.

    ``keys[i]`` is lane ``i``'s index ``(from, to, id)``, ``packed[i]`` its row (see ``PARAMS``);
    ``scale`` bounds the magnitudes its distance is computed from (m, rad), for the error bound."""

    def __init__(self, network: Any):
        from highway_env.road.lane import CircularLane, SineLane, StraightLane

        self.keys: list[tuple[Any, Any, int]] = []
        self.lanes: list[Any] = []
        for _from, to_dict in network.graph.items():
            for _to, lanes in to_dict.items():
                for _id, lane in enumerate(lanes):
                    self.keys.append((_from, _to, _id))
                    self.lanes.append(lane)
        self.signature = tuple(map(id, self.lanes))
        self.size = len(self.lanes)
        rows = []
        for lane in self.lanes:
            row = [float(OTHER)] + [0.0] * (PARAMS - 1)
            if type(lane) in (StraightLane, SineLane):
                sine = type(lane) is SineLane
                row[:12] = [float(STRAIGHT), *(float(v) for v in (*lane.start[:2], *lane.direction[:2],
                                                               *lane.direction_lateral[:2], lane.length,
                                                               lane.heading)),
                            *((float(lane.amplitude), float(lane.pulsation), float(lane.phase)) if sine
                              else (0.0, 0.0, 0.0))]
                row[12] = 1.0 + abs(row[1]) + abs(row[2]) + abs(row[7]) + abs(row[8]) + abs(row[9]) * (
                    1.0 + abs(row[10])) + abs(row[11])
            elif type(lane) is CircularLane:
                geometry = (*lane.center[:2], lane.radius, lane.start_phase, lane.direction, lane.length)
                row[:7] = [float(CIRCULAR), *(float(v) for v in geometry)]
                row[12] = (1.0 + abs(row[1]) + abs(row[2]) + abs(row[3]) * (1.0 + _TWO_PI) + abs(row[6])
                           + abs(row[4]))
            rows.append(row)
        self.packed = np.ascontiguousarray(np.array(rows, dtype=np.float64).reshape(self.size, PARAMS))
        self.finite = bool(np.isfinite(self.packed).all())
        self.kind = self.packed[:, 0].astype(np.intp)
        self.scratch = np.empty(2 * self.size, dtype=np.float64)
        self.survivors = np.empty(self.size, dtype=ctypes.c_long)  # closest_lane.c writes C longs

    def approximate(self, x: float, y: float, heading: float | None) -> tuple[np.ndarray, np.ndarray]:
        """Every lane's ``distance_with_heading`` (m + rad) up to rounding and its error bound, in
        numpy (the path without a C compiler); NaN where only the exact call can tell."""
        approx = np.full(self.size, np.nan)
        tol = np.zeros(self.size)
        extent = 1.0 + abs(x) + abs(y) + (abs(heading) if heading is not None else 0.0)
        with np.errstate(all="ignore"):
            rows = self.kind == STRAIGHT
            if rows.any():
                p = self.packed[rows].T
                dx, dy = x - p[1], y - p[2]
                lon = dx * p[3] + dy * p[4]
                arg = p[10] * lon + p[11]
                lat = dx * p[5] + dy * p[6] - p[9] * np.sin(arg)
                dist = np.abs(lat) + np.maximum(lon - p[7], 0.0) + np.maximum(-lon, 0.0)
                if heading is not None:
                    dist = dist + np.abs(_wrap(heading - (p[8] + np.arctan(p[9] * p[10] * np.cos(arg)))))
                scale = p[12] + extent
                approx[rows] = dist
                tol[rows] = _REL_TOL * scale * (1.0 + np.abs(p[10]) * scale)
            rows = self.kind == CIRCULAR
            if rows.any():
                p = self.packed[rows].T
                dx, dy = x - p[1], y - p[2]
                angle = _wrap(np.arctan2(dy, dx) - p[4])
                r = np.hypot(dx, dy)
                lon = p[5] * angle * p[3]
                dist = np.abs(p[5] * (p[3] - r)) + np.maximum(lon - p[6], 0.0) + np.maximum(-lon, 0.0)
                if heading is not None:
                    dist = dist + np.abs(_wrap(heading - (p[4] + angle + p[5] * (_PI / 2))))
                seam = (np.abs(angle) > _PI - _SEAM) | (r < _SEAM * (1.0 + np.abs(p[3])))
                dist[seam] = np.nan
                approx[rows] = dist
                tol[rows] = _REL_TOL * (p[12] + extent)
        approx[~np.isfinite(approx) | ~np.isfinite(tol)] = np.nan
        return approx, tol

    def candidates(self, x: float, y: float, heading: float | None) -> np.ndarray:
        """The lanes that may be the closest, in lane order: every lane whose distance may be at most
        the lowest upper bound, and every lane only the exact call can tell."""
        lib = _native()
        if lib is not None:
            count = lib.closest_lane_prune(self.size, self.packed.ctypes.data, x, y, heading is not None,
                                           0.0 if heading is None else heading, _REL_TOL, _SEAM,
                                           self.scratch.ctypes.data, self.survivors.ctypes.data)
            return self.survivors[:count]
        approx, tol = self.approximate(x, y, heading)
        exact_only = np.isnan(approx)
        if exact_only.all():
            return np.arange(self.size)
        # Lane i's exact distance lies in [approx_i - tol_i, approx_i + tol_i]: a lane whose lower end
        # is above the lowest upper end is strictly farther than another lane, so not the answer.
        upper = float(np.min((approx + tol)[~exact_only]))
        return np.flatnonzero(exact_only | (approx - tol <= upper))


_SOURCE = cbuild.source(__package__, "closest_lane.c")
_LIB: Any = None


def _declare(lib: ctypes.CDLL) -> None:
    p, d = ctypes.c_void_p, ctypes.c_double
    lib.closest_lane_prune.argtypes = [ctypes.c_long, p, d, d, ctypes.c_int, d, d, d, p, p]
    lib.closest_lane_prune.restype = ctypes.c_long


def _native() -> Any:
    """The compiled pruning pass (``spikeprof.cbuild``), or None: no compiler, a failed build, or
    ``SPIKEPROF_NATIVE=0`` (then numpy's)."""
    global _LIB
    if _LIB is None:
        _LIB = cbuild.load("closest_lane", _SOURCE, _declare) or False
    return _LIB or None


def _table(network: Any) -> LaneTable:
    """The network's :class:`LaneTable`, rebuilt when its lanes are not the ones it was built from."""
    table = network.__dict__.get("_spikeprof_lane_table")
    lanes = [lane for to_dict in network.graph.values() for lanes in to_dict.values() for lane in lanes]
    if table is None or table.signature != tuple(map(id, lanes)):
        table = LaneTable(network)
        network.__dict__["_spikeprof_lane_table"] = table
    return table


def _highway_env_answer(network: Any, position: Any, heading: float | None) -> Any:
    """highway-env's own answer (the cases this module leaves to it)."""
    search = PATCH.original("get_closest_lane_index") or type(network).get_closest_lane_index
    return search(network, position, heading)


def get_closest_lane_index(network: Any, position: Any, heading: float | None = None) -> Any:
    """The index ``(from, to, id)`` of the lane closest to ``position`` [m] (weighted with the heading
    difference [rad] when ``heading`` is given): the same value highway-env's
    ``RoadNetwork.get_closest_lane_index`` returns."""
    try:
        x, y = (float(v) for v in np.asarray(position, dtype=np.float64).reshape(2))
        h = None if heading is None else float(heading)
    except (TypeError, ValueError):
        return _highway_env_answer(network, position, heading)
    if not (math.isfinite(x) and math.isfinite(y) and (h is None or math.isfinite(h))):
        return _highway_env_answer(network, position, heading)
    table = _table(network)
    if table.size == 0 or not table.finite:
        return _highway_env_answer(network, position, heading)
    survivors = table.candidates(x, y, h)
    if survivors.size == 1:
        return table.keys[int(survivors[0])]
    exact = [table.lanes[i].distance_with_heading(position, heading) for i in survivors]
    if any(math.isnan(d) for d in exact):
        return _highway_env_answer(network, position, heading)
    return table.keys[int(survivors[int(np.argmin(exact))])]


def _replacements():
    from highway_env.road.road import RoadNetwork

    return [(RoadNetwork, "get_closest_lane_index", get_closest_lane_index)]


#: ``RoadNetwork.get_closest_lane_index`` made the fast search; ``spikeprof.sim.envs.make_env``
#: installs it.
PATCH = Patch(_replacements)
install, uninstall, installed = PATCH.install, PATCH.uninstall, PATCH.installed
