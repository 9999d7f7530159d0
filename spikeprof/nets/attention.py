"""Spiking cross-attention: standard spiking attention (SSA) and temporal-aware ternary (TTSA).

Both take time-batched token tensors ``xq [T*B, Nq, D]`` (queries) and ``xkv [T*B, Nk, D]``
(keys and values), step t in rows ``t*B .. t*B+B-1``, and return spikes ``[T*B, Nq, D]``.
Linear projections, batch norms and spiking neurons run over all T steps in one call (all with
``steps_per_call = T``, see ``spikeprof.nets.neurons.step_over_time`` and
``spikeprof.nets.blocks.time_batched``), except TTSA's attention-map neuron, which runs one step
per call, and the attention products, which have no weights.

Every piece of non-spiking arithmetic is a module of its own so a module-scoped profiler can
name it: ``TokenBatchNorm`` for BN, ``Scale`` for the omega multiply.

Batch norm in training mode normalises over all T steps, B samples and N tokens jointly (as
Spikformer / SpikingJelly multi-step BN); in eval mode it is the same per-step affine map.

Both modules end as the authors' code and Spikformer do: output projection, BN, binary LIF.
"""

from __future__ import annotations

import torch
from torch import nn

from spikeprof.nets import lif_kernels
from spikeprof.nets.blocks import time_batched
from spikeprof.nets.native import watched
from spikeprof.nets.neurons import BinaryLeaky, TernaryLeaky, step_over_time
from spikeprof.nets.ttsa_kernel import attention_map_product, unobserved


class Scale(nn.Module):
    """Multiply by a fixed constant (the attention scale omega); a module so profilers see it."""

    def __init__(self, factor: float):
        super().__init__()
        self.factor = float(factor)

    def extra_repr(self) -> str:
        return f"factor={self.factor}"

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.factor


