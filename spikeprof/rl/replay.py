"""The replay buffer: uniform replay of the last transitions, saved and restored exactly for ``--resume``."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from spikeprof.errors import SpikeprofError
from spikeprof.files import atomic_write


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
        atomic_write(path, lambda handle: np.savez(handle, state=np.array(state), **arrays))

    @staticmethod
    def stored_step(path: Path) -> int:
        """The training step a buffer file of :meth:`save` was written at (reads its state only)."""
        with np.load(path, allow_pickle=False) as data:
            return int(json.loads(str(data["state"]))["step"])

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
