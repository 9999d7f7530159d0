"""One PNG that shows what the agent sees: BEV image, LiDAR pseudo-image, heading and speed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from spikeprof.errors import check_positive, check_seed
from spikeprof.files import atomic_write
from spikeprof.sim.actions import IDLE
from spikeprof.sim.presets import get_preset


def snapshot(scenario: str, preset: str, seed: int, steps: int) -> tuple[dict[str, np.ndarray], dict]:
    """Reset ``scenario`` with ``seed``, take ``steps`` IDLE actions (stopping if the episode ends).

    Returns the last observation and a dict with ``step`` (steps taken), ``ended`` and ``crashed``.
    """
    from spikeprof.sim.envs import make_env

    check_positive("steps", steps)
    check_seed(seed)
    env = make_env(scenario, preset, seed=seed)
    try:
        obs, info = env.reset()
        taken, ended = 0, False
        for _ in range(steps):
            obs, _, terminated, truncated, info = env.step(IDLE)
            taken += 1
            if terminated or truncated:
                ended = True
                break
    finally:
        env.close()
    return obs, {"step": taken, "ended": ended, "crashed": bool(info.get("crashed", False))}


def plot_observation(
    obs: dict[str, np.ndarray], scenario: str, preset: str, seed: int, state: dict, out: Path
) -> Path:
    """Draw ``obs`` (bev, lidar, heading, speed) into a titled PNG at ``out``, written atomically.

    Both panels are drawn in metres relative to the ego (world-aligned: x to the right, y down,
    as highway-env draws its screen), so the same direction points the same way in both.
    """
    from matplotlib.figure import Figure

    settings = get_preset(preset)
    bev_half = settings.bev_size / settings.bev_scaling / 2
    lidar_half = settings.lidar_crop * settings.lidar_voxel / 2
    heading = float(obs["heading"][0])
    speed = float(obs["speed"][0])

    fig = Figure(figsize=(10, 5.6), dpi=100)
    ax_bev, ax_lidar = fig.subplots(1, 2)
    ax_bev.imshow(
        obs["bev"][0],
        cmap="gray",
        vmin=0,
        vmax=255,
        extent=(-bev_half, bev_half, bev_half, -bev_half),
        interpolation="nearest",
    )
    ax_bev.set_title(f"BEV {settings.bev_size}x{settings.bev_size} px, {settings.bev_scaling:g} px/m")
    ax_lidar.imshow(
        obs["lidar"].transpose(1, 2, 0),
        extent=(-lidar_half, lidar_half, lidar_half, -lidar_half),
        interpolation="nearest",
    )
    ax_lidar.set_title(
        f"LiDAR {settings.lidar_crop}x{settings.lidar_crop} cells, {settings.lidar_voxel:g} m voxels "
        f"(viridis, v/{settings.scenario(scenario).v_max:g} m/s)"
    )
    for ax in (ax_bev, ax_lidar):
        ax.set_xlabel("world x relative to ego (m)")
        ax.set_ylabel("world y relative to ego (m), down")
        # Heading arrow from the ego centre: the same direction in both panels.
        length = 6.0
        ax.annotate(
            "",
            xy=(length * math.cos(heading), length * math.sin(heading)),
            xytext=(0, 0),
            arrowprops={"arrowstyle": "->", "color": "red", "lw": 1.5},
        )
    status = " (episode ended" + (", crashed)" if state["crashed"] else ")") if state["ended"] else ""
    fig.suptitle(
        f"spikeprof show-obs: {scenario}, preset {preset}, seed {seed}, "
        f"after {state['step']} IDLE steps{status}\n"
        f"heading {heading:+.3f} rad ({math.degrees(heading):+.1f} deg), speed {speed:.2f} m/s "
        "- red arrow: ego heading"
    )
    fig.tight_layout()

    return atomic_write(out, lambda handle: fig.savefig(handle, format="png"))
