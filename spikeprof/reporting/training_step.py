"""The energy of one DQN update (``spikeprof profile --training-step``): ``training_step.csv``.

One gradient update of a checkpoint's network, run as training runs it (``rl.dqn.update_step``:
target forward and TD target, online forward, Huber loss, backward, Adam step) on a copy of the
network, under the engine's training-step profiler (``profiler.profile_training``), so the
backward and the optimizer are counted with the forward's rules. The update's inputs are real:

* the batch: ``batch_size`` transitions of the network's own greedy rollouts in the scenario
  (episode i resets with ``seed + i``), stored in the replay buffer and drawn from it as
  training draws (``rl.replay.ReplayBuffer``, seeded with ``seed``);
* the hyperparameters: the checkpoint's DQN config (``meta["dqn"]``: batch size, learning
  rate, gamma), else the preset's (``config_source`` says which);
* the networks: the online net in training mode (batch norm on batch statistics), a target net
  copied from it in eval mode, a fresh Adam (its op count per element does not depend on the
  step), the torch RNG seeded with ``seed`` (the spiking nets' rate encoders draw from it).

Per model, phase and layer: dense MACs, MACs, ACs, other adds / mults by column, and compute
energy in pJ per update (``layerwise_energy`` with the report's energy table; compute only,
memory traffic left out). ``training_step_summary`` gives the phase totals and the whole update,
with each one's ratio to the first ANN's. An op without a counting rule is not counted and is
listed in ``TrainingStepProfile.unclassified`` (none on the shipped nets on CPU).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from spikeprof.errors import SpikeprofError, check_positive, check_seed
from spikeprof.files import atomic_write_text, csv_text
from spikeprof.profiler import PHASES, TrainingResult, profile_training
from spikeprof.profiler.energy import EnergyTable, layerwise_energy
from spikeprof.reporting.net_rules import MODULE_RULES
from spikeprof.rl.config import DQN_PRESETS, DQNConfig
from spikeprof.rl.dqn import batch_to_torch, update_step
from spikeprof.rl.replay import ReplayBuffer
from spikeprof.rl.rollout import greedy_policy

FILE = "training_step.csv"
UPDATE = "update"  # the summary's row for the whole update
COUNT_COLUMNS = (
    "dense_macs", "macs", "acs", "synaptic_ops", "norm_ops", "softmax_ops", "scale_ops", "neuron_ops",
    "elementwise_ops", "other_adds", "other_mults",
)  # fmt: skip
COLUMNS = ("model", "variant", "batch_size", "phase", "layer", "kind", *COUNT_COLUMNS,
           "mac_pj", "ac_pj", "other_pj", "energy_pj")  # fmt: skip
SUMMARY_COLUMNS = ("model", "variant", "phase", "dense_macs", "macs", "acs", "other_ops", "energy_pj",
                   "energy_vs_ann")  # fmt: skip


@dataclass(frozen=True)
class TrainingStepProfile:
    """One model's profiled update: counts per phase and layer (``result``) and what it ran on."""

    name: str
    variant: str
    scenario: str
    batch_size: int
    learning_rate: float
    gamma: float
    config_source: str  # "checkpoint" or "preset <name>"
    seed: int
    result: TrainingResult

    @property
    def unclassified(self) -> tuple[str, ...]:
        """``"phase: op (layer) x calls"`` for every op that ran with no counting rule (not counted)."""
        return tuple(
            f"{phase}: {op.op} ({op.layer}) x {op.calls}"
            for phase, result in self.result.phases.items()
            for op in result.unclassified
        )


def dqn_config(meta: Mapping[str, Any], preset: str) -> tuple[DQNConfig, str]:
    """The checkpoint's DQN hyperparameters (``meta["dqn"]``), else ``preset``'s; and which it was."""
    fields = meta.get("dqn")
    if fields is None:
        if preset not in DQN_PRESETS:
            raise SpikeprofError(f"checkpoint has no DQN config and an unknown preset {preset!r}")
        return DQN_PRESETS[preset], f"preset {preset}"
    try:
        return DQNConfig(**dict(fields)).validate(), "checkpoint"
    except TypeError as exc:
        raise SpikeprofError(f"checkpoint's DQN config does not fit this spikeprof: {exc}") from None


