"""Evaluation rollouts: run a policy for whole episodes and collect per-episode statistics.

A *policy* is any callable ``policy(obs) -> action`` on one (unbatched) observation dict from
:func:`spikeprof.sim.envs.make_env`. Policies that use randomness also have ``reset(seed)``, which
:func:`run_episodes` calls before every episode, so that episode ``i`` of a run with seed ``s``
is reproducible on its own: the environment is reset with seed ``s + i`` and the policy is
reseeded with ``s + i``.

Three policies are provided: :func:`greedy_policy` (argmax of a network's Q-values; the spiking
nets' Bernoulli rate encoder draws from a stream seeded by the policy), :func:`idle_policy`
(always IDLE) and :func:`random_policy` (uniform over the actions of :mod:`spikeprof.sim.actions`).
The profiler wraps these rollouts, so they are kept minimal: no logging, no files.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from spikeprof.errors import check_positive
from spikeprof.sim.actions import IDLE, NUM_ACTIONS

Policy = Callable[[dict[str, np.ndarray]], int]


@dataclass(frozen=True)
class EpisodeStats:
    """What one episode gave. Units: return in reward units, speed in m/s, length in decision steps."""

    episode: int  # index within the run, 0-based
    seed: int  # seed the environment was reset with
    ret: float  # sum of rewards
    length: int  # decision (policy) steps
    crashed: bool  # the ego vehicle crashed at some step of the episode
    crashes: int  # decision steps at which ``info["crashed"]`` went from False to True
    mean_speed: float  # mean of ``info["speed"]`` over the episode's steps, m/s

    def as_row(self) -> dict[str, Any]:
        """The statistics as a flat dict (one CSV row); ``ret`` is written as ``return``."""
        row = asdict(self)
        row["return"] = row.pop("ret")
        return row


EPISODE_COLUMNS = ("episode", "seed", "return", "length", "crashed", "crashes", "mean_speed")
"""Columns of an episodes CSV (``evaluate --out``, a sweep trial's ``evaluate.csv``)."""


def episodes_csv(stats: Iterable[EpisodeStats]) -> str:
    """The episodes as CSV text, one row each, ``crashed`` as 0/1 (as in ``train.csv``)."""
    from spikeprof.files import csv_text

    return csv_text(({**s.as_row(), "crashed": int(s.crashed)} for s in stats), EPISODE_COLUMNS)


def summarize(stats: Iterable[EpisodeStats]) -> dict[str, float]:
    """Mean and spread over episodes.

    ``return_std`` is the population standard deviation (ddof 0); ``crash_per_step`` is the
    total number of crashes divided by the total number of decision steps, ``crash_per_episode``
    the fraction of episodes that ended in (or contained) a crash; ``speed_mean`` averages the
    per-episode mean speeds (m/s).
    """
    stats = list(stats)
    if not stats:
        raise ValueError("summarize() needs at least one episode")
    returns = np.array([s.ret for s in stats], dtype=np.float64)
    steps = sum(s.length for s in stats)
    return {
        "episodes": len(stats),
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std()),
        "crash_per_step": sum(s.crashes for s in stats) / max(steps, 1),
        "crash_per_episode": sum(s.crashed for s in stats) / len(stats),
        "speed_mean": float(np.mean([s.mean_speed for s in stats])),
        "length_mean": steps / len(stats),
    }


def run_episode(env: Any, policy: Policy, seed: int, episode: int = 0) -> EpisodeStats:
    """Play one episode of ``env`` (reset with ``seed``) with ``policy``; return its statistics."""
    if hasattr(policy, "reset"):
        policy.reset(seed)
    obs, _ = env.reset(seed=seed)
    ret, length, crashes, speeds = 0.0, 0, 0, []
    was_crashed = False
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        ret += float(reward)
        length += 1
        speeds.append(float(info["speed"]))
        crashed = bool(info["crashed"])
        crashes += crashed and not was_crashed
        was_crashed = crashed
        if terminated or truncated:
            break
    return EpisodeStats(episode, seed, ret, length, crashes > 0, crashes, float(np.mean(speeds)))


