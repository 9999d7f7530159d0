"""Spiking neurons: binary LIF (an snnTorch ``snn.Leaky``), a ternary LIF, and state reset.

Conventions shared by both neurons (snnTorch's, with its default ``reset_delay=True``):

* Per-step modules: ``spk, mem = neuron(current)`` advances one time step. The membrane ``mem``
  (unitless, same shape as the input current) is kept in the non-persistent buffer ``mem``;
  an empty ``mem`` means "fresh" and is replaced by zeros of the input's shape.
* Leak: ``beta = exp(-dt / tau_m)`` with ``dt = 1`` step and the paper's ``tau_m = 2`` gives
  ``beta = 0.6065``. (The authors' code hard-codes ``beta = 0.6``, this value rounded; pass
  ``beta=0.6`` to reproduce it exactly.)
* Subtractive reset by the threshold of the side that fired, applied at the next step and
  detached from the graph, exactly as snnTorch does::

      mem[t] = beta * mem[t-1] + I[t] - reset[t-1],   reset = V_th+ (after +1) or V_th- (after -1)

* Surrogate gradient: arctangent, ``dS/dm = (alpha/2) / (1 + (pi/2 * alpha * (m - V_th))^2)``
  with ``alpha = 2`` (snnTorch's ``surrogate.atan`` default).

Every spiking-neuron class here sets ``spike_kind`` (``"binary"`` or ``"ternary"``) so the
profiler can tell spike alphabets apart.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import snntorch as snn
import torch
from torch import nn

TAU_M = 2.0
"""Membrane time constant from the paper's Appendix C table, in time steps."""

DEFAULT_BETA = math.exp(-1.0 / TAU_M)
"""Leak factor per time step derived from ``TAU_M`` (0.6065)."""

ATAN_ALPHA = 2.0
"""Slope parameter of the arctangent surrogate (snnTorch's default)."""


def atan_surrogate_grad(shifted_mem: torch.Tensor, alpha: float = ATAN_ALPHA) -> torch.Tensor:
    """Derivative of the arctangent surrogate ``(1/pi) atan(pi/2 * alpha * x) + 1/2`` at ``x``."""
    return (alpha / 2) / (1 + (math.pi / 2 * alpha * shifted_mem) ** 2)


def _atan_backward(grad_spk: torch.Tensor, mem: torch.Tensor, threshold: float, alpha: float) -> torch.Tensor:
    """``grad_spk * atan'(mem - threshold)`` in one buffer and three passes (the maps are large)."""
    denom = torch.sub(mem, threshold)
    torch.addcmul(_ONE.to(mem), denom, denom, value=(math.pi / 2 * alpha) ** 2, out=denom)
    grad = torch.div(grad_spk, denom, out=denom)
    return grad if alpha == 2.0 else grad.mul_(alpha / 2)


_ONE = torch.ones(())

_NO_STATE: dict[torch.device, torch.Tensor] = {}


def _no_state(device: torch.device) -> torch.Tensor:
    """A shared empty membrane ("no state yet"), one per device: never written (the next call
    replaces it), and reusing it spares a tensor creation per neuron and forward."""
    empty = _NO_STATE.get(device)
    if empty is None:
        empty = _NO_STATE[device] = torch.zeros(0, device=device)
    return empty


class BinaryAtanSpike(torch.autograd.Function):
    """Heaviside spike ``mem > threshold`` (as snnTorch: strict) with the arctangent surrogate.

    Saves only the membrane, not a shifted copy, so the forward pass allocates one tensor.
    """

    @staticmethod
    def forward(ctx, mem: torch.Tensor, threshold: float, alpha: float) -> torch.Tensor:  # type: ignore[override]
        ctx.save_for_backward(mem)
        ctx.threshold, ctx.alpha = threshold, alpha
        # Compare straight into a float tensor: a third of the time of bool-then-cast on big maps.
        return torch.gt(mem, threshold, out=torch.empty_like(mem))

    @staticmethod
    def backward(ctx, grad_spk: torch.Tensor):  # type: ignore[override]
        (mem,) = ctx.saved_tensors
        return _atan_backward(grad_spk, mem, ctx.threshold, ctx.alpha), None, None


