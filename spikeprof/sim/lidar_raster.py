"""LiDAR scan -> RGB pseudo-image (Appendix B of the paper), fully vectorised numpy.

Input is highway-env's ``LidarObservation`` array, shape ``(N, 2)``: per ray ``[distance,
radial velocity]``; with ``normalize=True`` (the default, used here) *both* columns are divided
by the maximum range, and an empty ray reads ``[1, 1]``. Ray ``i`` points at azimuth
``phi_i = 2 pi i / N`` in the world frame (0 along world +x, growing toward world +y), and its
velocity is the obstacle's velocity relative to the ego, projected on the ray direction.

Algorithm, for every ray with a hit (distance < 1):
  points at d_k = r_i * R + k * step, k = 0, 1, ... while d_k <= R   (R = maximum range)
  at (x, y) = d_k (cos phi_i, sin phi_i), valued z = 0.98**k * (v_i + v_ego)   [m/s]
Then the ego footprint (L x W rectangle rotated by the heading) is set to v_ego, the grid is
divided by v_max and mapped through viridis to uint8 RGB.

Frame convention (the same as highway-env's BEV rendering, so both images overlay):
  * the grid is world-aligned and centred on the ego: the ego centre is the image centre;
  * column index grows with world +x, row index grows with world +y; cell (row, col) covers
    x in [(col - C/2) * voxel, (col + 1 - C/2) * voxel), likewise y with row (C = crop size);
  * highway-env's world +y is *down* on its screen, so with the image shown the usual way
    (row 0 at the top) world +x is to the right, and a vehicle with heading 0 (driving along
    the highway) faces right and has its left side (the LANE_LEFT side, smaller lane index)
    toward the top of the image. Heading theta turns from +x toward +y, i.e. clockwise on screen.

Several points in one voxel: the voxel keeps the **maximum** value. A sum would make voxels
near the ego bright only because many of the 800 rays converge there, and "last write wins"
would depend on ray order; the max is order-independent and keeps the strongest (least decayed)
evidence. Empty voxels are 0 (which viridis maps to dark purple, not black).
If ``integer_grid`` is set the grid values are truncated toward zero to whole m/s before
normalising, as the authors' code does (their grid array is an integer array).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from spikeprof import cbuild
from spikeprof.errors import check_positive

DECAY = 0.98  # per sampled point along a ray (Appendix B)


@dataclass(frozen=True)
class LidarGeometry:
    """Rasterisation geometry. Lengths in metres, speeds in m/s."""

    max_range: float = 60.0
    voxel: float = 0.5
    crop: int = 150  # cells per side of the square output
    sample_step: float = 0.5  # m between points sampled along a ray
    v_max: float = 30.0  # normalisation scale s
    ego_length: float = 5.0
    ego_width: float = 2.0
    integer_grid: bool = True

    def __post_init__(self) -> None:
        for name in ("max_range", "voxel", "crop", "sample_step", "v_max", "ego_length", "ego_width"):
            check_positive(name, getattr(self, name))

    @property
    def max_samples(self) -> int:
        """Most points one ray can contribute (a hit at distance 0)."""
        return int(np.floor(self.max_range / self.sample_step + 1e-9)) + 1

    @property
    def samples_in_crop(self) -> int:
        """Samples per ray worth computing: none beyond the crop's corner can land in the image."""
        corner = self.crop / 2 * self.voxel * np.sqrt(2.0)
        return min(self.max_samples, int(np.ceil(corner / self.sample_step)) + 1)


@lru_cache(maxsize=1)
def viridis_lut() -> np.ndarray:
    """(3, 256) uint8 lookup table equal to ``(viridis(x)[..., :3] * 255).astype(uint8)``."""
    import matplotlib

    rgba = matplotlib.colormaps["viridis"](np.arange(256))
    return np.ascontiguousarray((rgba[:, :3] * 255).astype(np.uint8).T)


def colormap_index(normalised: np.ndarray) -> np.ndarray:
    """Index into the 256-entry colormap exactly as matplotlib picks it (values clipped to [0, 1])."""
    return np.clip(np.floor(normalised * 256.0), 0, 255).astype(np.intp)


