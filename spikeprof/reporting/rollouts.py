"""Profile a trained agent over greedy evaluation rollouts (the numbers ``spikeprof profile`` reports)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import ProfileResult
from spikeprof.profiler.energy.models import parameter_bytes
from spikeprof.reporting import profile_worker
from spikeprof.reporting.net_rules import profile_net
from spikeprof.rl.rollout import EpisodeStats, greedy_policy, run_episodes, summarize


@dataclass(frozen=True)
class RolloutProfile:
    """One model profiled over ``episodes`` greedy episodes (episode i resets with ``seed + i``).

    ``result`` holds totals over all decisions; ``decisions`` (= forwards of the model, one per
    environment step) normalises them per decision. ``param_bytes``: {layer: bytes of its own
    parameters} (``energy.models.parameter_bytes``), where the memory estimators place its weights
    (None: unknown, the estimators' upper bound).
    """

    name: str
    variant: str
    scenario: str
    preset: str
    num_steps: int
    seed: int
    episodes: tuple[EpisodeStats, ...]
    result: ProfileResult
    meta: dict[str, Any] = field(default_factory=dict)
    param_bytes: dict[str, int] | None = None

    @property
    def decisions(self) -> int:
        return sum(ep.length for ep in self.episodes)

    @property
    def summary(self) -> dict[str, float]:
        """Episode statistics (see ``spikeprof.rl.rollout.summarize``)."""
        return summarize(self.episodes)


def profile_rollouts(
    model: nn.Module,
    *,
    name: str,
    scenario: str,
    preset: str,
    episodes: int,
    seed: int,
    device: str = "cpu",
    progress: bool = False,
    meta: dict[str, Any] | None = None,
    overlap: bool | None = None,
) -> RolloutProfile:
    """Run greedy episodes of ``model`` with the profiler on; every forward is one decision.

    ``overlap``: count in a worker process while the environment steps (``profile_worker``: the
    same counts, checked by the actions; networks of ``nets.build`` only); ``None`` (default): for
    such a network when ``device`` is the CPU, this process may use two CPUs or more and the system
    is POSIX. Otherwise the profiler runs in this process, on the forwards that choose the actions.

    Raises ``SpikeprofError`` if the profiler did not see exactly one forward per decision
    (a model that bypasses its own ``forward`` would otherwise be under-counted silently).
    """
    if overlap is None:
        overlap = (
            profile_worker.SUPPORTED
            and device == "cpu"
            and profile_worker.usable_cpus() >= 2
            and profile_worker.can_rebuild(model)
        )
    elif overlap and device != "cpu":
        raise SpikeprofError(f"overlapped profiling runs on the CPU only, not on {device!r}")
    policy = greedy_policy(model, device=device, seed=seed)
    param_bytes = parameter_bytes(policy.model)
    try:
        if overlap:
            result, stats = _profile_in_worker(policy, name, scenario, preset, episodes, seed, progress)
        else:
            with profile_net(policy.model) as prof:
                stats = run_episodes(policy, scenario, preset, episodes, seed, progress=progress)
            result = prof.result()
    finally:
        policy.release()
    decisions = sum(ep.length for ep in stats)
    if result.forwards != decisions:
        raise SpikeprofError(
            f"model {name!r}: the profiler saw {result.forwards} forwards for {decisions} decisions"
        )
    return RolloutProfile(
        name=name,
        variant=str(getattr(model, "variant", type(model).__name__)),
        scenario=scenario,
        preset=preset,
        num_steps=int(getattr(model, "num_steps", 1)),
        seed=seed,
        episodes=tuple(stats),
        result=result,
        meta=dict(meta or {}),
        param_bytes=param_bytes,
    )


def _profile_in_worker(policy, name: str, scenario: str, preset: str, episodes: int, seed: int,
                       progress: bool) -> tuple[ProfileResult, list[EpisodeStats]]:
    """The episodes played with ``policy``'s plain forwards, counted by a ``ProfileWorker``.

    The two processes share this one's torch threads: OpenMP threads that outnumber the cores spin
    against each other, which slows both processes many times over (measured: benchmarks/RESULTS.md)."""
    threads = torch.get_num_threads()
    share = max(1, threads // 2)
    worker = profile_worker.shared_worker()
    done = False
    torch.set_num_threads(share)
    try:
        worker.begin(policy.model, share)
        mirrored = profile_worker.MirroredPolicy(policy, worker)
        stats = run_episodes(mirrored, scenario, preset, episodes, seed, progress=progress)
        result, actions = worker.finish()
        done = True
    finally:
        torch.set_num_threads(threads)
        if not done:  # a failed or interrupted session ends the worker
            profile_worker.discard(worker)
    profile_worker.check_same_actions(mirrored.actions, actions, name)
    return result, stats
