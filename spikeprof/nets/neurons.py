"""Spiking neurons: binary LIF (an snnTorch ``snn.Leaky``), a ternary LIF, and state reset.

Conventions shared by both neurons (snnTorch's, with its default ``reset_delay=True``):

* ``spk, mem = neuron(current)`` advances ``neuron.steps_per_call`` time steps (default 1). The
  membrane ``mem`` (unitless, same shape as one step's current) is kept in the non-persistent
  buffer ``mem``; an empty ``mem`` means "fresh" and is replaced by zeros of the input's shape.
* Multi-step protocol (neutral, read by ``step_over_time`` and by profilers): a neuron with the
  instance attribute ``steps_per_call: int = T`` (absent means 1) takes a time-batched current
  ``[T*B, ...]`` and returns spikes ``[T*B, ...]`` in one call, step t in rows
  ``t*B .. (t+1)*B-1``, run in time order; ``mem`` is then the last step's membrane.
* Leak: ``beta = exp(-dt / tau_m)`` with ``dt = 1`` step and the paper's ``tau_m = 2`` gives
  ``beta = 0.6065``. (The authors' code hard-codes ``beta = 0.6``, this value rounded; pass
  ``beta=0.6`` to reproduce it exactly.)
* Subtractive reset by the threshold of the side that fired, applied at the next step and
  detached from the graph, exactly as snnTorch does::

      mem[t] = beta * mem[t-1] + I[t] - reset[t-1],   reset = V_th+ (after +1) or V_th- (after -1)

* Surrogate gradient: arctangent, ``dS/dm = (alpha/2) / (1 + (pi/2 * alpha * (m - V_th))^2)``
  with ``alpha = 2`` (snnTorch's ``surrogate.atan`` default).
* Two paths, same spikes and membranes bit for bit, gradients equal to float rounding: the
  fused kernels of ``spikeprof.nets.lif_kernels`` (one autograd Function per call, all its T
  steps; the default, see ``lif_kernels._FUSED`` for the measurements) and the per-step
  reference path (a few graph nodes per step). A neuron's ``fused`` (None: follow
  ``lif_kernels.set_fused`` / ``fused_kernels``) picks one.

Every spiking-neuron class here sets ``spike_kind`` (``"binary"`` or ``"ternary"``) so the
profiler can tell spike alphabets apart. Both derive from ``LeakyNeuron`` (state, reset,
multi-step dispatch, explicit membrane); ``BinaryLeaky`` is also an ``snn.Leaky``.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterator

import snntorch as snn
import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.nets import lif_kernels
from spikeprof.nets.lif_kernels import (  # noqa: F401  (the switch, re-exported)
    BinaryLIFSteps,
    TernaryLIFSteps,
    atan_backward,
    fused_kernels,
    set_fused,
)

TAU_M = 2.0
"""Membrane time constant from the paper's Appendix C table, in time steps."""

DEFAULT_BETA = math.exp(-1.0 / TAU_M)
"""Leak factor per time step derived from ``TAU_M`` (0.6065)."""

ATAN_ALPHA = 2.0
"""Slope parameter of the arctangent surrogate (snnTorch's default)."""


def atan_surrogate_grad(shifted_mem: torch.Tensor, alpha: float = ATAN_ALPHA) -> torch.Tensor:
    """Derivative of the arctangent surrogate ``(1/pi) atan(pi/2 * alpha * x) + 1/2`` at ``x``."""
    return (alpha / 2) / (1 + (math.pi / 2 * alpha * shifted_mem) ** 2)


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
        return atan_backward(grad_spk, mem, ctx.threshold, ctx.alpha), None, None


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


def _check_steps(steps_per_call: int) -> int:
    try:
        steps = operator.index(steps_per_call)
    except TypeError:
        steps = 0
    if isinstance(steps_per_call, bool) or steps < 1:
        raise SpikeprofError(f"steps_per_call must be a positive int, got {steps_per_call!r}")
    return steps