def collect_batch(
    model: nn.Module, scenario: str, preset: str, batch_size: int, seed: int, device: str = "cpu"
) -> dict[str, Any]:
    """A training batch (tensors on ``device``, see ``rl.dqn.batch_to_torch``) of ``batch_size``
    transitions drawn from a replay buffer filled by greedy rollouts of ``model``."""
    from spikeprof.sim.envs import make_env

    check_positive("batch-size", batch_size)
    env = make_env(scenario, preset, modalities=tuple(model.input_keys))
    policy = greedy_policy(model, device=device, seed=seed)
    buffer = ReplayBuffer(batch_size, env.observation_space, seed=seed)
    try:
        episode = 0
        while len(buffer) < batch_size:
            policy.reset(seed + episode)
            obs, _ = env.reset(seed=seed + episode)
            done = False
            while not done and len(buffer) < batch_size:
                action = policy(obs)
                next_obs, reward, terminated, truncated, _ = env.step(action)
                buffer.add({k: v[None] for k, v in obs.items()}, {k: v[None] for k, v in next_obs.items()},
                           np.array([action]), np.array([reward]), np.array([terminated]))  # fmt: skip
                obs, done = next_obs, terminated or truncated
            episode += 1
    finally:
        policy.release()
        env.close()
    return batch_to_torch(buffer.sample(batch_size), torch.device(device))


def profile_training_step(
    model: nn.Module,
    *,
    name: str,
    scenario: str,
    preset: str,
    meta: Mapping[str, Any],
    seed: int = 0,
    device: str = "cpu",
) -> TrainingStepProfile:
    """Profile one DQN update of (a copy of) ``model`` on a real batch (see the module docstring).

    ``meta``: the checkpoint's metadata (its ``dqn`` config); ``model`` itself is not changed.
    """
    check_seed(seed, "--seed")
    cfg, source = dqn_config(meta, preset)
    batch = collect_batch(model, scenario, preset, cfg.batch_size, seed, device)
    online = copy.deepcopy(model).to(device).train()
    target = copy.deepcopy(online).eval()
    optimizer = torch.optim.Adam(online.parameters(), lr=cfg.learning_rate)
    torch.manual_seed(seed)
    with profile_training(online, target=target, optimizer=optimizer, module_rules=MODULE_RULES) as prof:
        update_step(online, target, optimizer, batch, cfg.gamma, phase=prof.phase)
    return TrainingStepProfile(
        name=name,
        variant=str(getattr(model, "variant", type(model).__name__)),
        scenario=scenario,
        batch_size=cfg.batch_size,
        learning_rate=cfg.learning_rate,
        gamma=cfg.gamma,
        config_source=source,
        seed=seed,
        result=prof.result(),
    )


def training_step_rows(profiles: Sequence[TrainingStepProfile], table: EnergyTable) -> list[dict[str, Any]]:
    """One row per model, phase and layer (``COLUMNS``): counts and compute energy per update, pJ."""
    rows = []
    for prof in profiles:
        for phase, result in prof.result.phases.items():
            for layer in result.layers:
                energy = layerwise_energy(layer.macs, layer.acs, layer.other_adds, layer.other_mults, table)
                rows.append({
                    "model": prof.name, "variant": prof.variant, "batch_size": prof.batch_size,
                    "phase": phase, "layer": layer.name, "kind": layer.kind,
                    **{column: getattr(layer, column) for column in COUNT_COLUMNS},
                    "mac_pj": energy.mac_pj, "ac_pj": energy.ac_pj, "other_pj": energy.other_pj,
                    "energy_pj": energy.total_pj,
                })  # fmt: skip
    return rows


def training_step_summary(
    profiles: Sequence[TrainingStepProfile], table: EnergyTable
) -> list[dict[str, Any]]:
    """Per model, one row per phase and one for the whole update (``UPDATE``), ``SUMMARY_COLUMNS``:
    counts and pJ per update; ``energy_vs_ann`` divides by the first ``ann`` model's same row
    (None without one)."""
    summary = []
    for prof in profiles:
        rows = training_step_rows([prof], table)
        for phase in (*PHASES, UPDATE):
            picked = [row for row in rows if phase in (UPDATE, row["phase"])]
            summary.append({
                "model": prof.name, "variant": prof.variant, "phase": phase,
                **{c: sum(row[c] for row in picked) for c in ("dense_macs", "macs", "acs", "energy_pj")},
                "other_ops": sum(row["other_adds"] + row["other_mults"] for row in picked),
                "energy_vs_ann": None,
            })  # fmt: skip
    ann = next((p.name for p in profiles if p.variant == "ann"), None)
    reference = {row["phase"]: row["energy_pj"] for row in summary if row["model"] == ann}
    for row in summary:
        if reference.get(row["phase"]):
            row["energy_vs_ann"] = row["energy_pj"] / reference[row["phase"]]
    return summary


def write_training_step(out: Path, profiles: Sequence[TrainingStepProfile], table: EnergyTable) -> Path:
    """Write ``training_step.csv`` into the folder ``out`` (atomically); returns its path."""
    return atomic_write_text(Path(out) / FILE, csv_text(training_step_rows(profiles, table), COLUMNS))
