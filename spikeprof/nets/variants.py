"""The five variants by name: their default configs, validation, and the builders
``build(variant, obs_space, **overrides)`` and ``build_from_config(variant, config)``.

A config is plain Python (tuples, numbers, strings) so it survives a ``weights_only`` checkpoint;
``build_from_config`` refuses a config whose keys differ from the variant's, so every checkpoint
says exactly how its network was built.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from torch import nn

from spikeprof.errors import SpikeprofError, check_choice
from spikeprof.nets.blocks import conv_output_hw
from spikeprof.nets.models import INPUT_KEYS, MMDQN, NatureDQN
from spikeprof.nets.neurons import DEFAULT_BETA

VARIANTS = tuple(INPUT_KEYS)
"""The network variants by name, in the order of ``INPUT_KEYS`` (the one list of them)."""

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