class LeakyNeuron(nn.Module):
    """Base of spikeprof's LIF neurons: membrane state, reset, multi-step calls, explicit membrane.

    A subclass sets ``spike_kind`` and implements ``_integrate(input_) -> new membrane`` (from
    ``self.mem`` and the detached last spikes ``self._last_spk``), ``_fire(mem) -> spikes`` (with
    the surrogate gradient) and ``_spikes_of(mem)`` (the spikes a given membrane emits, for the
    reset after an explicit ``mem``): the per-step reference path; and ``_fused(input_, mem0,
    spk0, steps) -> (spikes, last membrane)``, all T steps in one kernel call. It has no
    ``__init__``: a subclass calls its own base's and then ``_init_state(steps_per_call, fused)``.
    """

    spike_kind: str
    steps_per_call: int
    fused: bool | None

    def _init_state(self, steps_per_call: int, fused: bool | None = None) -> None:
        if "mem" not in self._buffers:  # ``_set_state`` writes the buffer directly
            raise TypeError(f"{type(self).__name__} must register the buffer 'mem' before _init_state")
        self.steps_per_call = _check_steps(steps_per_call)
        self.fused = None if fused is None else bool(fused)
        self._last_spk: torch.Tensor | None = None

    def _set_state(self, mem: torch.Tensor, last_spk: torch.Tensor | None) -> None:
        # nn.Module.__setattr__ re-registers a buffer on every assignment (type checks, hooks), twice
        # per neuron call and per reset: a large share of a small fused call.
        self._buffers["mem"] = mem
        self.__dict__["_last_spk"] = last_spk

    def reset_mem(self) -> torch.Tensor:
        """Forget all state; the next call starts from a zero membrane."""
        empty = _no_state(self._buffers["mem"].device)
        self._set_state(empty, None)
        return empty

    def forward(self, input_: torch.Tensor, mem: torch.Tensor | None = None):  # type: ignore[override]
        """``steps_per_call`` time steps: returns ``(spk, mem)``, ``spk`` shaped like ``input_`` and
        ``mem`` the last step's membrane (one step: also shaped like ``input_``).

        With ``steps_per_call = T``, ``input_`` is a time-batched current ``[T*B, ...]`` (see
        ``step_over_time``): the T steps run in order. An explicit ``mem`` replaces the state
        first, its reset recomputed from it as snnTorch does.
        """
        if mem is not None:
            self._set_state(mem, self._spikes_of(mem))
        steps = self.steps_per_call
        fused = self.fused if self.fused is not None else lif_kernels.fused_enabled()
        if fused and input_.dim():  # a 0-d current (one neuron, one step) takes the per-step path
            return self._fused_steps(input_, steps)
        return self._step(input_) if steps == 1 else run_steps(self._step, input_, steps)

    def _fused_steps(self, input_: torch.Tensor, steps: int):
        size, rest = divmod(input_.shape[0], steps)
        if rest:
            raise ValueError(f"first dimension {input_.shape[0]} is not a multiple of num_steps {steps}")
        block = (size, *input_.shape[1:])
        if self._last_spk is None or self.mem.shape != block:  # fresh, as in ``_step``
            mem0 = spk0 = None
        else:
            mem0, spk0 = self.mem, self._last_spk.detach()
        spk, mem = self._fused(input_, mem0, spk0, steps)
        self._set_state(mem, spk[-size:])
        return spk, mem

    def _fused(self, input_, mem0, spk0, steps: int) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def _step(self, input_: torch.Tensor):
        if self.mem.shape != input_.shape or self._last_spk is None:
            new_mem = input_  # beta * 0 + I - 0, bit for bit
        else:
            new_mem = self._integrate(input_)
        spk = self._fire(new_mem)
        self._set_state(new_mem, spk)
        return spk, new_mem

    def _integrate(self, input_: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _fire(self, mem: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _spikes_of(self, mem: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError


class BinaryLeaky(LeakyNeuron, snn.Leaky):
    """Binary LIF: an ``snn.Leaky`` (subtractive reset, arctangent surrogate) with a lean forward.

    Same parameters, buffers and arithmetic as ``snn.Leaky(beta, threshold, reset_mechanism=
    "subtract")`` with snnTorch's default ``reset_delay=True`` (tests check spikes and membrane
    against the stock class). The forward differs only in bookkeeping: the reset of step t is
    the (detached) spike of step t-1 instead of a second threshold comparison, and the
    surrogate saves the membrane instead of a shifted copy. Spikes are in {0, 1}.

    ``inplace=True`` (like ``nn.ReLU(inplace=True)``) builds the membrane in the input
    current's storage: for large temporaries such as an attention map that nothing else reads.
    ``steps_per_call``: time steps per call; ``fused``: which path a multi-step call takes (see
    the module docstring).
    """

    spike_kind = "binary"

    def __init__(
        self,
        beta: float = DEFAULT_BETA,
        threshold: float = 1.0,
        alpha: float = ATAN_ALPHA,
        inplace: bool = False,
        steps_per_call: int = 1,
        fused: bool | None = None,
    ):
        super().__init__(beta=beta, threshold=threshold, reset_mechanism="subtract")  # snn.Leaky's
        self._init_state(steps_per_call, fused)
        self.alpha = float(alpha)
        self.inplace = bool(inplace)
        # Plain floats for the hot path; the snnTorch buffers stay for compatibility.
        self._beta = float(min(max(beta, 0.0), 1.0))
        self._threshold = float(threshold)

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

    def _integrate(self, input_: torch.Tensor) -> torch.Tensor:
        # One fused multiply-add (may round differently from snnTorch's two ops by 1 ulp).
        if self.inplace:
            new_mem = input_.add_(self.mem, alpha=self._beta)
        else:
            new_mem = torch.add(input_, self.mem, alpha=self._beta)
        return new_mem.sub_(self._last_spk.detach(), alpha=self._threshold)

    def _fire(self, mem: torch.Tensor) -> torch.Tensor:
        return BinaryAtanSpike.apply(mem, self._threshold, self.alpha)

    def _spikes_of(self, mem: torch.Tensor) -> torch.Tensor:
        return (mem > self._threshold).to(mem.dtype)

    def _fused(self, input_, mem0, spk0, steps):
        spk, mem = BinaryLIFSteps.apply(
            input_, mem0, spk0, steps, self._beta, self._threshold, self.alpha, self.inplace
        )
        # In place, the Function returns the whole trace (the input's storage): keep the last step.
        return spk, mem[-(input_.shape[0] // steps) :] if self.inplace and steps > 1 else mem


class TernaryLeaky(LeakyNeuron):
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

    def __init__(
        self,
        beta: float = DEFAULT_BETA,
        threshold_pos: float = 1.0,
        threshold_neg: float = -4.0,
        alpha: float = ATAN_ALPHA,
        steps_per_call: int = 1,
        fused: bool | None = None,
    ):
        super().__init__()
        if not threshold_neg < 0 < threshold_pos:
            raise ValueError(f"need threshold_neg < 0 < threshold_pos, got {threshold_neg}, {threshold_pos}")
        self.beta = float(beta)
        self.threshold_pos = float(threshold_pos)
        self.threshold_neg = float(threshold_neg)
        self.alpha = float(alpha)
        self.register_buffer("mem", torch.zeros(0), persistent=False)
        self._init_state(steps_per_call, fused)

    def extra_repr(self) -> str:
        return f"beta={self.beta:.4f}, threshold_pos={self.threshold_pos}, threshold_neg={self.threshold_neg}"

    def _integrate(self, input_: torch.Tensor) -> torch.Tensor:
        last = self._last_spk.detach()
        # reset = th_pos where the last spike was +1, th_neg where it was -1 (both as values).
        reset = torch.where(last > 0, self.threshold_pos, torch.where(last < 0, self.threshold_neg, 0.0))
        return input_ + self.beta * self.mem - reset

    def _fire(self, mem: torch.Tensor) -> torch.Tensor:
        return TernaryAtanSpike.apply(mem, self.threshold_pos, self.threshold_neg, self.alpha)

    def _spikes_of(self, mem: torch.Tensor) -> torch.Tensor:
        return (mem >= self.threshold_pos).to(mem.dtype) - (mem <= self.threshold_neg).to(mem.dtype)

    def _fused(self, input_, mem0, spk0, steps):
        return TernaryLIFSteps.apply(
            input_, mem0, spk0, steps, self.beta, self.threshold_pos, self.threshold_neg, self.alpha
        )


def spiking_neurons(model: nn.Module) -> Iterator[nn.Module]:
    """Every spiking neuron inside ``model`` (snnTorch neurons and ours), at any depth."""
    for module in model.modules():
        if isinstance(module, (snn.SpikingNeuron, LeakyNeuron)) or hasattr(module, "spike_kind"):
            yield module


def reset_neurons(model: nn.Module) -> int:
    """Reset the state of every spiking neuron in ``model`` (nested ones too); return how many.

    Walks ``model.modules()`` instead of ``snntorch.utils.reset``, which looks only at
    top-level children and resets every ``Leaky`` in the process, other models included.
    """
    count = 0
    for neuron in spiking_neurons(model):
        if isinstance(neuron, LeakyNeuron):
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
    """Run a neuron over a time-batched current ``[T*B, ...]``; return spikes ``[T*B, ...]``.

    The first dimension holds the T steps in time order, each a block of B samples. A neuron with
    ``steps_per_call == T`` runs them in one call; one with ``steps_per_call`` 1 or absent
    (``snn.Leaky``, say) is called exactly T times, step 0 first; anything else is an error.
    """
    steps = getattr(neuron, "steps_per_call", 1)
    if steps == num_steps:
        return _spikes(neuron(current))
    if steps != 1:
        raise SpikeprofError(
            f"{type(neuron).__name__} runs steps_per_call={steps} steps per call, not 1 or {num_steps}"
        )
    # One split and one cat: the fewest dispatched ops per call (cheaper to profile too).
    return torch.cat([_spikes(neuron(step)) for step in time_steps(current, num_steps)])


def _spikes(output) -> torch.Tensor:
    """The spikes of a neuron's output: itself, or the first element of ``(spk, mem, ...)``."""
    return output[0] if isinstance(output, (tuple, list)) else output
