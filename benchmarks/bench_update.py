"""Time of one DQN update per network variant, and the spiking/ANN ratio, measured in one run.

One update = online forward (train mode) + Huber TD loss + backward + Adam step, plus the target
network's forward under ``no_grad``, on random uint8 observations of the preset's shapes.
Reported: the median over ``--repeats`` timed updates after one warm-up, in seconds, and the
ratio to the ANN's median at the same preset and batch. Timings on a shared machine are noisy:
compare the ratios within one run.

Each variant is timed on both neuron paths (``--paths``): ``reference`` (the per-step graph) and
``fused`` (the multi-step kernels of ``spikeprof.nets.lif_kernels``), on the same model and inputs,
their repeats interleaved so drift hits both alike; printed: both medians, the speed-up and each
path's ratio to the ANN (the ANN has no neurons: its two columns show the noise).

    python benchmarks/bench_update.py                       # both presets, batch 32 and 64
    python benchmarks/bench_update.py --presets paper --batches 32 --variants ann,ssa,ttsa --threads 1

``THP_MEM_ALLOC_ENABLE=1`` (PyTorch's transparent-huge-page allocation for large CPU tensors) is
set before torch is imported unless ``--no-thp``: the spiking nets' large temporaries (the TTSA
attention map is 14 M floats per step at the paper preset, batch 32) otherwise spend much of
their time in page faults.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

PARSER = argparse.ArgumentParser(description=__doc__.splitlines()[0])
PARSER.add_argument("--presets", default="cpu,paper")
PARSER.add_argument("--batches", default="32,64")
PARSER.add_argument("--variants", default="ann,ssa,ssa:kv_first,ttsa,dqn-4frame,dqn-1frame")
PARSER.add_argument("--repeats", type=int, default=3)
PARSER.add_argument("--paths", default="reference,fused", help="neuron paths to time: reference, fused")
PARSER.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
PARSER.add_argument("--no-thp", action="store_true", help="do not enable huge-page allocations")
ARGS = PARSER.parse_args()
if not ARGS.no_thp:
    os.environ.setdefault("THP_MEM_ALLOC_ENABLE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from gymnasium import spaces  # noqa: E402

from spikeprof.nets import build  # noqa: E402
from spikeprof.nets.lif_kernels import fused_kernels  # noqa: E402
from spikeprof.sim.actions import NUM_ACTIONS  # noqa: E402

SHAPES = {"paper": ((1, 128, 128), (3, 150, 150)), "cpu": ((1, 64, 64), (3, 75, 75))}


def obs_space(preset: str) -> spaces.Dict:
    bev, lidar = SHAPES[preset]
    return spaces.Dict(
        {
            "bev": spaces.Box(0, 255, bev, np.uint8),
            "lidar": spaces.Box(0, 255, lidar, np.uint8),
            "bev_stack": spaces.Box(0, 255, (4, *bev[1:]), np.uint8),
        }
    )


PATHS = {"reference": False, "fused": True}


def time_update(spec: str, preset: str, batch: int, repeats: int, paths: list[str]) -> dict[str, float]:
    """Median seconds of one DQN update of ``spec`` (``variant`` or ``variant:ssa_order``) per path."""
    variant, _, order = spec.partition(":")
    overrides = {"ssa_order": order} if order else {}
    torch.manual_seed(0)
    space = obs_space(preset)
    online, target = build(variant, space, **overrides), build(variant, space, **overrides)
    target.load_state_dict(online.state_dict())
    optimiser = torch.optim.Adam(online.parameters(), lr=1e-4)
    gen = torch.Generator().manual_seed(0)

    def images() -> dict[str, torch.Tensor]:
        shape = lambda k: (batch, *space[k].shape)  # noqa: E731
        return {
            k: torch.randint(0, 256, shape(k), generator=gen, dtype=torch.uint8) for k in online.input_keys
        }

    obs, next_obs = images(), images()
    actions = torch.randint(0, NUM_ACTIONS, (batch,), generator=gen)
    rewards = torch.rand(batch, generator=gen)

    def update() -> None:
        with torch.no_grad():
            td_target = rewards + 0.99 * target(next_obs).max(dim=1).values
        q = online(obs).gather(1, actions[:, None]).squeeze(1)
        loss = torch.nn.functional.smooth_l1_loss(q, td_target)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        optimiser.step()

    times: dict[str, list[float]] = {path: [] for path in paths}
    for repeat in range(repeats + 1):  # repeat 0 warms up (allocator, oneDNN primitive caches)
        for path in paths:
            with fused_kernels(PATHS[path]):
                start = time.perf_counter()
                update()
                if repeat:
                    times[path].append(time.perf_counter() - start)
    return {path: statistics.median(seconds) for path, seconds in times.items()}


def main() -> int:
    if ARGS.threads:
        torch.set_num_threads(ARGS.threads)
    specs = ARGS.variants.split(",")
    paths = ARGS.paths.split(",")
    unknown = set(paths) - set(PATHS)
    if unknown:
        PARSER.error(f"unknown path(s) {', '.join(sorted(unknown))}; valid: {', '.join(PATHS)}")
    print(
        f"# one DQN update (online fwd+bwd+Adam, target fwd), median of {ARGS.repeats}; "
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, "
        f"THP_MEM_ALLOC_ENABLE={os.environ.get('THP_MEM_ALLOC_ENABLE', '0')}"
    )
    header = "".join(f" {path[:9] + ' s':>11}" for path in paths)
    header += f" {'speed-up':>8}" if len(paths) == 2 else ""
    header += "".join(f" {path[:9] + '/ann':>13}" for path in paths)
    print(f"{'preset':<6} {'batch':>5} {'variant':<14}{header}")
    for preset in ARGS.presets.split(","):
        for batch in (int(b) for b in ARGS.batches.split(",")):
            ann: dict[str, float] | None = None
            for spec in specs:
                seconds = time_update(spec, preset, batch, ARGS.repeats, paths)
                if spec == "ann":
                    ann = seconds
                row = "".join(f" {seconds[path]:11.3f}" for path in paths)
                if len(paths) == 2:
                    row += f" {seconds[paths[0]] / seconds[paths[1]]:7.2f}x"
                row += "".join(
                    f" {seconds[path] / ann[path]:12.2f}x" if ann else f" {'-':>13}" for path in paths
                )
                print(f"{preset:<6} {batch:>5} {spec:<14}{row}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
