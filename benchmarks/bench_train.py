"""Training speed at the ``cpu`` preset, per variant: where a DQN run's wall time goes.

For each variant it measures, in one process one after the other (so the figures compare):

- the environment alone (random actions, the variant's observations): env steps/s, and per step
  the time in highway-env's simulation, its LiDAR trace, the BEV rendering and our LiDAR raster;
- the learner: one DQN update (``rl.dqn.update_step``: online forward + backward, target forward,
  Adam) at the preset's batch size, updates/s, and one greedy action (batch 1);
- from these, the split of a full cpu-preset run's work between simulation, observation building
  and learning, and its projected wall time with the learner overlapping the environment workers;
- with ``--loop N``: a real ``spikeprof.rl.dqn.train`` run of N steps (learning from step 0,
  epsilon decaying over 70 % of N), timed from the inside (see below).

``--full`` runs one real cpu-preset training run of ``--variant`` (default ttsa; 2e4 steps, the
preset's evaluations and checkpoints) alone and prints its wall time and where it went: in the
learner the updates, replay sampling and copying, waiting for the actor thread, evaluations and
checkpoints; in the actor thread (alongside the updates) the greedy actions and the wait for the
env workers; in the workers (CPU seconds, in parallel with the learner) highway-env's
simulation, its LiDAR trace, the BEV render and the LiDAR raster. Then both the trained model and
the shipped ``models/<variant>-highway.pt`` are evaluated as the model card does (20 greedy
episodes, seeds 0-19) and compared. It takes about 10 minutes.

Usage: ``python benchmarks/bench_train.py [--variants ann ssa ttsa] [--steps 200] [--loop 400]``,
``python benchmarks/bench_train.py --full [--variant ttsa]``. The machine is shared: figures vary
from run to run, and a wall time measured while other jobs run is an upper bound.
"""

from __future__ import annotations

import argparse
import collections
import csv
import functools
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from spikeprof.sim.actions import NUM_ACTIONS

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
ROOT = Path(__file__).resolve().parents[1]
WORKER_PARTS = ("simulation", "lidar trace", "bev render", "lidar raster")


class Clock:
    """Seconds and calls per named part; ``timer``: wall clock, or ``time.process_time`` for the CPU
    time of this process (what an env worker spends, whatever the other processes do)."""

    def __init__(self, timer=time.perf_counter):
        self.timer = timer
        self.seconds: dict[str, float] = collections.defaultdict(float)
        self.calls: dict[str, int] = collections.defaultdict(int)

    def wrap(self, name: str, fn):
        timer = self.timer

        @functools.wraps(fn)
        def timed(*args, **kwargs):
            start = timer()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[name] += timer() - start
                self.calls[name] += 1

        return timed


def timed_env(env, clock: Clock):
    """Time ``env``'s parts in place (simulation = step minus the three observation parts); returns
    a function that takes the module-level raster timer off again."""
    from highway_env.envs.common.observation import LidarObservation

    from spikeprof.sim import envs as sim_envs

    # highway-env rebuilds its observation objects at every reset: time the class's method
    trace, raster = LidarObservation.observe, sim_envs.lidar_image
    LidarObservation.observe = clock.wrap("lidar trace", trace)
    sim_envs.lidar_image = clock.wrap("lidar raster", raster)
    env._render_bev = clock.wrap("bev render", env._render_bev)
    env.step = clock.wrap("step", env.step)
    env.reset = clock.wrap("step", env.reset)

    def undo():
        LidarObservation.observe, sim_envs.lidar_image = trace, raster

    return undo


def worker_parts(clock: Clock) -> dict[str, float]:
    observe = sum(clock.seconds[p] for p in WORKER_PARTS[1:])
    return {"simulation": clock.seconds["step"] - observe, **{p: clock.seconds[p] for p in WORKER_PARTS[1:]}}


def time_env(variant: str, steps: int, seed: int = 0) -> dict[str, float]:
    """Step a single environment with random actions; split its time into the parts above."""
    from spikeprof.nets import INPUT_KEYS
    from spikeprof.sim.envs import make_env

    env = make_env("highway", "cpu", modalities=INPUT_KEYS[variant])
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    clock = Clock(time.process_time)
    undo = timed_env(env, clock)
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(int(rng.integers(NUM_ACTIONS)))
        if terminated or truncated:
            env.reset()
    env.close()
    undo()
    parts = worker_parts(clock)
    total = clock.seconds["step"]
    # per step in CPU time of this process; steps/s from it (the env alone on a free core)
    return {"env_steps_per_s": steps / total, **{f"{k} ms": 1e3 * v / steps for k, v in parts.items()}}


