"""TTSA's ``BSN(Q K^T) V`` over all T steps as one autograd Function on the C kernels of ``native``.

``attention_map_product(q, k, v, steps, neuron, scale)`` returns what the reference loop of
``attention.TernaryTemporalAttention`` computes (per step ``bmm(Q, K^T)``, the scale, the binary
attention-map neuron carried across steps, ``bmm(S, V)``), bit for bit in the forward (see
``native``), or None when this path does not apply; the caller then runs the reference loop.

It applies only where nothing could tell the two apart: the neuron takes the fused path (its
``fused``, else ``lif_kernels.fused_enabled()``), the kernels are built, the tensors are float32
on the CPU, and nothing watches the neuron's calls: no ``TorchDispatchMode`` is active (an
op-counting profiler sees the reference ops and the neuron's per-step calls) and the neuron has
no hooks or wrapped ``forward``. The neuron's state is left fresh (``reset_mem``): every forward
of the nets starts from it anyway.

Memory: saves Q, K and V (``[T*B, N, D]`` each, the nets' token layout: no transposed copies), not
the ``[T, B*H, Nq, Nk]`` membrane trace, which backward recomputes one batch-head at a time.
"""

from __future__ import annotations

import torch
import torch.nn.modules.module as _module_state
from torch.autograd.function import once_differentiable

from spikeprof.nets import lif_kernels, native
from spikeprof.nets.native import ptr

LANES = 16
"""Queries (forward) or keys (backward) per block of the kernels."""
HEAD_DIM = 4
"""The per-head width the kernels are written for (32 / 8 in both presets); others: reference path."""


class TTSAMap(torch.autograd.Function):
    """``apply(q [T*B, Nq, H*4], k [T*B, Nk, H*4], v [T*B, Nk, H*4], steps, heads, beta, threshold,
    scale, alpha)`` -> ``[T*B, Nq, H*4]``: per step t and head, ``BSN(Q_t K_t^T * scale) V_t`` with
    the binary neuron's membrane carried from step to step (fresh at t = 0), heads side by side in
    the last dimension as the nets' tokens hold them; ``scale`` None: no scaling. Float32 CPU
    tensors; the forward equals the reference's bit for bit when Q and K hold small integers
    (ternary spikes). Saves q, k, v."""

    @staticmethod
    def forward(ctx, q, k, v, steps, heads, beta, threshold, scale, alpha):  # type: ignore[override]
        n, nq, width = q.shape
        nk = k.shape[1]
        if width != heads * HEAD_DIM or k.shape != (n, nk, width) or v.shape != k.shape or n % steps:
            raise ValueError(f"TTSAMap needs q [T*B, Nq, H*{HEAD_DIM}], k and v [T*B, Nk, H*{HEAD_DIM}] "
                             f"(T={steps}, H={heads}); got {tuple(q.shape)}, {tuple(k.shape)}, "
                             f"{tuple(v.shape)}")
        if not all(x.dtype == torch.float32 and x.device.type == "cpu" for x in (q, k, v)):
            raise ValueError("TTSAMap needs float32 CPU tensors")
        q, k, v = q.contiguous(), k.contiguous(), v.contiguous()
        out = torch.empty_like(q)
        use_scale = scale is not None
        dims = (steps, n // steps, heads, nq, nk)
        args = (*dims, ptr(q), ptr(k), ptr(v), beta, threshold, scale if use_scale else 1.0, int(use_scale),
                ptr(out))
        native.split_run(native.lib().ttsa_forward, dims[1] * heads, args, work_floats=nk * LANES)
        ctx.save_for_backward(q, k, v)
        ctx.params = (dims, beta, threshold, scale, alpha)
        return out

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out):  # type: ignore[override]
        q, k, v = ctx.saved_tensors
        dims, beta, threshold, scale, alpha = ctx.params
        steps, batch, heads, nq, nk = dims
        go = grad_out.contiguous()
        gq, gk, gv = torch.empty_like(q), torch.empty_like(k), torch.empty_like(v)
        use_scale = scale is not None
        args = (*dims, ptr(q), ptr(k), ptr(v), ptr(go), beta, threshold, scale if use_scale else 1.0,
                int(use_scale), alpha, ptr(gq), ptr(gk), ptr(gv))
        blocks = -(-nk // LANES)
        work = (steps + 1) * blocks * LANES * nq + nq * HEAD_DIM * LANES
        native.split_run(native.lib().ttsa_backward, batch * heads, args, work_floats=work)
        return gq, gk, gv, None, None, None, None, None, None


def unobserved(module: torch.nn.Module) -> bool:
    """True when no dispatch mode is active and ``module``'s calls are not hooked or wrapped."""
    return (
        not native.watched()
        and not module._forward_hooks
        and not module._forward_pre_hooks
        and not _module_state._global_forward_hooks
        and not _module_state._global_forward_pre_hooks
        and "forward" not in module.__dict__
    )


def attention_map_product(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, steps: int, heads: int,
                          neuron, scale: float | None) -> torch.Tensor | None:
    """Tokens ``q [T*B, Nq, D]``, ``k`` and ``v [T*B, Nk, D]`` (``heads`` heads side by side in D) ->
    the per-head products, merged back to ``[T*B, Nq, D]``, or None (see the module docstring).
    ``neuron``: the attention-map ``BinaryLeaky`` (its beta, threshold, alpha and ``fused`` switch)."""
    fused = neuron.fused if neuron.fused is not None else lif_kernels.fused_enabled()
    if not fused or not all(x.dtype == torch.float32 and x.device.type == "cpu" for x in (q, k, v)):
        return None
    if not unobserved(neuron) or not native.usable() or q.shape[-1] != heads * HEAD_DIM:
        return None
    out = TTSAMap.apply(q, k, v, steps, heads, neuron._beta, neuron._threshold, scale, neuron.alpha)
    neuron.reset_mem()
    return out
