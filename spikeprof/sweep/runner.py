"""Run a sweep's unfinished trials on Ray Tune, locally or on a Ray cluster.

Why Tune and a function trainable: Tune schedules the trials on the cluster's CPUs
(``tune.with_resources``), retries a trial that raised *or whose worker process died*
(``FailureConfig(max_failures)``: a failure of the trial counts, as does a lost actor), and
reports each trial's start, retry, error and completion to a driver-side callback (the progress
view). Each trial reports its final ``trial.json`` (``tune.report`` in
:func:`~spikeprof.sweep.trial.tune_entry`), so a run's outcome is read from its ``ResultGrid``:
a result reporting ``done`` finished, one with an error failed, any other was stopped. What was
finished *before* a run is not taken from Tune's experiment state (``Tuner.restore``) but from
the trial folders: each run gives Tune only the trials whose ``trial.json`` is not ``done``, and
a trial resumes its own training from its last checkpoint, whether Tune retries it within a run
or a later run starts it again. So a rerun of the same command continues, and a trial folder can
be moved, copied or deleted to redo it without touching Ray's files.

Local (default): ``ray.init(address="local", num_cpus=...)``, a private Ray instance on this
machine (no dashboard, worker output not forwarded: each trial logs to its folder). Cluster:
``address`` (``HOST:PORT`` of a head started with ``ray start --head``, ``auto``, or
``ray://HOST:10001``); ``spikeprof`` must be installed on every node and ``--out`` must be a
folder every node sees at the same path (a shared file system), since the trials write there.
Ray 2.60 clusters use token authentication: to join one by address, the driver needs
``RAY_AUTH_MODE=token`` and the head's token (``~/.ray/auth_token`` or ``RAY_AUTH_TOKEN``).
A process already connected to Ray (``ray.init`` called before, e.g. in a notebook or a test
session) keeps its connection: the sweep runs on that Ray (``address`` and ``cpus`` do not apply)
and leaves it running; otherwise the sweep shuts down the Ray it started or joined.

Ctrl-C: Tune stops the running trials (their training keeps its last checkpoint) and the driver
writes the tables of what finished; a second Ctrl-C stops at once.

A killed driver (SIGKILL, or a SIGTERM that lands outside Python): Ray's gcs_server and raylet die
with it, but its DashboardAgent and RuntimeEnvAgent (children of the raylet; they are started even
with ``include_dashboard=False``) notice the raylet's death only to try to report it to the dead GCS,
and Ray waits 60 s for that (``ray._private.process_watcher.report_raylet_error_logs``, a fixed
timeout no setting changes). So the local instance is started with a reaper (:func:`start_reaper`):
a small process in its own session that records the driver's descendant processes every 0.5 s and,
once the driver is gone (its pipe closes), ends those still running (SIGTERM, SIGKILL after 3 s).
Linux only (it reads /proc); elsewhere the agents may linger up to that minute. A driver stopped
by SIGTERM or SIGINT in Python shuts Ray down itself (``ray.shutdown`` in :func:`run_sweep`).
"""

from __future__ import annotations

import logging
import os
import socket
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from spikeprof.errors import SpikeprofError
from spikeprof.sweep.grid import SweepSpec, Trial, trial_folder
from spikeprof.sweep.progress import SweepView
from spikeprof.sweep.trial import describe, is_done, read_status, write_status

#: Variables the trials' processes need (forwarded to Ray workers, also on a cluster).
FORWARDED = ("SDL_VIDEODRIVER", "MPLBACKEND", "THP_MEM_ALLOC_ENABLE")
_QUIET = {"RAY_AIR_NEW_OUTPUT": "0", "TUNE_DISABLE_AUTO_CALLBACK_LOGGERS": "1", "RAY_CHDIR_TO_TRIAL_DIR": "0",
          "RAY_DEDUP_LOGS": "0", "TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S": "1e9"}