class TernaryAtanSpike(torch.autograd.Function):
    """Ternary spike: +1 if ``mem >= th_pos``, -1 if ``mem <= th_neg``, else 0.

    The surrogate is the sum of one arctangent bump per threshold, so gradients flow through
    both sides: ``dS/dm = atan'(m - th_pos) + atan'(m - th_neg)``.
    """

    @staticmethod
    def forward(ctx, mem: torch.Tensor, th_pos: float, th_neg: float, alpha: float) -> torch.Tensor:  # type: ignore[override]
        ctx.save_for_backward(mem)
        ctx.th_pos, ctx.th_neg, ctx.alpha = th_pos, th_neg, alpha
        spk = torch.ge(mem, th_pos, out=torch.empty_like(mem))
        return spk.sub_(torch.le(mem, th_neg, out=torch.empty_like(mem)))

    @staticmethod
    def backward(ctx, grad_spk: torch.Tensor):  # type: ignore[override]
        (mem,) = ctx.saved_tensors
        surrogate = atan_surrogate_grad(mem - ctx.th_pos, ctx.alpha) + atan_surrogate_grad(
            mem - ctx.th_neg, ctx.alpha
        )
        return grad_spk * surrogate, None, None, None


class BinaryLeaky(snn.Leaky):
    """Binary LIF: an ``snn.Leaky`` (subtractive reset, arctangent surrogate) with a lean forward.

    Same parameters, buffers and arithmetic as ``snn.Leaky(beta, threshold, reset_mechanism=
    "subtract")`` with snnTorch's default ``reset_delay=True`` (tests check spikes and membrane
    against the stock class). The forward differs only in bookkeeping: the reset of step t is
    the (detached) spike of step t-1 instead of a second threshold comparison, and the
    surrogate saves the membrane instead of a shifted copy. Spikes are in {0, 1}.

    ``inplace=True`` (like ``nn.ReLU(inplace=True)``) builds the membrane in the input
    current's storage: for large temporaries such as an attention map that nothing else reads.
    """

    spike_kind = "binary"
    # Takes ``num_steps=T`` and runs T time steps in one call (the profiler counts each step).
    spikeprof_multistep = True

    def __init__(
        self,
        beta: float = DEFAULT_BETA,
        threshold: float = 1.0,
        alpha: float = ATAN_ALPHA,
        inplace: bool = False,
    ):
        super().__init__(beta=beta, threshold=threshold, reset_mechanism="subtract")
        self.alpha = float(alpha)
        self.inplace = bool(inplace)
        # Plain floats for the hot path; the snnTorch buffers stay for compatibility.
        self._beta = float(min(max(beta, 0.0), 1.0))
        self._threshold = float(threshold)
        self._last_spk: torch.Tensor | None = None

    def reset_mem(self) -> torch.Tensor:
        """Forget all state; the next call starts from a zero membrane."""
        self.mem = _no_state(self.mem.device)
        self._last_spk = None
        return self.mem

    def _load_from_state_dict(
        self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs
    ):
        # The hot path reads plain floats: refresh them from the loaded buffers, so a threshold or
        # beta stored in a checkpoint is the one that is used.
        super()._load_from_state_dict(
            state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs
        )
        graded, reset = float(self.graded_spikes_factor), int(self.reset_mechanism_val)
        if graded != 1.0 or reset != 0:
            error_msgs.append(
                f"{prefix.rstrip('.') or '(root)'}: BinaryLeaky supports unit spikes and reset by "
                f"subtraction only (got graded_spikes_factor {graded}, reset_mechanism_val {reset})"
            )
        self._beta = float(min(max(float(self.beta), 0.0), 1.0))
        self._threshold = float(self.threshold)

    def forward(  # type: ignore[override]
        self, input_: torch.Tensor, mem: torch.Tensor | None = None, *, num_steps: int | None = None
    ):
        """One time step: returns ``(spk, mem)``, both shaped like ``input_``.

        With ``num_steps=T``, ``input_`` is a time-batched current ``[T*B, ...]`` (see
        ``step_over_time``): the T steps run in order and ``spk`` is ``[T*B, ...]``, ``mem`` the
        last step's membrane.
        """
        if mem is not None:
            # An explicit membrane: recompute its reset as snnTorch does.
            self.mem = mem
            self._last_spk = (mem > self._threshold).to(mem.dtype)
        return self._step(input_) if num_steps is None else run_steps(self._step, input_, num_steps)

    def _step(self, input_: torch.Tensor):
        if self.mem.shape != input_.shape or self._last_spk is None:
            new_mem = input_  # beta * 0 + I - 0, bit for bit
        else:
            # One fused multiply-add (may round differently from snnTorch's two ops by 1 ulp).
            if self.inplace:
                new_mem = input_.add_(self.mem, alpha=self._beta)
            else:
                new_mem = torch.add(input_, self.mem, alpha=self._beta)
            new_mem.sub_(self._last_spk.detach(), alpha=self._threshold)
        spk = BinaryAtanSpike.apply(new_mem, self._threshold, self.alpha)
        self.mem = new_mem
        self._last_spk = spk
        return spk, new_mem


