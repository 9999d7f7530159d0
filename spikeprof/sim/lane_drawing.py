"""highway-env's lane markings drawn without the stripes that fall outside the picture: the same pixels.

Each BEV frame, highway-env's ``LaneGraphics.draw_stripes`` walks every lane of the network and,
for ~60 stripes per lane side around the camera, computes both ends with ``lane.position`` and
``surface.vec2pix`` and calls ``pygame.draw.line``, whether or not the stripe is on screen. At the
``cpu`` preset (64 x 64 px at 1 px/m) nearly all of them are off screen in the roundabout (32 lanes),
and this drawing was a third of a roundabout step.

:func:`draw_stripes` keeps the original's selection (the same ``np.clip`` of the stripe ends and the
same length test) and then computes every stripe's two ends for the whole lane at once, as numpy
arrays of the lane class's own formula, to *cull*: a stripe whose two ends, widened by the line's
width and a rounding margin of several pixels, lie on one outer side of the surface draws no pixel
(pygame clips every line to the surface), so it is skipped. Every other stripe is drawn by the
original calls, in the original order, so the picture is the original's. Covered: highway-env's
``StraightLane``, ``SineLane`` and ``CircularLane`` (the classes themselves); any other lane, and a
surface without a numeric ``origin`` / ``scaling``, draws every stripe as the original does.

:func:`install` patches ``highway_env.road.graphics.LaneGraphics`` (``spikeprof.sim.envs.make_env``
calls it); ``SPIKEPROF_FAST_SIM=0`` leaves highway-env untouched.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from spikeprof.sim.patching import Patch

__all__ = ["PATCH", "display", "draw_stripes", "install", "installed", "off_screen", "uninstall", "visible"]

# Pixels around the surface a culled stripe must clear, beyond its line width: pix() truncates
# toward zero (-0.9 px lands on pixel 0), and the arrays' ends differ from lane.position's by
# rounding only (far below a pixel).
_MARGIN_PX = 4
# Stripes a lane side must draw before they are culled one by one.
_CULL_FROM = 6



def _ends(lane: Any, longitudinal: np.ndarray, lateral: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """World x, y [m] of ``lane.position(longitudinal, lateral)`` for arrays, or None for a lane class
    whose formula is not known here."""
    from highway_env.road.lane import CircularLane, SineLane, StraightLane

    kind = type(lane)
    if kind is StraightLane or kind is SineLane:
        if kind is SineLane:
            lateral = lateral + lane.amplitude * np.sin(lane.pulsation * longitudinal + lane.phase)
        x = lane.start[0] + longitudinal * lane.direction[0] + lateral * lane.direction_lateral[0]
        y = lane.start[1] + longitudinal * lane.direction[1] + lateral * lane.direction_lateral[1]
        return x, y
    if kind is CircularLane:
        phi = lane.direction * longitudinal / lane.radius + lane.start_phase
        radius = lane.radius - lateral * lane.direction
        return lane.center[0] + radius * np.cos(phi), lane.center[1] + radius * np.sin(phi)
    return None


def _view(surface: Any) -> tuple[float, float, float, int, int] | None:
    """``surface``'s world origin x, y [m], scaling [px/m], width and height [px]; None for a surface
    without them (then everything is drawn)."""
    try:
        return (float(surface.origin[0]), float(surface.origin[1]), float(surface.scaling),
                surface.get_width(), surface.get_height())
    except (AttributeError, TypeError, ValueError, IndexError):
        return None


def visible(lane: Any, surface: Any, starts: np.ndarray, ends: np.ndarray, lats: np.ndarray,
            width_px: int) -> np.ndarray | None:
    """Per stripe, False where the segment from ``(starts, lats)`` to ``(ends, lats)`` surely leaves
    every pixel of ``surface`` untouched; None when it cannot tell (draw them all)."""
    view = _view(surface)
    if view is None or lats.shape != starts.shape:
        return None
    a, b = _ends(lane, starts, lats), _ends(lane, ends, lats)
    if a is None or b is None:
        return None
    origin_x, origin_y, scaling, width, height = view
    with np.errstate(all="ignore"):
        x1, y1 = (a[0] - origin_x) * scaling, (a[1] - origin_y) * scaling
        x2, y2 = (b[0] - origin_x) * scaling, (b[1] - origin_y) * scaling
        pad = width_px + _MARGIN_PX
        off = ((np.maximum(x1, x2) < -pad) | (np.minimum(x1, x2) > width - 1 + pad)
               | (np.maximum(y1, y2) < -pad) | (np.minimum(y1, y2) > height - 1 + pad))
        finite = np.isfinite(x1) & np.isfinite(y1) & np.isfinite(x2) & np.isfinite(y2)
    return ~(off & finite)


def _lane_box(lane: Any) -> tuple[float, float, float, float] | None:
    """World box ``(x_min, y_min, x_max, y_max)`` [m] holding every point the lane's markings can be
    drawn at (longitudinal 0..length, lateral within its width, sine swing included), or None."""
    from highway_env.road.lane import CircularLane, SineLane, StraightLane

    kind = type(lane)
    if kind is StraightLane or kind is SineLane:
        reach = abs(float(lane.width)) / 2 + (abs(float(lane.amplitude)) if kind is SineLane else 0.0)
        xs = (float(lane.start[0]), float(lane.end[0]))
        ys = (float(lane.start[1]), float(lane.end[1]))
        return min(xs) - reach, min(ys) - reach, max(xs) + reach, max(ys) + reach
    if kind is CircularLane:
        return _arc_box(lane)
    return None


def _arc_box(lane: Any) -> tuple[float, float, float, float] | None:
    """The box of a circular lane's ring sector: phases start..end, radii radius -+ width / 2."""
    x, y = float(lane.center[0]), float(lane.center[1])
    radius, half = float(lane.radius), abs(float(lane.width)) / 2
    if not radius > half:
        return None
    inner, outer = radius - half, radius + half
    a, b = sorted((float(lane.start_phase), float(lane.end_phase)))
    if not (math.isfinite(a) and math.isfinite(b)):
        return None
    if b - a >= 2 * math.pi - 1e-9:
        return x - outer, y - outer, x + outer, y + outer
    cosines, sines = [math.cos(a), math.cos(b)], [math.sin(a), math.sin(b)]
    for k in range(math.ceil(a / (math.pi / 2)), math.floor(b / (math.pi / 2)) + 1):
        angle = k * math.pi / 2  # an axis direction inside the arc: an extreme of cos or sin
        cosines.append(math.cos(angle))
        sines.append(math.sin(angle))
    c_lo, c_hi, s_lo, s_hi = min(cosines), max(cosines), min(sines), max(sines)
    slack = 1e-9 * (1.0 + outer)  # the trigonometry's rounding
    return (x + min(inner * c_lo, outer * c_lo) - slack, y + min(inner * s_lo, outer * s_lo) - slack,
            x + max(inner * c_hi, outer * c_hi) + slack, y + max(inner * s_hi, outer * s_hi) + slack)


