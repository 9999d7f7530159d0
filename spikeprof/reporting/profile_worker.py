"""The profiler in a second process, fed the rollout's observations while the environment steps.

Why: a profiled forward costs more than a plain one (the counting, and the reference paths it must
see; still less than a highway step), and on a machine with
two cores the counting does not have to wait for the environment. So ``profile_rollouts(...,
overlap=True)`` plays the episodes as ``evaluate`` does, acting with a plain forward of the model,
and sends every episode start and every observation to a worker process that holds a copy of the
model (in eval mode, its rate encoders seeded the same way) and runs the same greedy forward under
``profile()``. The worker's forwards are the rollout's: same weights, same observations, same
encoder streams, same order, so its counts are the ones an in-process profile would give. The
parent checks it: the worker returns the action of every profiled forward, and the rollout's
actions must equal them (else ``SpikeprofError``: the profiled forward would not describe the
rollout).

The worker is a fresh interpreter (``subprocess``, POSIX: a socket pair; not multiprocessing's
spawn, which would re-run the caller's ``__main__``) with the parent's environment. One worker
serves a process's profiling sessions one after another (``shared_worker``: its start, seconds of imports, is
paid once, not per checkpoint). A session begins with ``(spec, threads, fused)``: the network rebuilt
from its ``variant``, ``config`` and state dict, the torch thread count and the fused-kernel switch;
then ``("reset", seed)`` and ``("obs", {key: array})`` messages, and ``("end", None)``, answered by
``("done", result, actions)``. A failure is answered ``("error", kind, message)`` at once (the
parent sees it at its next message) and ends the worker. It runs in its own session, so Ctrl-C
reaches only the parent, which closes the socket: the worker then exits.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import pickle
import queue
import socket
import subprocess
import sys
import threading
import traceback
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from spikeprof.errors import SpikeprofError

SUPPORTED = os.name == "posix"  # the worker gets its socket through ``pass_fds``


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity where the platform tells it)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _pickled(message: Any) -> bytes:
    # Plain pickle: Connection.send's pickler would pass tensors as shared-memory handles, which need
    # multiprocessing's own process start.
    return pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)


def _put(conn: Connection, message: Any) -> None:
    conn.send_bytes(_pickled(message))


def _get(conn: Connection) -> Any:
    return pickle.loads(conn.recv_bytes())


def can_rebuild(model: Any) -> bool:
    """Whether a worker can rebuild ``model``: a network of ``spikeprof.nets.build`` (its ``variant`` and
    ``config``; snnTorch's surrogate closures make the module itself unpicklable)."""
    variant, config = getattr(model, "variant", None), getattr(model, "config", None)
    return isinstance(variant, str) and isinstance(config, dict)


def main() -> None:
    """Worker process entry: ``python -c ... main() FD``, FD a socket to the parent; one profiling
    session after another until the parent closes the socket or a session fails."""
    conn = Connection(int(sys.argv[1]))
    with contextlib.suppress(EOFError, OSError):  # EOF: the parent is done with us
        while _serve(conn, *_get(conn)):
            pass
    conn.close()
    # Everything is sent: skip the interpreter's teardown (slow with torch loaded).
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _serve(conn: Connection, spec: tuple, threads: int, fused: bool) -> bool:
    """One session: profile greedy forwards of the model ``spec`` rebuilds (variant, config, state) on
    the observations ``conn`` brings, answer the counts; False when it failed (the error is sent)."""
    try:
        import torch

        from spikeprof.nets import build_from_config, lif_kernels
        from spikeprof.reporting.net_rules import profile_net
        from spikeprof.rl.rollout import greedy_policy

        torch.set_num_threads(threads)
        lif_kernels.set_fused(fused)
        variant, config, state = spec
        model = build_from_config(variant, config)
        model.load_state_dict(state)
        policy = greedy_policy(model)  # reseeded by every episode's "reset"
        actions: list[int] = []
        with profile_net(policy.model) as prof:
            while (message := _get(conn))[0] != "end":
                kind, value = message
                if kind == "obs":
                    actions.append(policy(value))
                elif kind == "reset":
                    policy.reset(value)
        _put(conn, ("done", prof.result(), actions))
        return True
    except (EOFError, OSError):  # the parent stopped (Ctrl-C, or it failed): nothing to answer
        return False
    except SpikeprofError as err:
        _answer(conn, ("error", "user", str(err)))
    except Exception:
        _answer(conn, ("error", "bug", traceback.format_exc()))
    return False


def _answer(conn: Connection, message: tuple) -> None:
    with contextlib.suppress(OSError):  # the parent may be gone
        _put(conn, message)


class ProfileWorker:
    """A worker process that profiles copies of networks (on the CPU), one session at a time.

    ``begin(model, threads)`` starts a session on a copy of ``model`` (``can_rebuild(model)``) with
    ``threads`` torch threads; ``reset(seed)`` and ``observe(obs)`` mirror the rollout's policy
    calls; ``finish()`` returns ``(ProfileResult, actions)`` and leaves the process ready for the
    next session; ``close()`` stops it (after any failure: the worker exits when a session fails).
    Messages are pickled at once (the arrays may be reused by the caller) and sent by a thread from
    a queue of at most ``QUEUE_LIMIT``: a socket holds ~10 observations, and the worker, busy with
    its imports at first, would otherwise hold the rollout back to its own pace.
    """

    QUEUE_LIMIT = 4096  # observations (~21 kB each at the cpu preset); beyond it the rollout waits

    def __init__(self):
        if not SUPPORTED:
            raise SpikeprofError("overlapped profiling needs a POSIX system; profile in process instead")
        self._sock, theirs = socket.socketpair()
        package_root = str(Path(__file__).resolve().parents[2])
        code = f"import sys; sys.path.insert(0, {package_root!r}); from {__name__} import main; main()"
        # A fresh interpreter (not multiprocessing's spawn, which re-runs the caller's __main__), in its
        # own session so a Ctrl-C reaches only the parent, which stops it.
        self.env = _spikeprof_env()
        self._proc = subprocess.Popen(
            [sys.executable, "-c", code, str(theirs.fileno())],
            pass_fds=(theirs.fileno(),),
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        theirs.close()
        self._conn = Connection(os.dup(self._sock.fileno()))
        self._queue: queue.Queue[bytes | None] = queue.Queue(self.QUEUE_LIMIT)
        self._broken = False
        self._sender = threading.Thread(target=self._send_queued, name="spikeprof-sender", daemon=True)
        self._sender.start()

    def begin(self, model: Any, threads: int) -> None:
        from spikeprof.nets import lif_kernels

        if not can_rebuild(model):
            raise SpikeprofError(
                "a profiling worker can only rebuild networks of spikeprof.nets.build, not "
                f"{type(model).__name__}"
            )
        state = {key: value.detach().cpu() for key, value in model.state_dict().items()}
        self._send(((model.variant, model.config, state), threads, lif_kernels.fused_enabled()))

    def _send_queued(self) -> None:
        while (data := self._queue.get()) is not None:
            try:
                self._conn.send_bytes(data)
            except OSError:  # the worker is gone; the next call says why
                self._broken = True
                return

    def _send(self, message: Any) -> None:
        if self._broken or self._conn.poll():  # it failed (the only early answer): say why now
            self._raise(self._answer())
        self._queue.put(_pickled(message))

    def reset(self, seed: int) -> None:
        self._send(("reset", seed))

    def observe(self, obs: dict[str, np.ndarray]) -> None:
        self._send(("obs", obs))

    def finish(self):
        """Wait for the session's counts: ``(ProfileResult, [action of each profiled forward])``."""
        self._send(("end", None))
        answer = self._answer()
        if answer[0] != "done":
            self._raise(answer)
        return answer[1], answer[2]

    def _answer(self) -> tuple:
        try:
            return _get(self._conn)
        except (EOFError, OSError):
            code = self._proc.wait()
            raise SpikeprofError(
                f"the profiling worker process stopped without an answer (exit code {code})"
            ) from None

    def _raise(self, answer: tuple) -> None:
        if answer[0] == "done":
            raise RuntimeError("the profiling worker answered before it was asked to finish")
        _, kind, message = answer
        if kind == "user":
            raise SpikeprofError(message)
        raise RuntimeError(f"the profiling worker process failed:\n{message}")

    def close(self) -> None:
        # Shut the socket first: a send blocked in the thread fails, a worker still reading sees EOF
        # and exits.
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(queue.Full):
            self._queue.put_nowait(None)
        self._sender.join()
        self._conn.close()
        self._sock.close()
        try:
            self._proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()


def _spikeprof_env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k.startswith("SPIKEPROF_")}


_shared: ProfileWorker | None = None


def shared_worker() -> ProfileWorker:
    """This process's reusable worker (started on first use, or again when the ``SPIKEPROF_*``
    environment it was started with changed); ``discard`` it after a failed session."""
    global _shared
    if _shared is not None and (_shared.env != _spikeprof_env() or _shared._proc.poll() is not None):
        discard(_shared)
    if _shared is None:
        _shared = ProfileWorker()
    return _shared


def discard(worker: ProfileWorker) -> None:
    """Close ``worker``; the next ``shared_worker()`` starts a fresh one if it was the shared one."""
    global _shared
    if worker is _shared:
        _shared = None
    worker.close()


@atexit.register
def _close_shared() -> None:
    if _shared is not None:
        discard(_shared)


class MirroredPolicy:
    """``policy`` (a ``GreedyPolicy``) whose episode starts and observations also go to ``worker``;
    ``actions`` are the ones it took, for the check against the worker's."""

    def __init__(self, policy: Any, worker: ProfileWorker):
        self.policy, self.worker = policy, worker
        self.input_keys = policy.input_keys
        self.actions: list[int] = []

    def reset(self, seed: int) -> None:
        self.policy.reset(seed)
        self.worker.reset(seed)

    def __call__(self, obs: dict[str, np.ndarray]) -> int:
        action = self.policy(obs)
        self.worker.observe({key: obs[key] for key in self.input_keys})
        self.actions.append(action)
        return action


def check_same_actions(taken: list[int], profiled: list[int], name: str) -> None:
    """The rollout's actions must be the profiled forwards' (else the counts would not describe it)."""
    if len(taken) != len(profiled):
        raise SpikeprofError(
            f"model {name!r}: the profiling worker ran {len(profiled)} forwards for {len(taken)} decisions"
        )
    for i, (a, b) in enumerate(zip(taken, profiled, strict=True)):
        if a != b:
            raise SpikeprofError(
                f"model {name!r}: at decision {i} the profiled forward chose action {b}, the rollout {a}: "
                "the model does not compute the same under the profiler; profile it in process "
                "(--no-overlap)"
            )