class TernaryLeaky(nn.Module):
    """Ternary LIF with one membrane and asymmetric thresholds (the paper's TSN).

    Fires +1 when ``mem >= threshold_pos`` (default +1) and -1 when ``mem <= threshold_neg``
    (default -4, Appendix C); subtractive reset by the threshold of the side that fired
    (``mem <- mem - threshold_pos`` after +1, ``mem <- mem - threshold_neg`` i.e. ``+4``
    after -1), applied at the next step and detached, as in ``BinaryLeaky``. The arctangent
    surrogate acts on both sides. Interface as ``snn.Leaky`` with ``init_hidden=False``:
    ``spk, mem = neuron(current)``; ``reset_mem()`` forgets the state. Spikes are in {-1, 0, 1}.

    Note the comparisons are inclusive (``>=``, ``<=``) as the issue specifies, whereas
    snnTorch's binary Heaviside is strict (``>``); this matters only for a membrane exactly at
    a threshold.
    """

    spike_kind = "ternary"
    spikeprof_multistep = True

    def __init__(
        self,
        beta: float = DEFAULT_BETA,
        threshold_pos: float = 1.0,
        threshold_neg: float = -4.0,
        alpha: float = ATAN_ALPHA,
    ):
        super().__init__()
        if not threshold_neg < 0 < threshold_pos:
            raise ValueError(f"need threshold_neg < 0 < threshold_pos, got {threshold_neg}, {threshold_pos}")
        self.beta = float(beta)
        self.threshold_pos = float(threshold_pos)
        self.threshold_neg = float(threshold_neg)
        self.alpha = float(alpha)
        self.register_buffer("mem", torch.zeros(0), persistent=False)
        self._last_spk: torch.Tensor | None = None

    def extra_repr(self) -> str:
        return f"beta={self.beta:.4f}, threshold_pos={self.threshold_pos}, threshold_neg={self.threshold_neg}"

    def reset_mem(self) -> torch.Tensor:
        """Forget all state; the next call starts from a zero membrane."""
        self.mem = _no_state(self.mem.device)
        self._last_spk = None
        return self.mem

    def forward(self, input_: torch.Tensor, mem: torch.Tensor | None = None, *, num_steps: int | None = None):
        """One time step: returns ``(spk, mem)``, both shaped like ``input_``; ``num_steps`` as
        ``BinaryLeaky.forward``."""
        if mem is not None:
            self.mem = mem
            self._last_spk = (mem >= self.threshold_pos).to(mem.dtype) - (mem <= self.threshold_neg).to(
                mem.dtype
            )
        return self._step(input_) if num_steps is None else run_steps(self._step, input_, num_steps)

    def _step(self, input_: torch.Tensor):
        if self.mem.shape != input_.shape or self._last_spk is None:
            new_mem = input_
        else:
            last = self._last_spk.detach()
            # reset = th_pos where the last spike was +1, th_neg where it was -1 (both as values).
            reset = torch.where(last > 0, self.threshold_pos, torch.where(last < 0, self.threshold_neg, 0.0))
            new_mem = input_ + self.beta * self.mem - reset
        spk = TernaryAtanSpike.apply(new_mem, self.threshold_pos, self.threshold_neg, self.alpha)
        self.mem = new_mem
        self._last_spk = spk
        return spk, new_mem