def off_screen(lane: Any, surface: Any, width_px: int) -> bool:
    """True when no marking of ``lane`` can touch a pixel of ``surface`` (its box, widened by the
    line width ``width_px`` and the rounding margin, lies outside the surface's view)."""
    view, box = _view(surface), _lane_box(lane)
    if view is None or box is None or not view[2] > 0:
        return False
    origin_x, origin_y, scaling, width, height = view
    pad = (width_px + _MARGIN_PX) / scaling
    x_min, y_min, x_max, y_max = box
    view_x_max, view_y_max = origin_x + width / scaling, origin_y + height / scaling
    return bool(x_max < origin_x - pad or x_min > view_x_max + pad
                or y_max < origin_y - pad or y_min > view_y_max + pad)


def display(cls: Any, lane: Any, surface: Any) -> None:
    """``LaneGraphics.display``: nothing for a lane surely off the picture, else the original."""
    if off_screen(lane, surface, max(surface.pix(cls.STRIPE_WIDTH), 1)):
        return
    original = PATCH.original("display") or _lane_graphics().__dict__["display"]
    original.__func__(cls, lane, surface)


def draw_stripes(cls: Any, lane: Any, surface: Any, starts: Any, ends: Any, lats: Any) -> None:
    """``LaneGraphics.draw_stripes``: the same stripes drawn by the same calls, the off-screen ones
    skipped (see the module doc)."""
    import pygame

    starts = np.clip(starts, 0, lane.length)
    ends = np.clip(ends, 0, lane.length)
    width_px = max(surface.pix(cls.STRIPE_WIDTH), 1)
    drawn = np.abs(starts - ends) > 0.5 * cls.STRIPE_LENGTH
    # Culling costs about as much as drawing a few stripes: worth it on long lanes only.
    if np.count_nonzero(drawn) > _CULL_FROM:
        shown = visible(lane, surface, starts, ends, np.asarray(lats, dtype=np.float64), width_px)
        if shown is not None:
            drawn &= shown
    for k in np.flatnonzero(drawn):
        pygame.draw.line(
            surface,
            surface.WHITE,
            (surface.vec2pix(lane.position(starts[k], lats[k]))),
            (surface.vec2pix(lane.position(ends[k], lats[k]))),
            width_px,
        )


def _lane_graphics() -> type:
    from highway_env.road.graphics import LaneGraphics

    return LaneGraphics


def _replacements():
    graphics = _lane_graphics()
    return [(graphics, name, classmethod(function))
            for name, function in (("display", display), ("draw_stripes", draw_stripes))]


#: ``LaneGraphics.display`` / ``draw_stripes`` made the culling ones; ``spikeprof.sim.envs.make_env``
#: installs it.
PATCH = Patch(_replacements)
install, uninstall, installed = PATCH.install, PATCH.uninstall, PATCH.installed
