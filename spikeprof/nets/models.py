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
each per-step neuron is called T times in time order; all neuron state is reset at the start
of every forward.

Uni-modal DQN (Mnih et al. 2015): conv 32 k8 s4, 64 k4 s2, 64 k3 s1, ReLU, FC 512, 5 actions;
``dqn-4frame`` reads ``bev_stack`` (4 frames), ``dqn-1frame`` reads one ``bev`` frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import nn

from spikeprof.errors import SpikeprofError, check_choice
from spikeprof.nets.attention import SpikingCrossAttention, TernaryTemporalAttention
from spikeprof.nets.encoding import BernoulliRateEncoder
from spikeprof.nets.neurons import DEFAULT_BETA, BinaryLeaky, reset_neurons, step_over_time

VARIANTS = ("ann", "ssa", "ttsa", "dqn-4frame", "dqn-1frame")
SPIKING_VARIANTS = ("ssa", "ttsa")
NUM_ACTIONS = 5
INPUT_KEYS = {
    "ann": ("bev", "lidar"),
    "ssa": ("bev", "lidar"),
    "ttsa": ("bev", "lidar"),
    "dqn-4frame": ("bev_stack",),
    "dqn-1frame": ("bev",),
}

_MMDQN_DEFAULTS: dict[str, Any] = {
    "bev_kernels": (5, 3, 3),
    "bev_strides": (3, 2, 1),
    "lidar_kernels": (7, 5, 3),
    "lidar_strides": (3, 3, 1),
    "channels": (8, 16, 16),
    "d_model": 32,
    "num_heads": 8,
    "d_ff": 128,
    "head_hidden": 512,
    "query_modality": "lidar",
}
_SPIKING_DEFAULTS: dict[str, Any] = {
    "num_steps": 5,
    "beta": DEFAULT_BETA,
    "threshold": 1.0,
    "attn_threshold": 1.0,
}
_VARIANT_DEFAULTS: dict[str, dict[str, Any]] = {
    "ann": dict(_MMDQN_DEFAULTS),
    "ssa": {**_MMDQN_DEFAULTS, **_SPIKING_DEFAULTS, "attn_scale": 0.18, "ssa_order": "qk_first"},
    "ttsa": {**_MMDQN_DEFAULTS, **_SPIKING_DEFAULTS, "attn_scale": None, "ternary_threshold_neg": -4.0},
    "dqn-4frame": {"channels": (32, 64, 64), "kernels": (8, 4, 3), "strides": (4, 2, 1), "hidden": 512},
    "dqn-1frame": {"channels": (32, 64, 64), "kernels": (8, 4, 3), "strides": (4, 2, 1), "hidden": 512},
}


def conv_output_hw(hw: Sequence[int], kernels: Sequence[int], strides: Sequence[int]) -> tuple[int, int]:
    """Spatial size after unpadded convs: ``floor((n - k) / s) + 1`` per layer, in pixels."""
    h, w = hw
    for k, s in zip(kernels, strides, strict=True):
        h, w = (h - k) // s + 1, (w - k) // s + 1
    return h, w


class ConvStack(nn.Module):
    """Unpadded convs, each followed by ReLU (``num_steps == 0``) or a binary LIF over T steps."""

    def __init__(
        self,
        in_channels: int,
        channels: Sequence[int],
        kernels: Sequence[int],
        strides: Sequence[int],
        num_steps: int = 0,
        beta: float = DEFAULT_BETA,
        threshold: float = 1.0,
    ):
        super().__init__()
        self.num_steps = num_steps
        self.convs = nn.ModuleList()
        self.acts = nn.ModuleList()
        for out_channels, k, s in zip(channels, kernels, strides, strict=True):
            self.convs.append(nn.Conv2d(in_channels, out_channels, k, s))
            self.acts.append(BinaryLeaky(beta, threshold) if num_steps else nn.ReLU())
            in_channels = out_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for conv, act in zip(self.convs, self.acts, strict=True):
            x = conv(x)
            x = step_over_time(act, x, self.num_steps) if self.num_steps else act(x)
        return x


