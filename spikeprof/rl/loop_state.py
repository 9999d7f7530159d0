"""What the training loop carries: the :class:`Learner` (what the algorithm updates), the
:class:`Counters` (where the run stands, saved in every snapshot) and the :class:`LoopState`
(counters, logs, running episodes, meters: everything else the loop changes as it goes)."""

from __future__ import annotations

import copy
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn

from spikeprof import nets
from spikeprof.nets.encoding import seed_encoders
from spikeprof.rl.replay import ReplayBuffer
from spikeprof.rl.run_folder import RunSpec


@dataclass
class Counters:
    """Where a run stands: environment steps, finished episodes, gradient updates, seconds trained."""

    step: int = 0
    episode: int = 0
    updates: int = 0
    wall_s: float = 0.0


@dataclass
class Learner:
    """What the algorithm updates: online and target networks, Adam, replay, the exploration stream."""

    q_net: nn.Module
    target_net: nn.Module
    optimizer: torch.optim.Optimizer
    rb: ReplayBuffer
    rng: np.random.Generator  # exploration draws
    device: torch.device
    keys: tuple[str, ...]  # the observations the network reads
    # Picks the actions: a copy of q_net as it was before the current step's updates (eval mode;
    # its rate encoders draw from their own generator, so the actor thread and the updates never
    # share a random stream).
    actor: nn.Module
    actor_updates: int | None = None  # q_net's update count when actor was copied from it

    def sync_actor(self, updates: int) -> None:
        """Copy q_net's weights into the actor if q_net changed (``updates``) since the last copy."""
        if updates != self.actor_updates:
            self.actor.load_state_dict(self.q_net.state_dict())
            self.actor_updates = updates

    @classmethod
    def create(cls, spec: RunSpec, obs_space: Any, device: torch.device) -> Learner:
        """Fresh networks (the torch RNG seeded with the run's seed), optimiser, buffer and stream."""
        torch.manual_seed(spec.seed)
        q_net = nets.build(spec.variant, obs_space).to(device)
        target_net = nets.build(spec.variant, obs_space).to(device)
        # foreach: the per-parameter loop's numbers bit for bit, in fewer ops.
        optimizer = torch.optim.Adam(q_net.parameters(), lr=spec.dqn.learning_rate, foreach=True)
        rb = ReplayBuffer(spec.dqn.buffer_size, obs_space, seed=spec.seed)
        actor = copy.deepcopy(q_net).eval()
        seed_encoders(actor, spec.seed)
        return cls(q_net, target_net, optimizer, rb, np.random.default_rng(spec.seed), device,
                   tuple(nets.INPUT_KEYS[spec.variant]), actor)


@dataclass
class LoopState:
    """The training loop's mutable state: counters, logs, running episodes, the loss and rate meters."""

    counters: Counters
    train_rows: list[dict[str, Any]]
    eval_rows: list[dict[str, Any]]
    num_envs: int
    loss_sum: torch.Tensor  # losses since the last logged episode, summed on the device: no sync per update
    t_start: float = field(default_factory=time.perf_counter)
    ep_return: np.ndarray = field(init=False)  # reward units, per environment
    ep_length: np.ndarray = field(init=False)  # decision steps, per environment
    recent_returns: deque[float] = field(default_factory=lambda: deque(maxlen=20))
    loss_count: int = 0
    rate: float = 0.0  # env steps per second over the last >= 5 s
    rate_clock: float = field(default_factory=time.perf_counter)
    rate_step: int = 0
    last_flush: float = field(default_factory=time.perf_counter)

    def __post_init__(self) -> None:
        self.ep_return = np.zeros(self.num_envs)
        self.ep_length = np.zeros(self.num_envs, np.int64)
        self.rate_step = self.counters.step

    @property
    def step(self) -> int:
        return self.counters.step

    def wall(self) -> float:
        """Seconds of training, earlier sessions of a resumed run included."""
        return self.counters.wall_s + time.perf_counter() - self.t_start
