"""Spiking neurons: which modules they are, and their spike counts per time step.

A module is a spiking neuron when its class sets ``spike_kind = "binary" | "ternary"``
(spikeprof's neurons do), or, without that attribute, when it is an
``snntorch.SpikingNeuron`` (then binary). Its output spikes are the module's output, or the
first element when it returns a tuple (``snn.Leaky(init_hidden=False)`` returns
``(spk, mem)``). Per call the profiler records, on device, the number of +1 (``> 0``) and of
-1 (``< 0``) outputs and, on the host, the number of outputs; density is
``count_nonzero / numel`` = (pos + neg) / numel, so +1 and -1 never cancel.

Time steps per call: a neuron with the instance attribute ``steps_per_call = T`` (absent: 1)
takes a time-batched current ``[T*B, ...]`` and returns spikes ``[T*B, ...]`` (step t in rows
``t*B .. (t+1)*B-1``) in one call; the profiler reads the attribute at every call and counts
each of the T blocks as its own time step (see ``scopes``).

Membrane updates are a separate term (``neuron`` column), counted per neuron per time step,
not from the neuron's own tensor ops (which are skipped, as they emulate this in dense form).
Per neuron and time step, by neuron class (first match in ``MEMBRANE_COSTS``, by
``isinstance``; any other neuron, spikeprof's and ``snn.Leaky`` included, costs as Leaky):

===============  =====  ======  ===========================================================
class            adds   mults   update
===============  =====  ======  ===========================================================
Leaky (default)    1      1     ``U = beta * U + I``
snn.Synaptic       2      2     ``S = alpha * S + I``, ``U = beta * U + S``
snn.RLeaky         2      1     ``U = beta * U + I + R``: one more add for the recurrent
                                current R. ``all_to_all=True``: R is the child
                                ``recurrent`` nn.Linear / nn.Conv2d of the last spikes, a
                                synaptic op counted on that child's row (ACs: the spikes
                                are its input; its bias add there as elementwise).
                                One-to-one (``all_to_all=False``): R = V * spk is charged
                                no multiply (spk is 0/1, so V * spk is a select, not a
                                product) and no row of its own: only the add into U.
===============  =====  ======  ===========================================================

plus per neuron and time step 1 compare (an add) per threshold: binary 1, ternary 2; and
per emitted spike (+1 or -1) 1 add for the reset by subtraction, none when silent.
"""

from __future__ import annotations

from typing import NamedTuple

import snntorch
import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.profiler.rules import NEURON

SPIKE_KINDS = ("binary", "ternary")
THRESHOLDS = {"binary": 1, "ternary": 2}
RESET_ADDS_PER_SPIKE = 1


class MembraneCost(NamedTuple):
    """(adds, mults) of one membrane update per neuron and time step, thresholds and resets excluded."""

    adds: int
    mults: int


LEAKY_COST = MembraneCost(1, 1)  # leak beta * U: 1 multiply; integrate + I: 1 add
MEMBRANE_COSTS: tuple[tuple[type, MembraneCost], ...] = (
    (snntorch.Synaptic, MembraneCost(2, 2)),
    (snntorch.RLeaky, MembraneCost(2, 1)),
)


def spike_kind(module: nn.Module) -> str | None:
    """``"binary"`` or ``"ternary"`` for a spiking neuron, None for any other module."""
    kind = getattr(type(module), "spike_kind", None)
    if kind is None:
        return "binary" if isinstance(module, snntorch.SpikingNeuron) else None
    if kind not in SPIKE_KINDS:
        raise SpikeprofError(
            f"{type(module).__name__}.spike_kind is {kind!r}; valid choices: {', '.join(SPIKE_KINDS)}"
        )
    return kind


def membrane_cost(module: nn.Module) -> MembraneCost:
    """Membrane-update cost of ``module``'s class per neuron and time step (thresholds excluded)."""
    for cls, cost in MEMBRANE_COSTS:
        if isinstance(module, cls):
            return cost
    return LEAKY_COST


def membrane_update_cost(kind: str, cost: MembraneCost = LEAKY_COST) -> tuple[int, int]:
    """(adds, mults) of one neuron's time step, threshold compares included, resets excluded (they
    go per spike); the cost is linear in neurons."""
    return cost.adds + THRESHOLDS[kind], cost.mults


def find_neurons(model: nn.Module) -> dict[int, str]:
    """Spiking neurons of ``model``: index in ``named_modules()`` order -> spike kind."""
    found = {}
    for index, (_, module) in enumerate(model.named_modules()):
        kind = spike_kind(module)
        if kind is not None:
            found[index] = kind
    return found


class NeuronRecorder:
    """Records what spiking neurons return: spikes per time step and membrane-update costs.

    ``counters`` (``counters.Counters``) receives the counts; ``log`` (``scopes.CallLog``) gives the
    time index; ``table`` the module names (for errors). Kept across profiling sessions.
    """

    def __init__(self, neurons: dict[int, str], modules: list[nn.Module], names: list[str], counters, log):
        self.names, self.counters, self.log = names, counters, log
        self.cost = {
            i: membrane_update_cost(kind, membrane_cost(modules[i])) for i, kind in neurons.items()
        }
        self.steps = dict.fromkeys(neurons, 0)  # time steps run, per neuron

    def record(self, index: int, module: nn.Module, output) -> None:
        """Neuron ``index`` returned ``output`` (spikes, or a tuple with the spikes first)."""
        spk = output[0] if isinstance(output, (tuple, list)) else output
        if not isinstance(spk, torch.Tensor):
            raise SpikeprofError(
                f"spiking neuron {self.names[index]!r} returned {type(spk).__name__}, expected spikes"
            )
        spk = spk.detach()
        # An instance attribute (the protocol): a plain dict read, cheaper than getattr's miss on
        # snnTorch neurons, which goes through nn.Module.__getattr__ and an exception.
        steps = module.__dict__.get("steps_per_call", 1)
        if steps != 1 and (
            type(steps) is not int or steps < 1 or spk.dim() == 0 or spk.shape[0] % steps
        ):
            raise SpikeprofError(
                f"spiking neuron {self.names[index]!r} has steps_per_call={steps!r} but returned spikes "
                f"of shape {tuple(spk.shape)}; the first dimension must hold the steps"
            )
        # Counted in bulk at the next fold.
        self.counters.add_spikes(index, self.log.next_step(index, steps), spk, steps)
        self.steps[index] += steps
        adds, mults = self.cost[index]  # per neuron; the cost is linear in neurons
        n = spk.numel()
        self.counters.add_other(index, NEURON, adds * n, mults * n)