class TokenEmbedding(nn.Module):
    """Feature map ``[N', C, h, w]`` -> tokens ``[N', h*w, d_model]``: Linear plus learnable position."""

    def __init__(self, in_channels: int, d_model: int, num_tokens: int):
        super().__init__()
        self.proj = nn.Linear(in_channels, d_model)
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

    def __init__(
        self, attn: nn.Module, d_model: int, d_ff: int, num_steps: int, beta: float, threshold: float
    ):
        super().__init__()
        self.num_steps = num_steps
        self.norm_q = nn.LayerNorm(d_model)
        self.norm_kv = nn.LayerNorm(d_model)
        self.attn = attn
        self.norm_ff = nn.LayerNorm(d_model)
        self.ff1 = nn.Linear(d_model, d_ff)
        self.ff_lif = BinaryLeaky(beta, threshold)
        self.ff2 = nn.Linear(d_ff, d_model)

    def forward(self, xq: torch.Tensor, xkv: torch.Tensor) -> torch.Tensor:
        x = xq + self.attn(self.norm_q(xq), self.norm_kv(xkv))
        hidden = step_over_time(self.ff_lif, self.ff1(self.norm_ff(x)), self.num_steps)
        return x + self.ff2(hidden)


class QHead(nn.Module):
    """Flattened tokens -> hidden -> ReLU or binary LIF -> one value per action."""

    def __init__(
        self,
        in_features: int,
        hidden: int,
        num_steps: int = 0,
        beta: float = DEFAULT_BETA,
        threshold: float = 1.0,
    ):
        super().__init__()
        self.num_steps = num_steps
        self.fc1 = nn.Linear(in_features, hidden)
        self.act = BinaryLeaky(beta, threshold) if num_steps else nn.ReLU()
        self.fc2 = nn.Linear(hidden, NUM_ACTIONS)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.fc1(x)
        x = step_over_time(self.act, x, self.num_steps) if self.num_steps else self.act(x)
        return self.fc2(x)


def _check_uint8(obs: Mapping[str, torch.Tensor], keys: Sequence[str]) -> None:
    for key in keys:
        if key not in obs:
            raise SpikeprofError(f"observation has no {key!r}; this network reads {', '.join(keys)}")
        if obs[key].dtype != torch.uint8:
            raise SpikeprofError(
                f"observation {key!r} must be the env's raw uint8 image, got {obs[key].dtype}"
            )


class MMDQN(nn.Module):
    """Multi-modal DQN (``ann``) or its spiking version (``ssa`` / ``ttsa``); see the module doc."""

    def __init__(self, variant: str, config: Mapping[str, Any]):
        super().__init__()
        self.variant = variant
        self.config = dict(config)
        self.input_keys = INPUT_KEYS[variant]
        cfg = self.config
        spiking = variant in SPIKING_VARIANTS
        self.num_steps = int(cfg["num_steps"]) if spiking else 1
        steps = self.num_steps if spiking else 0  # 0: ReLU layers
        neuron_kw = {"beta": cfg["beta"], "threshold": cfg["threshold"]} if spiking else {}
        d_model = cfg["d_model"]

        self.encoder = BernoulliRateEncoder(self.num_steps) if spiking else None
        grids = {}
        for name in ("bev", "lidar"):
            shape = cfg[f"{name}_shape"]
            kernels, strides = cfg[f"{name}_kernels"], cfg[f"{name}_strides"]
            grids[name] = conv_output_hw(shape[1:], kernels, strides)
            stack = ConvStack(shape[0], cfg["channels"], kernels, strides, steps, **neuron_kw)
            setattr(self, f"{name}_conv", stack)
            num_tokens = grids[name][0] * grids[name][1]
            setattr(self, f"{name}_embed", TokenEmbedding(cfg["channels"][-1], d_model, num_tokens))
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
            self.cross = SpikingCrossBlock(attn, d_model, cfg["d_ff"], self.num_steps, **neuron_kw)
        self.head = QHead(num_queries * d_model, cfg["head_hidden"], steps, **neuron_kw)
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
        _check_uint8(obs, self.input_keys)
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


