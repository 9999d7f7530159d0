"""Training speed at the ``cpu`` preset, per variant: where a DQN run's wall time goes.

For each variant it measures, in one process one after the other (so the figures compare):

- the environment alone (random actions, the variant's observations): env steps/s, and per step
  the time in highway-env's simulation vs in building the observation (BEV rendering + LiDAR
  trace inside highway-env's ``observe()``, plus our LiDAR rasteriser in the wrapper);
- the learner: one DQN update (online forward + backward, target forward, Adam) at the preset's
  batch size, updates/s, and one greedy action (batch 1);
- from these, the split of a full cpu-preset run's work between simulation, observation building
  and learning, and its projected wall time with the learner overlapping the environment workers;
- with ``--loop N``: a real ``spikeprof.rl.dqn.train`` run of N steps (learning from the start),
  reporting the measured steps/s and updates/s of the overlapped loop (between its first and
  last finished episodes, so worker start-up is not counted; epsilon decays over 70 % of N, so
  most actions are greedy forwards, as late in a full run).

Usage: ``python benchmarks/bench_train.py [--variants ann ssa ttsa] [--steps 200] [--loop 400]``.
The machine is shared: figures vary from run to run; compare within one run.
"""

from __future__ import annotations

import argparse
import csv
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from spikeprof.sim.actions import NUM_ACTIONS

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")


def time_env(variant: str, steps: int, seed: int = 0) -> dict[str, float]:
    """Step a single environment with random actions; split simulation from observation time."""
    from spikeprof.nets import INPUT_KEYS
    from spikeprof.sim.envs import MultiModalObservation, make_env

    env = make_env("highway", "cpu", modalities=INPUT_KEYS[variant])
    inner = env.unwrapped
    spent = {"observe": 0.0}
    observe = inner.observation_type.observe

    def timed_observe():
        t0 = time.perf_counter()
        result = observe()
        spent["observe"] += time.perf_counter() - t0
        return result

    inner.observation_type.observe = timed_observe
    wrapper_observation = env.observation

    def timed_wrapper(observation):
        t0 = time.perf_counter()
        result = MultiModalObservation.observation(env, observation)
        spent["observe"] += time.perf_counter() - t0
        return result

    env.observation = timed_wrapper
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    spent["observe"] = 0.0
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(int(rng.integers(NUM_ACTIONS)))
        if terminated or truncated:
            env.reset()
    total = time.perf_counter() - t0
    env.observation = wrapper_observation
    env.close()
    return {"env_steps_per_s": steps / total, "sim_ms": 1e3 * (total - spent["observe"]) / steps,
            "obs_ms": 1e3 * spent["observe"] / steps}


def time_learner(variant: str, batch_size: int, repeats: int, threads: int) -> dict[str, float]:
    """One DQN update and one greedy action on random uint8 observations of the cpu preset's shapes."""
    from spikeprof import nets
    from spikeprof.rl.dqn import batch_to_torch, dqn_loss
    from spikeprof.sim.envs import make_env

    torch.set_num_threads(threads)
    env = make_env("highway", "cpu", modalities=nets.INPUT_KEYS[variant])
    space = env.observation_space
    env.close()
    torch.manual_seed(0)
    q_net, target = nets.build(variant, space), nets.build(variant, space)
    target.eval()
    optimizer = torch.optim.Adam(q_net.parameters(), lr=1e-4)
    rng = np.random.default_rng(0)

    def random_obs(n):
        return {k: rng.integers(0, 256, (n, *space[k].shape), dtype=np.uint8) for k in space}

    batch = batch_to_torch({"obs": random_obs(batch_size), "next_obs": random_obs(batch_size),
                            "actions": rng.integers(0, NUM_ACTIONS, batch_size),
                            "rewards": rng.random(batch_size, dtype=np.float32),
                            "terminated": np.zeros(batch_size, bool)}, torch.device("cpu"))

    def update():
        loss = dqn_loss(q_net, target, batch, 0.99)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    update()  # warm-up (allocator, lazy init)
    t0 = time.perf_counter()
    for _ in range(repeats):
        update()
    update_s = (time.perf_counter() - t0) / repeats
    one = {k: torch.from_numpy(v) for k, v in random_obs(1).items()}
    q_net.eval()
    with torch.no_grad():
        q_net(one)
        t0 = time.perf_counter()
        for _ in range(5 * repeats):
            q_net(one)
    act_s = (time.perf_counter() - t0) / (5 * repeats)
    return {"update_ms": 1e3 * update_s, "updates_per_s": 1 / update_s, "act_ms": 1e3 * act_s}


