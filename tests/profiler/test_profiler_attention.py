"""Attention: nn.MultiheadAttention (incl. its fused eval path) and functional SDPA."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from spikeprof.profiler import profile

B, L, E, H = 2, 5, 8, 2


class SelfAttention(nn.Module):
    def __init__(self, need_weights: bool):
        super().__init__()
        self.need_weights = need_weights
        self.attn = nn.MultiheadAttention(E, H, batch_first=True)

    def forward(self, x):
        return self.attn(x, x, x, need_weights=self.need_weights)[0]


@pytest.mark.parametrize("need_weights", [False, True], ids=["sdpa-path", "bmm-path"])
def test_multihead_self_attention_in_eval_matches_hand_formula(need_weights):
    # Self-attention, batch_first, eval, no_grad, even heads: exactly the case PyTorch would run
    # as one fused _native_multi_head_attention op; the profiler steers it to the counted path.
    torch.manual_seed(0)
    model = SelfAttention(need_weights).eval()
    x = torch.randn(B, L, E)
    with torch.no_grad():
        expected_out = model(x)
        assert torch.backends.mha.get_fastpath_enabled()
        with profile(model) as prof:
            out = model(x)
            assert not torch.backends.mha.get_fastpath_enabled()
        assert torch.backends.mha.get_fastpath_enabled()  # restored
    torch.testing.assert_close(out, expected_out)
    layer = prof.result().layer("attn")
    projections = 3 * B * L * E * E + B * L * E * E  # in_proj (q, k, v) + out_proj
    scores = B * L * L * E  # Q K^T over all heads: Nq x Nk x d per head
    mix = B * L * L * E  # A V
    assert layer.dense_macs == projections + scores + mix
    assert layer.macs == layer.dense_macs and layer.acs == 0
    assert layer.softmax_ops == 5 * B * H * L * L
    assert prof.result().unclassified == ()


class Sdpa(nn.Module):
    def forward(self, q, k, v):
        return F.scaled_dot_product_attention(q, k, v)


@pytest.mark.parametrize("dv", [6, 5], ids=["fused-kernel", "reference-path"])
def test_sdpa_with_spike_operands_counts_coincidences_and_accumulates(dv):
    # dv == d runs the fused CPU kernel (one op); dv != d runs the reference path, which scales
    # Q and K by sqrt(scale) before the product: scaled spikes must still count as spikes.
    gen = torch.Generator().manual_seed(3)
    q = (torch.rand(2, 3, 4, 6, generator=gen) < 0.3).float()  # (B, H, L, d)
    k = (torch.rand(2, 3, 7, 6, generator=gen) < 0.3).float()  # (B, H, S, d)
    v = (torch.rand(2, 3, 7, dv, generator=gen) < 0.3).float()  # (B, H, S, dv)
    model = Sdpa()
    with torch.no_grad(), profile(model) as prof:
        model(q, k, v)
    result = prof.result()
    layer = result.layer("(root)")
    coincidences = int(torch.einsum("bhld,bhsd->", q, k).item())
    v_accumulates = int(v.count_nonzero().item()) * 4  # each non-zero v_sd feeds all L queries
    assert layer.acs == coincidences + v_accumulates and layer.macs == 0
    assert layer.dense_macs == 2 * 3 * 4 * 7 * 6 + 2 * 3 * 4 * 7 * dv
    assert layer.softmax_ops == 5 * 2 * 3 * 4 * 7
    assert layer.scale_ops > 0 and result.unclassified == ()


def test_sdpa_with_real_operands_is_all_macs():
    q, k, v = (torch.randn(1, 2, 3, 4) for _ in range(3))
    model = Sdpa()
    with torch.no_grad(), profile(model) as prof:
        model(q, k, v)
    layer = prof.result().layer("(root)")
    assert layer.macs == layer.dense_macs == 2 * (1 * 2 * 3 * 3 * 4) and layer.acs == 0
