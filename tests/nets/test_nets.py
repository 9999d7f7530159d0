"""Network variants: shapes, the time-batched == step-by-step equivalence, spikes, learning."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
import torch
from gymnasium import spaces

import spikeprof
from spikeprof.errors import SpikeprofError
from spikeprof.nets import SPIKING_VARIANTS, VARIANTS, build, build_from_config
from spikeprof.nets.attention import SpikingCrossAttention
from spikeprof.nets.neurons import reset_neurons, spiking_neurons

SHAPES = {
    "paper": {"bev": (1, 128, 128), "lidar": (3, 150, 150)},
    "cpu": {"bev": (1, 64, 64), "lidar": (3, 75, 75)},
}


def obs_space(preset: str) -> spaces.Dict:
    bev, lidar = SHAPES[preset]["bev"], SHAPES[preset]["lidar"]
    return spaces.Dict(
        {
            "bev": spaces.Box(0, 255, bev, np.uint8),
            "lidar": spaces.Box(0, 255, lidar, np.uint8),
            "bev_stack": spaces.Box(0, 255, (4, *bev[1:]), np.uint8),
        }
    )


def random_obs(model, space: spaces.Dict, batch: int, seed: int = 0) -> dict[str, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    return {
        key: torch.randint(0, 256, (batch, *space[key].shape), generator=gen, dtype=torch.uint8)
        for key in model.input_keys
    }


@pytest.mark.parametrize("preset", ["cpu", "paper"])
@pytest.mark.parametrize("variant", VARIANTS)
def test_every_variant_builds_and_gives_one_q_value_per_action(variant, preset):
    torch.manual_seed(0)
    space = obs_space(preset)
    model = build(variant, space)
    assert model.variant == variant
    assert model.num_steps == (5 if variant in SPIKING_VARIANTS else 1)
    with torch.no_grad():
        q = model(random_obs(model, space, batch=2))
    assert q.shape == (2, 5) and torch.isfinite(q).all()


def test_paper_preset_token_counts():
    model = build("ttsa", obs_space("paper"))
    assert model.bev_embed.pos.shape == (18 * 18, 32)
    assert model.lidar_embed.pos.shape == (13 * 13, 32)
    assert model.head.fc1.in_features == 169 * 32  # LiDAR tokens are the queries
    swapped = build("ann", obs_space("paper"), query_modality="bev")
    assert swapped.head.fc1.in_features == 324 * 32


def test_config_rebuilds_the_same_architecture():
    model = build("ssa", obs_space("cpu"), num_steps=3, ssa_order="kv_first")
    rebuilt = build_from_config(model.variant, model.config)
    assert rebuilt.num_steps == 3 and rebuilt.cross.attn.order == "kv_first"
    assert {k: v.shape for k, v in rebuilt.state_dict().items()} == {
        k: v.shape for k, v in model.state_dict().items()
    }


def test_bad_build_input_gives_one_line_errors():
    space = obs_space("cpu")
    with pytest.raises(SpikeprofError, match="valid choices: ann, ssa, ttsa"):
        build("snn", space)
    with pytest.raises(SpikeprofError, match="unknown option 'numsteps'.*num_steps"):
        build("ttsa", space, numsteps=3)
    with pytest.raises(SpikeprofError, match="needs observation 'bev_stack'"):
        build("dqn-4frame", spaces.Dict({"bev": space["bev"]}))
    with pytest.raises(SpikeprofError, match="too small"):
        build("ann", spaces.Dict({"bev": spaces.Box(0, 255, (1, 8, 8), np.uint8), "lidar": space["lidar"]}))
    with pytest.raises(SpikeprofError, match="num_steps must be positive"):
        build("ssa", space, num_steps=0)
    with pytest.raises(SpikeprofError, match="query_modality"):
        build("ann", space, query_modality="camera")
    model = build("ann", space)
    with pytest.raises(SpikeprofError, match="raw uint8"):
        model({"bev": torch.zeros(1, 1, 64, 64), "lidar": torch.zeros(1, 3, 75, 75)})


def _heads(x: torch.Tensor, num_heads: int) -> torch.Tensor:
    return x.unflatten(-1, (num_heads, -1)).transpose(1, 2)


def _attention_one_step(attn, xq: torch.Tensor, xkv: torch.Tensor) -> torch.Tensor:
    """Reference: the paper's SSA / TTSA formulas for one time step."""
    H = attn.num_heads
    if isinstance(attn, SpikingCrossAttention):
        q = _heads(attn.q_lif(attn.q_bn(attn.q_proj(xq)))[0], H)
        k = _heads(attn.k_lif(attn.k_bn(attn.k_proj(xkv)))[0], H)
        v = _heads(attn.v_lif(attn.v_bn(attn.v_proj(xkv)))[0], H)
        mixed = attn.attn_lif(q @ k.transpose(-2, -1) @ v * attn.scale.factor)[0]
    else:
        q = _heads(attn.q_tsn(attn.q_bn(attn.q_proj(xq)))[0], H)
        k = _heads(attn.k_tsn(attn.k_bn(attn.k_proj(xkv)))[0], H)
        v = _heads(attn.v_proj(xkv), H)
        score = q @ k.transpose(-2, -1)
        if attn.scale is not None:
            score = score * attn.scale.factor
        mixed = attn.attn_lif(score)[0] @ v
    return attn.out_lif(attn.out_bn(attn.out_proj(mixed.transpose(1, 2).flatten(2))))[0]


