"""Fused multi-step LIF kernels: the T-step recurrence of a binary or ternary neuron in one
``torch.autograd.Function``, forward and backward.

The maths is the per-step reference path's (``spikeprof.nets.neurons``), op for op where it
decides a spike, so spikes and membranes are bit-identical::

    mem[t] = beta * mem[t-1] + I[t] - reset[t-1]     (reset: the detached spike of step t-1 times
    spk[t] = H(mem[t] - V_th)                         the threshold of the side that fired)

Gradients: the reset is detached, so ``d mem[t] / d mem[t-1] = beta`` and ``d mem[t] / d I[t] = 1``;
the spike's surrogate is the arctangent's derivative. Backward runs the recurrence in reverse::

    g[T-1] = dL/dspk[T-1] * S'(mem[T-1]) + dL/dmem_out
    g[t]   = dL/dspk[t]   * S'(mem[t])   + beta * g[t+1]
    dL/dI[t] = g[t],   dL/dmem_in = beta * g[0]

Why a Function instead of the per-step graph: autograd's per-step graph allocates a fresh
membrane and spike block per step, a concatenation of the spikes, a ``beta * grad`` block per
step and a concatenation of the input gradient; on a CPU these fresh allocations (page faults,
zeroing) cost about as much as the arithmetic. Here forward writes into two preallocated
``[T*B, ...]`` tensors (membrane trace, spikes) and backward into one (input gradient), every
per-step op an ``out=`` or in-place op on a block of them.

Saved for backward: only the membrane trace ``[T*B, ...]``. Both surrogates are functions of
the membrane alone, and the recurrence's Jacobians are the constants ``1`` and ``beta``; the
spikes and the input current are not needed (the reference path keeps the input alive through
its first step's saved membrane; this path does not).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch.autograd.function import once_differentiable

from spikeprof.nets import native
from spikeprof.nets.native import ptr

_ONE = torch.ones(())

_FUSED = True
"""Module-wide default: the fast paths (a neuron's ``fused`` overrides for its own calls). On: multi-step
neuron calls use these kernels, TTSA's attention map the C kernel of ``ttsa_kernel`` and SSA the
cheaper product order (both only where no dispatch mode or hook watches); off: the per-step
reference path everywhere. Same spikes and membranes bit for bit either way (tests), gradients to
float rounding. How much faster: ``benchmarks/bench_update.py`` (figures in benchmarks/RESULTS.md)."""


def fused_enabled() -> bool:
    """Whether multi-step neuron calls whose neuron has ``fused=None`` use the fused kernels."""
    return _FUSED


def set_fused(enabled: bool) -> bool:
    """Set the module-wide default (``True``: fused kernels, ``False``: the per-step reference path);
    returns the previous value."""
    global _FUSED
    previous, _FUSED = _FUSED, bool(enabled)
    return previous


@contextmanager
def fused_kernels(enabled: bool) -> Iterator[None]:
    """``with fused_kernels(False): ...`` runs the per-step reference path inside the block."""
    previous = set_fused(enabled)
    try:
        yield
    finally:
        set_fused(previous)


def atan_backward(
    grad_spk: torch.Tensor, mem: torch.Tensor, threshold: float, alpha: float, out: torch.Tensor | None = None
) -> torch.Tensor:
    """``grad_spk * atan'(mem - threshold)`` in one buffer (``out``, else a new one), three passes."""
    denom = torch.sub(mem, threshold, out=out)
    torch.addcmul(_ONE.to(mem), denom, denom, value=(math.pi / 2 * alpha) ** 2, out=denom)
    grad = torch.div(grad_spk, denom, out=denom)
    return grad if alpha == 2.0 else grad.mul_(alpha / 2)


def _atan_factor_into(out: torch.Tensor, mem: torch.Tensor, threshold: float, alpha: float) -> torch.Tensor:
    """``atan'(mem - threshold) = (alpha/2) / (1 + (pi/2 alpha (mem - threshold))^2)`` into ``out``."""
    torch.sub(mem, threshold, out=out)
    torch.addcmul(_ONE.to(mem), out, out, value=(math.pi / 2 * alpha) ** 2, out=out)
    return out.reciprocal_().mul_(alpha / 2)


def _blocks(x: torch.Tensor | None, size: int) -> tuple[torch.Tensor, ...] | None:
    return None if x is None else x.split(size)


def _reverse_recurrence(ctx, grad_spk, grad_mem, surrogate_into):
    """Shared backward: ``surrogate_into(out, grad_spk_t, mem_t)`` writes ``dL/dspk[t] * S'(mem[t])``.

    ``grad_mem`` is the gradient of the second output: the last step's membrane, or (in place)
    the whole trace. Returns the gradients of (current, mem0)."""
    (trace,) = ctx.saved_tensors
    steps, beta = ctx.steps, ctx.beta
    size = trace.shape[0] // steps
    grad = torch.empty(trace.shape, dtype=trace.dtype, device=trace.device)
    g, mem, spk_grad = grad.split(size), trace.split(size), _blocks(grad_spk, size)
    mem_grad = _blocks(grad_mem, size) if ctx.whole_trace else None
    for t in reversed(range(steps)):
        if spk_grad is None:
            g[t].zero_()
        else:
            surrogate_into(g[t], spk_grad[t], mem[t])
        if mem_grad is not None:
            g[t].add_(mem_grad[t])
        elif grad_mem is not None and t == steps - 1:
            g[t].add_(grad_mem)
        if t < steps - 1:
            g[t].add_(g[t + 1], alpha=beta)
    grad_mem0 = torch.mul(g[0], beta) if ctx.needs_input_grad[1] else None
    return grad, grad_mem0


_GRAIN = 1 << 16
"""Elements per thread at least when a C LIF kernel is split across threads."""


def _native_ok(*tensors: torch.Tensor | None) -> bool:
    """Whether the C LIF kernels (``native.lif_forward`` / ``lif_backward``) take these tensors."""
    return native.usable() and all(
        x is None or (x.dtype == torch.float32 and x.device.type == "cpu") for x in tensors
    )


def _native_forward(ctx, ternary, current, mem0, spk0, steps, beta, thp, thn, inplace):
    """Both neurons' forward in one C call: the trace (``current`` itself in place) and the spikes."""
    if not inplace:
        current = current.contiguous()
    elif not current.is_contiguous():
        raise ValueError("an in-place LIF call needs a contiguous current")
    mem0, spk0 = (None, None) if mem0 is None else (mem0.contiguous(), spk0.contiguous())
    trace = current if inplace else torch.empty_like(current)
    spk = torch.empty_like(current)
    n = current.numel() // steps
    args = (int(ternary), steps, n, ptr(current), ptr(mem0), ptr(spk0), beta, thp, thn, ptr(trace), ptr(spk))
    native.split_run(native.lib().lif_forward, n, args, grain=_GRAIN)
    return _outputs(ctx, current, trace, spk, steps, inplace)


def _native_backward(ctx, ternary, grad_spk, grad_mem, thp, thn):
    """Both neurons' backward in one C call: the gradients of (current, mem0)."""
    (trace,) = ctx.saved_tensors
    steps, beta = ctx.steps, ctx.beta
    n = trace.numel() // steps
    grad_spk = None if grad_spk is None else grad_spk.contiguous()
    grad_mem = None if grad_mem is None else grad_mem.contiguous()
    last, whole = (None, grad_mem) if ctx.whole_trace else (grad_mem, None)
    grad = torch.empty_like(trace)
    args = (int(ternary), steps, n, ptr(trace), ptr(grad_spk), ptr(last), ptr(whole), beta, thp, thn,
            ctx.alpha, ptr(grad))
    native.split_run(native.lib().lif_backward, n, args, grain=_GRAIN)
    grad_mem0 = torch.mul(grad[: trace.shape[0] // steps], beta) if ctx.needs_input_grad[1] else None
    return grad, grad_mem0


def _outputs(ctx, current, trace, spk, steps, inplace):
    """Save the trace, and return (spikes, last membrane) or, in place, (spikes, whole trace)."""
    ctx.save_for_backward(trace)
    ctx.whole_trace = inplace
    if inplace:
        # The trace is the input's storage: autograd needs it returned whole and marked dirty.
        ctx.mark_dirty(current)
        return spk, current
    return spk, trace[-(trace.shape[0] // steps) :]


class BinaryLIFSteps(torch.autograd.Function):
    """T steps of ``BinaryLeaky`` (strict ``mem > threshold``, subtractive reset, atan surrogate).

    ``apply(current [T*B, ...], mem0 [B, ...] | None, spk0 | None, steps, beta, threshold, alpha,
    inplace)``; ``mem0 = None`` is a fresh neuron (step 0's membrane is the current, bit for bit).
    Returns ``(spikes [T*B, ...], last membrane [B, ...])``, or with ``inplace`` the membrane trace
    written into ``current``'s storage, returned whole (the caller slices the last step).
    Saves the membrane trace only (see the module docstring).
    """

    @staticmethod
    def forward(ctx, current, mem0, spk0, steps, beta, threshold, alpha, inplace):  # type: ignore[override]
        ctx.set_materialize_grads(False)  # the membrane output is usually unused: no zero tensor for it
        ctx.steps, ctx.beta, ctx.threshold, ctx.alpha = steps, beta, threshold, alpha
        if _native_ok(current, mem0, spk0):
            return _native_forward(ctx, False, current, mem0, spk0, steps, beta, threshold, 0.0, inplace)
        size = current.shape[0] // steps
        trace = current if inplace else torch.empty(current.shape, dtype=current.dtype, device=current.device)
        spk = torch.empty(current.shape, dtype=current.dtype, device=current.device)
        inp, mem, out = current.split(size), trace.split(size), spk.split(size)
        for t in range(steps):
            prev_mem, prev_spk = (mem0, spk0) if t == 0 else (mem[t - 1], out[t - 1])
            if prev_mem is None:
                if not inplace:
                    mem[t].copy_(inp[t])
            else:
                # Same kernels as the reference (add with alpha, then sub with alpha): same bits.
                torch.add(inp[t], prev_mem, alpha=beta, out=mem[t]).sub_(prev_spk, alpha=threshold)
            torch.gt(mem[t], threshold, out=out[t])
        return _outputs(ctx, current, trace, spk, steps, inplace)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_spk, grad_mem):  # type: ignore[override]
        threshold, alpha = ctx.threshold, ctx.alpha
        if _native_ok():  # at backward time: a watching dispatch mode sees the PyTorch ops
            grad, grad_mem0 = _native_backward(ctx, False, grad_spk, grad_mem, threshold, 0.0)
            return grad, grad_mem0, None, None, None, None, None, None

        def surrogate_into(out, grad_spk_t, mem_t):
            atan_backward(grad_spk_t, mem_t, threshold, alpha, out=out)

        grad, grad_mem0 = _reverse_recurrence(ctx, grad_spk, grad_mem, surrogate_into)
        return grad, grad_mem0, None, None, None, None, None, None


class TernaryLIFSteps(torch.autograd.Function):
    """T steps of ``TernaryLeaky`` (+1 if ``mem >= th_pos``, -1 if ``mem <= th_neg``; reset by the
    threshold of the side that fired; surrogate ``atan'(m - th_pos) + atan'(m - th_neg)``).

    ``apply(current, mem0 | None, spk0 | None, steps, beta, th_pos, th_neg, alpha)`` returns
    ``(spikes, last membrane)``. The reset is two subtractions of the previous step's 0/1 masks
    (each element gets at most one non-zero one), bit-identical to the reference's
    ``mem - where(...)``. Saves the membrane trace only.
    """

    @staticmethod
    def forward(ctx, current, mem0, spk0, steps, beta, th_pos, th_neg, alpha):  # type: ignore[override]
        ctx.set_materialize_grads(False)
        ctx.steps, ctx.beta, ctx.th_pos, ctx.th_neg, ctx.alpha = steps, beta, th_pos, th_neg, alpha
        if _native_ok(current, mem0, spk0):
            return _native_forward(ctx, True, current, mem0, spk0, steps, beta, th_pos, th_neg, False)
        size = current.shape[0] // steps
        like = {"dtype": current.dtype, "device": current.device}
        trace, spk = torch.empty(current.shape, **like), torch.empty(current.shape, **like)
        inp, mem, out = current.split(size), trace.split(size), spk.split(size)
        if mem0 is not None:
            pos, neg = (spk0 > 0).to(current.dtype), (spk0 < 0).to(current.dtype)
        else:
            pos, neg = torch.empty(inp[0].shape, **like), torch.empty(inp[0].shape, **like)
        for t in range(steps):
            if t == 0 and mem0 is None:
                mem[t].copy_(inp[t])
            else:
                prev = mem0 if t == 0 else mem[t - 1]
                # The reference's (I + beta * mem) - reset, in the same rounding order.
                torch.mul(prev, beta, out=mem[t]).add_(inp[t])
                mem[t].sub_(pos, alpha=th_pos).sub_(neg, alpha=th_neg)
            torch.ge(mem[t], th_pos, out=pos)
            torch.le(mem[t], th_neg, out=neg)
            torch.sub(pos, neg, out=out[t])
        return _outputs(ctx, current, trace, spk, steps, False)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_spk, grad_mem):  # type: ignore[override]
        th_pos, th_neg, alpha = ctx.th_pos, ctx.th_neg, ctx.alpha
        if _native_ok():  # at backward time: a watching dispatch mode sees the PyTorch ops
            grad, grad_mem0 = _native_backward(ctx, True, grad_spk, grad_mem, th_pos, th_neg)
            return grad, grad_mem0, None, None, None, None, None, None
        scratch = []

        def surrogate_into(out, grad_spk_t, mem_t):
            if not scratch:
                scratch.append(torch.empty_like(mem_t))
            _atan_factor_into(out, mem_t, th_pos, alpha)
            out.add_(_atan_factor_into(scratch[0], mem_t, th_neg, alpha)).mul_(grad_spk_t)

        grad, grad_mem0 = _reverse_recurrence(ctx, grad_spk, grad_mem, surrogate_into)
        return grad, grad_mem0, None, None, None, None, None, None
