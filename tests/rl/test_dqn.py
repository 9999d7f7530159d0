"""DQN pieces: TD targets and loss (rl.dqn), epsilon schedule and presets (rl.config), replay buffer
(rl.replay), final observations and reset seeds (rl.vector_env)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.rl import config, dqn, vector_env
from spikeprof.rl.replay import ReplayBuffer


class FixedQ(nn.Module):
    """Q(s, a) = s * w[a] for a scalar observation ``x``: values known by hand."""

    def __init__(self, weights: list[float]) -> None:
        super().__init__()
        self.w = nn.Parameter(torch.tensor(weights))

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return obs["x"].float() * self.w


def hand_batch() -> dict:
    # Three transitions: ongoing, terminated (crash), truncated (time limit: stored as not terminated).
    return {
        "obs": {"x": torch.tensor([[1.0], [2.0], [3.0]])},
        "next_obs": {"x": torch.tensor([[2.0], [4.0], [-1.0]])},
        "actions": torch.tensor([0, 2, 4]),
        "rewards": torch.tensor([0.5, -1.0, 0.25]),
        "terminated": torch.tensor([False, True, False]),
    }


def test_td_target_bootstraps_except_on_termination() -> None:
    target = FixedQ([1.0, 2.0, 3.0, -1.0, 0.0])
    batch = hand_batch()
    y = dqn.td_target(target, batch["rewards"], batch["next_obs"], batch["terminated"], 0.9)
    # max_a Q(s'): s'=2 -> 6; s'=4 (terminated, ignored); s'=-1 -> max(-1,-2,-3,1,0) = 1
    expected = torch.tensor([0.5 + 0.9 * 6.0, -1.0, 0.25 + 0.9 * 1.0])
    torch.testing.assert_close(y, expected)


def test_loss_uses_the_target_network_and_does_not_train_it() -> None:
    online = FixedQ([0.5, 0.5, 0.5, 0.5, 0.5])
    target = FixedQ([1.0, 2.0, 3.0, -1.0, 0.0])
    batch = hand_batch()
    loss = dqn.dqn_loss(online, target, batch, gamma=0.9)
    q_taken = torch.tensor([1.0, 2.0, 3.0]) * 0.5  # s * w[a], all w = 0.5
    y = torch.tensor([0.5 + 0.9 * 6.0, -1.0, 0.25 + 0.9 * 1.0])
    torch.testing.assert_close(loss, torch.nn.functional.smooth_l1_loss(q_taken, y))
    # Had the online net been used for the target, the value would differ.
    wrong = dqn.dqn_loss(online, online, batch, gamma=0.9)
    assert not torch.isclose(loss, wrong)
    loss.backward()
    assert target.w.grad is None
    assert online.w.grad is not None and online.w.grad.abs().sum() > 0


def test_huber_loss_is_linear_for_large_errors() -> None:
    online = FixedQ([0.0] * 5)
    target = FixedQ([0.0] * 5)
    batch = hand_batch()
    batch["rewards"] = torch.tensor([10.0, 10.0, 10.0])
    loss = dqn.dqn_loss(online, target, batch, gamma=0.9)
    assert loss.item() == pytest.approx(10.0 - 0.5)  # |e| - 1/2 for |e| > 1, not e^2 / 2


def test_epsilon_schedule_endpoints() -> None:
    cfg = config.DQNConfig(total_timesteps=1000)
    assert cfg.epsilon(0) == 1.0
    assert cfg.epsilon(350) == pytest.approx(0.55)
    assert cfg.epsilon(700) == pytest.approx(0.1)
    assert cfg.epsilon(699) > 0.1
    assert cfg.epsilon(1000) == pytest.approx(0.1)
    paper = config.get_config("paper")
    assert paper.epsilon(70_000) == pytest.approx(0.1) and paper.epsilon(69_000) > 0.1


def test_paper_preset_is_the_table() -> None:
    p = config.get_config("paper")
    assert (p.total_timesteps, p.buffer_size, p.batch_size, p.gamma, p.learning_rate) == (
        100_000, 50_000, 64, 0.99, 1e-4)
    assert (p.target_network_frequency, p.start_e, p.end_e, p.exploration_fraction) == (100, 1.0, 0.1, 0.7)
    assert p.checkpoint_every == 5000 and p.eval_episodes == 20


def test_cpu_preset_differs_from_the_paper_only_where_documented() -> None:
    paper, cpu = config.get_config("paper"), config.get_config("cpu")
    changed = {f for f in paper.__dataclass_fields__ if getattr(paper, f) != getattr(cpu, f)}
    assert changed == {"total_timesteps", "train_frequency", "batch_size", "gamma", "learning_rate",
                       "num_envs", "eval_episodes"}
    assert (cpu.buffer_size, cpu.target_network_frequency, cpu.exploration_fraction) == (50_000, 100, 0.7)


def test_config_rejects_bad_values() -> None:
    with pytest.raises(SpikeprofError, match="total-timesteps must be positive"):
        config.get_config("cpu", total_timesteps=0)
    with pytest.raises(SpikeprofError, match="unknown preset"):
        config.get_config("gpu")
    with pytest.raises(SpikeprofError, match="unknown hyperparameter"):
        config.get_config("cpu", lr=1e-3)
    with pytest.raises(SpikeprofError, match="eval-seed must be a non-negative integer, got -1"):
        config.get_config("cpu", eval_seed=-1)


def image_space(shape=(1, 4, 4)) -> dict:
    return {"bev": gym.spaces.Box(0, 255, shape, np.uint8)}


def test_replay_wraps_around_and_keeps_uint8() -> None:
    rb = ReplayBuffer(5, image_space(), seed=0)
    assert rb.obs["bev"].dtype == np.uint8
    for t in range(4):  # 8 transitions from 2 envs into 5 slots
        obs = {"bev": np.full((2, 1, 4, 4), [[[[2 * t]]], [[[2 * t + 1]]]], np.uint8)}
        nxt = {"bev": obs["bev"] + 100}
        rb.add(obs, nxt, np.array([t, t]), np.array([t, -t], np.float32), np.array([False, t == 3]))
    assert len(rb) == 5 and rb.pos == 8 % 5
    # Slots hold transitions 5, 6, 7 (at 0, 1, 2) and 3, 4 (at 3, 4): the three oldest were overwritten.
    assert rb.obs["bev"][:, 0, 0, 0].tolist() == [5, 6, 7, 3, 4]
    assert rb.next_obs["bev"][:, 0, 0, 0].tolist() == [105, 106, 107, 103, 104]
    assert rb.terminated.tolist() == [False, False, True, False, False]
    sample = rb.sample(64)
    assert sample["obs"]["bev"].dtype == np.uint8
    assert set(sample["obs"]["bev"][:, 0, 0, 0].tolist()) <= {3, 4, 5, 6, 7}
    # Every sampled next_obs belongs to its obs (same slot).
    assert (sample["next_obs"]["bev"].astype(int) - sample["obs"]["bev"] == 100).all()


def test_replay_uint8_round_trip_is_exact_through_save_and_load(tmp_path) -> None:
    rng = np.random.default_rng(1)
    rb = ReplayBuffer(10, image_space((3, 5, 5)), seed=3)
    for _ in range(3):
        obs = {"bev": rng.integers(0, 256, (2, 3, 5, 5), dtype=np.uint8)}
        actions, rewards = rng.integers(0, 5, 2), rng.random(2, np.float32)
        rb.add(obs, {"bev": 255 - obs["bev"]}, actions, rewards, np.array([0, 1], bool))
    rb.save(tmp_path / "replay.npz")
    other = ReplayBuffer(10, image_space((3, 5, 5)), seed=99)
    other.load(tmp_path / "replay.npz")
    assert (other.pos, other.size) == (rb.pos, rb.size)
    for name in ("obs", "next_obs"):
        np.testing.assert_array_equal(getattr(other, name)["bev"][:6], getattr(rb, name)["bev"][:6])
    np.testing.assert_array_equal(other.actions[:6], rb.actions[:6])
    # The sampling stream continues where it was saved.
    np.testing.assert_array_equal(other.sample(8)["actions"], rb.sample(8)["actions"])


def test_replay_bytes_per_transition_matches_the_documented_figure() -> None:
    space = {"bev": gym.spaces.Box(0, 255, (1, 64, 64), np.uint8),
             "lidar": gym.spaces.Box(0, 255, (3, 75, 75), np.uint8)}
    rb = ReplayBuffer(10, space)
    assert rb.bytes_per_transition == 2 * (64 * 64 + 3 * 75 * 75) + 8 + 4 + 1  # 41,955 B


class CountingEnv(gym.Env):
    """Observation = steps taken in the episode; truncated after 3 steps (a time limit)."""

    observation_space = gym.spaces.Dict({"bev": gym.spaces.Box(0, 255, (1, 1, 1), np.uint8)})
    action_space = gym.spaces.Discrete(5)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return {"bev": np.zeros((1, 1, 1), np.uint8)}, {}

    def step(self, action):
        self.t += 1
        return {"bev": np.full((1, 1, 1), self.t, np.uint8)}, 1.0, False, self.t == 3, {}


def test_final_observations_keep_the_truncated_episodes_last_frame() -> None:
    mode = gym.vector.AutoresetMode.SAME_STEP
    envs = gym.vector.SyncVectorEnv([CountingEnv, CountingEnv], autoreset_mode=mode)
    envs.reset(seed=0)
    for _ in range(2):
        envs.step(np.array([1, 1]))
    next_obs, _, terminated, truncated, infos = envs.step(np.array([1, 1]))
    assert truncated.all() and next_obs["bev"].max() == 0  # the vector env already reset
    real = vector_env.final_observations(next_obs, infos, terminated | truncated)
    assert real["bev"].ravel().tolist() == [3, 3]
    assert next_obs["bev"].max() == 0  # the returned observations are not modified


def test_reset_seeds_differ_between_start_and_resume() -> None:
    seeds = vector_env.reset_seeds
    assert seeds(0, 0, 2) == seeds(0, 0, 2)
    assert len(set(seeds(0, 0, 2) + seeds(0, 5000, 2) + seeds(1, 0, 2))) == 6


def test_env_workers_run_at_a_lower_priority_than_the_learner() -> None:
    import os

    envs = vector_env.make_vector_env("highway", "cpu", ("speed",), 2, asynchronous=True)
    try:
        envs.reset(seed=0)  # the workers have built their environments
        mine = os.getpriority(os.PRIO_PROCESS, 0)
        workers = [os.getpriority(os.PRIO_PROCESS, p.pid) for p in envs.processes]
    finally:
        envs.close()
    assert workers == [min(mine + vector_env.WORKER_NICE, 19)] * 2