class TokenBatchNorm(nn.BatchNorm1d):
    """BatchNorm1d over the feature (last) dimension of a token tensor ``[..., D]`` (only reshapes
    around BatchNorm1d's arithmetic)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        return super().forward(x.reshape(-1, x.shape[-1])).view(x.shape)


def split_heads(x: torch.Tensor, num_heads: int) -> torch.Tensor:
    """``[N', L, D] -> [N', H, L, D/H]``."""
    return x.unflatten(-1, (num_heads, -1)).transpose(1, 2)


def merge_heads(x: torch.Tensor) -> torch.Tensor:
    """``[N', H, L, D/H] -> [N', L, D]``."""
    return x.transpose(1, 2).flatten(2)


class _SpikingAttentionBase(nn.Module):
    def __init__(self, d_model: int, num_heads: int, num_steps: int, beta: float, threshold: float):
        super().__init__()
        if d_model % num_heads:
            raise ValueError(f"d_model {d_model} is not divisible by num_heads {num_heads}")
        self.d_model, self.num_heads, self.num_steps = d_model, num_heads, num_steps
        self.out_proj = time_batched(nn.Linear(d_model, d_model, bias=False), num_steps)
        self.out_bn = time_batched(TokenBatchNorm(d_model), num_steps)
        self.out_lif = BinaryLeaky(beta=beta, threshold=threshold, steps_per_call=num_steps)

    def _project_out(self, heads: torch.Tensor) -> torch.Tensor:
        return self._project_tokens(merge_heads(heads))

    def _project_tokens(self, tokens: torch.Tensor) -> torch.Tensor:
        out = self.out_bn(self.out_proj(tokens))
        return step_over_time(self.out_lif, out, self.num_steps)


class SpikingCrossAttention(_SpikingAttentionBase):
    """Standard spiking attention (SSA, Spikformer style), the paper's eq. for SSA:

    ``Q, K, V = BSN(BN(X W))`` (binary spikes), ``SSA = BSN(Q K^T V * omega)``.

    ``omega`` (``attn_scale``) defaults to the authors' 0.18 (Spikformer uses 0.125); the
    attention neuron's threshold to the paper's 1.0 (Spikformer: 0.5). ``order`` picks the
    evaluation order of the product: ``"qk_first"`` computes ``(Q K^T) V`` (the formula as
    written, Spikformer's code, and the op count the paper's energy estimate assumes);
    ``"kv_first"`` computes ``Q (K^T V)``, equal in value (products of 0/1 spikes are exact
    integers in float32) but with far fewer operations.
    The authors' code differs: no BN on Q, K, V and no neuron before the omega product.
    """

    def __init__(
        self,
        d_model: int,
        num_heads: int,
        num_steps: int,
        beta: float,
        threshold: float = 1.0,
        attn_scale: float = 0.18,
        attn_threshold: float = 1.0,
        order: str = "qk_first",
    ):
        super().__init__(d_model, num_heads, num_steps, beta, threshold)
        if order not in ("qk_first", "kv_first"):
            raise ValueError(f"order must be 'qk_first' or 'kv_first', got {order!r}")
        self.order = order
        for name in ("q", "k", "v"):
            setattr(self, f"{name}_proj", time_batched(nn.Linear(d_model, d_model, bias=False), num_steps))
            setattr(self, f"{name}_bn", time_batched(TokenBatchNorm(d_model), num_steps))
            lif = BinaryLeaky(beta=beta, threshold=threshold, steps_per_call=num_steps)
            setattr(self, f"{name}_lif", lif)
        self.scale = Scale(attn_scale)
        self.attn_lif = BinaryLeaky(beta=beta, threshold=attn_threshold, steps_per_call=num_steps)

    def _spikes(self, name: str, x: torch.Tensor) -> torch.Tensor:
        proj, bn, lif = (getattr(self, f"{name}_{part}") for part in ("proj", "bn", "lif"))
        return split_heads(step_over_time(lif, bn(proj(x)), self.num_steps), self.num_heads)

    def forward(self, xq: torch.Tensor, xkv: torch.Tensor) -> torch.Tensor:
        q, k, v = self._spikes("q", xq), self._spikes("k", xkv), self._spikes("v", xkv)
        shape = q.shape
        # 3-D operands for bmm (a 4-D ``@`` expands and reshapes around each product).
        q, k, v = (x.reshape(-1, *x.shape[2:]) for x in (q, k, v))
        # Binary spikes: both orders give the same exact integers. Unless a dispatch mode (an op counter)
        # watches, take the cheap one; the gradients then differ by float rounding only.
        if self.order == "qk_first" and (watched() or not lif_kernels.fused_enabled()):
            mixed = torch.bmm(torch.bmm(q, k.transpose(-2, -1)), v)
        else:
            mixed = torch.bmm(q, torch.bmm(k.transpose(-2, -1), v))
        attn = step_over_time(self.attn_lif, self.scale(mixed.view(shape)), self.num_steps)
        return self._project_out(attn)


class TernaryTemporalAttention(_SpikingAttentionBase):
    """Temporal-aware ternary spiking attention (TTSA), the paper's eqs. for Q, K and TTSA:

    ``Q, K = TSN(BN(X W))`` (ternary spikes, one membrane, thresholds +1 / -4),
    ``TTSA = BSN(Q K^T) V`` with V = X W_V not spike-encoded.

    The binary neuron on the attention map ``Q K^T`` keeps its membrane across the T steps:
    that is the temporal-aware part. The map is computed, spiked and applied to V one step at
    a time, so the ``[B, H, Nq, Nk]`` map never exists for all T steps at once (the neuron
    needs the steps in order anyway). ``attn_scale`` (default ``None``: none, as the paper's
    formula) multiplies ``Q K^T`` before the neuron; the authors' code uses 0.18. The authors'
    code also differs in using two separate membranes for the +1 / -1 sides and no BN.
    """

    def __init__(
        self,
        d_model: int,
        num_heads: int,
        num_steps: int,
        beta: float,
        threshold: float = 1.0,
        ternary_threshold_neg: float = -4.0,
        attn_scale: float | None = None,
        attn_threshold: float = 1.0,
    ):
        super().__init__(d_model, num_heads, num_steps, beta, threshold)
        for name in ("q", "k"):
            setattr(self, f"{name}_proj", time_batched(nn.Linear(d_model, d_model, bias=False), num_steps))
            setattr(self, f"{name}_bn", time_batched(TokenBatchNorm(d_model), num_steps))
            setattr(
                self,
                f"{name}_tsn",
                TernaryLeaky(
                    beta=beta,
                    threshold_pos=threshold,
                    threshold_neg=ternary_threshold_neg,
                    steps_per_call=num_steps,
                ),
            )
        self.v_proj = time_batched(nn.Linear(d_model, d_model), num_steps)
        self.scale = Scale(attn_scale) if attn_scale is not None else None
        # In place: the map Q K^T of one step is a temporary that only this neuron reads. One step per
        # call: the map is computed, spiked and applied to V step by step.
        self.attn_lif = BinaryLeaky(beta=beta, threshold=attn_threshold, inplace=True, steps_per_call=1)

    def _ternary(self, name: str, x: torch.Tensor) -> torch.Tensor:
        """Ternary spike tokens ``[T*B, N, D]`` of the ``q`` or ``k`` projection."""
        proj, bn, tsn = (getattr(self, f"{name}_{part}") for part in ("proj", "bn", "tsn"))
        return step_over_time(tsn, bn(proj(x)), self.num_steps)

    def forward(self, xq: torch.Tensor, xkv: torch.Tensor) -> torch.Tensor:
        T, H = self.num_steps, self.num_heads
        q, k, v = self._ternary("q", xq), self._ternary("k", xkv), self.v_proj(xkv)
        factor = self.scale.factor if self.scale is not None else None
        if self.scale is None or unobserved(self.scale):
            fused = attention_map_product(q, k, v, T, H, self.attn_lif, factor)
            if fused is not None:  # the same numbers in one kernel call (``ttsa_kernel``)
                return self._project_tokens(fused)
        # Per step, 3-D [B*H, ., .] operands for bmm: a 4-D ``@`` would re-expand and reshape its
        # operands at every step (several extra ops each, which a dispatch-level profiler pays for).
        q, k, v = split_heads(q, H), split_heads(k, H), split_heads(v, H)
        batch_heads, nq = q.shape[0] // T * H, q.shape[2]
        q = q.reshape(T, batch_heads, nq, -1).unbind(0)
        k_t = k.transpose(-2, -1)
        k_t = k_t.reshape(T, batch_heads, *k_t.shape[2:]).unbind(0)
        v = v.reshape(T, batch_heads, *v.shape[2:]).unbind(0)
        mixed = []
        for t in range(T):
            score = torch.bmm(q[t], k_t[t])
            if self.scale is not None:
                score = self.scale(score)
            attn, _ = self.attn_lif(score)
            mixed.append(torch.bmm(attn, v[t]))
        return self._project_out(torch.stack(mixed).view(T * batch_heads // H, H, nq, -1))
