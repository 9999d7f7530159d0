"""Which modules are spiking neurons in each framework, what they emit, how they lay out time, and
what one update costs: recognised by class, with no framework imported.

A class is matched on its hierarchy's names and modules (``type(m).__mro__``: the defining
package and the class name), so snnTorch, SpikingJelly, norse and sinabs stay optional and a
stand-in class named and placed like theirs is recognised the same way. First match wins:

===============  ==================================================  ==========  =====================
framework        neurons (class, or any subclass)                    spike kind  time per call
===============  ==================================================  ==========  =====================
spikeprof        a class attribute ``spike_kind``                    its value   ``steps_per_call``
snnTorch         ``snntorch.SpikingNeuron``                          binary      ``steps_per_call``
SpikingJelly     ``BaseNode`` / ``SimpleBaseNode``                   binary      ``step_mode == "m"``:
                 (``Ternary*Node``: ternary)                                     ``[T, B, ...]``
norse            ``SNNCell`` (one step), ``SNN`` (a sequence), their binary      ``SNN``: ``[T, B, ...]``
                 ``*Recurrent`` forms (their input and recurrent
                 weights are counted as synapses inside the cell);
                 the leaky integrators ``LI*`` emit voltages: none
sinabs           ``StatefulLayer`` with a ``spike_fn``               binary /    ``*Squeeze``:
                 (``SingleSpike``: binary; ``MultiSpike``,           count       ``[B*T, ...]``; else
                 ``MaxSpike`` and others: count, 0..n per step)                  ``[B, T, ...]``
===============  ==================================================  ==========  =====================

``profile(model, neurons={cls: kind})`` adds (or overrides) classes by ``isinstance``; a value
may also be a ``NeuronSpec`` to state the update cost and time layout.

Time layouts. A call's output holds ``steps`` time steps, either **time-major** (step t is the
t-th block along dim 0: ``[T, B, ...]`` or ``[T*B, ...]``) or **batch-major** (``[B, T, ...]``
or ``[B*T, ...]``, sinabs' order: sample b's steps are contiguous). ``time_layout=`` overrides
every neuron's: ``"time-major"`` / ``"batch-major"`` (steps: the module's declaration,
``steps_per_call`` or sinabs' ``num_timesteps`` / ``batch_size``, else dim 0 / dim 1 of the
output), or a callable ``fn(module, spikes) -> (steps, "time-major" | "batch-major")``.

Update costs (``NeuronModel``), per neuron and time step, each counted from its framework's own
update equation as written there (a constant product such as ``dt * tau_inv`` is folded; a
multiply by 1 or a select is free); thresholds and resets are separate terms:

==================  =====  =====  ==================================================================
model               adds   mults  update
==================  =====  =====  ==================================================================
IF                    1      0    ``V = V + X`` (SpikingJelly IFNode, norse IAF, sinabs IAF)
LIF (snnTorch)        1      1    ``U = beta * U + I`` (snnTorch Leaky; spikeprof's; sinabs LIF)
LIF (SpikingJelly)    3      1    ``H = V + (X - (V - V_reset)) / tau``; 2 adds when ``v_reset`` is
                                  0 or None (``decay_input=False``: ``V - (V - V_reset)/tau + X``)
LIF (norse)           5      2    ``I = I + X``; ``V = V + dt/tau_m ((V_leak - V) + I)``;
                                  ``I = I - dt/tau_s I`` (current-based: two state variables)
CuBa LIF              2      2    ``S = alpha S + I``, ``U = beta U + S`` (snnTorch Synaptic,
                                  SpikingJelly CUBALIFNode, sinabs LIF with ``tau_syn``)
RLeaky                2      1    ``U = beta U + I + R`` (snnTorch; R: see ``spikes``)
adaptive LIF          4      2    LIF plus ``b = rho b + (1 - rho) S``, threshold ``V_th + b``
                                  (norse LSNN / LIFAdEx, sinabs ALIF, SpikingJelly Izhikevich:
                                  a lower bound for the exponential / quadratic terms)
==================  =====  =====  ==================================================================

Thresholds per neuron and time step: binary 1 compare, ternary 2, count 1 compare and 1
multiply (sinabs' ``trunc(V / theta)``). Resets per non-zero output: a subtraction (snnTorch
``"subtract"``, SpikingJelly ``v_reset=None``, spikeprof's neurons) 1 add; subtracting ``n *
theta`` (sinabs ``MembraneSubtract`` of a count) 1 add and 1 multiply; a hard reset to a value
(norse, SpikingJelly's default, sinabs ``MembraneReset``, snnTorch ``"zero"``) is a select: 0.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import torch
from torch import nn

from spikeprof.errors import SpikeprofError

SPIKE_KINDS = ("binary", "ternary", "count")
TIME_LAYOUTS = ("time-major", "batch-major")
#: Threshold cost per neuron and time step, (adds, mults).
THRESHOLD_COSTS = {"binary": (1, 0), "ternary": (2, 0), "count": (1, 1)}

Layout = Callable[[nn.Module, torch.Tensor], tuple[int, str]]


@dataclass(frozen=True)
class NeuronModel:
    """One neuron's membrane update per time step, (adds, mults), thresholds excluded, and its reset
    per non-zero output (``reset_adds``, ``reset_mults``)."""

    name: str
    adds: int
    mults: int
    reset_adds: int = 1
    reset_mults: int = 0
    equation: str = ""


IF = NeuronModel("IF", 1, 0, equation="V = V + X")
LEAKY = NeuronModel("LIF", 1, 1, equation="U = beta * U + I")
SJ_LIF = NeuronModel("LIF (SpikingJelly)", 3, 1, equation="H = V + (X - (V - V_reset)) / tau")
NORSE_LIF = NeuronModel("LIF (norse, current-based)", 5, 2,
                        equation="I = I + X; V = V + dt/tau_m ((V_leak - V) + I); I = I - dt/tau_s I")
NORSE_LIF_BOX = NeuronModel("LIF box (norse)", 3, 1, equation="V = V + dt/tau_m ((V_leak - V) + X)")
CUBA = NeuronModel("CuBa LIF", 2, 2, equation="S = alpha * S + I; U = beta * U + S")
RLEAKY = NeuronModel("RLeaky", 2, 1, equation="U = beta * U + I + R")
ADAPTIVE = NeuronModel("adaptive LIF", 4, 2, equation="U = beta U + I; b = rho b + (1 - rho) S; V_th + b")


@dataclass(frozen=True)
class NeuronSpec:
    """What the profiler needs to know of one neuron module: its spike kind, update model, framework
    and time layout (None: one time step per call unless ``steps_per_call`` says otherwise)."""

    kind: str
    model: NeuronModel = LEAKY
    framework: str = "user"
    layout: Layout | None = None

    def __post_init__(self):
        if self.kind not in SPIKE_KINDS:
            raise SpikeprofError(f"spike kind {self.kind!r}; valid choices: {', '.join(SPIKE_KINDS)}")


NeuronOverride = Mapping[type, str | NeuronSpec]


def _lineage(module: nn.Module) -> list[tuple[str, str]]:
    return [(cls.__module__.split(".")[0], cls.__name__) for cls in type(module).__mro__]


def _has(lineage, package: str, *names: str) -> bool:
    return any(pkg == package and name in names for pkg, name in lineage)


def declared_steps(module: nn.Module, spikes: torch.Tensor) -> int | None:
    """T a module states for its merged ``[T*B, ...]`` / ``[B*T, ...]`` calls, or None."""
    steps = module.__dict__.get("steps_per_call")
    if steps is not None:
        return steps
    num_timesteps = getattr(module, "num_timesteps", None)
    if isinstance(num_timesteps, int) and num_timesteps > 0:
        return num_timesteps
    batch_size = getattr(module, "batch_size", None)
    if isinstance(batch_size, int) and batch_size > 0 and spikes.dim() and spikes.shape[0] % batch_size == 0:
        return spikes.shape[0] // batch_size
    return None


def steps_per_call(module: nn.Module, spikes: torch.Tensor) -> tuple[int, str]:
    """The spikeprof / snnTorch protocol: ``steps_per_call`` (absent: 1), time-major."""
    return module.__dict__.get("steps_per_call", 1), "time-major"


def time_major(module: nn.Module, spikes: torch.Tensor) -> tuple[int, str]:
    """``[T, B, ...]`` (T = dim 0), or ``[T*B, ...]`` with T declared by the module."""
    declared = declared_steps(module, spikes)
    return (declared if declared is not None else (spikes.shape[0] if spikes.dim() else 1)), "time-major"


def batch_major(module: nn.Module, spikes: torch.Tensor) -> tuple[int, str]:
    """``[B*T, ...]`` with T declared by the module (sinabs' squeeze layers), or ``[B, T, ...]``
    (T = dim 1)."""
    declared = declared_steps(module, spikes)
    if declared is not None:
        return declared, "batch-major"
    return (spikes.shape[1] if spikes.dim() > 1 else 1), "batch-major"


def _spikingjelly_layout(module: nn.Module, spikes: torch.Tensor) -> tuple[int, str]:
    if getattr(module, "step_mode", "s") == "m":
        return (spikes.shape[0] if spikes.dim() else 1), "time-major"
    return 1, "time-major"


def _spikingjelly(lineage, module) -> NeuronSpec | None:
    if not _has(lineage, "spikingjelly", "BaseNode", "SimpleBaseNode"):
        return None
    kind = "ternary" if type(module).__name__.startswith("Ternary") else "binary"
    v_reset = getattr(module, "v_reset", 0.0)
    hard = v_reset is not None
    names = {name for _, name in lineage}
    if names & {"IFNode", "SimpleIFNode", "TernaryIFNode", "HalfThresholdIFNode"}:
        model = IF
    elif "CUBALIFNode" in names:
        model = CUBA
    elif names & {"AdaptBaseNode", "IzhikevichNode"}:
        model = ADAPTIVE
    else:  # LIFNode and its variants, ParametricLIFNode, QIF / EIF (a lower bound)
        zero_reset = v_reset is None or v_reset == 0
        model = replace(SJ_LIF, adds=2 if zero_reset else 3)
    model = replace(model, reset_adds=0 if hard else 1)
    return NeuronSpec(kind, model, "spikingjelly", _spikingjelly_layout)


def _norse_sequence(module: nn.Module, spikes: torch.Tensor) -> tuple[int, str]:
    return (spikes.shape[0] if spikes.dim() else 1), "time-major"


def _norse(lineage, module) -> NeuronSpec | None:
    cell = _has(lineage, "norse", "SNNCell", "SNNRecurrentCell")
    sequence = _has(lineage, "norse", "SNN", "SNNRecurrent")
    if not (cell or sequence):
        return None
    name = type(module).__name__
    if name.startswith("LI") and not name.startswith("LIF"):
        return None  # leaky integrators (LI, LICell, LIBoxCell): their output is a voltage
    if name.startswith("IAF"):
        model = IF
    elif name.startswith(("LSNN", "LIFAdEx", "LIFEx", "Izhikevich")):
        model = ADAPTIVE
    elif name.startswith("LIFBox"):
        model = NORSE_LIF_BOX
    else:
        model = NORSE_LIF
    return NeuronSpec("binary", replace(model, reset_adds=0), "norse",
                      _norse_sequence if sequence and not cell else None)


def _sinabs(lineage, module) -> NeuronSpec | None:
    if not _has(lineage, "sinabs", "StatefulLayer"):
        return None
    spike_fn = getattr(module, "spike_fn", None)
    if spike_fn is None:
        return None  # ExpLeak and other layers that do not spike
    fn_name = getattr(spike_fn, "__name__", type(spike_fn).__name__)
    kind = "binary" if fn_name == "SingleSpike" else "count"
    names = {name for _, name in lineage}
    if "ALIF" in names:
        model = ADAPTIVE
    elif "IAF" in names:
        model = IF
    elif getattr(module, "tau_syn", None) is not None:
        model = CUBA
    else:
        model = LEAKY
    reset = type(getattr(module, "reset_fn", None)).__name__
    if reset == "MembraneReset":
        model = replace(model, reset_adds=0, reset_mults=0)
    elif kind == "count":
        model = replace(model, reset_adds=1, reset_mults=1)
    return NeuronSpec(kind, model, "sinabs", batch_major)


def _snntorch(lineage, module) -> NeuronSpec | None:
    if not _has(lineage, "snntorch", "SpikingNeuron"):
        return None
    names = {name for _, name in lineage}
    if "Synaptic" in names:
        model = CUBA
    elif "RLeaky" in names:
        model = RLEAKY
    else:
        model = LEAKY
    reset = getattr(module, "_reset_mechanism", None) or getattr(module, "reset_mechanism", "subtract")
    if reset in ("zero", "none"):
        model = replace(model, reset_adds=0)
    return NeuronSpec("binary", model, "snntorch", steps_per_call)


_FRAMEWORKS = (_snntorch, _spikingjelly, _norse, _sinabs)


def recognise(module: nn.Module, overrides: NeuronOverride | None = None) -> NeuronSpec | None:
    """The ``NeuronSpec`` of ``module`` if it is a spiking neuron, else None (see the module docstring)."""
    for cls, value in (overrides or {}).items():
        if isinstance(module, cls):
            if isinstance(value, NeuronSpec):
                return value
            return NeuronSpec(value, LEAKY, "user", steps_per_call)
    kind = getattr(type(module), "spike_kind", None)
    if kind is not None:
        if kind not in SPIKE_KINDS:
            raise SpikeprofError(
                f"{type(module).__name__}.spike_kind is {kind!r}; valid choices: {', '.join(SPIKE_KINDS)}"
            )
        return NeuronSpec(kind, LEAKY, "spikeprof", steps_per_call)
    lineage = _lineage(module)
    for framework in _FRAMEWORKS:
        spec = framework(lineage, module)
        if spec is not None:
            return spec
    return None


def check_overrides(neurons: object) -> dict[type, str | NeuronSpec]:
    """``neurons=`` as given to ``profile``: {class: kind or NeuronSpec}; SpikeprofError otherwise."""
    if neurons is None:
        return {}
    if not isinstance(neurons, Mapping):
        raise SpikeprofError(f"neurons must be a dict {{class: kind}}, got {type(neurons).__name__}")
    for cls, value in neurons.items():
        if not (isinstance(cls, type) and issubclass(cls, nn.Module)):
            raise SpikeprofError(f"neurons: keys must be nn.Module classes, got {cls!r}")
        if not isinstance(value, NeuronSpec) and value not in SPIKE_KINDS:
            raise SpikeprofError(
                f"neurons[{cls.__name__}] is {value!r}; valid choices: "
                f"{', '.join(SPIKE_KINDS)} or a NeuronSpec"
            )
    return dict(neurons)


def layout_override(time_layout: object) -> Layout | None:
    """``time_layout=`` as given to ``profile``: None, a name of ``TIME_LAYOUTS`` or a callable."""
    if time_layout is None:
        return None
    if callable(time_layout):
        return time_layout
    if time_layout == "time-major":
        return time_major
    if time_layout == "batch-major":
        return batch_major
    raise SpikeprofError(
        f"time_layout is {time_layout!r}; valid choices: {', '.join(TIME_LAYOUTS)} or a callable"
    )


def reset_state(module: nn.Module) -> bool:
    """Reset ``module``'s own neuron state as its framework does (SpikingJelly ``MemoryModule.reset``,
    sinabs ``StatefulLayer.reset_states``, snnTorch / spikeprof ``reset_mem`` of a neuron that keeps
    its state); True if it had state to reset. norse modules keep none (state is passed in and out)."""
    lineage = _lineage(module)
    if _has(lineage, "spikingjelly", "MemoryModule"):
        module.reset()
        return True
    if _has(lineage, "sinabs", "StatefulLayer"):
        module.reset_states()
        return True
    if recognise(module) is not None and callable(getattr(module, "reset_mem", None)):
        if getattr(module, "init_hidden", True):
            module.reset_mem()
            return True
    return False


def multi_step(module: nn.Module, spec: NeuronSpec) -> str | None:
    """The input layout a neuron that runs a whole sequence per call takes, None for a single-step
    one: ``"time-major"`` (SpikingJelly ``step_mode="m"``, norse ``SNN``, ``steps_per_call``),
    ``"batch-major"`` (sinabs ``[B, T, ...]``) or ``"merged"`` (sinabs' squeeze layers ``[B*T, ...]``)."""
    if spec.framework == "sinabs":
        return "merged" if _has(_lineage(module), "sinabs", "SqueezeMixin") else "batch-major"
    if spec.framework == "spikingjelly":
        return "time-major" if getattr(module, "step_mode", "s") == "m" else None
    if spec.framework == "norse":
        return "time-major" if spec.layout is not None else None
    steps = module.__dict__.get("steps_per_call", 1)
    return "time-major" if steps != 1 else None

