"""DQN hyperparameters: one dataclass, one value per preset, the epsilon schedule.

Each field of :class:`DQNConfig` carries its help text in ``metadata["help"]``; the ``train``
command makes one ``--field-name`` option per field from it (:mod:`spikeprof.cli.options`), so a
new hyperparameter needs only a new field here. The field names are those of CleanRL and of the
run folders' ``config.json`` (``dqn``), and must stay as they are for old runs to load.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from spikeprof.errors import SpikeprofError, check_choice, check_positive, check_seed


def _hyper(default: Any, doc: str) -> Any:
    return field(default=default, metadata={"help": doc})


@dataclass(frozen=True)
class DQNConfig:
    """DQN hyperparameters, named as in CleanRL; defaults are the paper's Appendix C table.

    Steps are environment transitions summed over all parallel environments (the paper's
    "training steps"). The authors' code used ``batch_size=32``; the table says 64, used here.
    """

    total_timesteps: int = _hyper(100_000, "Environment steps of the run, all environments together")
    buffer_size: int = _hyper(50_000, "Replay buffer capacity, transitions")
    batch_size: int = _hyper(64, "Transitions per gradient update (authors' code: 32)")
    gamma: float = _hyper(0.99, "Discount factor")
    learning_rate: float = _hyper(1e-4, "Adam learning rate")
    target_network_frequency: int = _hyper(100, "Env steps between hard copies online -> target network")
    start_e: float = _hyper(1.0, "Exploration rate (epsilon) at step 0")
    end_e: float = _hyper(0.1, "Exploration rate at the end of the decay")
    exploration_fraction: float = _hyper(0.7, "Fraction of the run over which epsilon decays linearly")
    learning_starts: int = _hyper(1000, "Env steps of warm-up before the first update")
    train_frequency: int = _hyper(1, "Env steps per gradient update")
    num_envs: int = _hyper(1, "Parallel training environments")
    async_envs: bool = _hyper(
        True, "Environments in worker processes (simulation overlaps learning; the same run as without)")
    eval_every: int = _hyper(5000, "Env steps between greedy evaluations")
    eval_episodes: int = _hyper(20, "Episodes per evaluation (paper: 20 test scenarios)")
    eval_seed: int = _hyper(0, "Evaluation episode j resets with eval-seed + j: the same scenarios each time")
    checkpoint_every: int = _hyper(5000, "Env steps between checkpoints")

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
        check_seed(self.eval_seed, "eval-seed")
        return self

    def epsilon(self, step: int) -> float:
        """Exploration rate at ``step`` (linear over ``exploration_fraction`` of the run)."""
        duration = self.exploration_fraction * self.total_timesteps
        return linear_schedule(self.start_e, self.end_e, duration, step)


#: Per-preset hyperparameters; ``cpu`` is the paper's table reduced to fit 2 CPU cores.
DQN_PRESETS: dict[str, DQNConfig] = {
    "paper": DQNConfig(),
    "cpu": DQNConfig(
        # A full spiking run must fit in 45 minutes on 2 cores (epsilon still decays over 70 %).
        total_timesteps=20_000,
        # The authors' code; halves the cost of an update.
        batch_size=32,
        # highway-env's own DQN settings for highway-fast: with 0.99 / 1e-4 and 1,250 updates an
        # ANN pilot still drove always-FASTER into crashes (eval return 5.6), with these 23.6.
        gamma=0.8,
        learning_rate=5e-4,
        # A spiking update (batch 32, T = 5) is the run's main cost: one per 4 steps, as the paper.
        train_frequency=4,
        # In worker processes: simulation overlaps learning on the second core.
        num_envs=2,
        eval_every=5000,
        # Halves the evaluation time.
        eval_episodes=10,
    ),
}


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
