"""The paper's Q-networks: MM-DQN (ANN), spiking MM-DQN with SSA or TTSA, uni-modal Nature DQN.

``build(variant, obs_space, **overrides)`` returns an ``nn.Module`` with ``variant``,
``config`` (plain Python, enough to rebuild it with ``build_from_config``), ``num_steps`` (T; 1
for non-spiking nets) and ``input_keys``. ``forward(obs)`` takes the env's raw uint8 images
``(B, C, H, W)`` keyed by observation name and returns Q-values ``(B, 5)``.

MM-DQN (Section 4, Appendix C; choices where the paper's text and the authors' code differ):

* Convs without padding: BEV k 5/3/3 s 3/2/1, LiDAR k 7/5/3 s 3/3/1, channels 8-16-16, each
  followed by ReLU (ANN) or a binary LIF (SNN). Paper preset: 18x18 = 324 BEV tokens and
  13x13 = 169 LiDAR tokens.
* Token embedding: Linear 16 -> 32, then a learnable positional encoding of one d_model vector
  per token (``[N, 32]``, added after the projection). The authors add one learnable scalar per
  position *before* the projection; adding after keeps the embedding's input a pure spike
  tensor in the SNNs (accumulates only) and is the usual learnable encoding.
* Queries come from LiDAR tokens, keys/values from BEV tokens (the authors' code; the paper's
  text is ambiguous); ``query_modality="bev"`` swaps them. The head reads the query tokens.
* Cross block, pre-norm as the authors' code: ``x = q + Attn(LN(q), LN(kv))``,
  ``x = x + FF(LN(x))`` with FF 32 -> 128 -> 32. (The paper's text writes post-norm
  ``LN(x + Sublayer(x))``.) The ANN uses ``nn.MultiheadAttention(32, 8)`` and ReLU in the FF
  (the paper: "ReLU activations are used throughout"; the authors' ANN uses GELU); the SNNs a
  binary LIF in the FF and SSA / TTSA (``spikeprof.nets.attention``) for the attention.
* Head: flatten Nq x 32 -> 512 -> ReLU / binary LIF -> 5. Spiking nets' Q-values are the sum of
  the head's outputs over the T = 5 steps.

Spiking nets: the /255 image is Bernoulli rate-coded (``spikeprof.nets.encoding``), every ReLU is a
binary LIF (``spikeprof.nets.neurons``: beta = exp(-1/tau_m), tau_m = 2, threshold 1, subtractive
reset, arctangent surrogate); stateless layers run on all T steps at once (``[T*B, ...]``) and
each neuron runs its T steps in time order in one call (``steps_per_call = T``, see
``spikeprof.nets.neurons``; TTSA's attention-map neuron one step per call); all neuron state is
reset at the start of every forward.

Uni-modal DQN (Mnih et al. 2015): conv 32 k8 s4, 64 k4 s2, 64 k3 s1, ReLU, FC 512, 5 actions;
``dqn-4frame`` reads ``bev_stack`` (4 frames), ``dqn-1frame`` reads one ``bev`` frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.nets.attention import SpikingCrossAttention, TernaryTemporalAttention
from spikeprof.nets.blocks import (
    ConvStack,
    CrossBlock,
    LIFSpec,
    QHead,
    SpikingCrossBlock,
    TokenEmbedding,
    conv_output_hw,
)
from spikeprof.nets.encoding import BernoulliRateEncoder
from spikeprof.nets.neurons import reset_neurons

SPIKING_VARIANTS = ("ssa", "ttsa")
INPUT_KEYS = {
    "ann": ("bev", "lidar"),
    "ssa": ("bev", "lidar"),
    "ttsa": ("bev", "lidar"),
    "dqn-4frame": ("bev_stack",),
    "dqn-1frame": ("bev",),
}
"""Observation keys each variant reads (the env computes only these)."""


class QNetwork(nn.Module):
    """What every Q-network here has: its ``variant``, its plain-Python ``config`` (enough to rebuild
    it, see ``spikeprof.nets.variants``), the observation keys it reads and T (``num_steps``, 1 for
    non-spiking nets); ``forward(obs)`` takes the env's raw uint8 images."""

    def __init__(self, variant: str, config: Mapping[str, Any], num_steps: int = 1):
        super().__init__()
        self.variant = variant
        self.config = dict(config)
        self.input_keys = INPUT_KEYS[variant]
        self.num_steps = num_steps

    def check_obs(self, obs: Mapping[str, torch.Tensor]) -> None:
        """Refuse an observation without this network's keys, or not the env's raw uint8 images."""
        for key in self.input_keys:
            if key not in obs:
                raise SpikeprofError(
                    f"observation has no {key!r}; this network reads {', '.join(self.input_keys)}"
                )
            if obs[key].dtype != torch.uint8:
                raise SpikeprofError(
                    f"observation {key!r} must be the env's raw uint8 image, got {obs[key].dtype}"
                )


