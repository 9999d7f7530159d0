"""Spiking neurons: which modules they are, and their spike counts per time step.

Which modules are neurons, their spike kind (binary {0, 1}, ternary {-1, 0, 1}, count 0..n per
step), their time layout and their update cost come from ``frameworks`` (snnTorch, SpikingJelly,
norse, sinabs, spikeprof's own, by class; ``profile(..., neurons=)`` for anything else). A
neuron's output spikes are the module's output, or the first element when it returns a tuple
(``snn.Leaky(init_hidden=False)`` returns ``(spk, mem)``, norse cells ``(z, state)``). Per call
the profiler records the number of positive and of negative outputs per time step and, for count
neurons, the sum of the values (``events``); density is ``count_nonzero / numel`` = (pos + neg) /
numel, so +1 and -1 never cancel; ``events`` is pos + neg for binary and ternary neurons.

Time steps per call: a call's output holds ``steps`` blocks, time-major (``[T*B, ...]`` or
``[T, B, ...]``, step t the t-th block along dim 0) or batch-major (``[B*T, ...]`` or ``[B, T,
...]``, reordered here so each step is counted as its own); the layout is the neuron's
framework's (``frameworks``) unless ``time_layout=`` says otherwise. spikeprof's and snnTorch's
neurons declare several steps per call with the instance attribute ``steps_per_call = T``.

Membrane updates are a separate term (``neuron`` column), counted per neuron per time step from
the neuron's ``frameworks.NeuronModel``, not from the neuron's own tensor ops (which are skipped,
as they emulate this in dense form): the model's adds and mults, plus the threshold compares of
its kind, plus per non-zero output its reset (``NeuronModel.reset_adds`` / ``reset_mults``).
snnTorch's ``RLeaky``: ``U = beta * U + I + R``, one more add for the recurrent current R.
``all_to_all=True``: R is the child ``recurrent`` nn.Linear / nn.Conv2d of the last spikes, a
synaptic op counted on that child's row (ACs: the spikes are its input; its bias add there as
elementwise). One-to-one (``all_to_all=False``): R = V * spk is charged no multiply (spk is 0/1,
so V * spk is a select, not a product) and no row of its own: only the add into U.
"""

from __future__ import annotations

import warnings

import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import frameworks
from spikeprof.profiler.frameworks import SPIKE_KINDS, THRESHOLD_COSTS, NeuronOverride, NeuronSpec
from spikeprof.profiler.rules import NEURON

__all__ = ["SPIKE_KINDS", "NeuronRecorder", "NeuronSpec", "find_neurons", "spike_kind"]

def spike_kind(module: nn.Module, neurons: NeuronOverride | None = None) -> str | None:
    """``"binary"``, ``"ternary"`` or ``"count"`` for a spiking neuron, None for any other module."""
    spec = frameworks.recognise(module, neurons)
    return None if spec is None else spec.kind


def membrane_update_cost(spec: NeuronSpec) -> tuple[int, int]:
    """(adds, mults) of one neuron's time step, threshold compares included, resets excluded (they
    go per non-zero output); the cost is linear in neurons."""
    t_adds, t_mults = THRESHOLD_COSTS[spec.kind]
    return spec.model.adds + t_adds, spec.model.mults + t_mults


def find_neurons(model: nn.Module, neurons: NeuronOverride | None = None) -> dict[int, NeuronSpec]:
    """Spiking neurons of ``model``: index in ``named_modules()`` order -> its ``NeuronSpec``."""
    found = {}
    for index, (_, module) in enumerate(model.named_modules()):
        spec = frameworks.recognise(module, neurons)
        if spec is not None:
            found[index] = spec
    return found