def time_loop(variant: str, steps: int) -> dict[str, float]:
    """A real overlapped training run of ``steps`` cpu-preset steps (updates from the first step)."""
    from spikeprof.rl import dqn
    from spikeprof.rl.run_folder import prepare_run

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        spec = prepare_run(out, variant=variant, scenario="highway", preset="cpu", seed=0, resume=False,
                           force=False, total_timesteps=steps, learning_starts=0, eval_every=10 * steps,
                           checkpoint_every=10 * steps, eval_episodes=1)
        dqn.train(spec, out, device="cpu", quiet=True, log=lambda _: None)
        with open(out / "train.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    # Between the first and the last finished episode: excludes worker start-up and the final evaluation.
    first, last = rows[0], rows[-1]
    wall = float(last["wall_s"]) - float(first["wall_s"])
    return {"loop_steps_per_s": (int(last["step"]) - int(first["step"])) / wall,
            "loop_updates_per_s": (int(last["updates"]) - int(first["updates"])) / wall}


def main() -> None:
    from spikeprof.rl.config import get_config

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=["ann", "ssa", "ttsa", "dqn-4frame", "dqn-1frame"])
    parser.add_argument("--steps", type=int, default=200, help="environment steps timed per variant")
    parser.add_argument("--repeats", type=int, default=5, help="timed updates per variant")
    parser.add_argument("--loop", type=int, default=0, help="also time a real training loop of N steps")
    args = parser.parse_args()
    cfg = get_config("cpu")
    learner_threads = max(1, (os.cpu_count() or 1) - (cfg.num_envs if cfg.async_envs else 0))
    n, updates = cfg.total_timesteps, cfg.total_timesteps // cfg.train_frequency
    eval_steps = (n // cfg.eval_every + 1) * cfg.eval_episodes * 30  # at most 30 steps per episode
    greedy_steps = n * (1 - (cfg.start_e + cfg.end_e) / 2 * cfg.exploration_fraction
                        - cfg.end_e * (1 - cfg.exploration_fraction))
    print(f"cpu preset: {n} steps, batch {cfg.batch_size}, 1 update per {cfg.train_frequency} steps "
          f"({updates} updates), {cfg.num_envs} env workers, learner threads {learner_threads}, "
          f"torch {torch.__version__}, {os.cpu_count()} cores (shared: figures are noisy)")
    header = (f"{'variant':<11} {'env st/s':>8} {'sim ms':>7} {'obs ms':>7} {'upd ms':>7} {'upd/s':>6} "
              f"{'act ms':>7} | {'sim %':>5} {'obs %':>5} {'learn %':>7} | {'run min':>7}")
    if args.loop:
        header += f" | {'loop st/s':>9} {'loop upd/s':>10}"
    print(header)
    for variant in args.variants:
        e = time_env(variant, args.steps)
        lr = time_learner(variant, cfg.batch_size, args.repeats, learner_threads)
        sim = n * e["sim_ms"] / 1e3
        obs = n * e["obs_ms"] / 1e3
        learn = updates * lr["update_ms"] / 1e3 + greedy_steps / cfg.num_envs * lr["act_ms"] / 1e3
        evaluation = eval_steps * (e["sim_ms"] + e["obs_ms"] + lr["act_ms"]) / 1e3
        serial = sim + obs + learn
        # Workers (one core between them) simulate while the learner updates on the other core.
        worker_cores = min(cfg.num_envs, max(1, (os.cpu_count() or 1) - 1))
        overlapped = max((sim + obs) / worker_cores, learn) + evaluation
        line = (f"{variant:<11} {e['env_steps_per_s']:>8.1f} {e['sim_ms']:>7.1f} {e['obs_ms']:>7.1f} "
                f"{lr['update_ms']:>7.1f} {lr['updates_per_s']:>6.1f} {lr['act_ms']:>7.2f} | "
                f"{100 * sim / serial:>5.0f} {100 * obs / serial:>5.0f} {100 * learn / serial:>7.0f} | "
                f"{overlapped / 60:>7.1f}")
        if args.loop:
            loop = time_loop(variant, args.loop)
            line += f" | {loop['loop_steps_per_s']:>9.1f} {loop['loop_updates_per_s']:>10.1f}"
        print(line, flush=True)
    print("sim/obs ms: per env step (one env); upd ms: one update at the preset's batch; act ms: one greedy"
          " action; %: share of a full run's serial work; run min: projected wall time of a full cpu-preset"
          " run with the learner overlapping the workers, evaluations included.")


if __name__ == "__main__":
    main()
