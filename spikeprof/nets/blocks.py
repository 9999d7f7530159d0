"""The layers the paper's Q-networks are assembled from: conv stacks, token embedding, cross blocks,
the Q head. Each takes an explicit activation: ``neuron=None`` for ReLU (the ANNs), or a ``LIFSpec``
for binary LIF neurons over T time steps (the spiking nets, time-batched ``[T*B, ...]`` tensors).

Every stateless layer of a spiking net that runs on ``[T*B, ...]`` declares ``steps_per_call = T``
(``time_batched``), the same instance attribute as the multi-step neurons: a profiler then knows
one call runs T time steps (its weights are read once per step on a dense accelerator)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeVar

import torch
from torch import nn

from spikeprof.nets.neurons import DEFAULT_BETA, BinaryLeaky, step_over_time
from spikeprof.sim.actions import NUM_ACTIONS

M = TypeVar("M", bound=nn.Module)


def time_batched(module: M, num_steps: int | None) -> M:
    """``module`` with ``steps_per_call = num_steps`` when it runs ``num_steps`` time-batched steps per
    call (``[T*B, ...]``); unchanged for ``None`` (a non-spiking net: absent means 1)."""
    if num_steps is not None:
        module.steps_per_call = int(num_steps)
    return module


def _steps(neuron: LIFSpec | None) -> int | None:
    return None if neuron is None else neuron.num_steps


@dataclass(frozen=True)
class LIFSpec:
    """The binary LIF neurons of a spiking net: T time steps, leak ``beta``, firing ``threshold``."""

    num_steps: int
    beta: float = DEFAULT_BETA
    threshold: float = 1.0

    def make(self) -> BinaryLeaky:
        """A new binary LIF neuron with these parameters, running all ``num_steps`` steps in one call."""
        return BinaryLeaky(self.beta, self.threshold, steps_per_call=self.num_steps)


def _activation(neuron: LIFSpec | None) -> nn.Module:
    return nn.ReLU() if neuron is None else neuron.make()


def _activate(act: nn.Module, x: torch.Tensor, neuron: LIFSpec | None) -> torch.Tensor:
    return act(x) if neuron is None else step_over_time(act, x, neuron.num_steps)


def conv_output_hw(hw: Sequence[int], kernels: Sequence[int], strides: Sequence[int]) -> tuple[int, int]:
    """Spatial size after unpadded convs: ``floor((n - k) / s) + 1`` per layer, in pixels."""
    h, w = hw
    for k, s in zip(kernels, strides, strict=True):
        h, w = (h - k) // s + 1, (w - k) // s + 1
    return h, w


class ConvStack(nn.Module):
    """Unpadded convs, each followed by ReLU (``neuron=None``) or a binary LIF over T steps."""

    def __init__(
        self,
        in_channels: int,
        channels: Sequence[int],
        kernels: Sequence[int],
        strides: Sequence[int],
        neuron: LIFSpec | None = None,
    ):
        super().__init__()
        self.neuron = neuron
        self.convs = nn.ModuleList()
        self.acts = nn.ModuleList()
        for out_channels, k, s in zip(channels, kernels, strides, strict=True):
            self.convs.append(time_batched(nn.Conv2d(in_channels, out_channels, k, s), _steps(neuron)))
            self.acts.append(_activation(neuron))
            in_channels = out_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for conv, act in zip(self.convs, self.acts, strict=True):
            x = _activate(act, conv(x), self.neuron)
        return x


class TokenEmbedding(nn.Module):
    """Feature map ``[N', C, h, w]`` -> tokens ``[N', h*w, d_model]``: Linear plus learnable position
    (``num_steps``: T of a spiking net, whose ``N' = T*B``; None for an ANN)."""

    def __init__(self, in_channels: int, d_model: int, num_tokens: int, num_steps: int | None = None):
        super().__init__()
        self.proj = time_batched(nn.Linear(in_channels, d_model), num_steps)
        self.pos = nn.Parameter(torch.randn(num_tokens, d_model) * 0.02)

    def forward(self, fmap: torch.Tensor) -> torch.Tensor:
        return self.proj(fmap.flatten(2).transpose(1, 2)) + self.pos


class CrossBlock(nn.Module):
    """ANN pre-norm cross-attention block: ``x = q + MHA(LN q, LN kv)``, ``x = x + FF(LN x)``."""

    def __init__(self, d_model: int, num_heads: int, d_ff: int):
        super().__init__()
        self.norm_q = nn.LayerNorm(d_model)
        self.norm_kv = nn.LayerNorm(d_model)
        self.attn = nn.MultiheadAttention(d_model, num_heads, batch_first=True)
        self.norm_ff = nn.LayerNorm(d_model)
        self.ff1 = nn.Linear(d_model, d_ff)
        self.ff_act = nn.ReLU()
        self.ff2 = nn.Linear(d_ff, d_model)

    def forward(self, xq: torch.Tensor, xkv: torch.Tensor) -> torch.Tensor:
        kv = self.norm_kv(xkv)
        x = xq + self.attn(self.norm_q(xq), kv, kv, need_weights=False)[0]
        return x + self.ff2(self.ff_act(self.ff1(self.norm_ff(x))))


class SpikingCrossBlock(nn.Module):
    """Spiking pre-norm cross block: the ANN block with SSA/TTSA attention and a LIF in the FF."""

    def __init__(self, attn: nn.Module, d_model: int, d_ff: int, neuron: LIFSpec):
        super().__init__()
        self.neuron = neuron
        steps = neuron.num_steps
        self.norm_q = time_batched(nn.LayerNorm(d_model), steps)
        self.norm_kv = time_batched(nn.LayerNorm(d_model), steps)
        self.attn = attn
        self.norm_ff = time_batched(nn.LayerNorm(d_model), steps)
        self.ff1 = time_batched(nn.Linear(d_model, d_ff), steps)
        self.ff_lif = neuron.make()
        self.ff2 = time_batched(nn.Linear(d_ff, d_model), steps)

    def forward(self, xq: torch.Tensor, xkv: torch.Tensor) -> torch.Tensor:
        x = xq + self.attn(self.norm_q(xq), self.norm_kv(xkv))
        hidden = _activate(self.ff_lif, self.ff1(self.norm_ff(x)), self.neuron)
        return x + self.ff2(hidden)


class QHead(nn.Module):
    """Flattened tokens -> hidden -> ReLU (``neuron=None``) or binary LIF -> one value per action."""

    def __init__(self, in_features: int, hidden: int, neuron: LIFSpec | None = None):
        super().__init__()
        self.neuron = neuron
        self.fc1 = time_batched(nn.Linear(in_features, hidden), _steps(neuron))
        self.act = _activation(neuron)
        self.fc2 = time_batched(nn.Linear(hidden, NUM_ACTIONS), _steps(neuron))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(_activate(self.act, self.fc1(x), self.neuron))