@dataclass
class SweepOutcome:
    """What a run did: trials finished now and before, failed (name -> error), left unfinished."""

    finished: list[str] = field(default_factory=list)
    finished_before: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    unfinished: list[str] = field(default_factory=list)
    interrupted: bool = False


def split_grid(out: Path, spec: SweepSpec) -> tuple[list[Trial], list[Trial]]:
    """``(finished, to_run)`` trials of the grid, read from their folders."""
    finished = [t for t in spec.trials if is_done(trial_folder(out, t))]
    return finished, [t for t in spec.trials if t not in finished]


def check_resources(cpus: int | None, cpus_per_trial: int, max_failures: int, address: str | None) -> None:
    """Refuse resource options no sweep can run with (before anything is started or written)."""
    if cpus_per_trial < 1:
        raise SpikeprofError(f"--cpus-per-trial must be >= 1, got {cpus_per_trial}")
    if max_failures < 0:
        raise SpikeprofError(f"--max-failures must be >= 0, got {max_failures}")
    if address is not None and cpus is not None:
        raise SpikeprofError("--cpus sizes the local Ray instance; with --address the cluster has its own")
    if cpus is not None and cpus < cpus_per_trial:
        raise SpikeprofError(f"--cpus-per-trial {cpus_per_trial} exceeds --cpus {cpus}: no trial could start")


# The reaper (see the module docstring): stdin is a pipe from the driver, EOF = the driver is gone.
_REAPER = r"""
import os, select, signal, sys, time
signal.signal(signal.SIGINT, signal.SIG_IGN)
driver, me, known = int(sys.argv[1]), os.getpid(), {}

def table():
    procs = {}
    for name in os.listdir("/proc"):
        try:
            with open(f"/proc/{name}/stat", "rb") as handle:
                fields = handle.read().rsplit(b")", 1)[1].split()
            procs[int(name)] = (int(fields[1]), fields[19], fields[0])  # ppid, start time, state
        except (OSError, ValueError, IndexError):
            pass
    return procs

def alive(procs):
    return [pid for pid, start in known.items() if pid in procs and procs[pid][1] == start
            and procs[pid][2] != b"Z"]

while not (select.select([0], [], [], 0.5)[0] and not os.read(0, 1)):
    procs, front = table(), [driver]
    while front:
        parent = front.pop()
        for pid, (ppid, start, _) in procs.items():
            if ppid == parent and pid != me:
                known[pid] = start
                front.append(pid)
for sig, wait in ((signal.SIGTERM, 3.0), (signal.SIGKILL, 0.0)):
    for pid in alive(table()):
        try:
            os.kill(pid, sig)
        except OSError:
            pass
    deadline = time.monotonic() + wait
    while alive(table()) and time.monotonic() < deadline:
        time.sleep(0.1)
"""
_reaper: subprocess.Popen | None = None


def start_reaper() -> subprocess.Popen | None:
    """Start (once per process) the reaper that ends this process's descendants when it dies, by
    any signal (see the module docstring). None where there is no /proc (not Linux)."""
    global _reaper
    if _reaper is None and os.path.isdir("/proc/self"):
        _reaper = subprocess.Popen([sys.executable, "-c", _REAPER, str(os.getpid())], stdin=subprocess.PIPE,
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                   start_new_session=True)
    return _reaper