def time_learner(variant: str, batch_size: int, repeats: int, threads: int) -> dict[str, float]:
    """One DQN update and one greedy action on random uint8 observations of the cpu preset's shapes."""
    from spikeprof import nets
    from spikeprof.rl.dqn import batch_to_torch, update_step
    from spikeprof.rl.memory import keep_freed_memory
    from spikeprof.sim.envs import make_env

    torch.set_num_threads(threads)
    keep_freed_memory()  # as a training process does
    env = make_env("highway", "cpu", modalities=nets.INPUT_KEYS[variant])
    space = env.observation_space
    env.close()
    torch.manual_seed(0)
    q_net, target = nets.build(variant, space), nets.build(variant, space)
    target.eval()
    optimizer = torch.optim.Adam(q_net.parameters(), lr=1e-4, foreach=True)
    rng = np.random.default_rng(0)

    def random_obs(n):
        return {k: rng.integers(0, 256, (n, *space[k].shape), dtype=np.uint8) for k in space}

    batch = batch_to_torch({"obs": random_obs(batch_size), "next_obs": random_obs(batch_size),
                            "actions": rng.integers(0, NUM_ACTIONS, batch_size),
                            "rewards": rng.random(batch_size, dtype=np.float32),
                            "terminated": np.zeros(batch_size, bool)}, torch.device("cpu"))
    update_step(q_net, target, optimizer, batch, 0.99)  # warm-up (allocator, lazy init, kernel build)
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        update_step(q_net, target, optimizer, batch, 0.99)
        seconds.append(time.perf_counter() - start)
    update_s = float(np.median(seconds))
    one = {k: torch.from_numpy(v) for k, v in random_obs(1).items()}
    q_net.eval()
    with torch.no_grad():
        q_net(one)
        acts = []
        for _ in range(5 * repeats):
            start = time.perf_counter()
            q_net(one)
            acts.append(time.perf_counter() - start)
    act_ms = 1e3 * float(np.median(acts))
    return {"update_ms": 1e3 * update_s, "updates_per_s": 1 / update_s, "act_ms": act_ms}


# --- a real training run, timed from the inside ---------------------------------------------------


def _timed_worker_env(scenario, preset, modalities):
    """A worker's environment whose info carries the seconds its parts took this step."""
    import gymnasium as gym

    from spikeprof.rl.vector_env import _worker_env

    class Timed(gym.Wrapper):
        def __init__(self, env):
            super().__init__(env)
            self.clock = Clock(time.process_time)
            timed_env(env, self.clock)

        def _with_times(self, info):
            parts = worker_parts(self.clock)
            info["bench_s"] = np.array([parts[p] for p in WORKER_PARTS])
            return info

        def step(self, action):
            obs, reward, terminated, truncated, info = self.env.step(action)
            return obs, reward, terminated, truncated, self._with_times(info)

    return Timed(_worker_env(scenario, preset, modalities))


def instrument(clock: Clock, worker_seconds: dict[str, float]):
    """Wrap the training loop's steps (in ``spikeprof.rl.dqn``'s namespace) with timers; returns an
    undo function. Workers report their parts through ``info["bench_s"]`` (cumulative)."""
    import gymnasium as gym

    from spikeprof.rl import dqn, replay

    saved = {name: getattr(dqn, name) for name in ("act", "update_step", "batch_to_torch", "evaluate",
                                                    "save_checkpoint", "record_step", "make_vector_env",
                                                    "join")}
    saved_rb = {name: getattr(replay.ReplayBuffer, name) for name in ("sample", "add")}
    labels = {"act": "greedy actions", "update_step": "updates", "batch_to_torch": "replay sample + copy",
              "evaluate": "evaluations", "save_checkpoint": "checkpoints", "record_step": "logging",
              "join": "waiting for the actor thread"}
    for name, label in labels.items():
        setattr(dqn, name, clock.wrap(label, saved[name]))
    replay.ReplayBuffer.sample = clock.wrap("replay sample + copy", saved_rb["sample"])
    replay.ReplayBuffer.add = clock.wrap("replay add", saved_rb["add"])

    def make_vector_env(scenario, preset, modalities, num_envs, asynchronous):
        fns = [functools.partial(_timed_worker_env, scenario, preset, modalities) for _ in range(num_envs)]
        mode = gym.vector.AutoresetMode.SAME_STEP
        envs = (gym.vector.AsyncVectorEnv(fns, context="forkserver", autoreset_mode=mode) if asynchronous
                else gym.vector.SyncVectorEnv(fns, autoreset_mode=mode))
        wait = envs.step_wait if asynchronous else envs.step
        last = {}

        def step_wait(*args):
            result = clock.wrap("waiting for env workers", wait)(*args)  # in the actor thread
            infos = result[4]
            if "bench_s" in infos:
                for i, times in enumerate(infos["bench_s"]):
                    # a same-step reset starts a fresh clock in no worker: the totals only grow
                    for p, total in zip(WORKER_PARTS, times, strict=True):
                        worker_seconds[p] += total - last.get((i, p), 0.0)
                        last[i, p] = total
            return result

        if asynchronous:
            envs.step_wait = step_wait
        else:
            envs.step = step_wait
        return envs

    dqn.make_vector_env = make_vector_env

    def undo():
        for name, fn in saved.items():
            setattr(dqn, name, fn)
        for name, fn in saved_rb.items():
            setattr(replay.ReplayBuffer, name, fn)

    return undo


