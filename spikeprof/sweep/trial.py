"""One trial of a sweep, the unit of work: train, evaluate the final checkpoint, profile it.

Each phase makes the same library calls as the command of the same name, into the trial's folder
(``OUT/trials/<variant>-s<seed>/``):

1. **train** (``spikeprof train``: :func:`spikeprof.rl.run_folder.prepare_run`,
   :func:`spikeprof.rl.dqn.train`): ``config.json``, ``model.pt``, ``checkpoints/``,
   ``trainer_state.pt``, ``train.csv``, ``eval.csv``; once training is complete ``replay.npz``
   (``steps`` x 42 kB at the cpu preset: 840 MB for 2e4 steps) is deleted, as nothing needs it;
2. **evaluate** (``spikeprof evaluate``: :func:`spikeprof.rl.rollout.run_episodes`, greedy):
   ``evaluate.csv``, one row per episode, episode i reset with seed ``episode_seed + i``;
3. **profile** (``spikeprof profile``: :func:`spikeprof.reporting.rollouts.profile_rollouts`,
   :func:`spikeprof.reporting.report.write_report`, fp32 energy table): ``profile/`` with
   ``layers.csv``, ``timesteps.csv``, ``summary.csv``, ``summary.json``, ``energy.csv``,
   ``breakeven.csv`` and ``report.md`` (no PNGs: the sweep plots across trials).

``trial.json`` records the trial's status (``running`` with its phase, ``error`` after an attempt
raised, ``failed`` when the sweep gave up on it, ``done``), the attempts, the worker's pid and host
and the seconds of each phase; ``trial.log`` the training's log lines; ``error.txt`` the last
traceback. A trial is finished when ``trial.json`` says ``done``. Run again, a trial skips the
phases it finished, and training continues from the last checkpoint (``train --resume``); a
snapshot is written so that a kill during its writing leaves the previous one (see
``spikeprof.rl.snapshot``); one that still cannot be read makes training start over.

Under Ray Tune, :func:`tune_entry` reports the final ``trial.json`` through ``tune.report``: the
``ResultGrid`` of the sweep's ``Tuner.fit`` holds each finished trial's status as its metrics.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
import traceback
from pathlib import Path
from typing import Any

from spikeprof.errors import SpikeprofError
from spikeprof.files import atomic_write_text, json_text
from spikeprof.sweep.grid import SweepSpec, Trial

TRIAL_JSON = "trial.json"
EVALUATE_CSV = "evaluate.csv"
PROFILE = "profile"
#: ``evaluate.csv``: the columns ``spikeprof evaluate --out`` writes (crashed as 0/1).
PHASES = ("train", "evaluate", "profile")


def read_status(folder: Path) -> dict[str, Any]:
    """The trial's ``trial.json`` (``{}`` when absent or unreadable: a trial that never started)."""
    import json

    try:
        return json.loads((folder / TRIAL_JSON).read_text())
    except (OSError, ValueError):
        return {}


def write_status(folder: Path, status: dict[str, Any]) -> None:
    """Replace ``trial.json`` atomically."""
    atomic_write_text(folder / TRIAL_JSON, json_text(status))


def is_done(folder: Path) -> bool:
    """True when the trial finished all three phases."""
    return read_status(folder).get("status") == "done"


def trained_step(folder: Path) -> int | None:
    """The training step of the folder's last snapshot (``trainer_state.pt``), None without one."""
    import torch

    path = folder / "trainer_state.pt"
    if not path.exists():
        return None
    try:
        return int(torch.load(path, map_location="cpu", weights_only=True)["step"])
    except Exception:  # noqa: BLE001 - an unreadable snapshot is no snapshot: training starts over
        return None


def tune_entry(config: dict[str, Any]) -> None:
    """The function trainable Ray Tune runs: ``config["sweep"]`` = ``{"out", "spec", "trial", "cpus"}``.

    Runs the trial and reports its final ``trial.json`` (``tune.report``): the trial's result in
    the sweep's ``ResultGrid``. A trial that raises reports nothing (Tune records the error)."""
    from ray import tune

    job = config["sweep"]
    spec = SweepSpec.from_json(job["spec"])
    tune.report(run_trial(spec, Trial(**job["trial"]), Path(job["out"]), cpus=int(job["cpus"])))


