"""DQN training of the paper's agents (Section 3.1, Appendix C), in one CleanRL-style file.

Read top to bottom: hyperparameters (:class:`DQNConfig`, one preset per name in
:data:`DQN_PRESETS`), the epsilon schedule, the replay buffer, the TD target and loss, then
:func:`train`, the loop itself, with its checkpointing, evaluation and CSV logs.

The algorithm is Mnih et al.'s DQN as the authors ran it: epsilon-greedy collection, a uniform
replay buffer, Huber loss on ``r + gamma * max_a' Q_target(s', a')``, a hard target copy every
``target_network_frequency`` environment steps, Adam. A transition that *terminated* (a crash,
or the roundabout's end) does not bootstrap; one that was *truncated* by the time limit does
(its stored ``next_obs`` is the true final observation, not the next episode's first).

Speed (the ``cpu`` preset): the environments run in worker processes (gymnasium's
``AsyncVectorEnv``); the learner sends the actions, does its gradient updates while the workers
simulate and render, then collects the results, so simulation and learning overlap on the two
cores. Results do not depend on timing: the same seed gives the same run.

Files in the run folder (all written atomically, temp file + ``os.replace``):

- ``config.json``: variant, scenario, preset, seed and every hyperparameter of the run;
- ``model.pt``: the latest checkpoint (:func:`spikeprof.rl.checkpoint.save`), what
  ``spikeprof evaluate`` reads; ``checkpoints/step_NNNNNNN.pt``: one per checkpoint;
- ``trainer_state.pt``: what ``--resume`` needs besides the model: online and target weights,
  Adam state, step and episode counters, the random streams (numpy and torch);
- ``replay.npz``: the filled part of the replay buffer (``resume`` restores it exactly);
- ``train.csv``: one row per finished training episode; ``eval.csv``: one row per evaluation.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import multiprocessing
import os
import signal
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from spikeprof.errors import SpikeprofError, check_choice, check_positive
from spikeprof.rl.device import resolve_device

# --------------------------------------------------------------------------------------------
# Hyperparameters
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DQNConfig:
    """DQN hyperparameters, named as in CleanRL; defaults are the paper's Appendix C table.

    Steps are environment transitions summed over all parallel environments (the paper's
    "training steps"). The authors' code used ``batch_size=32``; the table says 64, used here.
    """

    total_timesteps: int = 100_000  # paper: 1e5 training steps per scenario
    buffer_size: int = 50_000  # paper: 5e4 transitions
    batch_size: int = 64  # paper table (authors' code: 32)
    gamma: float = 0.99
    learning_rate: float = 1e-4  # Adam
    target_network_frequency: int = 100  # env steps between hard copies online -> target
    start_e: float = 1.0
    end_e: float = 0.1
    exploration_fraction: float = 0.7  # epsilon reaches end_e after this fraction of the run (7e4 of 1e5)
    learning_starts: int = 1000  # env steps of warm-up before the first update
    train_frequency: int = 1  # env steps per gradient update (authors: one update per env step)
    num_envs: int = 1  # parallel environments
    async_envs: bool = True  # environments in worker processes (overlap simulation with learning)
    eval_every: int = 5000  # env steps between greedy evaluations (paper: every saved checkpoint)
    eval_episodes: int = 20  # paper: 20 test scenarios per checkpoint
    eval_seed: int = 0  # evaluation episode j resets with eval_seed + j: the same scenarios every time
    checkpoint_every: int = 5000  # paper: checkpoints every 5k steps

    def validate(self) -> DQNConfig:
        """Raise SpikeprofError for a value no run can use; return self."""
        for name in ("total_timesteps", "buffer_size", "batch_size", "learning_rate",
                     "target_network_frequency", "train_frequency", "num_envs", "eval_every",
                     "eval_episodes", "checkpoint_every"):
            check_positive(name.replace("_", "-"), getattr(self, name))
        if self.learning_starts < 0:
            raise SpikeprofError(f"learning-starts must be >= 0, got {self.learning_starts}")
        if not 0 < self.exploration_fraction <= 1:
            raise SpikeprofError(f"exploration-fraction must be in (0, 1], got {self.exploration_fraction}")
        if not 0 <= self.gamma <= 1:
            raise SpikeprofError(f"gamma must be in [0, 1], got {self.gamma}")
        return self

    def epsilon(self, step: int) -> float:
        """Exploration rate at ``step`` (linear over ``exploration_fraction`` of the run)."""
        duration = self.exploration_fraction * self.total_timesteps
        return linear_schedule(self.start_e, self.end_e, duration, step)


#: Per-preset hyperparameters. ``cpu`` differs from ``paper`` only where listed in CPU_REDUCTIONS.
DQN_PRESETS: dict[str, DQNConfig] = {
    "paper": DQNConfig(),
    "cpu": DQNConfig(
        total_timesteps=20_000,
        batch_size=32,
        gamma=0.8,
        learning_rate=5e-4,
        train_frequency=4,
        num_envs=2,
        eval_every=5000,
        eval_episodes=10,
    ),
}

#: (what the ``cpu`` preset changes, why) - for the README.
CPU_REDUCTIONS: tuple[tuple[str, str], ...] = (
    ("2e4 training steps instead of 1e5 (epsilon still decays over 70 % of the run)",
     "a full spiking run must fit in 45 minutes on 2 CPU cores"),
    ("one update per 4 env steps (5,000 updates) instead of one per step",
     "a spiking update (batch 32, T = 5) costs ~0.2-0.3 s here; 2e4 of them would take 1.5 h"),
    ("batch 32 (the authors' code) instead of the table's 64", "halves the cost of each update"),
    ("gamma 0.8 and Adam lr 5e-4 instead of 0.99 and 1e-4",
     "highway-env's own DQN example for highway-fast uses these; with 0.99 / 1e-4 and 1,250 updates our "
     "ANN pilot still drove always-FASTER into crashes (eval return 5.6), with 0.8 / 5e-4 it reached 23.6"),
    ("2 environments in worker processes", "simulation overlaps learning on the second core"),
    ("10 evaluation episodes per evaluation instead of 20", "halves the evaluation time"),
)


def get_config(preset: str, **overrides: Any) -> DQNConfig:
    """The hyperparameters of ``preset`` with ``overrides`` (None values ignored), validated."""
    from spikeprof.sim.presets import PRESETS

    check_choice("preset", preset, PRESETS)
    fields = {f.name for f in dataclasses.fields(DQNConfig)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise SpikeprofError(f"unknown hyperparameter {unknown[0]!r}; valid: {', '.join(sorted(fields))}")
    changes = {k: v for k, v in overrides.items() if v is not None}
    return dataclasses.replace(DQN_PRESETS[preset], **changes).validate()


def linear_schedule(start_e: float, end_e: float, duration: float, t: int) -> float:
    """Epsilon at step ``t``: ``start_e`` at 0, linear to ``end_e`` at ``duration``, then constant."""
    slope = (end_e - start_e) / duration
    return max(slope * t + start_e, end_e)


# --------------------------------------------------------------------------------------------
# Replay buffer
# --------------------------------------------------------------------------------------------


class ReplayBuffer:
    """Uniform replay of the last ``capacity`` transitions, stored as numpy arrays.

    Images are kept as uint8, exactly as the environment returns them (the networks divide by
    255 themselves); ``obs`` and ``next_obs`` are stored separately so that a truncated
    transition keeps its true final observation. Memory: ``capacity * bytes_per_transition``,
    e.g. cpu preset, multi-modal (BEV 1x64x64 + LiDAR 3x75x75 = 20,971 B per observation):
    2 x 20,971 + 10 B = 41.95 kB per transition, 2.10 GB for 5e4 transitions; paper preset
    (1x128x128 + 3x150x150 = 83,884 B): 8.39 GB. The arrays are allocated with ``np.zeros``,
    whose pages the OS commits only when written, so a run of N < capacity steps uses N/capacity
    of that.
    """

    def __init__(self, capacity: int, obs_space: Mapping[str, Any], seed: int = 0) -> None:
        self.capacity = int(capacity)
        self.keys = tuple(obs_space)
        self.obs = {k: np.zeros((capacity, *obs_space[k].shape), obs_space[k].dtype) for k in self.keys}
        self.next_obs = {k: np.zeros_like(v) for k, v in self.obs.items()}
        self.actions = np.zeros(capacity, np.int64)
        self.rewards = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, np.bool_)
        self.pos = 0  # next slot to write
        self.size = 0  # filled slots
        self.rng = np.random.default_rng(seed)

    @property
    def bytes_per_transition(self) -> int:
        """Bytes one stored transition takes (obs + next_obs + action + reward + flag)."""
        per_obs = sum(v[0].nbytes for v in self.obs.values())
        return 2 * per_obs + self.actions.itemsize + self.rewards.itemsize + self.terminated.itemsize

    def __len__(self) -> int:
        return self.size

    def add(self, obs: Mapping[str, np.ndarray], next_obs: Mapping[str, np.ndarray], actions: np.ndarray,
            rewards: np.ndarray, terminated: np.ndarray) -> None:
        """Store a batch of ``n`` transitions (leading axis n in every array), overwriting the oldest."""
        n = len(actions)
        idx = (self.pos + np.arange(n)) % self.capacity
        for k in self.keys:
            self.obs[k][idx] = obs[k]
            self.next_obs[k][idx] = next_obs[k]
        self.actions[idx] = actions
        self.rewards[idx] = rewards
        self.terminated[idx] = terminated
        self.pos = int((self.pos + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int) -> dict[str, Any]:
        """``batch_size`` transitions drawn uniformly with replacement, as numpy arrays."""
        idx = self.rng.integers(0, self.size, batch_size)
        return {
            "obs": {k: v[idx] for k, v in self.obs.items()},
            "next_obs": {k: v[idx] for k, v in self.next_obs.items()},
            "actions": self.actions[idx],
            "rewards": self.rewards[idx],
            "terminated": self.terminated[idx],
        }

    def save(self, path: Path, step: int = 0) -> None:
        """Write the filled slots, position and sampling stream to ``path`` (.npz, atomically).

        ``step`` (the training step) is stored so a resume can check the buffer matches its state.
        """
        n = self.size
        arrays = {f"obs.{k}": v[:n] for k, v in self.obs.items()}
        arrays |= {f"next_obs.{k}": v[:n] for k, v in self.next_obs.items()}
        state = json.dumps({"pos": self.pos, "size": n, "capacity": self.capacity, "step": step,
                            "rng": self.rng.bit_generator.state})
        arrays |= {"actions": self.actions[:n], "rewards": self.rewards[:n],
                   "terminated": self.terminated[:n]}
        _atomic_write(path, lambda f: np.savez(f, state=np.array(state), **arrays))

    def load(self, path: Path) -> int:
        """Restore what :meth:`save` wrote (into a buffer of the same capacity and keys); return its step."""
        with np.load(path, allow_pickle=False) as data:
            state = json.loads(str(data["state"]))
            if state["capacity"] != self.capacity:
                raise SpikeprofError(f"{path}: replay capacity {state['capacity']} != {self.capacity}")
            n = state["size"]
            for k in self.keys:
                self.obs[k][:n] = data[f"obs.{k}"]
                self.next_obs[k][:n] = data[f"next_obs.{k}"]
            self.actions[:n] = data["actions"]
            self.rewards[:n] = data["rewards"]
            self.terminated[:n] = data["terminated"]
        self.pos, self.size = state["pos"], n
        self.rng.bit_generator.state = state["rng"]
        return int(state["step"])


# --------------------------------------------------------------------------------------------
# TD target and loss
# --------------------------------------------------------------------------------------------


def td_target(target_net: nn.Module, rewards: torch.Tensor, next_obs: dict[str, torch.Tensor],
              terminated: torch.Tensor, gamma: float) -> torch.Tensor:
    """``r + gamma * max_a' Q_target(s', a')``, with no bootstrap where ``terminated`` (shape (B,))."""
    with torch.no_grad():
        next_max = target_net(next_obs).max(dim=1).values
        return rewards + gamma * next_max * (~terminated).to(next_max.dtype)


