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

Memory: saves Q, K and V (``[T*B, H, N, d]`` each), not the ``[T, B*H, Nq, Nk]`` membrane trace,
which backward recomputes one batch-head at a time.
"""

from __future__ import annotations

import torch
import torch.nn.modules.module as _module_state
from torch.autograd.function import once_differentiable

from spikeprof.nets import lif_kernels, native
from spikeprof.nets.native import ptr

LANES = 16
"""Queries (forward) or keys (backward) per block of the kernels: padded with zeros to a multiple."""
HEAD_DIM = 4
"""The per-head width the kernels are written for (32 / 8 in both presets); others: reference path."""


def _padded(x: torch.Tensor, size: int) -> torch.Tensor:
    """``x [..., n]`` with zeros appended to the last dimension up to ``size``, contiguous."""
    return torch.nn.functional.pad(x, (0, size - x.shape[-1])).contiguous()


class TTSAMap(torch.autograd.Function):
    """``apply(q [T, BH, Nq, 4], k [T, BH, Nk, 4], v [T, BH, Nk, 4], beta, threshold, scale, alpha)``
    -> ``[T, BH, Nq, 4]``: per step t, ``BSN(Q_t K_t^T * scale) V_t`` with the binary neuron's
    membrane carried from step to step (fresh at t = 0); ``scale`` None: no scaling. Float32 CPU
    tensors; the forward equals the reference's bit for bit when Q and K hold small integers
    (ternary spikes). Saves q, k, v."""

    @staticmethod
    def forward(ctx, q, k, v, beta, threshold, scale, alpha):  # type: ignore[override]
        steps, heads, nq, d = q.shape
        nk = k.shape[2]
        if d != HEAD_DIM or k.shape != (steps, heads, nk, d) or v.shape != k.shape:
            raise ValueError(f"TTSAMap needs q [T, BH, Nq, {HEAD_DIM}], k and v [T, BH, Nk, {HEAD_DIM}]; "
                             f"got {tuple(q.shape)}, {tuple(k.shape)}, {tuple(v.shape)}")
        if not all(x.dtype == torch.float32 and x.device.type == "cpu" for x in (q, k, v)):
            raise ValueError("TTSAMap needs float32 CPU tensors")
        k, v = k.contiguous(), v.contiguous()
        nqp = -(-nq // LANES) * LANES
        qT = _padded(q.transpose(-1, -2), nqp)  # [T, BH, d, Nqp]: zero queries, dropped below
        outT = torch.empty_like(qT)
        use_scale = scale is not None
        args = (steps, heads, nqp, nk, ptr(qT), ptr(k), ptr(v), beta, threshold, scale if use_scale else 1.0,
                int(use_scale), ptr(outT))
        native.split_run(native.lib().ttsa_forward, heads, args, work_floats=nk * LANES)
        ctx.save_for_backward(q, k, v)
        ctx.params = (beta, threshold, scale, alpha)
        return outT[..., :nq].transpose(-1, -2)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_out):  # type: ignore[override]
        q, k, v = ctx.saved_tensors
        beta, threshold, scale, alpha = ctx.params
        steps, heads, nq, d = q.shape
        nk = k.shape[2]
        nkp = -(-nk // LANES) * LANES
        q, go = q.contiguous(), grad_out.contiguous()
        kT, vT = _padded(k.transpose(-1, -2), nkp), _padded(v.transpose(-1, -2), nkp)  # zero keys
        gq, gkT, gvT = torch.empty_like(q), torch.empty_like(kT), torch.empty_like(vT)
        use_scale = scale is not None
        args = (steps, heads, nq, nkp, ptr(q), ptr(kT), ptr(vT), ptr(go), beta, threshold,
                scale if use_scale else 1.0, int(use_scale), alpha, ptr(gq), ptr(gkT), ptr(gvT))
        work = (steps + 1) * nkp * nq + nq * d * LANES
        native.split_run(native.lib().ttsa_backward, heads, args, work_floats=work)
        return gq, gkT[..., :nk].transpose(-1, -2), gvT[..., :nk].transpose(-1, -2), None, None, None, None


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


def attention_map_product(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, steps: int, neuron,
                          scale: float | None) -> torch.Tensor | None:
    """``q [T*B, H, Nq, d]``, ``k`` and ``v [T*B, H, Nk, d]`` -> ``[T*B, H, Nq, d]``, or None (see
    the module docstring). ``neuron``: the attention-map ``BinaryLeaky`` (its beta, threshold,
    alpha and ``fused`` switch)."""
    fused = neuron.fused if neuron.fused is not None else lif_kernels.fused_enabled()
    if not fused or not all(x.dtype == torch.float32 and x.device.type == "cpu" for x in (q, k, v)):
        return None
    if not unobserved(neuron) or not native.usable():
        return None
    n, heads, nq, d = q.shape
    if d != HEAD_DIM:
        return None
    shape = (steps, n // steps * heads, -1, d)
    out = TTSAMap.apply(q.reshape(shape), k.reshape(shape), v.reshape(shape), neuron._beta,
                        neuron._threshold, scale, neuron.alpha)
    neuron.reset_mem()
    return out.reshape(n, heads, nq, d)