def ego_footprint_cells(geometry: LidarGeometry, heading: float) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the cells whose centres lie in the ego rectangle rotated by ``heading``.

    A cell centre (x, y) relative to the ego is inside when, rotated into the ego frame
    (Appendix B), ``|x'| <= L/2`` and ``|y'| <= W/2``; a 1e-9 m tolerance keeps exact-boundary
    cells in at every heading despite rounding in cos/sin. Only a window around the centre that
    can hold the rectangle is tested.
    """
    reach = np.hypot(geometry.ego_length, geometry.ego_width) / 2
    half_window = int(np.ceil(reach / geometry.voxel)) + 1
    centre = geometry.crop // 2
    index = np.arange(max(centre - half_window, 0), min(centre + half_window + 1, geometry.crop))
    centres = (index + 0.5 - geometry.crop / 2) * geometry.voxel
    x = centres[np.newaxis, :]  # columns: world x
    y = centres[:, np.newaxis]  # rows: world y
    cos_h, sin_h = np.cos(heading), np.sin(heading)
    along = cos_h * x + sin_h * y
    across = -sin_h * x + cos_h * y
    tol = 1e-9
    inside = (np.abs(along) <= geometry.ego_length / 2 + tol) & (
        np.abs(across) <= geometry.ego_width / 2 + tol
    )
    rows, cols = np.nonzero(inside)
    return index[rows], index[cols]


def _cell_index(d: np.ndarray, direction: np.ndarray, geometry: LidarGeometry) -> np.ndarray:
    """floor(d * direction / voxel + crop / 2) as intp, computed in place on one temporary."""
    index = d * direction
    index /= geometry.voxel
    index += geometry.crop / 2
    np.floor(index, out=index)
    return index.astype(np.intp)


def lidar_grid(scan: np.ndarray, ego_speed: float, heading: float, geometry: LidarGeometry) -> np.ndarray:
    """Velocity-weighted BEV grid G(x, y) in m/s, float64 (crop, crop); see the module docstring.

    ``scan``: (N, 2) normalised LiDAR array; ``ego_speed`` in m/s (forward speed, signed);
    ``heading`` in radians (world frame, 0 = +x, toward +y).
    """
    scan = np.asarray(scan, dtype=np.float64)
    n_rays = scan.shape[0]
    grid = np.zeros((geometry.crop, geometry.crop), dtype=np.float64)

    hit = scan[:, 0] < 1.0
    if hit.any():
        rays = np.flatnonzero(hit)
        distance = scan[rays, 0] * geometry.max_range  # m
        value = scan[rays, 1] * geometry.max_range + ego_speed  # v_i + v_ego, m/s
        # Same expression as highway-env's index_to_direction: rays along an axis (e.g. 3 pi / 2)
        # have a cos/sin of +-1e-16 whose sign, and so the cell, depends on the last bit.
        angle = rays * (2.0 * np.pi / n_rays)
        k = np.arange(geometry.samples_in_crop)
        decay = DECAY**k
        lib = _native()
        if lib is not None:
            _rasterise_native(lib, grid, distance, value, np.cos(angle), np.sin(angle), decay, geometry)
        else:
            _rasterise(grid, distance, value, np.cos(angle), np.sin(angle), k, decay, geometry)

    grid[ego_footprint_cells(geometry, float(heading))] = ego_speed
    if geometry.integer_grid:
        np.trunc(grid, out=grid)
    return grid


def _rasterise(grid, distance, value, cos, sin, k, decay, geometry: LidarGeometry) -> None:
    """The hit rays' sample points into ``grid`` (each cell keeps the maximum), vectorised numpy."""
    d = distance[:, np.newaxis] + k[np.newaxis, :] * geometry.sample_step  # (hits, K), m
    z = decay[np.newaxis, :] * value[:, np.newaxis]
    col = _cell_index(d, cos[:, np.newaxis], geometry)
    row = _cell_index(d, sin[:, np.newaxis], geometry)
    crop = np.uintp(geometry.crop)
    # Viewed as unsigned, negative indices become huge: one comparison per axis checks both ends.
    keep = (col.view(np.uintp) < crop) & (row.view(np.uintp) < crop) & (d <= geometry.max_range + 1e-9)
    # Points outside the crop go to one spare cell past the end (cheaper than boolean indexing).
    cells = geometry.crop * geometry.crop
    flat = np.where(keep, row * geometry.crop + col, cells)
    buffer = np.zeros(cells + 1, dtype=np.float64)
    np.maximum.at(buffer, flat.ravel(), z.ravel())
    grid[:] = buffer[:cells].reshape(grid.shape)


# The same points in C: per point the same float64 operations in the same order (no contraction into
# fused multiply-adds), so the same cells and values, without the Python loop.
_SOURCE = cbuild.source(__package__, "lidar_raster.c")
_LIB: object = None
# Portable (no -march=native): the raster's double arithmetic in the order written.
_FLAGS = ("-O2", "-ffp-contract=off", "-shared", "-fPIC")


def _declare(lib: ctypes.CDLL) -> None:
    p, d = ctypes.c_void_p, ctypes.c_double
    lib.lidar_raster.argtypes = [ctypes.c_long, ctypes.c_int, p, p, p, p, p, d, d, ctypes.c_int, d, p]
    lib.lidar_raster.restype = None


def _native():
    """The compiled ``lidar_raster`` (``spikeprof.cbuild``: built on first use, cached), or None: no
    compiler, a failed build, or ``SPIKEPROF_NATIVE=0``."""
    global _LIB
    if _LIB is None:
        _LIB = cbuild.load("lidar", _SOURCE, _declare, flags=_FLAGS) or False
    return _LIB or None


def _rasterise_native(lib, grid, distance, value, cos, sin, decay, geometry: LidarGeometry) -> None:
    arrays = [np.ascontiguousarray(a, dtype=np.float64) for a in (distance, value, cos, sin, decay)]
    lib.lidar_raster(len(distance), len(decay), *(a.ctypes.data for a in arrays), geometry.sample_step,
                     geometry.voxel, geometry.crop, geometry.max_range + 1e-9, grid.ctypes.data)


def grid_to_rgb(grid: np.ndarray, v_max: float) -> np.ndarray:
    """Map a grid in m/s to uint8 RGB (3, H, W): viridis(grid / v_max), clipped to [0, 1]."""
    return np.take(viridis_lut(), colormap_index(grid / v_max), axis=1)  # = lut[:, index], one gather


def lidar_image(scan: np.ndarray, ego_speed: float, heading: float, geometry: LidarGeometry) -> np.ndarray:
    """The LiDAR pseudo-image of Appendix B: uint8 RGB (3, crop, crop)."""
    return grid_to_rgb(lidar_grid(scan, ego_speed, heading, geometry), geometry.v_max)
