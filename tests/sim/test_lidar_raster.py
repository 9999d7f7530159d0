"""Geometry of the Appendix B LiDAR rasteriser on hand-made scans."""

from __future__ import annotations

import math

import matplotlib
import numpy as np
import pytest

from spikeprof.errors import SpikeprofError
from spikeprof.sim import lidar_raster
from spikeprof.sim.lidar_raster import (
    LidarGeometry,
    ego_footprint_cells,
    grid_to_rgb,
    lidar_grid,
    lidar_image,
)

PAPER = LidarGeometry(max_range=60.0, voxel=0.5, crop=150, sample_step=0.5, v_max=30.0)
CPU = LidarGeometry(max_range=60.0, voxel=1.0, crop=75, sample_step=0.5, v_max=30.0)
# Small float geometry: 1 m voxels and 1 m steps, 30 x 30 cells, the ego centre at the corner
# shared by cells 14 and 15; 10 m range.
SMALL = LidarGeometry(max_range=10.0, voxel=1.0, crop=30, sample_step=1.0, v_max=30.0, integer_grid=False)


def empty_scan(n_rays: int) -> np.ndarray:
    return np.ones((n_rays, 2))


def single_hit(n_rays: int, ray: int, distance: float, velocity: float, max_range: float) -> np.ndarray:
    scan = empty_scan(n_rays)
    scan[ray] = [distance / max_range, velocity / max_range]  # highway-env normalises both columns
    return scan


def nonzero_cells(grid: np.ndarray) -> set[tuple[int, int]]:
    return {(int(r), int(c)) for r, c in zip(*np.nonzero(grid), strict=True)}


def test_hit_along_plus_x_fills_one_row_to_the_right_from_hit_to_max_range():
    # ego_speed 0 keeps the ego footprint at the background value 0, isolating the ray.
    grid = lidar_grid(single_hit(4, 0, 3.0, 6.0, SMALL.max_range), 0.0, 0.0, SMALL)
    assert nonzero_cells(grid) == {(15, col) for col in range(18, 26)}  # x = 3..10 m -> cols 18..25


def test_hit_along_plus_y_fills_one_column_downward():
    grid = lidar_grid(single_hit(4, 1, 3.0, 6.0, SMALL.max_range), 0.0, 0.0, SMALL)
    assert nonzero_cells(grid) == {(row, 15) for row in range(18, 26)}  # +y is increasing row


def test_hit_at_135_degrees_lands_on_the_up_left_diagonal():
    # Ray 3 of 8 points at 135 deg: world (-x, +y), i.e. image left and down.
    distance = 4.3
    grid = lidar_grid(single_hit(8, 3, distance, 6.0, SMALL.max_range), 0.0, 0.0, SMALL)
    expected = set()
    for k in range(int(SMALL.max_range - distance) + 1):
        offset = (distance + k) / math.sqrt(2)
        expected.add((math.floor(offset + 15), math.floor(-offset + 15)))
    assert nonzero_cells(grid) == expected
    assert (18, 11) in expected  # first point: (-3.04, +3.04) m -> row 18, col 11


def test_values_decay_by_0_98_per_sample_from_the_hit():
    grid = lidar_grid(single_hit(4, 0, 3.0, 6.0, SMALL.max_range), 2.0, 0.0, SMALL)
    values = grid[15, 18:26]
    np.testing.assert_allclose(values, (6.0 + 2.0) * 0.98 ** np.arange(8), rtol=1e-12)
    assert np.all(np.diff(values) < 0)


def test_two_samples_in_one_voxel_keep_the_larger_value():
    geometry = LidarGeometry(
        max_range=10.0, voxel=1.0, crop=30, sample_step=0.5, v_max=30.0, integer_grid=False
    )
    grid = lidar_grid(single_hit(4, 0, 3.0, 6.0, geometry.max_range), 0.0, 0.0, geometry)
    # d = 3.0 (k=0) and 3.5 (k=1) share col 18: the max, 6.0, not 6 * 0.98 nor their sum.
    assert grid[15, 18] == pytest.approx(6.0)
    assert grid[15, 19] == pytest.approx(6.0 * 0.98**2)


def test_integer_grid_truncates_values():
    geometry = LidarGeometry(
        max_range=10.0, voxel=1.0, crop=30, sample_step=1.0, v_max=30.0, integer_grid=True
    )
    grid = lidar_grid(single_hit(4, 0, 3.0, 6.0, geometry.max_range), 0.0, 0.0, geometry)
    assert grid[15, 18] == 6.0 and grid[15, 19] == 5.0  # 5.88 -> 5


def test_empty_rays_leave_only_the_ego_footprint():
    grid = lidar_grid(empty_scan(800), 25.0, 0.0, PAPER)
    rows, cols = ego_footprint_cells(PAPER, 0.0)
    assert nonzero_cells(grid) == set(zip(rows.tolist(), cols.tolist(), strict=True))
    assert np.all(grid[rows, cols] == 25.0)
    image = lidar_image(empty_scan(800), 25.0, 0.0, PAPER)
    background = image[:, 0, 0]
    outside = np.ones(grid.shape, dtype=bool)
    outside[rows, cols] = False
    assert np.all(image[:, outside] == background[:, None])
    assert not np.array_equal(image[:, rows[0], cols[0]], background)


@pytest.mark.parametrize(
    "heading, long_axis", [(0.0, "cols"), (math.pi / 2, "rows"), (-math.pi / 2, "rows"), (math.pi, "cols")]
)
def test_ego_footprint_is_5_by_2_m_along_the_heading(heading, long_axis):
    rows, cols = ego_footprint_cells(PAPER, heading)
    assert len(rows) == 40  # 10 x 4 cells of 0.5 m = 5 m x 2 m
    row_span = rows.max() - rows.min() + 1
    col_span = cols.max() - cols.min() + 1
    assert (row_span, col_span) == ((4, 10) if long_axis == "cols" else (10, 4))
    # Centred on the ego: the image centre lies between cells 74 and 75.
    assert rows.min() + rows.max() == 149 and cols.min() + cols.max() == 149