def spiking_neurons(model: nn.Module) -> Iterator[nn.Module]:
    """Every spiking neuron inside ``model`` (snnTorch neurons and ours), at any depth."""
    for module in model.modules():
        if isinstance(module, (snn.SpikingNeuron, TernaryLeaky)) or hasattr(module, "spike_kind"):
            yield module


def reset_neurons(model: nn.Module) -> int:
    """Reset the state of every spiking neuron in ``model`` (nested ones too); return how many.

    Walks ``model.modules()`` instead of ``snntorch.utils.reset``, which looks only at
    top-level children and resets every ``Leaky`` in the process, other models included.
    """
    count = 0
    for neuron in spiking_neurons(model):
        if isinstance(neuron, (BinaryLeaky, TernaryLeaky)):
            neuron.reset_mem()
        elif hasattr(neuron, "mem"):
            neuron.mem = torch.zeros(0, device=neuron.mem.device)  # snnTorch re-zeroes on shape change
        else:
            reset = getattr(neuron, "reset_hidden_state", None) or getattr(neuron, "reset_mem", None)
            if reset is None:
                raise TypeError(f"do not know how to reset {type(neuron).__name__}")
            reset()
        count += 1
    return count


def time_steps(current: torch.Tensor, num_steps: int) -> tuple[torch.Tensor, ...]:
    """The T step blocks ``[B, ...]`` of a time-batched ``[T*B, ...]`` tensor, in time order."""
    steps, rest = divmod(current.shape[0], num_steps)
    if rest or num_steps < 1:
        raise ValueError(f"first dimension {current.shape[0]} is not a multiple of num_steps {num_steps}")
    return current.split(steps)


def run_steps(step, current: torch.Tensor, num_steps: int) -> tuple[torch.Tensor, torch.Tensor]:
    """A neuron's multi-step call: ``step(block) -> (spk, mem)`` on each step in time order;
    returns the spikes ``[T*B, ...]`` and the last step's membrane."""
    spikes, mem = [], None
    for block in time_steps(current, num_steps):
        spk, mem = step(block)
        spikes.append(spk)
    return torch.cat(spikes), mem


def step_over_time(neuron: nn.Module, current: torch.Tensor, num_steps: int) -> torch.Tensor:
    """Run a per-step neuron over a time-batched current ``[T*B, ...]``; return spikes ``[T*B, ...]``.

    The first dimension holds the T steps in time order, each a block of B samples. A neuron
    whose class sets ``spikeprof_multistep`` runs them in one call (``num_steps=T``); any other
    (``snn.Leaky``, say) is called exactly ``num_steps`` times, step 0 first.
    """
    if getattr(type(neuron), "spikeprof_multistep", False):
        return neuron(current, num_steps=num_steps)[0]
    # One split and one cat: the fewest dispatched ops per call (cheaper to profile too).
    return torch.cat([neuron(step)[0] for step in time_steps(current, num_steps)])
