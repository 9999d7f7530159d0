"""Overlapped profiling: the counts of a worker process fed the rollout's observations are the
in-process profiler's, and any disagreement or failure is an error, never other numbers."""

from __future__ import annotations

import contextlib

import pytest
import torch

import spikeprof
from spikeprof import nets
from spikeprof.errors import SpikeprofError
from spikeprof.profiler import energy
from spikeprof.reporting import profile_worker
from spikeprof.reporting.rollouts import profile_rollouts
from spikeprof.reporting.tables import layer_rows, timestep_rows


def rollout(model, episodes=1, seed=0, **options):
    return profile_rollouts(
        model, name="ttsa", scenario="highway", preset="cpu", episodes=episodes, seed=seed, **options
    )


@pytest.fixture(scope="module")
def ttsa():
    space = spikeprof.make_env("highway", preset="cpu", seed=0).observation_space
    torch.manual_seed(0)
    return nets.build("ttsa", space)


def test_overlapped_counts_equal_the_in_process_counts_and_episodes(ttsa):
    runs = {
        overlap: rollout(ttsa, episodes=2, seed=5, overlap=overlap)
        for overlap in (False, True)
    }
    inline, overlapped = runs[False], runs[True]
    assert overlapped.episodes == inline.episodes and overlapped.decisions > 2
    assert overlapped.result == inline.result  # every layer, time step, traffic column and op group
    table = energy.resolve_table(None)
    assert layer_rows([overlapped], table) == layer_rows([inline], table)
    assert timestep_rows([overlapped]) == timestep_rows([inline])
    assert overlapped.result.total("acs") > 0


def test_overlap_restores_the_thread_count_and_leaves_no_worker(ttsa):
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        rollout(ttsa, overlap=True)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


@contextlib.contextmanager
def flipped_actions(model):
    """A hook on the rollout's model that changes its actions; a worker's rebuilt copy has no hook."""
    handle = model.register_forward_hook(lambda module, args, q: -q)
    try:
        yield
    finally:
        handle.remove()


@pytest.fixture
def session(ttsa):
    """A private worker (not the shared one) in a session on ``ttsa``, after its first episode start."""
    worker = profile_worker.ProfileWorker()
    try:
        worker.begin(ttsa, 1)
        worker.reset(0)
        yield worker
    finally:
        worker.close()


def test_rollout_actions_that_differ_from_the_profiled_forwards_are_an_error(ttsa):
    # The worker's counts would describe forwards the rollout did not take.
    with flipped_actions(ttsa), pytest.raises(SpikeprofError, match=r"decision 0 the profiled forward chose"):
        rollout(ttsa, overlap=True)


def test_a_worker_that_dies_is_a_one_line_error(session):
    session._proc.kill()
    session._proc.wait()
    with pytest.raises(SpikeprofError, match=r"stopped without an answer \(exit code -9\)"):
        for _ in range(100):  # the socket may take a few sends to report the broken pipe
            session.observe({})
        session.finish()


def test_an_error_inside_the_worker_reaches_the_parent_and_ends_it(session):
    session.observe({"bev": "not an image"})  # the worker's forward fails on it
    with pytest.raises(RuntimeError, match="the profiling worker process failed:\n(.|\n)*Traceback"):
        session.finish()
    assert session._proc.wait(timeout=10) == 0  # a failed session ends the worker


def test_closing_a_waiting_worker_ends_it_cleanly(session):
    session.close()
    assert session._proc.returncode == 0


def test_one_worker_serves_session_after_session_and_a_dead_one_is_replaced(ttsa):
    first = rollout(ttsa, overlap=True)
    worker = profile_worker.shared_worker()
    again = rollout(ttsa, overlap=True)
    assert again.result == first.result and again.episodes == first.episodes
    with flipped_actions(ttsa), pytest.raises(SpikeprofError, match="chose action"):
        rollout(ttsa, overlap=True)  # the session ends normally, then the check fails
    assert profile_worker.shared_worker() is worker and worker._proc.poll() is None
    worker._proc.kill()
    worker._proc.wait()
    assert rollout(ttsa, overlap=True).result == first.result
    assert profile_worker.shared_worker() is not worker


def test_only_networks_of_nets_build_can_be_overlapped():
    plain = torch.nn.Linear(2, 2)
    assert not profile_worker.can_rebuild(plain)
    worker = profile_worker.ProfileWorker()
    try:
        with pytest.raises(SpikeprofError, match="only rebuild networks of spikeprof.nets.build, not Linear"):
            worker.begin(plain, 1)
    finally:
        worker.close()


def test_overlap_on_a_gpu_device_is_refused(ttsa):
    with pytest.raises(SpikeprofError, match="overlapped profiling runs on the CPU only"):
        rollout(ttsa, device="cuda", overlap=True)