def run_episodes(
    policy: Policy,
    scenario: str,
    preset: str,
    episodes: int,
    seed: int,
    *,
    env: Any = None,
    progress: bool = False,
) -> list[EpisodeStats]:
    """Play ``episodes`` episodes; episode ``i`` resets the environment (and policy) with ``seed + i``.

    ``env`` may be passed to reuse an environment made by ``make_env(scenario, preset)`` (it is
    then not closed); otherwise one is made with the modalities the policy declares in
    ``policy.input_keys`` (all four paper modalities when it declares none) and closed at the end.
    ``progress`` shows a rich progress bar on stderr.
    """
    check_positive("episodes", episodes)
    own_env = env is None
    if own_env:
        from spikeprof.sim.envs import make_env

        keys = getattr(policy, "input_keys", None)
        env = make_env(scenario, preset, **({"modalities": tuple(keys)} if keys else {}))
    try:
        if not progress:
            return [run_episode(env, policy, seed + i, i) for i in range(episodes)]
        from rich.console import Console
        from rich.progress import Progress

        stats = []
        with Progress(transient=True, console=Console(stderr=True)) as bar:
            task = bar.add_task(f"{scenario} episodes", total=episodes)
            for i in range(episodes):
                stats.append(run_episode(env, policy, seed + i, i))
                bar.advance(task)
        return stats
    finally:
        if own_env:
            env.close()


class GreedyPolicy:
    """argmax_a Q(obs, a) of a network built by :func:`spikeprof.nets.build`.

    The network's forward takes the raw uint8 images; this class only adds the batch axis,
    moves them to ``device`` and runs the forward in eval mode under ``torch.no_grad()``.
    The spiking nets' Bernoulli rate encoders are switched to a private generator seeded by
    ``seed`` / :meth:`reset` (:func:`spikeprof.nets.encoding.seed_encoders`), so the same seed gives
    the same actions whatever else used the global torch RNG, on CPU and GPU alike.
    :meth:`release` hands the encoders back to the global RNG (training does this after each
    evaluation).
    """

    def __init__(self, model: Any, device: str = "cpu", seed: int = 0) -> None:
        import torch

        self.model = model.to(device).eval()
        self.device = torch.device(device)
        self.input_keys: tuple[str, ...] = tuple(model.input_keys)
        self.reset(seed)

    def reset(self, seed: int) -> None:
        """Restart the encoders' random stream at ``seed``."""
        from spikeprof.nets.encoding import seed_encoders

        seed_encoders(self.model, seed)

    def release(self) -> None:
        """Let the model's encoders draw from the global torch RNG again."""
        from spikeprof.nets.encoding import seed_encoders

        seed_encoders(self.model, None)

    def q_values(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Q-values ``(NUM_ACTIONS,)`` of one observation, float32."""
        import torch

        batch = {k: torch.from_numpy(np.asarray(obs[k]))[None].to(self.device) for k in self.input_keys}
        with torch.no_grad():
            q = self.model(batch)
        return q[0].float().cpu().numpy()

    def __call__(self, obs: dict[str, np.ndarray]) -> int:
        return int(np.argmax(self.q_values(obs)))


def greedy_policy(model: Any, device: str = "cpu", seed: int = 0) -> GreedyPolicy:
    """The greedy policy of ``model`` (see :class:`GreedyPolicy`)."""
    return GreedyPolicy(model, device, seed)


def idle_policy() -> Policy:
    """Always IDLE: the baseline a learned highway policy must beat."""

    def policy(obs: dict[str, np.ndarray]) -> int:
        return IDLE

    policy.input_keys = ("speed",)  # the cheapest observation to build
    return policy


class RandomPolicy:
    """Uniformly random actions from a numpy generator seeded by ``seed`` / :meth:`reset`."""

    input_keys = ("speed",)

    def __init__(self, seed: int = 0) -> None:
        self.reset(seed)

    def reset(self, seed: int) -> None:
        """Restart the action stream at ``seed``."""
        self._rng = np.random.default_rng(seed)

    def __call__(self, obs: dict[str, np.ndarray]) -> int:
        return int(self._rng.integers(NUM_ACTIONS))


def random_policy(seed: int = 0) -> RandomPolicy:
    """Uniformly random actions (see :class:`RandomPolicy`)."""
    return RandomPolicy(seed)