def run_training(variant: str, out: Path, **overrides) -> dict:
    """One real ``dqn.train`` run at the cpu preset (``overrides``: DQNConfig fields), instrumented."""
    from spikeprof.rl import dqn
    from spikeprof.rl.run_folder import prepare_run

    clock, workers = Clock(), collections.defaultdict(float)
    spec = prepare_run(out, variant=variant, scenario="highway", preset="cpu", seed=0, resume=False,
                       force=True, **overrides)
    undo = instrument(clock, workers)
    start, cpu_start = time.perf_counter(), time.process_time()
    try:
        last_eval = dqn.train(spec, out, device="cpu", quiet=True, log=lambda _: None)
    finally:
        undo()
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    with open(out / "train.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return {"wall": wall, "cpu": cpu, "clock": clock, "workers": dict(workers), "last_eval": last_eval,
            "rows": rows, "steps": spec.dqn.total_timesteps}


def report_run(run: dict) -> None:
    wall, clock = run["wall"], run["clock"]
    updates = int(run["rows"][-1]["updates"]) if run["rows"] else 0
    print(f"wall time {wall:.0f} s = {wall / 60:.1f} min for {run['steps']} steps, {updates} updates "
          f"(shared machine: an upper bound on a run alone)")
    print("learner process                      s   % wall   calls   ms/call")
    # "updates" is inside learn, "replay sample + copy" both the sampling and batch_to_torch. With
    # worker processes the greedy actions and the wait for the workers happen in the actor thread,
    # alongside the learner's updates; the learner itself waits only for that thread.
    learner_parts = ["updates", "replay sample + copy", "replay add", "waiting for the actor thread",
                     "evaluations", "checkpoints", "logging"]
    actor_parts = ["greedy actions", "waiting for env workers"]
    threaded = clock.calls.get("waiting for the actor thread", 0) > 0
    if not threaded:
        learner_parts = actor_parts + learner_parts[:3] + learner_parts[4:]
    accounted = 0.0
    for part in learner_parts:
        s, n = clock.seconds.get(part, 0.0), clock.calls.get(part, 0)
        accounted += s
        print(f"  {part:<28} {s:7.1f} {100 * s / wall:7.1f} {n:7d} {1e3 * s / max(n, 1):9.2f}")
    print(f"  {'other (loop, start-up)':<28} {wall - accounted:7.1f} {100 * (wall - accounted) / wall:7.1f}")
    if threaded:
        print("actor thread (in parallel with the learner's updates)")
        for part in actor_parts:
            s, n = clock.seconds.get(part, 0.0), clock.calls.get(part, 0)
            print(f"  {part:<28} {s:7.1f} {100 * s / wall:7.1f} {n:7d} {1e3 * s / max(n, 1):9.2f}")
    print("env workers (CPU s, summed over workers, in parallel with the learner)")
    for part in WORKER_PARTS:
        s = run["workers"].get(part, 0.0)
        print(f"  {part:<28} {s:7.1f} {100 * s / wall:7.1f}")
    workers = sum(run["workers"].values())
    # Alone on the 2 cores the learner's CPU time bounds the wall time from below, and so does half
    # the CPU work of all processes together; the larger of the two is a floor, not a prediction.
    floor = max(run["cpu"], (run["cpu"] + workers) / 2)
    print(f"CPU time: learner process {run['cpu']:.0f} s, env workers {workers:.0f} s; on 2 free cores the "
          f"run could not take less than {floor:.0f} s = {floor / 60:.1f} min")


def evaluate_model(path: Path, episodes: int = 20, seed: int = 0) -> dict:
    from spikeprof.rl import checkpoint
    from spikeprof.rl.rollout import greedy_policy, run_episodes, summarize

    model, info = checkpoint.load(path)
    policy = greedy_policy(model, seed=seed)
    return summarize(run_episodes(policy, info["scenario"], info["preset"], episodes, seed))


