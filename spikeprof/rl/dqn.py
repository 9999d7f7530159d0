"""DQN training of the paper's agents (Section 3.1, Appendix C), read like CleanRL's ``dqn_atari.py``.

The algorithm is Mnih et al.'s DQN as the authors ran it: epsilon-greedy collection, a uniform
replay buffer (:mod:`spikeprof.rl.replay`), Huber loss on ``r + gamma * max_a' Q_target(s', a')``,
a hard target copy every ``target_network_frequency`` environment steps, Adam. A transition that
*terminated* (a crash, or the roundabout's end) does not bootstrap; one that was *truncated* by the
time limit does (its stored ``next_obs`` is the true final observation, not the next episode's first).

:func:`train` is the loop on one screen; each step it calls is a small function below it:
:func:`act`, :func:`learn`, :func:`record_step`, :func:`evaluate`, :func:`save_checkpoint`. One
gradient update is :func:`update_step`, the same code the training-step profile runs.
Hyperparameters: :mod:`spikeprof.rl.config`; the run folder: :mod:`spikeprof.rl.run_folder`;
checkpoints and ``--resume``: :mod:`spikeprof.rl.snapshot`.

Speed (the ``cpu`` preset): the environments run in worker processes (gymnasium's
``AsyncVectorEnv``, :mod:`spikeprof.rl.vector_env`) and simulation overlaps learning on the two
cores. The actions of step t+1 come from ``learner.actor``, a copy of the online net taken before
step t's updates, so a thread (:func:`step_and_act`) can collect step t, act and send step t+1
while the learner still updates: without it the workers idled through every update (an
update takes several environment steps' time). This one-step policy lag is the only
difference from the textbook loop. Results do not depend on timing: the same seed gives the same
run, with worker processes or without.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from spikeprof import nets
from spikeprof.rl import run_folder, snapshot
from spikeprof.rl.config import DQNConfig
from spikeprof.rl.device import resolve_device
from spikeprof.rl.loop_state import Counters, Learner, LoopState
from spikeprof.rl.memory import keep_freed_memory
from spikeprof.rl.run_folder import RunSpec
from spikeprof.rl.training_console import Interrupted, ProgressBar, StopFlag
from spikeprof.rl.vector_env import final_observations, make_vector_env, reset_seeds
from spikeprof.sim.actions import NUM_ACTIONS

__all__ = ["Interrupted", "batch_to_torch", "dqn_loss", "td_target", "train", "update_step"]

Phase = Callable[[str], contextlib.AbstractContextManager]
"""``phase(name)``: a context around each part of an update, named as the profiler's phases
(``online_forward``, ``target_forward``, ``loss``, ``backward``, ``optimizer``); training passes none."""


def no_phase(name: str) -> contextlib.AbstractContextManager:
    """The phase of a plain training update: nothing."""
    return contextlib.nullcontext()


def td_target(target_net: nn.Module, rewards: torch.Tensor, next_obs: dict[str, torch.Tensor],
              terminated: torch.Tensor, gamma: float) -> torch.Tensor:
    """``r + gamma * max_a' Q_target(s', a')``, with no bootstrap where ``terminated`` (shape (B,))."""
    with torch.no_grad():
        next_max = target_net(next_obs).max(dim=1).values
        return rewards + gamma * next_max * (~terminated).to(next_max.dtype)


def dqn_loss(q_net: nn.Module, target_net: nn.Module, batch: dict[str, Any], gamma: float,
             phase: Phase = no_phase) -> torch.Tensor:
    """Huber (smooth L1, delta 1) loss between ``Q(s, a)`` and the TD target, mean over the batch.

    ``phase`` marks the TD target (``target_forward``, its arithmetic included), the online
    forward and the loss (see :func:`update_step`)."""
    with phase("target_forward"):
        target = td_target(target_net, batch["rewards"], batch["next_obs"], batch["terminated"], gamma)
    with phase("online_forward"):
        q_values = q_net(batch["obs"])
    with phase("loss"):
        q_taken = q_values.gather(1, batch["actions"].unsqueeze(1)).squeeze(1)
        return F.smooth_l1_loss(q_taken, target)


