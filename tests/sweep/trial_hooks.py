"""Test-only faults for real sweeps, injected from outside the product.

The sweep runner hands Ray Tune the function trainable ``spikeprof.sweep.trial.tune_entry``. A test
replaces it (monkeypatch, or :func:`install` in a driver process it starts) by :func:`wrap` of it.
Tune pickles the trainable to its worker processes, which cannot import the tests: this module is
registered to be pickled by value (``ray.cloudpickle.register_pickle_by_value``), so the wrapper's
code travels with it. In the worker, the wrapper patches the trial's own functions for the one trial
it runs (each trial attempt has its own worker process: the runner sets ``reuse_actors=False``),
then runs the real ``tune_entry``:

- ``fail={"ann-s2": "evaluate"}``: that trial raises at the start of that phase, in every attempt;
- ``kill={"ann-s1"}``: that trial's worker SIGKILLs itself right after its first training snapshot
  (in its first attempt only), as a crashed or killed worker would die; its pid is written to
  :func:`killed_pid_file` first;
- ``hold={"ann-s0"}``: after its first snapshot that trial's training waits (``HOLD_S`` at most),
  still in its train phase, for the test to stop the sweep.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Mapping
from typing import Any

HOLD_S = 120.0


def failure_message(name: str, phase: str) -> str:
    """The message of the error an injected failure raises."""
    return f"injected failure: {name} fails at its {phase} phase"


def killed_pid_file(out: Any, name: str) -> Any:
    """Where the worker of trial ``name`` of the sweep in ``out`` writes its pid before it kills itself."""
    from pathlib import Path

    return Path(out).parent / f"{Path(out).name}.{name}.killed"


def wrap(entry: Callable[[dict[str, Any]], Any], *, fail: Mapping[str, str] | None = None,
         kill: Iterable[str] = (), hold: Iterable[str] = ()) -> Callable[[dict[str, Any]], Any]:
    """``entry`` with the faults above for the trials they name."""
    fail, kill, hold = dict(fail or {}), frozenset(kill), frozenset(hold)

    def faulty_entry(config: dict[str, Any]) -> Any:
        job = config["sweep"]
        name = f"{job['trial']['variant']}-s{job['trial']['seed']}"
        if name in fail:
            _fail_at(name, fail[name])
        if name in kill or name in hold:
            _after_first_snapshot(name, job["out"], kill=name in kill)
        return entry(config)

    return faulty_entry


def install(**faults: Any) -> None:
    """In a driver process (before the sweep starts): make the sweep run :func:`wrap` ``(**faults)``."""
    from spikeprof.sweep import trial

    register()
    trial.tune_entry = wrap(trial.tune_entry, **faults)


def register() -> None:
    """Pickle this module's functions by value (Ray workers cannot import the tests)."""
    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])


def _fail_at(name: str, phase: str) -> None:
    from spikeprof.sweep import trial

    def fail(*args: Any) -> bool:
        raise RuntimeError(failure_message(name, phase))

    setattr(trial, f"_{phase}", fail)  # run_trial looks each phase's function up when it starts it


def _after_first_snapshot(name: str, out: str, *, kill: bool) -> None:
    import os
    import signal
    import time
    from pathlib import Path

    from spikeprof.rl import dqn
    from spikeprof.sweep import trial

    save = dqn.save_checkpoint
    folder = Path(out) / "trials" / name

    def save_then_act(*args: Any) -> None:
        save(*args)
        dqn.save_checkpoint = save  # only the first snapshot
        if kill and trial.read_status(folder).get("attempts") == 1:
            killed_pid_file(out, name).write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)
        if not kill:
            deadline = time.monotonic() + HOLD_S
            while time.monotonic() < deadline:
                time.sleep(0.05)

    dqn.save_checkpoint = save_then_act