class MMDQN(QNetwork):
    """Multi-modal DQN (``ann``) or its spiking version (``ssa`` / ``ttsa``); see the module doc."""

    def __init__(self, variant: str, config: Mapping[str, Any]):
        spiking = variant in SPIKING_VARIANTS
        super().__init__(variant, config, int(config["num_steps"]) if spiking else 1)
        cfg = self.config
        neuron = LIFSpec(self.num_steps, cfg["beta"], cfg["threshold"]) if spiking else None
        neuron_kw = {"beta": cfg["beta"], "threshold": cfg["threshold"]} if spiking else {}
        d_model = cfg["d_model"]

        self.encoder = BernoulliRateEncoder(self.num_steps) if spiking else None
        grids = {}
        for name in ("bev", "lidar"):
            shape = cfg[f"{name}_shape"]
            kernels, strides = cfg[f"{name}_kernels"], cfg[f"{name}_strides"]
            grids[name] = conv_output_hw(shape[1:], kernels, strides)
            stack = ConvStack(shape[0], cfg["channels"], kernels, strides, neuron)
            setattr(self, f"{name}_conv", stack)
            num_tokens = grids[name][0] * grids[name][1]
            steps = self.num_steps if spiking else None
            embed = TokenEmbedding(cfg["channels"][-1], d_model, num_tokens, steps)
            setattr(self, f"{name}_embed", embed)
        self.query_key = cfg["query_modality"]
        self.kv_key = "bev" if self.query_key == "lidar" else "lidar"
        num_queries = math.prod(grids[self.query_key])

        if variant == "ann":
            self.cross = CrossBlock(d_model, cfg["num_heads"], cfg["d_ff"])
        else:
            if variant == "ssa":
                attn: nn.Module = SpikingCrossAttention(
                    d_model,
                    cfg["num_heads"],
                    self.num_steps,
                    attn_scale=cfg["attn_scale"],
                    attn_threshold=cfg["attn_threshold"],
                    order=cfg["ssa_order"],
                    **neuron_kw,
                )
            else:
                attn = TernaryTemporalAttention(
                    d_model,
                    cfg["num_heads"],
                    self.num_steps,
                    attn_scale=cfg["attn_scale"],
                    attn_threshold=cfg["attn_threshold"],
                    ternary_threshold_neg=cfg["ternary_threshold_neg"],
                    **neuron_kw,
                )
            self.cross = SpikingCrossBlock(attn, d_model, cfg["d_ff"], neuron)
        self.head = QHead(num_queries * d_model, cfg["head_hidden"], neuron)
        if spiking:
            self._init_synapses_feeding_neurons()

    def _init_synapses_feeding_neurons(self) -> None:
        """He-normal weights (std sqrt(2 / fan_in)) for every conv / linear whose output drives a neuron.

        The paper gives no initialisation. With PyTorch's default (uniform, std 1/sqrt(3 fan_in))
        the rate-coded images drive the spiking conv stacks below threshold: measured on a cpu
        highway frame, 0.7 % of the first conv layer's neurons fire and none of the later ones,
        so no image information reaches the head at initialisation. He init gives 7-12 %, 3 %,
        0.2-0.5 %. The ANN keeps PyTorch's default (as the authors' code).
        """
        feeding = [*self.bev_conv.convs, *self.lidar_conv.convs, self.cross.ff1, self.head.fc1]
        attn = self.cross.attn
        feeding += [attn.q_proj, attn.k_proj, attn.out_proj]
        if isinstance(attn, SpikingCrossAttention):
            feeding.append(attn.v_proj)
        for layer in feeding:
            nn.init.kaiming_normal_(layer.weight, nonlinearity="relu")

    def tokens(self, name: str, image: torch.Tensor) -> torch.Tensor:
        """Image (spikes or intensities) ``[N', C, H, W]`` -> embedded tokens ``[N', h*w, d_model]``."""
        return getattr(self, f"{name}_embed")(getattr(self, f"{name}_conv")(image))

    def forward(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Q-values ``(B, 5)`` from raw uint8 images ``obs['bev'], obs['lidar']`` ``(B, C, H, W)``."""
        self.check_obs(obs)
        if self.encoder is not None:
            reset_neurons(self)
        inputs = {}
        for name in ("bev", "lidar"):  # encoder draws in this fixed order: reproducible spikes
            image = obs[name]
            inputs[name] = self.encoder(image) if self.encoder is not None else image.float().div_(255.0)
        tokens = {name: self.tokens(name, image) for name, image in inputs.items()}
        fused = self.cross(tokens[self.query_key], tokens[self.kv_key])
        q_values = self.head(fused.flatten(1))
        if self.encoder is not None:
            q_values = q_values.unflatten(0, (self.num_steps, -1)).sum(0)
        return q_values


class NatureDQN(QNetwork):
    """Uni-modal CNN DQN (Mnih et al. 2015) on BEV frames (``dqn-4frame`` / ``dqn-1frame``)."""

    def __init__(self, variant: str, config: Mapping[str, Any]):
        super().__init__(variant, config)
        cfg = self.config
        shape = cfg[f"{self.input_keys[0]}_shape"]
        self.features = ConvStack(shape[0], cfg["channels"], cfg["kernels"], cfg["strides"])
        h, w = conv_output_hw(shape[1:], cfg["kernels"], cfg["strides"])
        self.head = QHead(cfg["channels"][-1] * h * w, cfg["hidden"])

    def forward(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Q-values ``(B, 5)`` from the raw uint8 BEV frames ``(B, C, H, W)``."""
        self.check_obs(obs)
        frames = obs[self.input_keys[0]].float().div_(255.0)
        return self.head(self.features(frames).flatten(1))
