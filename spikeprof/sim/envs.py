"""Highway-env scenarios with the paper's multi-modal observation as a gymnasium ``Dict``.

``make_env(scenario, preset, seed, modalities)`` builds the highway-env environment of the
preset (see :mod:`spikeprof.sim.presets`) and wraps it so that each observation is a dict:

- ``bev``: uint8 (1, H, W) grayscale bird's-eye view drawn by highway-env's offscreen renderer
  (as its GrayscaleObservation does, same luma weights), ego-centred, world-aligned; row 0 at
  the top, world +x (the highway's driving direction) to the right, world +y downward, exactly
  as highway-env draws its screen. (GrayscaleObservation itself returns the transpose, (W, H);
  we keep screen order so that both images share the frame of :mod:`spikeprof.sim.lidar_raster`.)
- ``lidar``: uint8 (3, Hl, Wl) RGB LiDAR pseudo-image (Appendix B, same frame as ``bev``);
- ``heading``: float32 (1,) ego heading in radians, wrapped to [-pi, pi] (0 = world +x,
  positive toward world +y, i.e. clockwise on screen);
- ``speed``: float32 (1,) ego forward speed in m/s;
- ``bev_stack``: uint8 (4, H, W) the last 4 BEV frames, oldest first (at reset the 3 older
  frames are zeros, as in highway-env's own frame stack).

Only the modalities asked for are computed. Actions are highway-env's ``DiscreteMetaAction``
(names by index in ``spikeprof.sim.actions.ACTIONS``). ``info`` is highway-env's (``speed``,
``crashed``, ``rewards``, ...).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from spikeprof.errors import SpikeprofError, check_choice, check_seed
from spikeprof.sim import closest_lane, lane_drawing, neighbours, scalar_clip
from spikeprof.sim.lidar_raster import LidarGeometry, lidar_image
from spikeprof.sim.presets import PRESETS, SCENARIOS, Preset, get_preset

MODALITIES = ("bev", "lidar", "heading", "speed", "bev_stack")
DEFAULT_MODALITIES = ("bev", "lidar", "heading", "speed")
BEV_STACK = 4
GRAYSCALE_WEIGHTS = (0.2989, 0.5870, 0.1140)  # RGB -> luma, highway-env's documented default
SPEED_LIMIT = 40.0  # m/s, |speed| bound of highway-env's Vehicle (MAX_SPEED / MIN_SPEED)

__all__ = ["DEFAULT_MODALITIES", "MODALITIES", "PRESETS", "SCENARIOS", "MultiModalObservation", "make_env"]


def _check_modalities(modalities: Sequence[str]) -> tuple[str, ...]:
    if isinstance(modalities, str):
        modalities = (modalities,)
    modalities = tuple(modalities)
    if not modalities:
        raise SpikeprofError(f"no modalities given; valid choices: {', '.join(MODALITIES)}")
    for name in modalities:
        check_choice("modality", name, MODALITIES)
    if len(set(modalities)) != len(modalities):
        raise SpikeprofError(f"modalities repeated: {', '.join(modalities)}")
    return modalities


def _env_class(env_id: str) -> type:
    # The classes behind the registered ids; built directly so no gymnasium wrappers or spec are involved.
    from highway_env.envs.highway_env import HighwayEnv, HighwayEnvFast
    from highway_env.envs.roundabout_env import RoundaboutEnv

    return {"highway-v0": HighwayEnv, "highway-fast-v0": HighwayEnvFast, "roundabout-v0": RoundaboutEnv}[
        env_id
    ]


class MultiModalObservation(gym.ObservationWrapper):
    """Builds the ``Dict`` observation: renders the BEV, rasterises highway-env's LiDAR scan.

    The BEV is rendered here rather than by highway-env's GrayscaleObservation because that
    class's viewer is disabled under ``SDL_VIDEODRIVER=dummy`` (all-black frames, highway-env
    1.12.1) and is rebuilt on every reset; here one viewer lives as long as the env.
    """

    def __init__(
        self,
        env: gym.Env,
        scenario: str,
        preset: Preset,
        modalities: tuple[str, ...],
        seed: int | None = None,
    ) -> None:
        super().__init__(env)
        self._pending_seed = seed
        if seed is not None:
            self.action_space.seed(seed)
        self.scenario = scenario
        self.preset = preset.name
        self.modalities = modalities
        settings = preset.scenario(scenario)
        self.geometry = LidarGeometry(
            max_range=preset.lidar_range,
            voxel=preset.lidar_voxel,
            crop=preset.lidar_crop,
            sample_step=preset.lidar_sample_step,
            v_max=settings.v_max,
            ego_length=preset.ego_length,
            ego_width=preset.ego_width,
            integer_grid=preset.lidar_integer_grid,
        )
        self._wants_bev = "bev" in modalities or "bev_stack" in modalities
        self._wants_lidar = "lidar" in modalities
        size = preset.bev_size
        self._bev_size, self._bev_scaling = size, preset.bev_scaling
        self._viewer = None
        self._frames = np.zeros((BEV_STACK, size, size), dtype=np.uint8)
        spaces: dict[str, gym.Space] = {}
        for name in modalities:
            if name == "bev":
                spaces[name] = gym.spaces.Box(0, 255, (1, size, size), np.uint8)
            elif name == "bev_stack":
                spaces[name] = gym.spaces.Box(0, 255, (BEV_STACK, size, size), np.uint8)
            elif name == "lidar":
                spaces[name] = gym.spaces.Box(0, 255, preset.lidar_shape, np.uint8)
            elif name == "heading":
                spaces[name] = gym.spaces.Box(-np.pi, np.pi, (1,), np.float32)
            else:
                spaces[name] = gym.spaces.Box(-SPEED_LIMIT, SPEED_LIMIT, (1,), np.float32)
        self.observation_space = gym.spaces.Dict(spaces)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[dict, dict]:
        if seed is None:
            seed, self._pending_seed = self._pending_seed, None
        else:
            self._pending_seed = None
        self._frames[:] = 0  # a new episode starts a new frame stack
        return super().reset(seed=seed, options=options)

    def _render_bev(self) -> np.ndarray:
        """One grayscale BEV frame (H, W), rendered as highway-env's GrayscaleObservation does."""
        from highway_env.envs.common.graphics import EnvViewer

        base = self.env.unwrapped
        if self._viewer is None or self._viewer.env is not base:
            config = dict(base.config)
            config.update(
                {
                    "offscreen_rendering": True,
                    "screen_width": self._bev_size,
                    "screen_height": self._bev_size,
                    "scaling": self._bev_scaling,
                    "centering_position": [0.5, 0.5],
                }
            )
            self._viewer = EnvViewer(base, config=config)
        # highway-env 1.12.1 disables its viewer whenever SDL_VIDEODRIVER=dummy, which is exactly
        # the headless set-up; the offscreen surface draws fine, so switch it back on.
        self._viewer.enabled = True
        self._viewer.observer_vehicle = base.vehicle
        self._viewer.display()
        rgb = self._viewer.get_image()  # (H, W, 3): row 0 at the top of the screen
        return np.dot(rgb[..., :3], GRAYSCALE_WEIGHTS).clip(0, 255).astype(np.uint8)

    def observation(self, observation: tuple) -> dict[str, np.ndarray]:
        scan = observation[0] if self._wants_lidar else None
        if self._wants_bev:
            self._frames = np.roll(self._frames, -1, axis=0)
            self._frames[-1] = self._render_bev()
        vehicle = self.env.unwrapped.vehicle
        speed = float(vehicle.speed)
        heading = float(np.arctan2(np.sin(vehicle.heading), np.cos(vehicle.heading)))
        out: dict[str, np.ndarray] = {}
        for name in self.modalities:
            if name == "bev":
                out[name] = self._frames[-1:].copy()
            elif name == "bev_stack":
                out[name] = self._frames.copy()
            elif name == "lidar":
                out[name] = lidar_image(scan, speed, heading, self.geometry)
            elif name == "heading":
                out[name] = np.array([heading], dtype=np.float32)
            else:
                out[name] = np.array([speed], dtype=np.float32)
        return out


