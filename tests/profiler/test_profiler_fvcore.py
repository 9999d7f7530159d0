"""Dense counts of the ``ann`` variant agree with fvcore's FlopCountAnalysis (1 MAC = 1 fvcore flop)."""

from __future__ import annotations

import warnings

import pytest
import torch
from torch import nn

import spikeprof
from spikeprof import nets
from spikeprof.profiler import profile


@pytest.mark.filterwarnings("ignore")  # fvcore's JIT tracing warns about torch.jit and traced shapes
def test_ann_dense_macs_equal_fvcore_and_attention_products_follow_the_hand_formula():
    with warnings.catch_warnings():  # fvcore's import warns about torch.jit.script
        warnings.simplefilter("ignore")
        from fvcore.nn import FlopCountAnalysis
    space = spikeprof.make_env("highway", preset="cpu", seed=0).observation_space
    torch.manual_seed(0)
    model = nets.build("ann", space).eval()
    gen = torch.Generator().manual_seed(0)
    obs = {
        k: torch.randint(0, 256, (1, *space[k].shape), dtype=torch.uint8, generator=gen)
        for k in model.input_keys
    }
    tokens = {}
    attn = next(m for m in model.modules() if isinstance(m, nn.MultiheadAttention))
    attn.register_forward_hook(lambda m, args, out: tokens.update(q=args[0].shape[1], k=args[1].shape[1]))
    with torch.no_grad():
        flops = FlopCountAnalysis(model, (obs,))
        flops.unsupported_ops_warnings(False)
        flops.uncalled_modules_warnings(False)
        by_module = flops.by_module()
        with profile(model) as prof:
            model(obs)
    result = prof.result()

    compared = 0
    for layer in result.layers:
        if layer.kind in ("Conv2d", "Linear"):
            assert layer.dense_macs == by_module[layer.name] > 0, layer.name
            compared += 1
    assert compared == 12  # 6 convs, 2 token embeddings, 2 feed-forward and 2 head linears

    # fvcore misses the attention products: nn.MultiheadAttention runs them in
    # aten::scaled_dot_product_attention, which fvcore has no handle for (it counts only the
    # functional in/out projections). Ours = fvcore's projections + Q K^T + A V, each Nq x Nk x d.
    assert "aten::scaled_dot_product_attention" in flops.unsupported_ops()
    name = next(n for n, m in model.named_modules() if m is attn)
    ours, theirs = result.layer(name).dense_macs, by_module[name]
    assert ours - theirs == 2 * tokens["q"] * tokens["k"] * attn.embed_dim
    nq, nk, e = tokens["q"], tokens["k"], attn.embed_dim
    assert theirs == nq * e * e + 2 * nk * e * e + nq * e * e  # q, k, v and output projections