def connect(address: str | None, cpus: int | None) -> bool:
    """Start the local Ray instance or join the cluster at ``address``; unreachable: SpikeprofError.

    Returns True when it started or joined Ray (the caller shuts it down), False when this process
    was connected already (that Ray is used as it is)."""
    if address is not None:
        _check_reachable(address)
    for name, value in _QUIET.items():
        os.environ.setdefault(name, value)
    try:
        import ray
    except ImportError:
        raise SpikeprofError('spikeprof sweep needs Ray Tune: pip install "ray[tune]"') from None
    for name in ("ray", "ray.tune", "ray.train", "ray.data"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    if ray.is_initialized():
        return False
    env_vars = {k: os.environ[k] for k in FORWARDED if k in os.environ}
    common = {"log_to_driver": False, "logging_level": logging.ERROR, "runtime_env": {"env_vars": env_vars}}
    if address is None:
        start_reaper()
        ray.init(address="local", num_cpus=cpus or os.cpu_count() or 1, include_dashboard=False,
                 object_store_memory=200 * 1024**2, **common)
        return True
    try:
        ray.init(address=address, **common)
        return True
    except Exception as exc:  # noqa: BLE001 - Ray raises ConnectionError, RuntimeError, ValueError, ...
        hint = ("; a cluster started by `ray start` uses token authentication: export RAY_AUTH_MODE=token "
                "(and the head's token in ~/.ray/auth_token or RAY_AUTH_TOKEN)"
                if address != "auto" and "RAY_AUTH_MODE" not in os.environ else "")
        raise SpikeprofError(f"cannot join the Ray cluster at {address}: {describe(exc)}{hint}") from None


def _check_reachable(address: str, timeout_s: float = 3.0) -> None:
    """A TCP connection to ``HOST:PORT`` (``ray://`` too), so a wrong address fails at once."""
    if address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise SpikeprofError(f"--address takes HOST:PORT (e.g. 10.0.0.1:6379), ray://HOST:PORT or auto, "
                             f"got {address!r}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise SpikeprofError(f"cannot reach a Ray cluster at {address}: {exc.strerror or exc}") from None


def run_trials(out: Path, spec: SweepSpec, todo: list[Trial], done_before: list[Trial], *,
               cpus_per_trial: int = 1, max_failures: int = 1, console: Any = None) -> SweepOutcome:
    """Run ``todo`` on the connected Ray (see :func:`connect`) and record the failures in their
    ``trial.json``; returns what happened, read from Tune's ``ResultGrid`` (each trial reports its
    final ``trial.json``)."""
    from ray import tune

    from spikeprof.sweep.trial import tune_entry

    configs = [{"out": str(out.resolve()), "spec": spec.to_json(),
                "trial": {"variant": t.variant, "seed": t.seed}, "cpus": cpus_per_trial} for t in todo]
    view = SweepView(out, spec, todo, len(done_before), console)
    tuner = tune.Tuner(
        tune.with_resources(tune_entry, {"cpu": cpus_per_trial}),
        param_space={"sweep": tune.grid_search(configs)},
        tune_config=tune.TuneConfig(trial_name_creator=_trial_name, trial_dirname_creator=_trial_name,
                                    reuse_actors=False),
        run_config=tune.RunConfig(
            name="tune", storage_path=str((out / ".tune").resolve()), verbose=0,
            failure_config=tune.FailureConfig(max_failures=max_failures),
            callbacks=[_callback_class()(out, view, max_failures)]),
    )
    with view:
        results = tuner.fit()
    outcome = SweepOutcome(finished_before=[t.name for t in done_before])
    done, errors = set(), {}
    for result in results:
        if not result.config:
            continue
        t = result.config["sweep"]["trial"]
        name = Trial(t["variant"], t["seed"]).name
        if result.error is not None:
            errors[name] = result.error
        elif (result.metrics or {}).get("status") == "done":
            done.add(name)
    for trial in todo:
        folder = trial_folder(out, trial)
        if trial.name in done:
            outcome.finished.append(trial.name)
        elif trial.name in errors:
            status = read_status(folder)
            message = status["error"] if status.get("status") == "error" else _lost(errors[trial.name])
            write_status(folder, {**status, "trial": trial.name, "status": "failed", "error": message})
            outcome.failed[trial.name] = message
        else:
            status = read_status(folder)
            if status.get("status") == "running":  # stopped by Ctrl-C: its worker was ended
                write_status(folder, {**status, "status": "interrupted"})
            outcome.unfinished.append(trial.name)
    outcome.interrupted = bool(outcome.unfinished)
    return outcome


def _trial_name(trial: Any) -> str:
    t = trial.config["sweep"]["trial"]
    return Trial(t["variant"], t["seed"]).name


def _lost(error: Any) -> str:
    """The error of an attempt that recorded none itself (its worker died): Tune's, in one line."""
    return f"worker lost: {describe(error)}"


def _callback_class() -> type:
    """The Tune callback that feeds :class:`SweepView` (a class made here: Ray loads lazily)."""
    from ray import tune

    class ViewCallback(tune.Callback):
        def __init__(self, out: Path, view: SweepView, max_failures: int) -> None:
            self.out, self.view, self.max_failures = out, view, max_failures

        def __getstate__(self) -> dict[str, Any]:  # Tune pickles its state; the view stays here
            return {"out": self.out, "view": None, "max_failures": self.max_failures}

        def _error(self, trial: Any) -> str:
            t = trial.config["sweep"]["trial"]
            status = read_status(trial_folder(self.out, Trial(t["variant"], t["seed"])))
            if status.get("status") == "error":
                return status["error"]
            text = (trial.get_error() or "").strip().splitlines()
            return f"worker lost: {text[-1][:200]}" if text else "worker lost (its process died)"

        def on_trial_start(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
            if self.view is not None:
                self.view.started(_trial_name(trial))

        def on_trial_recover(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
            if self.view is not None:
                self.view.errored(_trial_name(trial), self._error(trial), retrying=True)

        def on_trial_error(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
            if self.view is not None:
                self.view.errored(_trial_name(trial), self._error(trial), retrying=False)

        def on_trial_complete(self, iteration: int, trials: list, trial: Any, **info: Any) -> None:
            if self.view is not None:
                self.view.completed(_trial_name(trial))

    return ViewCallback


def run_sweep(out: Path, spec: SweepSpec, *, address: str | None = None, cpus: int | None = None,
              cpus_per_trial: int = 1, max_failures: int = 1, pair: str | None = None,
              console: Any = None, log: Any = print, allow_mixed: bool = False) -> tuple[SweepOutcome, Any]:
    """Check everything, then run the unfinished trials of ``spec`` in ``out`` and aggregate.

    Bad input (options, an ``out`` holding another sweep, an unreachable ``address``) raises
    SpikeprofError before anything is written. With every trial finished already, nothing runs
    and nothing is written (the tables are written only if ``sweep.csv`` is missing). Returns the
    outcome and the :class:`~spikeprof.sweep.aggregate.SweepTables` (None when nothing was written).
    When trials remain to run, started trials of another code version (``sweep.version``) are
    refused unless ``allow_mixed``; a finished grid is accepted from any one version.
    """
    from spikeprof.sweep.aggregate import aggregate, resolve_pair
    from spikeprof.sweep.grid import check_folder, check_versions, write_spec
    from spikeprof.sweep.version import code_version

    check_resources(cpus, cpus_per_trial, max_failures, address)
    resolve_pair(spec, pair)
    check_folder(out, spec)
    done, todo = split_grid(out, spec)
    if todo:  # a finished grid trains nothing, so it mixes nothing, whichever code reads it now
        check_versions(out, spec, code_version(), allow_mixed=allow_mixed)
    else:
        log(f"nothing to do: all {len(done)} trials of {out} are finished")
        outcome = SweepOutcome(finished_before=[t.name for t in done])
        tables = None if (out / "sweep.csv").exists() else aggregate(out, pair, allow_mixed=allow_mixed)
        return outcome, tables
    owned = connect(address, cpus)
    try:
        write_spec(out, spec)
        started = [t.name for t in todo if read_status(trial_folder(out, t))]
        log(f"{len(spec.trials)} trials: {len(done)} finished, {len(todo)} to run"
            + (f" ({len(started)} started before: {', '.join(started)})" if started else ""))
        outcome = run_trials(out, spec, todo, done, cpus_per_trial=cpus_per_trial,
                             max_failures=max_failures, console=console)
        write_spec(out, spec)  # the code versions of the trials as they stand now
    finally:
        if owned:  # also when stopped by SIGTERM / a second Ctrl-C in Python
            import ray

            ray.shutdown()
    return outcome, aggregate(out, pair, allow_mixed=allow_mixed)
