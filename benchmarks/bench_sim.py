"""highway-env's step with and without spikeprof's exact speed-ups, per scenario, in one run.

Modes, each on the same seeded episodes with the same random actions (the MM-DQN observations of
``--preset``, default ``cpu``: BEV, LiDAR, speed, heading):

* ``original``: highway-env untouched (every speed-up of ``spikeprof.sim`` uninstalled);
* ``neighbours+clip``: ``neighbours`` and ``scalar_clip`` only (the code before ``closest_lane``);
* ``+closest_lane``: those and ``closest_lane``;
* ``fast``: all four, ``lane_drawing`` too (the default of ``spikeprof.sim.envs.make_env``).

CPU seconds of this process per environment step (``time.process_time``: what an environment worker
spends, whatever else the machine runs), the modes alternated over ``--rounds`` rounds so that drift
hits all alike; medians over rounds. Every mode must play the same episodes: the script compares the
vehicles' positions, headings and speeds, the rewards and the observations (BEV pixels included)
step by step and fails loudly if they differ.

    python benchmarks/bench_sim.py [--scenarios highway,roundabout] [--steps 60] [--rounds 3] [--preset cpu]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from spikeprof.sim import closest_lane, lane_drawing, neighbours, scalar_clip  # noqa: E402
from spikeprof.sim.envs import make_env  # noqa: E402

SPEEDUPS = {"closest_lane": closest_lane, "lane_drawing": lane_drawing, "neighbours": neighbours,
            "scalar_clip": scalar_clip}
MODES = {"original": (), "neighbours+clip": ("neighbours", "scalar_clip"),
         "+closest_lane": ("neighbours", "scalar_clip", "closest_lane"), "fast": tuple(SPEEDUPS)}


def use(mode: str) -> None:
    """Install exactly the speed-ups of ``mode`` (make_env installs all of them: it is called first)."""
    for name, module in SPEEDUPS.items():
        if name in MODES[mode]:
            module.install()
        else:
            module.uninstall()


def play(scenario: str, mode: str, steps: int, seed: int,
         preset: str = "cpu") -> tuple[float, list[np.ndarray]]:
    """CPU seconds per step of ``steps`` random-action steps, and the trajectory (for the check)."""
    env = make_env(scenario, preset, seed=seed)
    use(mode)
    rng = np.random.default_rng(seed)
    env.reset()
    trajectory, seconds = [], 0.0
    for _ in range(steps):
        action = int(rng.integers(5))
        start = time.process_time()
        obs, reward, terminated, truncated, _ = env.step(action)
        seconds += time.process_time() - start
        road = env.unwrapped.road
        state = [[*v.position, v.heading, v.speed] for v in road.vehicles]
        images = [obs["bev"].ravel(), obs["lidar"].ravel()]
        trajectory.append(np.concatenate([np.ravel(state), [reward], *images]))
        if terminated or truncated:
            env.reset()
    env.close()
    return seconds / steps, trajectory


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", default="highway,roundabout")
    parser.add_argument("--steps", type=int, default=60, help="environment steps per mode and round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preset", default="cpu")
    args = parser.parse_args()
    print(f"closest_lane C pass: {'yes' if closest_lane._native() is not None else 'no (numpy)'}")
    print(f"{'scenario':11s} {'mode':14s} {'ms/step':>8s} {'vs original':>12s}")
    for scenario in args.scenarios.split(","):
        times: dict[str, list[float]] = {mode: [] for mode in MODES}
        reference = None
        for _ in range(args.rounds):
            for mode in MODES:
                seconds, trajectory = play(scenario, mode, args.steps, args.seed, args.preset)
                times[mode].append(seconds)
                if reference is None:
                    reference = trajectory
                for a, b in zip(reference, trajectory, strict=True):
                    if a.shape != b.shape or a.tobytes() != b.tobytes():
                        raise SystemExit(f"{scenario}: mode {mode} played another episode")
        use("fast")
        base = statistics.median(times["original"])
        for mode, values in times.items():
            median = statistics.median(values)
            print(f"{scenario:11s} {mode:14s} {median * 1e3:8.2f} {median / base:11.2f}x")


if __name__ == "__main__":
    main()
