"""Spiking neurons: which modules they are, and their spike counts per time step.

A module is a spiking neuron when its class sets ``spike_kind = "binary" | "ternary"``
(spikeprof's neurons do), or, without that attribute, when it is an
``snntorch.SpikingNeuron`` (then binary). Its output spikes are the module's output, or the
first element when it returns a tuple (``snn.Leaky(init_hidden=False)`` returns
``(spk, mem)``). Per call the profiler records, on device, the number of +1 (``> 0``) and of
-1 (``< 0``) outputs and, on the host, the number of outputs; density is
``count_nonzero / numel`` = (pos + neg) / numel, so +1 and -1 never cancel.

Membrane updates are a separate term (``neuron`` column), counted per neuron per time step,
not from the neuron's own tensor ops (which are skipped, as they emulate this in dense form):

* leak ``beta * U``: 1 multiply; integrate ``+ I``: 1 add;
* threshold test: 1 compare (an add) per threshold: binary 1, ternary 2;
* reset by subtraction: 1 add per emitted spike (+1 or -1), none when the neuron is silent.
"""

from __future__ import annotations

import snntorch
from torch import nn

from spikeprof.errors import SpikeprofError

SPIKE_KINDS = ("binary", "ternary")
THRESHOLDS = {"binary": 1, "ternary": 2}
LEAK_MULTS = 1
INTEGRATE_ADDS = 1
RESET_ADDS_PER_SPIKE = 1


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


def membrane_update_cost(kind: str, neurons: int) -> tuple[int, int]:
    """(adds, mults) of one time step of ``neurons`` neurons, resets excluded (they go per spike)."""
    return neurons * (INTEGRATE_ADDS + THRESHOLDS[kind]), neurons * LEAK_MULTS


def find_neurons(model: nn.Module) -> dict[int, str]:
    """Spiking neurons of ``model``: index in ``named_modules()`` order -> spike kind."""
    found = {}
    for index, (_, module) in enumerate(model.named_modules()):
        kind = spike_kind(module)
        if kind is not None:
            found[index] = kind
    return found