def update_step(q_net: nn.Module, target_net: nn.Module, optimizer: torch.optim.Optimizer,
                batch: dict[str, Any], gamma: float, phase: Phase = no_phase) -> torch.Tensor:
    """One DQN gradient update on ``batch`` (tensors, see :func:`batch_to_torch`): the loss of
    :func:`dqn_loss`, gradients cleared (set to None), backward, one optimizer step. Returns the
    loss (before the step). The one update of :func:`learn` and of the training-step profile
    (``spikeprof.reporting.training_step``), whose profiler's ``phase`` marks each part."""
    loss = dqn_loss(q_net, target_net, batch, gamma, phase)
    optimizer.zero_grad(set_to_none=True)
    with phase("backward"):
        loss.backward()
    with phase("optimizer"):
        optimizer.step()
    return loss


def batch_to_torch(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    """A numpy batch of :meth:`spikeprof.rl.replay.ReplayBuffer.sample` as tensors on ``device``
    (images stay uint8)."""

    def move(a: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(a).to(device, non_blocking=True)

    return {
        "obs": {k: move(v) for k, v in batch["obs"].items()},
        "next_obs": {k: move(v) for k, v in batch["next_obs"].items()},
        "actions": move(batch["actions"]),
        "rewards": move(batch["rewards"]),
        "terminated": move(batch["terminated"]),
    }


def train(spec: RunSpec, out: Path, *, resume: bool = False, device: str = "auto", quiet: bool = False,
          torch_threads: int | None = None, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run (or continue) the DQN training described by ``spec``, writing the run folder ``out``.

    Returns the last evaluation row. Raises :class:`Interrupted` after a Ctrl-C (its checkpoint
    written) and SpikeprofError for bad input. ``torch_threads`` defaults to the cores left over
    by the environment workers (at least 1).
    """
    from spikeprof.sim.envs import make_env

    cfg = spec.dqn
    dev = resolve_device(device)
    _setup_process(cfg, torch_threads)
    eval_env = make_env(spec.scenario, spec.preset, modalities=tuple(nets.INPUT_KEYS[spec.variant]))
    try:
        learner = Learner.create(spec, eval_env.observation_space, dev)
        counters, train_rows, eval_rows = _open_run(out, spec, learner, resume)
    except BaseException:
        eval_env.close()
        raise
    envs = make_vector_env(spec.scenario, spec.preset, learner.keys, cfg.num_envs, cfg.async_envs)
    state = LoopState(counters, train_rows, eval_rows, cfg.num_envs, torch.zeros((), device=dev))
    bar = ProgressBar(quiet, log)
    log = bar.log  # log lines above the bar

    last_eval = None
    # The actions of step t+1 are chosen by ``learner.actor``, the online net as it was before step
    # t's updates, so the workers can simulate step t+1 while the learner still updates (the actor
    # thread waits for step t, acts and sends step t+1). The same seed gives the same run.
    actor_thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="actor") if cfg.async_envs else None
    in_flight = False  # a step sent to the workers and not collected
    try:
        obs, _ = envs.reset(seed=reset_seeds(spec.seed, state.step, cfg.num_envs))
        learner.sync_actor(state.counters.updates)
        actions = act(learner, obs, cfg.epsilon(state.step), cfg.num_envs)
        state.rate_clock = state.last_flush = time.perf_counter()
        with StopFlag() as stop:
            bar.start(cfg.total_timesteps, state.step, cfg.epsilon(state.step))
            while state.step < cfg.total_timesteps:
                if stop.requested:  # a step still in the workers is collected and dropped below
                    save_checkpoint(out, spec, learner, state)
                    raise Interrupted(state.step, out)
                epsilon = cfg.epsilon(state.step)
                next_step = state.step + cfg.num_envs
                more = next_step < cfg.total_timesteps

                if actor_thread is not None:
                    if not in_flight:
                        envs.step_async(actions)
                    pending = actor_thread.submit(step_and_act, envs, learner, cfg, next_step, more)
                    learn(learner, state, cfg)  # while the workers simulate step t (and then t+1)
                    (next_obs, rewards, terminated, truncated, infos), next_actions = join(pending)
                    in_flight = more
                else:
                    learn(learner, state, cfg)
                    next_obs, rewards, terminated, truncated, infos = envs.step(actions)
                    next_actions = None
                    if more:
                        next_actions = act(learner, next_obs, cfg.epsilon(next_step), cfg.num_envs)
                learner.sync_actor(state.counters.updates)  # step t+2's actions see step t's updates

                done = terminated | truncated
                learner.rb.add(obs, final_observations(next_obs, infos, done), actions, rewards, terminated)
                obs, actions = next_obs, next_actions
                now = record_step(state, rewards, done, infos, epsilon)

                if _crossed(state.step, cfg.num_envs, cfg.eval_every):
                    last_eval = evaluate(learner, state, spec, eval_env, log)
                # The last step's snapshot is written once, below, after the final evaluation: a run
                # killed between the two must not look complete without its last eval.csv row.
                if _crossed(state.step, cfg.num_envs, cfg.checkpoint_every) and more:
                    save_checkpoint(out, spec, learner, state)
                elif now - state.last_flush > 30:
                    run_folder.write_logs(out, state.train_rows, state.eval_rows)
                    state.last_flush = now
                bar.update(state.step, state.rate, epsilon, state.recent_returns)

            if last_eval is None or last_eval["step"] != state.step:
                last_eval = evaluate(learner, state, spec, eval_env, log)
            save_checkpoint(out, spec, learner, state)
    finally:
        bar.stop()
        if actor_thread is not None:
            actor_thread.shutdown(wait=True)  # the thread must be done with the envs before they close
        if in_flight:  # collect it so the workers close cleanly (after a failure: whatever it raises)
            with contextlib.suppress(Exception):
                envs.step_wait()
        envs.close()
        eval_env.close()
    c = state.counters
    log(f"done: {c.step} steps, {c.episode} episodes, {c.updates} updates in {state.wall():.0f} s; "
        f"checkpoint {out / 'model.pt'}")
    return last_eval


def step_and_act(envs: Any, learner: Learner, cfg: DQNConfig, next_step: int,
                 more: bool) -> tuple[tuple, np.ndarray | None]:
    """The actor thread's part of a step: collect the workers' results, and unless the run ends choose
    the next actions (``learner.actor``, epsilon at ``next_step``) and send them to the workers."""
    result = envs.step_wait()
    if not more:
        return result, None
    actions = act(learner, result[0], cfg.epsilon(next_step), cfg.num_envs)
    envs.step_async(actions)
    return result, actions


def join(pending: Future) -> Any:
    """The learner waits for the actor thread's step (a function of its own so benchmarks can time it)."""
    return pending.result()


def act(learner: Learner, obs: dict[str, np.ndarray], epsilon: float, num_envs: int) -> np.ndarray:
    """Epsilon-greedy actions of ``learner.actor``, one per environment.

    Both exploration draws are made every step, whatever epsilon is, so the stream (and with it
    the run) depends only on the seed; the network runs only when some environment exploits.
    """
    explore = learner.rng.random(num_envs) < epsilon
    actions = learner.rng.integers(0, NUM_ACTIONS, num_envs)
    if explore.all():
        return actions
    with torch.no_grad():
        q = learner.actor({k: torch.from_numpy(obs[k]).to(learner.device) for k in learner.keys})
    return np.where(explore, actions, q.argmax(dim=1).cpu().numpy())


def learn(learner: Learner, state: LoopState, cfg: DQNConfig) -> None:
    """The gradient updates and target copy due while the step count goes from ``state.step`` to
    ``state.step + num_envs`` (one update per ``train_frequency`` steps after ``learning_starts``)."""
    step, new_step = state.step, state.step + cfg.num_envs
    if new_step <= cfg.learning_starts or len(learner.rb) == 0:
        return
    for _ in range(new_step // cfg.train_frequency - step // cfg.train_frequency):
        batch = batch_to_torch(learner.rb.sample(cfg.batch_size), learner.device)
        loss = update_step(learner.q_net, learner.target_net, learner.optimizer, batch, cfg.gamma)
        state.loss_sum += loss.detach()
        state.loss_count += 1
        state.counters.updates += 1
    if _crossed(new_step, cfg.num_envs, cfg.target_network_frequency):
        learner.target_net.load_state_dict(learner.q_net.state_dict())


def record_step(state: LoopState, rewards: np.ndarray, done: np.ndarray, infos: dict[str, Any],
                epsilon: float) -> float:
    """Count the step; log a ``train.csv`` row per finished episode. Returns the clock (s) it read."""
    state.ep_return += rewards
    state.ep_length += 1
    c = state.counters
    c.step += state.num_envs
    now = time.perf_counter()
    if now - state.rate_clock >= 5.0:
        state.rate = (c.step - state.rate_step) / (now - state.rate_clock)
        state.rate_clock, state.rate_step = now, c.step
    for i in np.flatnonzero(done):
        c.episode += 1
        ret = float(state.ep_return[i])
        state.recent_returns.append(ret)
        loss = round(float(state.loss_sum) / state.loss_count, 6) if state.loss_count else ""
        state.train_rows.append({
            "step": c.step, "episode": c.episode, "return": round(ret, 4), "length": int(state.ep_length[i]),
            "crashed": int(bool(infos["final_info"]["crashed"][i])), "epsilon": round(epsilon, 4),
            "loss": loss, "updates": c.updates, "steps_per_s": round(state.rate, 2),
            "wall_s": round(state.wall(), 1)})
        state.loss_sum.zero_()
        state.loss_count = 0
        state.ep_return[i], state.ep_length[i] = 0.0, 0
    return now


def evaluate(learner: Learner, state: LoopState, spec: RunSpec, eval_env: Any,
             log: Callable[[str], None]) -> dict[str, Any]:
    """Greedy episodes on the evaluation seeds; appends and returns the ``eval.csv`` row."""
    from spikeprof.rl.rollout import greedy_policy, run_episodes, summarize

    cfg = spec.dqn
    t0 = time.perf_counter()
    policy = greedy_policy(learner.q_net, str(learner.device), seed=cfg.eval_seed)
    try:
        stats = run_episodes(policy, spec.scenario, spec.preset, cfg.eval_episodes, cfg.eval_seed,
                             env=eval_env)
    finally:
        policy.release()
        learner.q_net.train()
    row = {"step": state.step, **summarize(stats), "eval_s": round(time.perf_counter() - t0, 2),
           "wall_s": round(state.wall(), 1)}
    state.eval_rows.append(row)
    log(f"eval step {state.step}: return {row['return_mean']:.2f} +- {row['return_std']:.2f}, "
        f"crashes/episode {row['crash_per_episode']:.2f}, speed {row['speed_mean']:.1f} m/s, "
        f"length {row['length_mean']:.1f}")
    return row


def save_checkpoint(out: Path, spec: RunSpec, learner: Learner, state: LoopState) -> None:
    """Write the snapshot (model, replay, trainer state) and both logs."""
    snapshot.write(out, spec, learner, state.counters, state.wall)
    run_folder.write_logs(out, state.train_rows, state.eval_rows)


def _open_run(out: Path, spec: RunSpec, learner: Learner,
              resume: bool) -> tuple[Counters, list[dict[str, Any]], list[dict[str, Any]]]:
    """Resume: restore ``learner`` and the logs from ``out``. Fresh: start the folder, copy online ->
    target. Returns the counters and the ``train.csv`` / ``eval.csv`` rows so far."""
    if resume:
        counters = snapshot.read(out, learner, spec.dqn.total_timesteps)
        train_rows, eval_rows = run_folder.read_logs(out, counters.step)
    else:
        run_folder.start_run(out, spec)
        learner.target_net.load_state_dict(learner.q_net.state_dict())
        counters, train_rows, eval_rows = Counters(), [], []
    learner.target_net.eval()
    learner.q_net.train()
    return counters, train_rows, eval_rows


def _crossed(step: int, num_envs: int, every: int) -> bool:
    """True when the last ``num_envs`` steps, ending at ``step``, crossed a multiple of ``every``."""
    return step // every > (step - num_envs) // every


def _setup_process(cfg: DQNConfig, torch_threads: int | None) -> None:
    # pygame's SDL would otherwise catch SIGTERM (turning it into an unread quit event) and SIGINT.
    os.environ.setdefault("SDL_NO_SIGNAL_HANDLERS", "1")
    if torch_threads is None:
        workers = cfg.num_envs if cfg.async_envs else 0
        torch_threads = max(1, (os.cpu_count() or 1) - workers)
    torch.set_num_threads(torch_threads)
    keep_freed_memory()  # the updates' big tensors reuse freed memory instead of fresh pages
    from spikeprof.nets.encoding import native_rng_ok

    native_rng_ok()  # build / load the C kernels now, not in two threads at once
