"""The training environments: ``num_envs`` copies in one gymnasium vector env, and their seeds.

Same-step autoreset: an environment whose episode ends is reset in the same ``step`` call, and
the observation the episode ended on comes back in ``infos["final_obs"]``
(:func:`final_observations` puts it back for the replay buffer).
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing
import os
import signal
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np

# Scheduling priority of the env workers below the learner's (``os.nice`` increment). The learner's
# updates are a run's critical path: sharing 2 cores with the learner at equal priority, the workers
# stretched its updates. Niced, they still get every cycle the
# learner leaves (the scheduler wastes none), only not the learner's. No effect with idle cores.
WORKER_NICE = 10


def _worker_env(scenario: str, preset: str, modalities: tuple[str, ...]) -> Any:
    """Make one environment; in a worker process, leave Ctrl-C to the learner (it checkpoints) and
    step back in priority (``WORKER_NICE``)."""
    from spikeprof.sim.envs import make_env

    if multiprocessing.parent_process() is not None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with contextlib.suppress(OSError, AttributeError):  # not permitted, or no os.nice (Windows)
            os.nice(WORKER_NICE)
    return make_env(scenario, preset, modalities=modalities)


def make_vector_env(scenario: str, preset: str, modalities: tuple[str, ...], num_envs: int,
                    asynchronous: bool) -> Any:
    """``num_envs`` copies of the environment with same-step autoreset (final obs in ``info``)."""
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