def make_env(
    scenario: str,
    preset: str = "cpu",
    seed: int | None = None,
    modalities: Sequence[str] = DEFAULT_MODALITIES,
) -> MultiModalObservation:
    """Build ``scenario`` (``highway`` or ``roundabout``) under ``preset`` (``paper`` or ``cpu``).

    ``seed`` is used by the first ``reset()`` that is given no seed of its own (and seeds the
    action space), so that the same seed gives the same observations bit for bit; later
    ``reset()`` calls without a seed continue the simulator's random stream.
    Raises SpikeprofError (a ValueError) naming the valid choices for bad input.
    """
    check_choice("scenario", scenario, SCENARIOS)
    settings = get_preset(preset)
    modalities = _check_modalities(modalities)
    if seed is not None:
        seed = check_seed(seed)

    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # offscreen rendering, no display needed
    # Otherwise pygame installs SIGINT/SIGTERM handlers that swallow a plain `kill` and Ctrl-C.
    os.environ.setdefault("SDL_NO_SIGNAL_HANDLERS", "1")
    sim = settings.scenario(scenario)
    observation_configs: list[dict[str, Any]] = []
    if "lidar" in modalities:
        observation_configs.append(
            {
                "type": "LidarObservation",
                "cells": settings.lidar_cells,
                "maximum_range": settings.lidar_range,
                "normalize": True,
            }
        )
    config = sim.env_config()
    config["observation"] = {"type": "TupleObservation", "observation_configs": observation_configs}
    # "action" is left to the environment's default: DiscreteMetaAction (roundabout: speeds 0/8/16).
    # Exact speed-ups of highway-env's simulation (the same episodes, bit for bit; see the modules).
    closest_lane.install()
    lane_drawing.install()
    neighbours.install()
    scalar_clip.install()
    env = _env_class(sim.env_id)(config=config)
    return MultiModalObservation(
        env, scenario, settings, modalities, seed=seed
    )