class NatureDQN(nn.Module):
    """Uni-modal CNN DQN (Mnih et al. 2015) on BEV frames (``dqn-4frame`` / ``dqn-1frame``)."""

    def __init__(self, variant: str, config: Mapping[str, Any]):
        super().__init__()
        self.variant = variant
        self.config = dict(config)
        self.input_keys = INPUT_KEYS[variant]
        self.num_steps = 1
        cfg = self.config
        shape = cfg[f"{self.input_keys[0]}_shape"]
        self.features = ConvStack(shape[0], cfg["channels"], cfg["kernels"], cfg["strides"])
        h, w = conv_output_hw(shape[1:], cfg["kernels"], cfg["strides"])
        self.head = QHead(cfg["channels"][-1] * h * w, cfg["hidden"])

    def forward(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Q-values ``(B, 5)`` from the raw uint8 BEV frames ``(B, C, H, W)``."""
        _check_uint8(obs, self.input_keys)
        frames = obs[self.input_keys[0]].float().div_(255.0)
        return self.head(self.features(frames).flatten(1))


def _obs_shapes(variant: str, obs_space: Any) -> dict[str, tuple[int, ...]]:
    """``{key}_shape`` entries for the observation keys the variant reads."""
    spaces = getattr(obs_space, "spaces", obs_space)
    if not isinstance(spaces, Mapping):
        raise SpikeprofError(f"obs_space must be a gymnasium.spaces.Dict, got {type(obs_space).__name__}")
    shapes = {}
    for key in INPUT_KEYS[variant]:
        if key not in spaces:
            raise SpikeprofError(
                f"variant {variant!r} needs observation {key!r}; "
                f"the space has {', '.join(spaces) or 'nothing'}"
            )
        shape = tuple(int(n) for n in spaces[key].shape)
        if len(shape) != 3:
            raise SpikeprofError(f"observation {key!r} must be an image (C, H, W), got shape {shape}")
        shapes[f"{key}_shape"] = shape
    return shapes


def _validate(variant: str, config: dict[str, Any]) -> None:
    positive = (
        "num_steps",
        "d_model",
        "num_heads",
        "d_ff",
        "head_hidden",
        "hidden",
        "threshold",
        "attn_threshold",
    )
    for key in positive:
        if key in config and not (isinstance(config[key], (int, float)) and config[key] > 0):
            raise SpikeprofError(f"{key} must be positive, got {config[key]!r}")
    if "num_steps" in config and not isinstance(config["num_steps"], int):
        raise SpikeprofError(f"num_steps must be an integer, got {config['num_steps']!r}")
    if "beta" in config and not 0 <= config["beta"] <= 1:
        raise SpikeprofError(f"beta must be in [0, 1], got {config['beta']!r}")
    if "ternary_threshold_neg" in config and not config["ternary_threshold_neg"] < 0:
        raise SpikeprofError(
            f"ternary_threshold_neg must be negative, got {config['ternary_threshold_neg']!r}"
        )
    if "query_modality" in config:
        check_choice("query_modality", config["query_modality"], ("lidar", "bev"))
    if "ssa_order" in config:
        check_choice("ssa_order", config["ssa_order"], ("qk_first", "kv_first"))
    if "d_model" in config and config["d_model"] % config["num_heads"]:
        raise SpikeprofError(
            f"d_model {config['d_model']} is not divisible by num_heads {config['num_heads']}"
        )
    for key, value in config.items():
        if key.endswith("_shape"):
            kind = key.removesuffix("_shape")
            prefix = "" if variant.startswith("dqn") else f"{kind}_"
            h, w = conv_output_hw(value[1:], config[f"{prefix}kernels"], config[f"{prefix}strides"])
            if h < 1 or w < 1:
                raise SpikeprofError(
                    f"observation {kind!r} of shape {tuple(value)} is too small for the convs"
                )


def build_from_config(variant: str, config: Mapping[str, Any]) -> nn.Module:
    """Rebuild a network from its ``variant`` and ``config`` (as stored in a checkpoint)."""
    check_choice("variant", variant, VARIANTS)
    config = dict(config)
    expected = set(_VARIANT_DEFAULTS[variant]) | {f"{key}_shape" for key in INPUT_KEYS[variant]}
    if set(config) != expected:
        missing, extra = sorted(expected - set(config)), sorted(set(config) - expected)
        raise SpikeprofError(f"config for {variant!r} does not match: missing {missing}, unexpected {extra}")
    _validate(variant, config)
    cls = NatureDQN if variant.startswith("dqn") else MMDQN
    return cls(variant, config)


def build(variant: str, obs_space: Any, **overrides: Any) -> nn.Module:
    """Build ``variant`` for ``obs_space`` (a ``gymnasium.spaces.Dict``) with the paper's defaults.

    ``overrides`` replace defaults by name (e.g. ``num_steps=3``, ``query_modality="bev"``,
    ``ssa_order="kv_first"``); an unknown name raises ``SpikeprofError`` listing the valid ones.
    """
    check_choice("variant", variant, VARIANTS)
    defaults = _VARIANT_DEFAULTS[variant]
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        raise SpikeprofError(
            f"unknown option {unknown[0]!r} for variant {variant!r}; valid options: {', '.join(defaults)}"
        )
    config = {**defaults, **overrides}
    # Plain-Python config: tuples for sequences, so it survives a weights_only checkpoint.
    config = {k: tuple(v) if isinstance(v, list) else v for k, v in config.items()}
    config.update(_obs_shapes(variant, obs_space))
    return build_from_config(variant, config)
