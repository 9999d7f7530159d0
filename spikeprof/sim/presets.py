"""Named configurations of the simulation and of the observation geometry.

Two presets exist, documented side by side in the README:

- ``paper``: the authors' configuration (Section 6, Appendices A-C of the paper and their
  published code): highway-v0 with 50-step episodes, 50 vehicles, 15 Hz; roundabout-v0 with
  11-step episodes; BEV 128x128 at 2 px/m; LiDAR 800 cells, 60 m range, 0.5 m voxels cropped
  to 150x150; v_max 30 m/s (highway) and 16 m/s (roundabout).
- ``cpu``: a reduced configuration so that a full training run fits on a 2-core machine; every
  difference from ``paper`` is commented, with its reason, next to :data:`CPU`.

Units: metres, seconds, m/s, pixels; ``duration`` is in policy steps (seconds at 1 Hz).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from spikeprof.errors import check_choice

PRESETS = ("paper", "cpu")
SCENARIOS = ("highway", "roundabout")


@dataclass(frozen=True)
class ScenarioSettings:
    """Simulation settings of one scenario (passed to highway-env as its ``config``).

    ``env_id`` names the highway-env environment whose class is used: ``highway-fast-v0``
    (``HighwayEnvFast``) checks collisions only for the ego vehicle, which is what makes it fast.
    ``None`` in a count field means "keep the environment's own default".
    """

    env_id: str
    duration: int  # policy steps per episode (s at 1 Hz policy frequency)
    simulation_frequency: int  # Hz
    policy_frequency: int  # Hz
    lanes_count: int | None
    vehicles_count: int | None
    v_max: float  # m/s, scale s of the LiDAR image normalisation (Appendix B)

    def env_config(self) -> dict[str, Any]:
        """The highway-env ``config`` overrides (observation and action are added by envs.py)."""
        config: dict[str, Any] = {
            "duration": self.duration,
            "simulation_frequency": self.simulation_frequency,
            "policy_frequency": self.policy_frequency,
        }
        if self.lanes_count is not None:
            config["lanes_count"] = self.lanes_count
        if self.vehicles_count is not None:
            config["vehicles_count"] = self.vehicles_count
        return config


@dataclass(frozen=True)
class Preset:
    """Everything that fixes what the agent sees: simulation per scenario and image geometry.

    BEV: highway-env's offscreen renderer, ego-centred, world-aligned (not rotated with the ego),
    ``bev_size`` x ``bev_size`` pixels at ``bev_scaling`` px/m, so it shows
    ``bev_size / bev_scaling`` metres edge to edge.
    LiDAR: ``lidar_cells`` rays over 360 deg up to ``lidar_range`` m, rasterised into
    ``lidar_voxel`` m cells and cropped to ``lidar_crop`` x ``lidar_crop`` cells around the ego
    (``lidar_crop * lidar_voxel`` metres edge to edge); along each ray points are sampled every
    ``lidar_sample_step`` m from the hit to the maximum range (decay 0.98 per sample).
    """

    name: str
    highway: ScenarioSettings
    roundabout: ScenarioSettings
    bev_size: int  # px
    bev_scaling: float  # px/m
    lidar_cells: int
    lidar_range: float  # m
    lidar_voxel: float  # m
    lidar_crop: int  # cells per side
    lidar_sample_step: float  # m between sampled points along a ray
    lidar_integer_grid: bool  # truncate grid values (m/s) to integers before normalising
    ego_length: float = 5.0  # m (highway-env Vehicle.LENGTH)
    ego_width: float = 2.0  # m (highway-env Vehicle.WIDTH)

    def scenario(self, name: str) -> ScenarioSettings:
        """Settings of scenario ``name`` (``highway`` or ``roundabout``)."""
        check_choice("scenario", name, SCENARIOS)
        return self.highway if name == "highway" else self.roundabout

    @property
    def bev_shape(self) -> tuple[int, int, int]:
        """Shape of the ``bev`` observation (C, H, W)."""
        return (1, self.bev_size, self.bev_size)

    @property
    def lidar_shape(self) -> tuple[int, int, int]:
        """Shape of the ``lidar`` observation (C, H, W)."""
        return (3, self.lidar_crop, self.lidar_crop)


PAPER = Preset(
    name="paper",
    highway=ScenarioSettings(
        env_id="highway-v0",
        duration=50,
        simulation_frequency=15,
        policy_frequency=1,
        lanes_count=4,
        vehicles_count=50,
        v_max=30.0,
    ),
    roundabout=ScenarioSettings(
        env_id="roundabout-v0",
        duration=11,
        simulation_frequency=15,
        policy_frequency=1,
        lanes_count=None,
        vehicles_count=None,
        v_max=16.0,
    ),
    bev_size=128,
    bev_scaling=2.0,
    lidar_cells=800,
    lidar_range=60.0,
    lidar_voxel=0.5,
    lidar_crop=150,
    lidar_sample_step=0.5,
    lidar_integer_grid=True,
)

CPU = Preset(
    name="cpu",
    highway=ScenarioSettings(
        env_id="highway-fast-v0",
        duration=30,
        simulation_frequency=5,
        policy_frequency=1,
        lanes_count=3,
        vehicles_count=20,
        v_max=30.0,
    ),
    roundabout=PAPER.roundabout,
    bev_size=64,
    bev_scaling=1.0,
    lidar_cells=800,
    lidar_range=60.0,
    lidar_voxel=1.0,
    lidar_crop=75,
    lidar_sample_step=0.5,
    lidar_integer_grid=True,
)

# Why ``cpu`` differs (the README's preset table says the same for users): highway-v0 runs ~2 steps/s
# here (50 vehicles at 15 Hz dominate), highway-fast-v0 ~10x more, and its own episodes are 30 steps;
# BEV 64x64 at 1 px/m and LiDAR 75x75 at 1 m keep the same field of view at 1/4 of the pixels (a
# vehicle, 5 x 2 m, still covers ~10 LiDAR cells), so the conv stacks cost ~4x less per frame.
# Kept equal on purpose: roundabout simulation, LiDAR range, sample step (same decay per metre),
# v_max, integer grid, and the 800 LiDAR cells: 200 cells would save under a tenth of a
# highway-fast-v0 step but leave ~1.2 m between rays at the crop edge, coarser than a voxel.

_BY_NAME = {"paper": PAPER, "cpu": CPU}


def get_preset(name: str) -> Preset:
    """Return the preset called ``name``; a SpikeprofError names the valid choices otherwise."""
    check_choice("preset", name, PRESETS)
    return _BY_NAME[name]
