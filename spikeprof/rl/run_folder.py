"""A training run's folder: what identifies the run, checks before anything is written, and its logs.

Files (all written atomically through :mod:`spikeprof.files`):

- ``config.json``: variant, scenario, preset, seed and every hyperparameter (:class:`RunSpec`);
- ``model.pt``: the latest checkpoint (:func:`spikeprof.rl.checkpoint.save`), what
  ``spikeprof evaluate`` reads; ``checkpoints/step_NNNNNNN.pt``: one per checkpoint;
- ``trainer_state.pt`` and ``replay.npz``: what ``--resume`` needs besides the model
  (:mod:`spikeprof.rl.snapshot`);
- ``train.csv``: one row per finished training episode (:data:`TRAIN_COLUMNS`);
  ``eval.csv``: one row per evaluation (:data:`EVAL_COLUMNS`).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from spikeprof.errors import SpikeprofError, check_choice, check_seed
from spikeprof.files import atomic_write_text, csv_text, json_text, read_csv
from spikeprof.rl.config import DQNConfig, get_config

RUN_FILES = ("config.json", "model.pt", "trainer_state.pt", "replay.npz", "replay.next.npz", "train.csv",
             "eval.csv")
TRAIN_COLUMNS = ("step", "episode", "return", "length", "crashed", "epsilon", "loss", "updates",
                 "steps_per_s", "wall_s")
EVAL_COLUMNS = ("step", "episodes", "return_mean", "return_std", "crash_per_step", "crash_per_episode",
                "speed_mean", "length_mean", "eval_s", "wall_s")


@dataclass
class RunSpec:
    """What identifies a run (``config.json``): the agent, the task and the hyperparameters."""

    variant: str
    scenario: str
    preset: str
    seed: int
    dqn: DQNConfig

    def to_json(self) -> dict[str, Any]:
        """The ``config.json`` content."""
        from spikeprof import __version__

        return {"variant": self.variant, "scenario": self.scenario, "preset": self.preset, "seed": self.seed,
                "dqn": dataclasses.asdict(self.dqn), "spikeprof_version": __version__}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunSpec:
        """The spec stored by :meth:`to_json`."""
        dqn = DQNConfig(**data["dqn"])
        return cls(data["variant"], data["scenario"], data["preset"], int(data["seed"]), dqn)


def holds_run(out: Path) -> bool:
    """True when ``out`` contains any file a training run writes."""
    return any((out / name).exists() for name in RUN_FILES) or (out / "checkpoints").is_dir()


def prepare_run(out: Path, *, variant: str | None, scenario: str | None, preset: str | None, seed: int | None,
                resume: bool, force: bool, **overrides: Any) -> RunSpec:
    """Validate everything a run needs before anything is written; return its spec.

    Fresh run: ``variant``, ``scenario``, ``preset`` required (``seed`` defaults to 0); refuses a
    folder that already holds a run unless ``force``. Resume: the spec comes from the folder's
    ``config.json``; any value given explicitly must match it. ``overrides`` are
    :class:`DQNConfig` fields (None: the preset's value).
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
                  **dataclasses.asdict(spec.dqn)}
        for name, value in given.items():
            if name not in stored:
                raise SpikeprofError(f"unknown hyperparameter {name!r}; valid: {', '.join(sorted(stored))}")
            if value is not None and value != stored[name]:
                raise SpikeprofError(f"--resume continues the run in {out} as it was started: its "
                                     f"{name.replace('_', '-')} is {stored[name]!r}, not {value!r}")
        return spec
    if variant is None or scenario is None or preset is None:
        raise SpikeprofError("a new run needs --variant, --env and --preset")
    check_choice("variant", variant, VARIANTS)
    check_choice("env", scenario, SCENARIOS)
    check_choice("preset", preset, PRESETS)
    seed = 0 if seed is None else check_seed(seed)
    dqn = get_config(preset, **overrides)
    if holds_run(out) and not force:
        raise SpikeprofError(f"{out} already holds a run; pass --resume to continue it or --force to replace"
                             " it")
    return RunSpec(variant, scenario, preset, seed, dqn)


def start_run(out: Path, spec: RunSpec) -> None:
    """Make ``out`` a fresh run folder: remove a previous run's files, write ``config.json``."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "checkpoints").mkdir(exist_ok=True)
    clear_run(out)
    atomic_write_text(out / "config.json", json_text(spec.to_json()))


def clear_run(out: Path) -> None:
    """Delete the files a run wrote in ``out`` (``--force``); the folders stay."""
    for name in RUN_FILES:
        (out / name).unlink(missing_ok=True)
    ckpts = out / "checkpoints"
    if ckpts.is_dir():
        for p in ckpts.glob("step_*.pt"):
            p.unlink()


def write_logs(out: Path, train_rows: list[dict[str, Any]], eval_rows: list[dict[str, Any]]) -> None:
    """Rewrite ``train.csv`` and ``eval.csv`` with all rows so far."""
    atomic_write_text(out / "train.csv", csv_text(train_rows, TRAIN_COLUMNS))
    atomic_write_text(out / "eval.csv", csv_text(eval_rows, EVAL_COLUMNS))


def read_logs(out: Path, step: int) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The ``train.csv`` and ``eval.csv`` rows up to ``step`` (a resumed run drops the later ones)."""
    train_rows = [r for r in read_csv(out / "train.csv") if int(r["step"]) <= step]
    eval_rows = [r for r in read_csv(out / "eval.csv") if int(r["step"]) <= step]
    return train_rows, eval_rows
