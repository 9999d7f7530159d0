"""Time of one DQN update and one greedy action per network variant, both code paths, in one run.

One update = online forward (train mode) + Huber TD loss + backward + Adam step, plus the target
network's forward under ``no_grad``, on random uint8 observations of the preset's shapes; one
action = a batch-1 forward of the eval-mode net under ``no_grad`` (what ``act`` and the greedy
rollouts run). Reported: medians over ``--repeats`` timed calls after one warm-up, in seconds
(actions in ms), and the ratio to the ANN's update at the same preset and batch.

Each variant is timed on two paths (``--paths``), on the same model and inputs, each path in a
process of its own (so that one path's heap and caches do not slow the other), the processes
alternated over ``--rounds`` rounds so that drift hits both alike; medians over all repeats:

* ``reference``: the pure-PyTorch per-step path (``fused_kernels(False)``, the C kernels of
  ``spikeprof.nets.native`` switched off): what the code did before the speed work, bit for bit
  the same spikes;
* ``fused``: the default: fused multi-step neuron kernels, TTSA's attention map in one C kernel,
  SSA's cheaper product order, the C rate encoder.

``--authors DIR``: also time the authors' published code (``DIR`` = ``Highway_Env/code/models`` of a
checkout of github.com/Aref7792/Spiking_MM_DQN; needs ``pip install einops``; nothing of it is
copied here) for ann / ssa / ttsa at the paper preset, the same batch, their own ``compute_loss``
(which also builds the target network's graph), ``zero_grad``, ``backward`` and Adam step, and
their ``act`` (batch 1), in the same process as ours.

The process keeps freed memory for reuse (``spikeprof.rl.memory.keep_freed_memory``, as a training
run does) unless ``--default-malloc``. The targets of issue 12 are checked on the paper preset at
batch 32 and printed at the end. The machine is shared: compare within one run.

    python benchmarks/bench_update.py --presets paper --batches 32 --variants ann,ssa,ttsa
    python benchmarks/bench_update.py                       # both presets, batch 32 and 64
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from contextlib import contextmanager

PARSER = argparse.ArgumentParser(description=__doc__.splitlines()[0])
PARSER.add_argument("--presets", default="cpu,paper")
PARSER.add_argument("--batches", default="32,64")
PARSER.add_argument("--variants", default="ann,ssa,ssa:kv_first,ttsa,dqn-4frame,dqn-1frame")
PARSER.add_argument("--repeats", type=int, default=5, help="timed updates per process")
PARSER.add_argument("--rounds", type=int, default=2, help="processes per path, alternated")
PARSER.add_argument("--worker", nargs=4, metavar=("PRESET", "BATCH", "VARIANT", "PATH"),
                    help=argparse.SUPPRESS)  # one path's timings, as JSON (internal)
PARSER.add_argument("--paths", default="reference,fused", help="code paths to time: reference, fused")
PARSER.add_argument("--threads", type=int, default=1, help="torch threads (a training run's learner: 1)")
PARSER.add_argument("--default-malloc", action="store_true", help="leave glibc's malloc settings alone")
PARSER.add_argument("--thp", action="store_true", help="THP_MEM_ALLOC_ENABLE=1 (huge pages for big tensors)")
PARSER.add_argument("--authors", default=None, help="the authors' models folder (see the docstring)")
ARGS = PARSER.parse_args()
if ARGS.thp:
    os.environ["THP_MEM_ALLOC_ENABLE"] = "1"  # read once, at torch's first allocation

import numpy as np  # noqa: E402
import torch  # noqa: E402
from gymnasium import spaces  # noqa: E402

from spikeprof.nets import build, native  # noqa: E402
from spikeprof.nets.lif_kernels import fused_kernels  # noqa: E402
from spikeprof.rl.memory import keep_freed_memory  # noqa: E402
from spikeprof.sim.actions import NUM_ACTIONS  # noqa: E402

SHAPES = {"paper": ((1, 128, 128), (3, 150, 150)), "cpu": ((1, 64, 64), (3, 75, 75))}
TARGETS = {"ttsa": 0.6, "ssa": 0.6}  # s per update, paper preset, batch 32
RATIO_TARGET, ACTION_TARGET_MS = 5.0, 8.0  # spiking / ANN update; greedy TTSA action, paper preset


def obs_space(preset: str) -> spaces.Dict:
    bev, lidar = SHAPES[preset]
    return spaces.Dict(
        {
            "bev": spaces.Box(0, 255, bev, np.uint8),
            "lidar": spaces.Box(0, 255, lidar, np.uint8),
            "bev_stack": spaces.Box(0, 255, (4, *bev[1:]), np.uint8),
        }
    )


@contextmanager
def code_path(path: str):
    """``reference``: fused kernels off and the C kernels unavailable; ``fused``: the defaults."""
    lib, fused = native.lib(), path == "fused"
    native._LIB = lib if fused else None
    try:
        with fused_kernels(fused):
            yield
    finally:
        native._LIB = lib


def time_path(spec: str, preset: str, batch: int, repeats: int, path: str) -> tuple[list, list]:
    """Seconds of ``repeats`` DQN updates and ms of as many greedy actions (5 each) of ``spec``
    (``variant`` or ``variant:ssa_order``) on ``path``, after one warm-up."""
    variant, _, order = spec.partition(":")
    overrides = {"ssa_order": order} if order else {}
    torch.manual_seed(0)
    space = obs_space(preset)
    online, target, actor = (build(variant, space, **overrides) for _ in range(3))
    target.load_state_dict(online.state_dict())
    actor.load_state_dict(online.state_dict())
    actor.eval()
    optimiser = torch.optim.Adam(online.parameters(), lr=1e-4, foreach=True)
    gen = torch.Generator().manual_seed(0)

    def images(n: int) -> dict[str, torch.Tensor]:
        return {
            k: torch.randint(0, 256, (n, *space[k].shape), generator=gen, dtype=torch.uint8)
            for k in online.input_keys
        }

    obs, next_obs, one = images(batch), images(batch), images(1)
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

    updates, acts = [], []
    with code_path(path):
        for repeat in range(repeats + 1):  # repeat 0 warms up (allocator, oneDNN primitive caches)
            start = time.perf_counter()
            update()
            middle = time.perf_counter()
            with torch.no_grad():
                for _ in range(5):
                    actor(one).argmax(dim=1)
            if repeat:
                updates.append(middle - start)
                acts.append((time.perf_counter() - middle) / 5 * 1e3)
    return updates, acts


def time_variant(spec: str, preset: str, batch: int, paths: list[str]) -> dict[str, tuple]:
    """Per path: (median s of one update, median ms of one action), each path in its own processes."""
    samples: dict[str, tuple[list, list]] = {path: ([], []) for path in paths}
    flags = [f"--repeats={ARGS.repeats}", f"--threads={ARGS.threads}"]
    flags += ["--default-malloc"] * ARGS.default_malloc + ["--thp"] * ARGS.thp
    for round_ in range(ARGS.rounds):
        for path in paths if round_ % 2 == 0 else paths[::-1]:
            command = [sys.executable, __file__, *flags, "--worker", preset, str(batch), spec, path]
            out = subprocess.run(command, check=True, capture_output=True, text=True).stdout
            updates, acts = json.loads(out.strip().splitlines()[-1])
            samples[path][0].extend(updates)
            samples[path][1].extend(acts)
    return {path: (statistics.median(u), statistics.median(a)) for path, (u, a) in samples.items()}


AUTHORS_MODULES = {"ann": "non_spiking", "ssa": "SSA", "ttsa": "TTSA"}


def time_authors(folder: str, variant: str, batch: int, repeats: int) -> tuple[float, float]:
    """(median s of one update, median ms of one action) of the authors' ``Network`` for ``variant``."""
    import importlib.util
    from types import SimpleNamespace

    name = AUTHORS_MODULES[variant]
    spec = importlib.util.spec_from_file_location(f"authors_{name}", os.path.join(folder, f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    env = SimpleNamespace(action_space=SimpleNamespace(n=NUM_ACTIONS),
                          observation_space=SimpleNamespace(shape=SHAPES["paper"][0]))
    kw = {"num_steps": 5} if variant != "ann" else {}
    torch.manual_seed(0)
    online, target = (module.Network(env, env, device=torch.device("cpu"), depths1=(8, 16, 16),
                                     depths2=(8, 16, 16), final_layer=512, scenario="bench", mode=variant,
                                     seed=0, **kw) for _ in range(2))
    target.load_state_dict(online.state_dict())
    optimiser = torch.optim.Adam(online.parameters(), lr=1e-4)
    rng = np.random.default_rng(0)

    def observation():
        return tuple(rng.integers(0, 256, shape).astype(np.float32) for shape in SHAPES["paper"])

    transitions = [(observation(), int(rng.integers(NUM_ACTIONS)), float(rng.random()), False, observation())
                   for _ in range(batch)]
    one = observation()
    updates, acts = [], []
    for repeat in range(repeats + 1):
        start = time.perf_counter()
        loss = online.compute_loss(transitions, target)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        middle = time.perf_counter()
        for _ in range(3):
            online.act(one, 0.0)
        if repeat:
            updates.append(middle - start)
            acts.append((time.perf_counter() - middle) / 3 * 1e3)
    return statistics.median(updates), statistics.median(acts)


def main() -> int:
    torch.set_num_threads(ARGS.threads)
    malloc = "default" if ARGS.default_malloc else f"keep freed memory: {keep_freed_memory()}"
    if ARGS.worker:
        preset, batch, spec, path = ARGS.worker
        print(json.dumps(time_path(spec, preset, int(batch), ARGS.repeats, path)))
        return 0
    specs = ARGS.variants.split(",")
    paths = ARGS.paths.split(",")
    unknown = set(paths) - {"reference", "fused"}
    if unknown:
        PARSER.error(f"unknown path(s) {', '.join(sorted(unknown))}; valid: reference, fused")
    print(
        f"# one DQN update (online fwd+bwd+Adam, target fwd) and one greedy action (batch 1), medians of "
        f"{ARGS.rounds} x {ARGS.repeats} (a process per path and round); torch {torch.__version__}, "
        f"{torch.get_num_threads()} thread(s), malloc {malloc}, "
        f"THP {os.environ.get('THP_MEM_ALLOC_ENABLE', '0')}, "
        f"C kernels {'built' if native.lib() else 'absent'}"
    )
    header = "".join(f" {path[:9] + ' s':>11}" for path in paths)
    header += f" {'speed-up':>8}" if len(paths) == 2 else ""
    header += "".join(f" {path[:9] + '/ann':>13}" for path in paths)
    header += "".join(f" {'act ms ' + path[:3]:>10}" for path in paths)
    print(f"{'preset':<6} {'batch':>5} {'variant':<14}{header}")
    checks = []
    for preset in ARGS.presets.split(","):
        for batch in (int(b) for b in ARGS.batches.split(",")):
            ann: dict[str, tuple] | None = None
            for spec in specs:
                got = time_variant(spec, preset, batch, paths)
                if spec == "ann":
                    ann = got
                row = "".join(f" {got[path][0]:11.3f}" for path in paths)
                if len(paths) == 2:
                    row += f" {got[paths[0]][0] / got[paths[1]][0]:7.2f}x"
                row += "".join(
                    f" {got[path][0] / ann[path][0]:12.2f}x" if ann else f" {'-':>13}" for path in paths
                )
                row += "".join(f" {got[path][1]:10.2f}" for path in paths)
                if ARGS.authors and preset == "paper" and spec in AUTHORS_MODULES:
                    theirs = time_authors(ARGS.authors, spec, batch, ARGS.repeats)
                    ours = got.get("fused", got[paths[-1]])
                    row += (f" | authors {theirs[0]:.3f} s ({theirs[0] / ours[0]:.1f}x ours), "
                            f"act {theirs[1]:.2f} ms ({theirs[1] / ours[1]:.1f}x ours)")
                print(f"{preset:<6} {batch:>5} {spec:<14}{row}", flush=True)
                if preset == "paper" and batch == 32 and "fused" in got and spec in TARGETS:
                    seconds, act_ms = got["fused"]
                    limit = TARGETS[spec]
                    checks.append(f"{spec} update {seconds:.3f} s <= {limit} s: {seconds <= limit}")
                    if ann:
                        ratio = seconds / ann["fused"][0]
                        checks.append(f"{spec}/ann {ratio:.2f}x <= {RATIO_TARGET}x: {ratio <= RATIO_TARGET}")
                    if spec == "ttsa":
                        ok = act_ms <= ACTION_TARGET_MS
                        checks.append(f"ttsa action {act_ms:.2f} ms <= {ACTION_TARGET_MS} ms: {ok}")
    if checks:
        print("# targets (paper preset, batch 32, fused path):", "; ".join(checks))
    return 0


if __name__ == "__main__":
    sys.exit(main())