def run_trial(spec: SweepSpec, trial: Trial, out: Path, *, cpus: int = 1) -> dict[str, Any]:
    """Run (or finish) ``trial`` of ``spec`` in its folder under the sweep folder ``out``.

    ``cpus``: the cores the trial may use (torch threads: those the environment workers leave,
    at least 1). Returns the final ``trial.json``; an exception is recorded (``error``,
    ``error.txt``) and raised again, so the scheduler can retry.
    """
    from spikeprof.sweep.grid import trial_folder
    from spikeprof.sweep.version import code_version

    folder = trial_folder(out, trial)
    folder.mkdir(parents=True, exist_ok=True)
    previous = read_status(folder)
    if previous.get("status") == "done":
        return previous
    status = {"trial": trial.name, "variant": trial.variant, "seed": trial.seed, "status": "running",
              "code_version": code_version(), "phase": "train",
              "attempts": int(previous.get("attempts", 0)) + 1, "pid": os.getpid(),
              "host": socket.gethostname(), "started_at": _now(), "error": None,
              **{f"{p}_s": previous.get(f"{p}_s") for p in PHASES}}
    write_status(folder, status)
    try:
        for phase, work in (("train", _train), ("evaluate", _evaluate), ("profile", _profile)):
            status["phase"] = phase
            write_status(folder, status)
            t0 = time.perf_counter()
            if work(spec, trial, folder, cpus):
                status[f"{phase}_s"] = round(time.perf_counter() - t0, 1)
        status.update(status="done", phase=None, finished_at=_now())
        write_status(folder, status)
        return status
    except BaseException as exc:
        status.update(status="error", error=describe(exc), finished_at=_now())
        write_status(folder, status)
        atomic_write_text(folder / "error.txt", "".join(traceback.format_exception(exc)))
        raise


def describe(exc: BaseException) -> str:
    """``Type: first line of the message`` (at most 300 characters)."""
    lines = str(exc).strip().splitlines()
    text = f"{type(exc).__name__}: {lines[0] if lines else ''}".rstrip(": ")
    return text if len(text) <= 300 else text[:297] + "..."


def _train(spec: SweepSpec, trial: Trial, folder: Path, cpus: int) -> bool:
    """Train to ``spec.dqn.total_timesteps`` (resuming from the last snapshot); False if already done."""
    from spikeprof.rl import dqn
    from spikeprof.rl.run_folder import prepare_run

    total = spec.dqn.total_timesteps
    step = trained_step(folder)
    if step is not None and step >= total:
        _drop_replay(folder)
        return False
    cfg = spec.dqn
    threads = max(1, cpus - (cfg.num_envs if cfg.async_envs else 0))
    hyper = dataclasses.asdict(cfg)
    log = _logger(folder)

    def start(resume: bool) -> None:
        run = prepare_run(folder, variant=trial.variant, scenario=spec.scenario, preset=spec.preset,
                          seed=trial.seed, resume=resume, force=not resume, **hyper)
        log(f"{'resume from step ' + str(step) if resume else 'start'}: {trial.name}, {total} steps")
        dqn.train(run, folder, resume=resume, device="cpu", quiet=True, torch_threads=threads, log=log)

    if step is None:
        start(resume=False)
    else:
        try:
            start(resume=True)
        except SpikeprofError as exc:  # a snapshot half rewritten when the worker died
            log(f"cannot resume ({exc}); training starts over")
            start(resume=False)
    _drop_replay(folder)
    return True


def _drop_replay(folder: Path) -> None:
    """Training is complete: the replay buffer (GBs at the presets) is no longer needed."""
    for name in ("replay.npz", "replay.next.npz"):
        (folder / name).unlink(missing_ok=True)


def _evaluate(spec: SweepSpec, trial: Trial, folder: Path, cpus: int) -> bool:
    """``spikeprof evaluate model.pt --episodes E --seed S --out evaluate.csv``; False if already done."""
    if (folder / EVALUATE_CSV).exists():
        return False
    import torch

    from spikeprof.rl import checkpoint, rollout

    torch.set_num_threads(max(1, cpus))
    model, info = checkpoint.load(folder / "model.pt", map_location="cpu")
    agent = rollout.greedy_policy(model, "cpu", seed=spec.episode_seed)
    stats = rollout.run_episodes(agent, spec.scenario, info["preset"], spec.episodes, spec.episode_seed)
    atomic_write_text(folder / EVALUATE_CSV, rollout.episodes_csv(stats))
    return True


def _profile(spec: SweepSpec, trial: Trial, folder: Path, cpus: int) -> bool:
    """``spikeprof profile model.pt --episodes E --seed S --out profile`` (fp32 table)."""
    import torch

    from spikeprof.profiler.energy import resolve_table
    from spikeprof.reporting.report import write_report
    from spikeprof.reporting.rollouts import profile_rollouts
    from spikeprof.rl import checkpoint

    torch.set_num_threads(max(1, cpus))
    model, info = checkpoint.load(folder / "model.pt", map_location="cpu")
    run = profile_rollouts(model, name=trial.name, scenario=spec.scenario, preset=info["preset"],
                           episodes=spec.episodes, seed=spec.episode_seed, device="cpu", meta=info["meta"],
                           overlap=None if cpus >= 2 else False)  # a worker process takes a second CPU
    (folder / PROFILE).mkdir(exist_ok=True)
    run_info = {"seed": spec.episode_seed, "episodes": spec.episodes, "env": spec.scenario,
                "checkpoints": [str(folder / "model.pt")]}
    write_report(folder / PROFILE, [run], resolve_table(None), run_info=run_info, figures=False)
    return True


def _logger(folder: Path):
    def log(line: str) -> None:
        with open(folder / "trial.log", "a", encoding="utf-8") as handle:
            handle.write(f"{_now()} {line}\n")

    return log


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S")