def batch_major_blocks(module: nn.Module, spk: torch.Tensor, steps: int) -> torch.Tensor | None:
    """A batch-major output, ``[B*T, ...]`` or ``[B, T, ...]``, as time-major blocks ``[T, B*rest]``
    (a copy); None if its shape holds no ``steps`` that way. Both readings fit when dim 0 is a
    multiple of T and dim 1 is T: the merged one when the module declares T (sinabs'
    ``num_timesteps`` / ``batch_size``), else ``[B, T, ...]``."""
    merged = spk.shape[0] % steps == 0
    two = spk.dim() > 1 and spk.shape[1] == steps
    if merged and two and frameworks.declared_steps(module, spk) is None:
        merged = False
    if not (merged or two):
        return None
    rows = spk.shape[0] if merged else spk.shape[0] * steps
    return spk.reshape(rows // steps, steps, -1).transpose(0, 1).contiguous()


class NeuronRecorder:
    """Records what spiking neurons return: spikes per time step and membrane-update costs.

    ``counters`` (``counters.Counters``) receives the counts; ``log`` (``scopes.CallLog``) gives the
    time index; ``table`` the module names (for errors). ``layout``: ``time_layout=`` resolved
    (``frameworks.layout_override``), None for each neuron's own. Kept across profiling sessions.
    """

    def __init__(self, neurons: dict[int, NeuronSpec], modules: list[nn.Module], names: list[str],
                 counters, log, layout: frameworks.Layout | None = None):
        self.names, self.counters, self.log = names, counters, log
        self.kinds = {i: spec.kind for i, spec in neurons.items()}
        self.cost = {i: membrane_update_cost(spec) for i, spec in neurons.items()}
        # None: the steps_per_call protocol, read inline in ``record`` (the common case, no call).
        chosen = {i: layout or spec.layout for i, spec in neurons.items()}
        self.layouts = {i: None if fn is frameworks.steps_per_call else fn for i, fn in chosen.items()}
        self.steps = dict.fromkeys(neurons, 0)  # time steps run, per neuron
        self.warned: set[int] = set()

    def record(self, index: int, module: nn.Module, output) -> None:
        """Neuron ``index`` returned ``output`` (spikes, or a tuple with the spikes first)."""
        spk = output[0] if isinstance(output, (tuple, list)) else output
        if not isinstance(spk, torch.Tensor):
            raise SpikeprofError(
                f"spiking neuron {self.names[index]!r} returned {type(spk).__name__}, expected spikes"
            )
        spk = spk.detach()
        layout = self.layouts[index]
        if layout is None:
            # An instance attribute (the protocol): a plain dict read, cheaper than getattr's miss on
            # snnTorch neurons, which goes through nn.Module.__getattr__ and an exception.
            steps, order = module.__dict__.get("steps_per_call", 1), "time-major"
        else:
            steps, order = layout(module, spk)
        if steps != 1:
            blocks = None
            if type(steps) is int and steps >= 1 and spk.dim() > 0:
                if order == "batch-major":
                    blocks = batch_major_blocks(module, spk, steps)
                elif spk.shape[0] % steps == 0:
                    blocks = spk
            if blocks is None:
                raise SpikeprofError(
                    f"spiking neuron {self.names[index]!r} ran steps={steps!r} in one call ({order}) but "
                    f"returned spikes of shape {tuple(spk.shape)}, which do not hold them: time-major "
                    "needs them along dim 0 ([T, B, ...] or [T*B, ...]), batch-major [B*T, ...] or "
                    "[B, T, ...]"
                )
            spk = blocks
        kind = self.kinds[index]
        t = self.log.next_step(index, steps)
        seen = self.counters.add_spikes(index, t, spk, steps)
        if seen is not None and kind != "count" and index not in self.warned and (
            seen[0] or (seen[1] and kind == "binary")
        ):
            self.warned.add(index)
            warnings.warn(
                f"spiking neuron {self.names[index]!r} is counted as {kind} but emitted "
                f"{'values of several magnitudes' if seen[0] else 'negative values'}: declare it with "
                f"profile(model, neurons={{{type(module).__name__}: 'count'}})"
                + (" (or 'ternary')" if not seen[0] else "") + " to count its events",
                stacklevel=4,
            )
        if kind == "count":
            self.counters.add_events(index, t, spk.reshape(steps, -1).abs().sum(dim=1, dtype=torch.float64))
        self.steps[index] += steps
        adds, mults = self.cost[index]  # per neuron; the cost is linear in neurons
        n = spk.numel()
        self.counters.add_other(index, NEURON, adds * n, mults * n)
