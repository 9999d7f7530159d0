"""One consistent snapshot of a training run, written at each checkpoint and read by ``--resume``.

A snapshot is ``replay.npz`` (the filled part of the replay buffer, restored exactly),
``checkpoints/step_NNNNNNN.pt`` and ``model.pt`` (the online network,
:func:`spikeprof.rl.checkpoint.save`) and ``trainer_state.pt``: online and target weights, Adam
state, step / episode / update counters, the exploration stream (numpy) and the torch RNG.
``trainer_state.pt`` is written last: it is the record that the other files belong to one step.
The new buffer goes to ``replay.next.npz`` first and replaces ``replay.npz`` only after
``trainer_state.pt`` names its step, so a process killed while writing a snapshot leaves a
consistent one (the previous, or the new with its buffer still under the next name) and a resume
continues from it instead of training over.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from spikeprof.errors import SpikeprofError
from spikeprof.files import atomic_write
from spikeprof.nets.encoding import generator_states, set_generator_states
from spikeprof.rl import checkpoint
from spikeprof.rl.loop_state import Counters
from spikeprof.rl.replay import ReplayBuffer

if TYPE_CHECKING:
    from spikeprof.rl.loop_state import Learner
    from spikeprof.rl.run_folder import RunSpec


REPLAY, REPLAY_NEXT = "replay.npz", "replay.next.npz"


def _settle_replay(out: Path, step: int) -> None:
    """A ``replay.next.npz`` left by a snapshot cut short: the buffer of ``step`` (trainer_state.pt
    was written) becomes ``replay.npz``; one of a later, unrecorded step is dropped."""
    pending = out / REPLAY_NEXT
    if not pending.exists():
        return
    try:
        ours = ReplayBuffer.stored_step(pending) == step
    except (OSError, ValueError, KeyError):
        ours = False
    if ours:
        pending.replace(out / REPLAY)
    else:
        pending.unlink()


def write(out: Path, spec: RunSpec, learner: Learner, counters: Counters, wall: Callable[[], float]) -> None:
    """Write the snapshot of ``learner`` at ``counters`` to ``out``; ``wall()``: seconds trained so far."""
    step = counters.step
    # torch_version as a plain str: torch's own TorchVersion object does not load with weights_only.
    meta = {"steps": step, "episodes": counters.episode, "updates": counters.updates, "seed": spec.seed,
            "dqn": dataclasses.asdict(spec.dqn), "wall_s": round(wall(), 1),
            "torch_version": str(torch.__version__)}
    learner.rb.save(out / REPLAY_NEXT, step)  # replay.npz stays the previous snapshot's until the end
    for path in (out / "checkpoints" / f"step_{step:07d}.pt", out / "model.pt"):
        checkpoint.save(path, learner.q_net, scenario=spec.scenario, preset=spec.preset, meta=meta)
    state = {"q_net": learner.q_net.state_dict(), "target_net": learner.target_net.state_dict(),
             "optimizer": learner.optimizer.state_dict(), "step": step, "episode": counters.episode,
             "updates": counters.updates, "numpy_rng": json.dumps(learner.rng.bit_generator.state),
             "torch_rng": torch.get_rng_state(), "actor_rng": generator_states(learner.actor),
             "wall_s": wall()}
    atomic_write(out / "trainer_state.pt", lambda handle: torch.save(state, handle))
    (out / REPLAY_NEXT).replace(out / REPLAY)


def read(out: Path, learner: Learner, total_timesteps: int) -> Counters:
    """Restore ``learner`` (networks, Adam, replay, random streams) from the snapshot in ``out``.

    Raises SpikeprofError when the files are unreadable or disagree, or when the run already
    reached ``total_timesteps``.
    """
    try:
        state = torch.load(out / "trainer_state.pt", map_location=learner.device, weights_only=True)
        learner.q_net.load_state_dict(state["q_net"])
        learner.target_net.load_state_dict(state["target_net"])
        learner.optimizer.load_state_dict(state["optimizer"])
        counters = Counters(int(state["step"]), int(state["episode"]), int(state["updates"]),
                            float(state["wall_s"]))
        _settle_replay(out, counters.step)
        replay_step = learner.rb.load(out / REPLAY)
        if replay_step != counters.step:
            raise ValueError(f"replay.npz is from step {replay_step}, trainer_state.pt from step "
                             f"{counters.step}")
    except (OSError, RuntimeError, KeyError, ValueError, EOFError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SpikeprofError(f"cannot resume from {out}: {first}") from None
    if counters.step >= total_timesteps:
        raise SpikeprofError(f"the run in {out} is complete ({counters.step} of {total_timesteps} steps)")
    learner.rng.bit_generator.state = json.loads(state["numpy_rng"])
    torch.set_rng_state(state["torch_rng"])
    if "actor_rng" in state:  # snapshots before the actor thread have none: its encoders start afresh
        try:
            set_generator_states(learner.actor, list(state["actor_rng"]))
        except (ValueError, RuntimeError) as exc:
            raise SpikeprofError(f"cannot resume from {out}: actor_rng: {exc}") from None
    (out / "checkpoints").mkdir(exist_ok=True)
    return counters