def stepwise_q_values(model, spikes: dict[str, torch.Tensor]) -> torch.Tensor:
    """Reference spiking MM-DQN: every layer one time step at a time, Q = sum of head outputs."""
    neurons = list(spiking_neurons(model))
    saved = [n.steps_per_call for n in neurons]
    for neuron in neurons:
        neuron.steps_per_call = 1  # the reference calls every neuron once per step
    try:
        return _stepwise_q_values(model, spikes)
    finally:
        for neuron, steps in zip(neurons, saved, strict=True):
            neuron.steps_per_call = steps


def _stepwise_q_values(model, spikes: dict[str, torch.Tensor]) -> torch.Tensor:
    T = model.num_steps
    reset_neurons(model)
    steps = {name: s.unflatten(0, (T, -1)) for name, s in spikes.items()}
    total = 0
    for t in range(T):
        tokens = {}
        for name in ("bev", "lidar"):
            x = steps[name][t]
            stack = getattr(model, f"{name}_conv")
            for conv, lif in zip(stack.convs, stack.acts, strict=True):
                x = lif(conv(x))[0]
            tokens[name] = getattr(model, f"{name}_embed")(x)
        xq, xkv = tokens[model.query_key], tokens[model.kv_key]
        block = model.cross
        x = xq + _attention_one_step(block.attn, block.norm_q(xq), block.norm_kv(xkv))
        x = x + block.ff2(block.ff_lif(block.ff1(block.norm_ff(x)))[0])
        head = model.head
        total = total + head.fc2(head.act(head.fc1(x.flatten(1)))[0])
    return total


@pytest.mark.parametrize(
    "variant, overrides",
    [("ssa", {}), ("ssa", {"ssa_order": "kv_first"}), ("ttsa", {}), ("ttsa", {"attn_scale": 0.18})],
)
def test_time_batched_forward_equals_step_by_step_reference(variant, overrides):
    torch.manual_seed(1)
    space = obs_space("cpu")
    model = build(variant, space, **overrides).eval()  # eval: BN is the same affine map at every step
    obs = random_obs(model, space, batch=3)
    model.encoder.seed(11)
    spikes = {name: model.encoder(obs[name]) for name in ("bev", "lidar")}
    model.encoder.seed(11)
    with torch.no_grad():
        batched = model(obs)
        reference = stepwise_q_values(model, spikes)
    assert torch.allclose(batched, reference, rtol=1e-5, atol=1e-5)
    assert batched.abs().sum() > 0


@pytest.mark.parametrize("variant", SPIKING_VARIANTS)
def test_spiking_nets_run_each_neuron_for_T_steps_and_emit_only_valid_spikes(variant):
    torch.manual_seed(2)
    space = obs_space("cpu")
    model = build(variant, space)
    calls: Counter[str] = Counter()  # time steps run, per neuron (a call runs steps_per_call steps)
    values: dict[str, set[float]] = {}
    names = {module: name for name, module in model.named_modules()}

    def record(module, args, kwargs, out):
        assert not kwargs  # the multi-step protocol is the steps_per_call attribute, not a keyword
        calls[names[module]] += getattr(module, "steps_per_call", 1)
        values.setdefault(names[module], set()).update(out[0].unique().tolist())

    neurons = list(spiking_neurons(model))
    for neuron in neurons:
        neuron.register_forward_hook(record, with_kwargs=True)
    model(random_obs(model, space, batch=2))
    assert set(calls.values()) == {model.num_steps} and len(calls) == len(neurons)
    kinds = {names[n]: n.spike_kind for n in neurons}
    assert "ternary" in kinds.values() if variant == "ttsa" else "ternary" not in kinds.values()
    for name, seen in values.items():
        allowed = {0.0, 1.0} if kinds[name] == "binary" else {-1.0, 0.0, 1.0}
        assert seen <= allowed, (name, seen)
    assert any(1.0 in seen for seen in values.values())


def test_spiking_forward_is_reproducible_from_the_encoder_seed():
    space = obs_space("cpu")
    torch.manual_seed(0)
    model = build("ttsa", space).eval()
    obs = random_obs(model, space, batch=2)
    outs = []
    for seed in (5, 5, 6):
        model.encoder.seed(seed)
        with torch.no_grad():
            outs.append(model(obs))
    assert torch.equal(outs[0], outs[1]) and not torch.equal(outs[0], outs[2])


def _real_obs_batch(modalities: tuple[str, ...], batch: int) -> tuple[spaces.Dict, dict[str, torch.Tensor]]:
    env = spikeprof.make_env("highway", preset="cpu", seed=0, modalities=modalities)
    try:
        first, _ = env.reset(seed=0)
        second, *_ = env.step(1)
    finally:
        env.close()
    frames = [first, second] * (batch // 2)
    return env.observation_space, {
        key: torch.as_tensor(np.stack([f[key] for f in frames]))
        for key in first
        if first[key].dtype == np.uint8
    }


@pytest.mark.parametrize("variant", VARIANTS)
def test_forward_on_a_real_env_batch_and_a_few_steps_reduce_the_loss(variant):
    modalities = ("bev_stack",) if variant == "dqn-4frame" else ("bev", "lidar", "heading", "speed")
    space, obs = _real_obs_batch(modalities, batch=4)
    torch.manual_seed(3)
    model = build(variant, space)
    target = torch.randn(4, 5)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(8):
        if model.num_steps > 1:
            model.encoder.seed(0)  # the same spikes every step: a fixed regression problem
        q = model(obs)
        assert q.shape == (4, 5)
        loss = torch.nn.functional.mse_loss(q, target)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    assert losses[-1] < 0.8 * losses[0], losses


def test_every_variant_has_defaults_and_input_keys():
    from spikeprof.nets import models, variants

    assert set(variants._VARIANT_DEFAULTS) == set(VARIANTS) == set(models.INPUT_KEYS)
    assert set(SPIKING_VARIANTS) < set(VARIANTS)
