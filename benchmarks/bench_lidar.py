"""Per-frame LiDAR rasterisation time: the C rasteriser, vectorised numpy and a plain loop, side by side.

Scans are real highway-env LiDAR traces (800 rays, 60 m) taken along an always-IDLE episode of
each scenario under each preset, plus one synthetic worst case (every ray hits at 3 m). The
implementations rasterise the same scans in the same run; their outputs are checked equal.
``lidar_image`` uses the C rasteriser (``lidar_raster._native``, built with ``cc`` on first use)
when it can, else the numpy one; the "C ms" column is blank without a compiler.

    python benchmarks/bench_lidar.py [--frames N] [--repeats R]

Timings are wall-clock medians per frame; on a shared machine they are noisy.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "sim"))

from test_lidar_raster import loop_reference  # noqa: E402  (the one plain-loop reference)

from spikeprof.sim import lidar_raster  # noqa: E402
from spikeprof.sim.envs import make_env  # noqa: E402
from spikeprof.sim.lidar_raster import LidarGeometry, grid_to_rgb, lidar_image  # noqa: E402
from spikeprof.sim.presets import PRESETS, SCENARIOS, get_preset  # noqa: E402


def loop_image(scan: np.ndarray, ego_speed: float, heading: float, g: LidarGeometry) -> np.ndarray:
    """Appendix B as plain Python loops: the tests' reference implementation, then the colour map."""
    return grid_to_rgb(loop_reference(scan, ego_speed, heading, g), g.v_max)


def collect(
    scenario: str, preset: str, frames: int
) -> tuple[list[tuple[np.ndarray, float, float]], LidarGeometry]:
    env = make_env(scenario, preset, seed=0, modalities=("lidar",))
    env.reset()
    lidar = env.unwrapped.observation_type.observation_types[0]
    out = []
    while len(out) < frames:
        vehicle = env.unwrapped.vehicle
        out.append((lidar.observe(), float(vehicle.speed), float(vehicle.heading)))
        _, _, terminated, truncated, _ = env.step(1)
        if terminated or truncated:
            env.reset()
    return out, env.geometry


def time_per_frame(fn, scans, geometry, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        for scan, speed, heading in scans:
            fn(scan, speed, heading, geometry)
        samples.append((time.perf_counter() - start) / len(scans))
    return statistics.median(samples) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=5, help="real frames per scenario and preset (>= 1)")
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats; the median is shown (>= 1)")
    args = parser.parse_args()
    if args.frames < 1 or args.repeats < 1:
        parser.error("--frames and --repeats must be positive")

    native = lidar_raster._native()
    print(f"{'preset':7} {'scans':24} {'hit rays':>8} {'C ms':>7} {'numpy ms':>9} {'loop ms':>9}", "loop/C")
    for preset in PRESETS:
        cases = [(scenario, *collect(scenario, preset, args.frames)) for scenario in SCENARIOS]
        worst = np.ones((800, 2))
        worst[:, 0] = 3.0 / 60.0
        worst[:, 1] = 0.0
        cases.append(("worst case (all hit 3 m)", [(worst, 25.0, 0.3)], cases[0][2]))
        for label, scans, geometry in cases:
            timed = {}
            for name, lib in (("C", native), ("numpy", False)):
                if name == "C" and not native:
                    continue
                lidar_raster._LIB = lib
                for scan, speed, heading in scans:  # every implementation agrees on these frames
                    want = loop_image(scan, speed, heading, geometry)
                    assert np.array_equal(lidar_image(scan, speed, heading, geometry), want)
                timed[name] = time_per_frame(lidar_image, scans, geometry, args.repeats)
            lidar_raster._LIB = native if native else False
            loop = time_per_frame(loop_image, scans, geometry, args.repeats)
            hits = statistics.mean(int((s[:, 0] < 1).sum()) for s, _, _ in scans)
            c_ms = f"{timed['C']:7.2f}" if "C" in timed else f"{'-':>7}"
            ratio = f"{loop / timed['C']:6.0f}x" if "C" in timed else f"{'-':>7}"
            print(f"{preset:7} {label:24} {hits:8.0f} {c_ms} {timed['numpy']:9.2f} {loop:9.1f} {ratio}")
    print(f"(paper preset geometry: {get_preset('paper').lidar_shape}, cpu: {get_preset('cpu').lidar_shape})")


if __name__ == "__main__":
    main()