def test_ego_footprint_on_the_1m_grid_is_5_by_3_cells_centred_on_a_cell():
    rows, cols = ego_footprint_cells(CPU, 0.0)
    assert (rows.max() - rows.min() + 1, cols.max() - cols.min() + 1) == (3, 5)
    rows, cols = ego_footprint_cells(CPU, math.pi / 2)
    assert (rows.max() - rows.min() + 1, cols.max() - cols.min() + 1) == (5, 3)
    assert set(rows.tolist()) == {35, 36, 37, 38, 39}


def test_ego_footprint_at_45_degrees_lies_on_the_down_right_diagonal():
    rows, cols = ego_footprint_cells(PAPER, math.pi / 4)
    x = (cols + 0.5 - 75) * 0.5
    y = (rows + 0.5 - 75) * 0.5
    assert abs(len(rows) - 40) <= 6  # area 10 m^2 up to boundary cells
    assert np.all(np.abs(x - y) <= math.sqrt(2) + 1e-9)  # |across| <= W/2 at 45 deg
    # Reaches ~1.77 m along both +x and +y (toward world +x +y, i.e. right and down on screen).
    assert x.max() > 1.5 and y.max() > 1.5 and x.min() < -1.5 and y.min() < -1.5
    assert np.all(np.abs(x + y) <= 2.5 * math.sqrt(2) + 1e-9)  # |along| <= L/2


def test_colormap_equals_matplotlib_viridis():
    rng = np.random.default_rng(1)
    grid = rng.uniform(-5.0, 35.0, size=(20, 20))
    expected = (matplotlib.colormaps["viridis"](grid / 30.0)[..., :3] * 255).astype(np.uint8)
    np.testing.assert_array_equal(grid_to_rgb(grid, 30.0), expected.transpose(2, 0, 1))


@pytest.fixture(params=["native", "numpy"])
def raster_path(request, monkeypatch):
    """Run a test on the C rasteriser (skipped without a compiler) and on the numpy one."""
    if request.param == "numpy":
        monkeypatch.setattr(lidar_raster, "_LIB", False)
    elif lidar_raster._native() is None:
        pytest.skip("no C compiler")
    return request.param


def test_bad_geometry_is_refused():
    with pytest.raises(SpikeprofError, match="voxel must be positive"):
        LidarGeometry(voxel=0.0)


def loop_reference(scan, ego_speed, heading, g: LidarGeometry) -> np.ndarray:
    """Appendix B written as plain loops, independently of the vectorised code."""
    n = len(scan)
    grid = np.zeros((g.crop, g.crop))
    for i in range(n):
        r, v = float(scan[i][0]), float(scan[i][1])
        if r >= 1.0:
            continue
        phi = i * (2 * math.pi / n)
        k = 0
        while True:
            d = r * g.max_range + k * g.sample_step
            if d > g.max_range + 1e-9:
                break
            col = math.floor(d * math.cos(phi) / g.voxel + g.crop / 2)
            row = math.floor(d * math.sin(phi) / g.voxel + g.crop / 2)
            if 0 <= row < g.crop and 0 <= col < g.crop:
                grid[row, col] = max(grid[row, col], 0.98**k * (v * g.max_range + ego_speed))
            k += 1
    for row in range(g.crop):
        for col in range(g.crop):
            x = (col + 0.5 - g.crop / 2) * g.voxel
            y = (row + 0.5 - g.crop / 2) * g.voxel
            along = math.cos(heading) * x + math.sin(heading) * y
            across = -math.sin(heading) * x + math.cos(heading) * y
            if abs(along) <= g.ego_length / 2 + 1e-9 and abs(across) <= g.ego_width / 2 + 1e-9:
                grid[row, col] = ego_speed
    if g.integer_grid:
        grid = np.trunc(grid)
    return grid


@pytest.mark.parametrize(
    "geometry", [PAPER, CPU, LidarGeometry(voxel=0.5, crop=150, integer_grid=False, v_max=16.0)]
)
@pytest.mark.parametrize("seed", [0, 1])
def test_vectorised_equals_plain_loop_reference(geometry, seed, raster_path):
    rng = np.random.default_rng(seed)
    scan = empty_scan(800)
    hits = rng.choice(800, size=300, replace=False)
    scan[hits, 0] = rng.uniform(0.0, 0.99, size=300)
    scan[hits, 1] = rng.uniform(-0.3, 0.3, size=300)
    ego_speed, heading = rng.uniform(5, 30), rng.uniform(-math.pi, math.pi)
    expected = loop_reference(scan, ego_speed, heading, geometry)
    got = lidar_grid(scan, ego_speed, heading, geometry)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(
        lidar_image(scan, ego_speed, heading, geometry), grid_to_rgb(expected, geometry.v_max)
    )


@pytest.mark.parametrize("geometry", [PAPER, CPU])
def test_vectorised_equals_reference_when_every_ray_hits_at_the_same_distance(geometry, raster_path):
    # Sample points on exact cell boundaries and rays along the axes: the rounding-sensitive case.
    scan = np.ones((800, 2))
    scan[:, 0], scan[:, 1] = 3.0 / 60.0, 0.0
    expected = loop_reference(scan, 25.0, 0.3, geometry)
    np.testing.assert_allclose(lidar_grid(scan, 25.0, 0.3, geometry), expected, rtol=0, atol=1e-9)