def dqn_loss(q_net: nn.Module, target_net: nn.Module, batch: dict[str, Any], gamma: float) -> torch.Tensor:
    """Huber (smooth L1, delta 1) loss between ``Q(s, a)`` and the TD target, mean over the batch."""
    target = td_target(target_net, batch["rewards"], batch["next_obs"], batch["terminated"], gamma)
    q_taken = q_net(batch["obs"]).gather(1, batch["actions"].unsqueeze(1)).squeeze(1)
    return F.smooth_l1_loss(q_taken, target)


def batch_to_torch(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    """The numpy batch of :meth:`ReplayBuffer.sample` as tensors on ``device`` (images stay uint8)."""

    def move(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(a).to(device, non_blocking=True)

    return {
        "obs": {k: move(v) for k, v in batch["obs"].items()},
        "next_obs": {k: move(v) for k, v in batch["next_obs"].items()},
        "actions": move(batch["actions"]),
        "rewards": move(batch["rewards"]),
        "terminated": move(batch["terminated"]),
    }


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------

RUN_FILES = ("config.json", "model.pt", "trainer_state.pt", "replay.npz", "train.csv", "eval.csv")
TRAIN_COLUMNS = ("step", "episode", "return", "length", "crashed", "epsilon", "loss", "updates",
                 "steps_per_s", "wall_s")
EVAL_COLUMNS = ("step", "episodes", "return_mean", "return_std", "crash_per_step", "crash_per_episode",
                "speed_mean", "length_mean", "eval_s", "wall_s")


def _atomic_write(path: Path, write: Callable[[Any], None], mode: str = "wb") -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, mode) as f:
            write(f)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _write_csv(path: Path, columns: tuple[str, ...], rows: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    _atomic_write(path, lambda f: f.write(buf.getvalue()), mode="w")


def _read_csv(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def holds_run(out: Path) -> bool:
    """True when ``out`` contains any file a training run writes."""
    return any((out / name).exists() for name in RUN_FILES) or (out / "checkpoints").is_dir()


# --------------------------------------------------------------------------------------------
# Environments
# --------------------------------------------------------------------------------------------


def _worker_env(scenario: str, preset: str, modalities: tuple[str, ...]) -> Any:
    """Make one environment; in a worker process, leave Ctrl-C to the learner (it checkpoints)."""
    from spikeprof.sim.envs import make_env

    if multiprocessing.parent_process() is not None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    return make_env(scenario, preset, modalities=modalities)


def make_vector_env(scenario: str, preset: str, modalities: tuple[str, ...], num_envs: int,
                    asynchronous: bool) -> Any:
    """``num_envs`` copies of the environment with same-step autoreset (final obs in ``info``)."""
    import functools

    import gymnasium as gym

    fns = [functools.partial(_worker_env, scenario, preset, modalities) for _ in range(num_envs)]
    mode = gym.vector.AutoresetMode.SAME_STEP
    if asynchronous:
        return gym.vector.AsyncVectorEnv(fns, context="forkserver", autoreset_mode=mode)
    return gym.vector.SyncVectorEnv(fns, autoreset_mode=mode)


def final_observations(next_obs: Mapping[str, np.ndarray], infos: Mapping[str, Any],
                       done: np.ndarray) -> dict[str, np.ndarray]:
    """The observation each environment reached in this step, for the replay buffer.

    With same-step autoreset the vector env returns the *next episode's first* observation for
    an environment whose episode just ended; the observation the episode ended on is in
    ``infos["final_obs"]``. Truncated transitions bootstrap from it, so it must be stored.
    """
    real = {k: np.array(v, copy=True) for k, v in next_obs.items()}
    for i in np.flatnonzero(done):
        for k in real:
            real[k][i] = infos["final_obs"][i][k]
    return real


def reset_seeds(seed: int, step: int, num_envs: int) -> list[int]:
    """Seeds for resetting the training environments at ``step`` (0 at the start, later on resume).

    Drawn from a SeedSequence of (seed, step) so they do not collide with the evaluation seeds
    ``eval_seed + j`` nor between a run and its resumption.
    """
    return [int(s) for s in np.random.SeedSequence([seed, step]).generate_state(num_envs)]


# --------------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------------


class Interrupted(Exception):
    """Training stopped on Ctrl-C after writing its checkpoint (``step`` is where it stopped)."""

    def __init__(self, step: int, out: Path) -> None:
        super().__init__(f"interrupted at step {step}; checkpoint written to {out}; continue with --resume")
        self.step = step


@dataclass
class RunSpec:
    """What identifies a run (``config.json``): the agent, the task and the hyperparameters."""

    variant: str
    scenario: str
    preset: str
    seed: int
    dqn: DQNConfig

    def to_json(self) -> dict[str, Any]:
        from spikeprof import __version__

        return {"variant": self.variant, "scenario": self.scenario, "preset": self.preset, "seed": self.seed,
                "dqn": dataclasses.asdict(self.dqn), "spikeprof_version": __version__}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunSpec:
        dqn = DQNConfig(**data["dqn"])
        return cls(data["variant"], data["scenario"], data["preset"], int(data["seed"]), dqn)


def prepare_run(out: Path, *, variant: str | None, scenario: str | None, preset: str | None, seed: int | None,
                resume: bool, force: bool, **overrides: Any) -> RunSpec:
    """Validate everything a run needs before anything is written; return its spec.

    Fresh run: ``variant``, ``scenario``, ``preset`` required (``seed`` defaults to 0); refuses a
    folder that already holds a run unless ``force``. Resume: the spec comes from the folder's
    ``config.json``; any value given explicitly must match it.
    """
    from spikeprof.nets import VARIANTS
    from spikeprof.sim.presets import PRESETS, SCENARIOS

    if resume and force:
        raise SpikeprofError("--resume and --force exclude each other")
    if out.exists() and not out.is_dir():
        raise SpikeprofError(f"output path exists and is not a folder: {out}")
    if resume:
        if not (out / "config.json").exists() or not (out / "trainer_state.pt").exists():
            raise SpikeprofError(f"nothing to resume in {out} (no config.json and trainer_state.pt)")
        spec = RunSpec.from_json(json.loads((out / "config.json").read_text()))
        given = {"variant": variant, "env": scenario, "preset": preset, "seed": seed, **overrides}
        stored = {"variant": spec.variant, "env": spec.scenario, "preset": spec.preset, "seed": spec.seed,
                  "steps": spec.dqn.total_timesteps, **dataclasses.asdict(spec.dqn)}
        for name, value in given.items():
            if value is not None and value != stored[name]:
                raise SpikeprofError(f"--resume continues the run in {out} as it was started: its "
                                     f"{name.replace('_', '-')} is {stored[name]!r}, not {value!r}")
        return spec
    if variant is None or scenario is None or preset is None:
        raise SpikeprofError("a new run needs --variant, --env and --preset")
    check_choice("variant", variant, VARIANTS)
    check_choice("env", scenario, SCENARIOS)
    check_choice("preset", preset, PRESETS)
    seed = 0 if seed is None else seed
    if seed < 0:
        raise SpikeprofError(f"seed must be >= 0, got {seed}")
    if "steps" in overrides:
        overrides["total_timesteps"] = overrides.pop("steps")
    dqn = get_config(preset, **overrides)
    if holds_run(out) and not force:
        raise SpikeprofError(f"{out} already holds a run; pass --resume to continue it or --force to replace"
                             " it")
    return RunSpec(variant, scenario, preset, seed, dqn)


def _clear_run(out: Path) -> None:
    for name in RUN_FILES:
        (out / name).unlink(missing_ok=True)
    ckpts = out / "checkpoints"
    if ckpts.is_dir():
        for p in ckpts.glob("step_*.pt"):
            p.unlink()


class _StopFlag:
    """First Ctrl-C asks the loop to stop at the next safe point; a second one interrupts at once."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: Any = None

    def __enter__(self) -> _StopFlag:
        try:
            self._previous = signal.signal(signal.SIGINT, self._handle)
        except ValueError:  # not the main thread: no handler, Ctrl-C behaves as usual
            self._previous = None
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc: Any) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def train(spec: RunSpec, out: Path, *, resume: bool = False, device: str = "auto", quiet: bool = False,
          torch_threads: int | None = None, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run (or continue) the DQN training described by ``spec``, writing the run folder ``out``.

    Returns the last evaluation row. Raises :class:`Interrupted` after a Ctrl-C (its checkpoint
    written) and SpikeprofError for bad input. ``torch_threads`` defaults to the cores left over
    by the environment workers (at least 1).
    """
    from spikeprof import nets
    from spikeprof.rl import checkpoint
    from spikeprof.rl.rollout import greedy_policy, run_episodes, summarize
    from spikeprof.sim.envs import make_env

    cfg = spec.dqn
    dev = resolve_device(device)
    # pygame's SDL would otherwise catch SIGTERM (turning it into an unread quit event) and SIGINT.
    os.environ.setdefault("SDL_NO_SIGNAL_HANDLERS", "1")
    if torch_threads is None:
        workers = cfg.num_envs if cfg.async_envs else 0
        torch_threads = max(1, (os.cpu_count() or 1) - workers)
    torch.set_num_threads(torch_threads)

    # The environments compute only the observations the network reads.
    keys = tuple(nets.INPUT_KEYS[spec.variant])
    eval_env = make_env(spec.scenario, spec.preset, modalities=keys)
    obs_space = eval_env.observation_space
    torch.manual_seed(spec.seed)
    q_net = nets.build(spec.variant, obs_space).to(dev)
    target_net = nets.build(spec.variant, obs_space).to(dev)
    optimizer = torch.optim.Adam(q_net.parameters(), lr=cfg.learning_rate)
    rb = ReplayBuffer(cfg.buffer_size, obs_space, seed=spec.seed)
    rng = np.random.default_rng(spec.seed)  # exploration draws

    out.mkdir(parents=True, exist_ok=True)
    (out / "checkpoints").mkdir(exist_ok=True)
    step, episode, updates = 0, 0, 0
    if resume:
        try:
            state = torch.load(out / "trainer_state.pt", map_location=dev, weights_only=True)
            q_net.load_state_dict(state["q_net"])
            target_net.load_state_dict(state["target_net"])
            optimizer.load_state_dict(state["optimizer"])
            step, episode, updates = int(state["step"]), int(state["episode"]), int(state["updates"])
            replay_step = rb.load(out / "replay.npz")
            if replay_step != step:
                raise ValueError(f"replay.npz is from step {replay_step}, trainer_state.pt from step {step}")
        except (OSError, RuntimeError, KeyError, ValueError, EOFError) as exc:
            eval_env.close()
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise SpikeprofError(f"cannot resume from {out}: {first}") from None
        if step >= cfg.total_timesteps:
            eval_env.close()
            raise SpikeprofError(f"the run in {out} is complete ({step} of {cfg.total_timesteps} steps)")
        rng.bit_generator.state = json.loads(state["numpy_rng"])
        torch.set_rng_state(state["torch_rng"])
        train_rows = [r for r in _read_csv(out / "train.csv") if int(r["step"]) <= step]
        eval_rows = [r for r in _read_csv(out / "eval.csv") if int(r["step"]) <= step]
        wall_offset = float(state["wall_s"])
    else:
        _clear_run(out)
        target_net.load_state_dict(q_net.state_dict())
        train_rows, eval_rows, wall_offset = [], [], 0.0
        text = json.dumps(spec.to_json(), indent=2) + "\n"
        _atomic_write(out / "config.json", lambda f: f.write(text), "w")
    target_net.eval()
    q_net.train()
    envs = make_vector_env(spec.scenario, spec.preset, keys, cfg.num_envs, cfg.async_envs)

    t_start = time.perf_counter()

    def wall() -> float:
        return wall_offset + time.perf_counter() - t_start

    def write_checkpoint() -> None:
        # torch_version as a plain str: torch's own TorchVersion object does not load with weights_only.
        meta = {"steps": step, "episodes": episode, "updates": updates, "seed": spec.seed,
                "dqn": dataclasses.asdict(cfg), "wall_s": round(wall(), 1),
                "torch_version": str(torch.__version__)}
        rb.save(out / "replay.npz", step)
        step_path = out / "checkpoints" / f"step_{step:07d}.pt"
        checkpoint.save(step_path, q_net, scenario=spec.scenario, preset=spec.preset, meta=meta)
        checkpoint.save(out / "model.pt", q_net, scenario=spec.scenario, preset=spec.preset, meta=meta)
        state = {"q_net": q_net.state_dict(), "target_net": target_net.state_dict(),
                 "optimizer": optimizer.state_dict(), "step": step, "episode": episode, "updates": updates,
                 "numpy_rng": json.dumps(rng.bit_generator.state), "torch_rng": torch.get_rng_state(),
                 "wall_s": wall()}
        # Written last: it is the record that the files above belong to one consistent step.
        _atomic_write(out / "trainer_state.pt", lambda f: torch.save(state, f))
        flush_logs()

    def flush_logs() -> None:
        _write_csv(out / "train.csv", TRAIN_COLUMNS, train_rows)
        _write_csv(out / "eval.csv", EVAL_COLUMNS, eval_rows)

    def evaluate() -> dict[str, Any]:
        t0 = time.perf_counter()
        policy = greedy_policy(q_net, str(dev), seed=cfg.eval_seed)
        try:
            stats = run_episodes(policy, spec.scenario, spec.preset, cfg.eval_episodes, cfg.eval_seed,
                                 env=eval_env)
        finally:
            policy.release()
            q_net.train()
        row = {"step": step, **summarize(stats), "eval_s": round(time.perf_counter() - t0, 2),
               "wall_s": round(wall(), 1)}
        eval_rows.append(row)
        log(f"eval step {step}: return {row['return_mean']:.2f} +- {row['return_std']:.2f}, "
            f"crashes/episode {row['crash_per_episode']:.2f}, speed {row['speed_mean']:.1f} m/s, "
            f"length {row['length_mean']:.1f}")
        return row

    def greedy_actions(obs: dict[str, np.ndarray]) -> np.ndarray:
        q_net.eval()  # BatchNorm: use running statistics, do not update them from 1-2 samples
        with torch.no_grad():
            q = q_net({k: torch.from_numpy(obs[k]).to(dev) for k in keys})
        q_net.train()
        return q.argmax(dim=1).cpu().numpy()

    progress = None
    if not quiet:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        progress = Progress(TextColumn("[bold]train[/bold]"), BarColumn(), MofNCompleteColumn(),
                            TextColumn("{task.fields[rate]:.1f} steps/s  eps {task.fields[eps]:.2f}  "
                                       "return {task.fields[ret]}"), TimeRemainingColumn())
        log = progress.console.print  # noqa: F811 - log lines above the bar
    task = None

    obs, _ = envs.reset(seed=reset_seeds(spec.seed, step, cfg.num_envs))
    ep_return = np.zeros(cfg.num_envs)
    ep_length = np.zeros(cfg.num_envs, np.int64)
    recent_returns: deque[float] = deque(maxlen=20)
    loss_sum = torch.zeros((), device=dev)
    loss_count = 0
    rate_clock, rate_step, rate = time.perf_counter(), step, 0.0
    last_flush = time.perf_counter()
    last_eval = None
    try:
        with _StopFlag() as stop:
            if progress is not None:
                progress.start()
                task = progress.add_task("train", total=cfg.total_timesteps, completed=step, rate=0.0,
                                         eps=cfg.epsilon(step), ret="-")
            while step < cfg.total_timesteps:
                if stop.requested:
                    write_checkpoint()
                    raise Interrupted(step, out)
                epsilon = cfg.epsilon(step)
                explore = rng.random(cfg.num_envs) < epsilon
                actions = rng.integers(0, 5, cfg.num_envs)
                if not explore.all():
                    actions = np.where(explore, actions, greedy_actions(obs))

                # Learn while the workers simulate: the updates use transitions up to the last step.
                if cfg.async_envs:
                    envs.step_async(actions)
                new_step = step + cfg.num_envs
                if new_step > cfg.learning_starts and len(rb) > 0:
                    n_updates = new_step // cfg.train_frequency - step // cfg.train_frequency
                    for _ in range(n_updates):
                        batch = batch_to_torch(rb.sample(cfg.batch_size), dev)
                        loss = dqn_loss(q_net, target_net, batch, cfg.gamma)
                        optimizer.zero_grad(set_to_none=True)
                        loss.backward()
                        optimizer.step()
                        loss_sum += loss.detach()
                        loss_count += 1
                        updates += 1
                    if new_step // cfg.target_network_frequency > step // cfg.target_network_frequency:
                        target_net.load_state_dict(q_net.state_dict())
                if cfg.async_envs:
                    next_obs, rewards, terminated, truncated, infos = envs.step_wait()
                else:
                    next_obs, rewards, terminated, truncated, infos = envs.step(actions)

                done = terminated | truncated
                rb.add(obs, final_observations(next_obs, infos, done), actions, rewards, terminated)
                obs = next_obs
                ep_return += rewards
                ep_length += 1
                step = new_step

                now = time.perf_counter()
                if now - rate_clock >= 5.0:
                    rate, rate_clock, rate_step = (step - rate_step) / (now - rate_clock), now, step
                for i in np.flatnonzero(done):
                    episode += 1
                    recent_returns.append(float(ep_return[i]))
                    crashed = bool(infos["final_info"]["crashed"][i])
                    train_rows.append({
                        "step": step, "episode": episode, "return": round(float(ep_return[i]), 4),
                        "length": int(ep_length[i]), "crashed": int(crashed), "epsilon": round(epsilon, 4),
                        "loss": round(float(loss_sum) / loss_count, 6) if loss_count else "",
                        "updates": updates, "steps_per_s": round(rate, 2), "wall_s": round(wall(), 1)})
                    loss_sum.zero_()
                    loss_count = 0
                    ep_return[i], ep_length[i] = 0.0, 0

                if step // cfg.eval_every > (step - cfg.num_envs) // cfg.eval_every:
                    last_eval = evaluate()
                if step // cfg.checkpoint_every > (step - cfg.num_envs) // cfg.checkpoint_every:
                    write_checkpoint()
                elif now - last_flush > 30:
                    flush_logs()
                    last_flush = now
                if progress is not None:
                    ret = f"{np.mean(recent_returns):.2f}" if recent_returns else "-"
                    progress.update(task, completed=step, rate=rate, eps=epsilon, ret=ret)

            if last_eval is None or last_eval["step"] != step:
                last_eval = evaluate()
            write_checkpoint()
    finally:
        if progress is not None:
            progress.stop()
        envs.close()
        eval_env.close()
    log(f"done: {step} steps, {episode} episodes, {updates} updates in {wall():.0f} s; "
        f"checkpoint {out / 'model.pt'}")
    return last_eval