def full_run(variant: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        print(f"full cpu-preset {variant} training run (highway, seed 0), torch {torch.__version__}, "
              f"{os.cpu_count()} cores", flush=True)
        run = run_training(variant, out)
        report_run(run)
        last = run["last_eval"]
        print(f"training's last evaluation (step {last['step']}, {last['episodes']} episodes): return "
              f"{last['return_mean']:.2f} +- {last['return_std']:.2f}")
        trained = evaluate_model(out / "model.pt")
    shipped_path = ROOT / "models" / f"{variant}-highway.pt"
    shipped = evaluate_model(shipped_path)
    within = abs(trained["return_mean"] - shipped["return_mean"]) <= shipped["return_std"]
    print(f"20 greedy episodes, seeds 0-19: trained {trained['return_mean']:.2f} +- "
          f"{trained['return_std']:.2f}, shipped {shipped_path.name} {shipped['return_mean']:.2f} +- "
          f"{shipped['return_std']:.2f}; within one std of the shipped: {within}")
    print(f"targets: wall <= 12 min: {run['wall'] <= 720} ({run['wall'] / 60:.1f} min); "
          f"return within one std: {within}")


def main() -> None:
    from spikeprof.rl.config import get_config

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=["ann", "ssa", "ttsa", "dqn-4frame", "dqn-1frame"])
    parser.add_argument("--steps", type=int, default=200, help="environment steps timed per variant")
    parser.add_argument("--repeats", type=int, default=5, help="timed updates per variant")
    parser.add_argument("--loop", type=int, default=0, help="also time a real training loop of N steps")
    parser.add_argument("--full", action="store_true", help="one real full cpu-preset run of --variant")
    parser.add_argument("--variant", default="ttsa", help="the variant of --full")
    args = parser.parse_args()
    if args.full:
        full_run(args.variant)
        return
    cfg = get_config("cpu")
    learner_threads = max(1, (os.cpu_count() or 1) - (cfg.num_envs if cfg.async_envs else 0))
    n, updates = cfg.total_timesteps, cfg.total_timesteps // cfg.train_frequency
    eval_steps = (n // cfg.eval_every + 1) * cfg.eval_episodes * 30  # at most 30 steps per episode
    greedy_steps = n * (1 - (cfg.start_e + cfg.end_e) / 2 * cfg.exploration_fraction
                        - cfg.end_e * (1 - cfg.exploration_fraction))
    print(f"cpu preset: {n} steps, batch {cfg.batch_size}, 1 update per {cfg.train_frequency} steps "
          f"({updates} updates), {cfg.num_envs} env workers, learner threads {learner_threads}, "
          f"torch {torch.__version__}, {os.cpu_count()} cores (shared: figures are noisy)")
    print(f"{'variant':<11} {'env st/s':>8} {'sim ms':>7} {'trace':>6} {'bev':>6} {'raster':>6} "
          f"{'upd ms':>7} {'upd/s':>6} {'act ms':>7} | {'sim %':>5} {'obs %':>5} {'learn %':>7} | run min")
    for variant in args.variants:
        e = time_env(variant, args.steps)
        lr = time_learner(variant, cfg.batch_size, args.repeats, learner_threads)
        obs_ms = sum(e[f"{p} ms"] for p in WORKER_PARTS[1:])
        sim = n * e["simulation ms"] / 1e3
        obs = n * obs_ms / 1e3
        learn = updates * lr["update_ms"] / 1e3 + greedy_steps / cfg.num_envs * lr["act_ms"] / 1e3
        evaluation = eval_steps * (e["simulation ms"] + obs_ms + lr["act_ms"]) / 1e3
        serial = sim + obs + learn
        # Workers (one core between them) simulate while the learner updates on the other core.
        worker_cores = min(cfg.num_envs, max(1, (os.cpu_count() or 1) - 1))
        overlapped = max((sim + obs) / worker_cores, learn) + evaluation
        print(f"{variant:<11} {e['env_steps_per_s']:>8.1f} {e['simulation ms']:>7.1f} "
              f"{e['lidar trace ms']:>6.2f} {e['bev render ms']:>6.2f} {e['lidar raster ms']:>6.2f} "
              f"{lr['update_ms']:>7.1f} "
              f"{lr['updates_per_s']:>6.1f} {lr['act_ms']:>7.2f} | {100 * sim / serial:>5.0f} "
              f"{100 * obs / serial:>5.0f} {100 * learn / serial:>7.0f} | {overlapped / 60:>7.1f}",
              flush=True)
        if args.loop:
            with tempfile.TemporaryDirectory() as tmp:
                run = run_training(variant, Path(tmp) / "run", total_timesteps=args.loop, learning_starts=0,
                                   eval_every=10 * args.loop, checkpoint_every=10 * args.loop,
                                   eval_episodes=1)
            print(f"  real loop of {args.loop} steps:", end=" ")
            report_run(run)
    print("sim/trace/bev/raster ms: per env step (one env); upd ms: one update at the preset's batch; "
          "act ms: one greedy action; %: share of a full run's serial work; run min: projected wall time "
          "of a full cpu-preset run with the learner overlapping the workers, evaluations included.")


if __name__ == "__main__":
    main()
