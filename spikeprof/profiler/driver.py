"""``profile_model``: profile a user's model on its inputs in one call, driven as its framework expects.

``inputs`` is one batch (a tensor), or several (a list or tuple of tensors, or any iterable of
tensors or of ``(x, label, ...)`` tuples, such as a ``DataLoader``), each laid out by
``time_layout``:

* ``"time-major"`` (default): ``[T, B, ...]``, the layout of SpikingJelly's multi-step mode and norse;
* ``"batch-major"``: ``[B, T, ...]`` (sinabs, tonic's frames);
* ``"static"``: ``[B, ...]`` with no time axis: the same input at every step (direct encoding),
  ``time_steps`` of them; a model whose ``forward`` loops over time itself (snnTorch's tutorials)
  takes it whole.

``drive`` says how the model is called on each batch:

* ``"step"``: once per time step with ``x[t]`` (``[B, ...]``); the neurons' time index counts
  across the T calls (a manual sequence);
* ``"sequence"``: once with the whole batch, in the layout the model's neurons take: time-major
  ``[T, B, ...]`` (SpikingJelly ``step_mode="m"``, norse ``SNN``, snnTorch and others), sinabs'
  ``[B, T, ...]``, or merged ``[B*T, ...]`` for sinabs' squeeze layers; a static batch as it is;
* ``"auto"`` (default): ``"sequence"`` when a neuron of the model runs a whole sequence per call
  (``frameworks.multi_step``) or the inputs are static without ``time_steps``; otherwise a trial
  call of a copy of the model on the first batch decides: ``"sequence"`` if every neuron then ran
  all T steps (a ``forward`` that loops over its time-major input, norse's cell tutorials), else
  ``"step"``.

Before each batch the framework's own state reset runs on every module (``frameworks.reset_state``:
SpikingJelly ``reset_net``, sinabs ``reset_states``, snnTorch ``reset_mem``), so a batch never
sees the last one's membranes. Normalisation: ``ProfileResult.samples`` is the number of samples
(sum of B); ``result.to_frame(per="sample")`` divides by it (see ``result``).
"""

from __future__ import annotations

import copy
from collections.abc import Iterable, Mapping
from typing import Any

import torch
from torch import nn

from spikeprof.errors import SpikeprofError, check_choice
from spikeprof.profiler import frameworks
from spikeprof.profiler.result import ProfileResult
from spikeprof.profiler.spikes import find_neurons
from spikeprof.profiler.traffic import ADDRESS_BYTES

INPUT_LAYOUTS = ("time-major", "batch-major", "static")
DRIVES = ("auto", "step", "sequence")


def _batches(inputs: Any) -> list[torch.Tensor]:
    if isinstance(inputs, torch.Tensor):
        return [inputs]
    if isinstance(inputs, (str, bytes, Mapping)) or not isinstance(inputs, Iterable):
        raise SpikeprofError(
            f"inputs must be a tensor or an iterable of tensors, got {type(inputs).__name__}"
        )
    batches = []
    for item in inputs:
        x = item[0] if isinstance(item, (tuple, list)) and item else item
        if not isinstance(x, torch.Tensor):
            raise SpikeprofError(f"inputs must hold tensors, got {type(x).__name__}")
        batches.append(x)
    if not batches:
        raise SpikeprofError("inputs hold no batch")
    return batches


def _check_batch(x: torch.Tensor, layout: str, time_steps: int | None) -> tuple[int, int]:
    """(T, B) of one batch; T is ``time_steps`` (or 0: unknown) for a static batch."""
    needed = 1 if layout == "static" else 2
    if x.dim() < needed:
        raise SpikeprofError(
            f"a {layout} input needs at least {needed} dimensions "
            f"({'[B, ...]' if needed == 1 else '[T, B, ...]' if layout == 'time-major' else '[B, T, ...]'}), "
            f"got shape {tuple(x.shape)}"
        )
    if layout == "static":
        return time_steps or 0, x.shape[0]
    t, b = (x.shape[0], x.shape[1]) if layout == "time-major" else (x.shape[1], x.shape[0])
    if time_steps is not None and t != time_steps:
        raise SpikeprofError(f"time_steps is {time_steps} but a {layout} batch of shape {tuple(x.shape)} "
                             f"holds {t} steps")
    if t < 1 or b < 1:
        raise SpikeprofError(f"an input batch of shape {tuple(x.shape)} holds no step or no sample")
    return t, b


def count_samples(inputs: Any, time_layout: str, time_steps: int | None = None) -> int:
    """The samples ``inputs`` hold (sum of B over its batches), checked as ``profile_model`` checks them."""
    return sum(_check_batch(x, time_layout, time_steps)[1] for x in _batches(inputs))


def _step_inputs(x: torch.Tensor, layout: str, steps: int) -> list[torch.Tensor]:
    if layout == "static":
        return [x] * steps
    return list(x.unbind(0 if layout == "time-major" else 1))


def _sequence_input(x: torch.Tensor, layout: str, wanted: str) -> torch.Tensor:
    """``x`` (``layout``) in the layout the model's neurons take (``frameworks.multi_step``)."""
    if layout == "static":
        return x
    batch_major = x if layout == "batch-major" else x.transpose(0, 1)
    if wanted == "time-major":
        return x if layout == "time-major" else x.transpose(0, 1).contiguous()
    if wanted == "batch-major":
        return batch_major.contiguous()
    return batch_major.reshape(-1, *x.shape[2:])  # merged [B*T, ...]


def _reset(model: nn.Module) -> None:
    for module in model.modules():
        frameworks.reset_state(module)


def _wanted_layout(model: nn.Module, neurons) -> str | None:
    """The layout of the first neuron that runs whole sequences, None when all are single-step."""
    modules = list(model.modules())
    for index, spec in find_neurons(model, neurons).items():
        wanted = frameworks.multi_step(modules[index], spec)
        if wanted is not None:
            return wanted
    return None


def _runs_all_steps(model: nn.Module, x: torch.Tensor, steps: int, neurons, layout) -> bool:
    """Whether a copy of ``model`` called once on the time-major batch ``x`` runs every neuron ``steps``
    time steps (its forward loops over time itself)."""
    trial = copy.deepcopy(model)
    ran: dict[int, int] = {}
    layouts = {}
    handles = []
    override = frameworks.layout_override(layout)
    for index, module in enumerate(trial.modules()):
        spec = frameworks.recognise(module, neurons)
        if spec is None:
            continue
        layouts[index] = override or spec.layout

        def hook(mod, args, output, index=index):
            spk = output[0] if isinstance(output, (tuple, list)) else output
            fn = layouts[index]
            n = fn(mod, spk)[0] if fn is not None and isinstance(spk, torch.Tensor) else \
                mod.__dict__.get("steps_per_call", 1)
            ran[index] = ran.get(index, 0) + n

        handles.append(module.register_forward_hook(hook))
    if not handles:
        return False
    _reset(trial)
    try:
        with torch.no_grad():
            trial(x)
    except Exception:  # noqa: BLE001 - a model that cannot take the whole batch is stepped
        return False
    finally:
        for handle in handles:
            handle.remove()
    return bool(ran) and len(ran) == len(layouts) and all(n == steps for n in ran.values())


def profile_model(
    model: nn.Module,
    inputs: Any,
    *,
    time_steps: int | None = None,
    time_layout: str = "time-major",
    drive: str = "auto",
    neurons: frameworks.NeuronOverride | None = None,
    neuron_layout: str | frameworks.Layout | None = None,
    count_inputs: bool | None = None,
    grad: bool = False,
    strict: bool = False,
    extra_rules: Mapping | None = None,
    module_rules: Mapping | None = None,
    address_bytes: int = ADDRESS_BYTES,
) -> ProfileResult:
    """Profile ``model`` on ``inputs`` and return the ``ProfileResult`` (see the module docstring).

    ``time_steps``: T (checked against time-major / batch-major inputs; required for static inputs
    driven step by step). ``time_layout``: the inputs' layout (``INPUT_LAYOUTS``). ``drive``:
    ``DRIVES``. ``neurons``, ``strict``, ``extra_rules``, ``module_rules``, ``address_bytes``: as
    ``profile``; ``neuron_layout``: ``profile``'s ``time_layout`` (how neuron outputs hold their
    steps); ``count_inputs``: as ``profile``. ``grad``: run with autograd on (default off:
    ``torch.no_grad``).
    """
    from spikeprof.profiler import profile

    if not isinstance(model, nn.Module):
        raise SpikeprofError(f"can only profile a torch.nn.Module, got {type(model).__name__}")
    check_choice("time_layout", time_layout, INPUT_LAYOUTS)
    check_choice("drive", drive, DRIVES)
    if time_steps is not None and (type(time_steps) is not int or time_steps < 1):
        raise SpikeprofError(f"time_steps must be a positive int, got {time_steps!r}")
    neurons = frameworks.check_overrides(neurons)
    batches = _batches(inputs)
    shapes = [_check_batch(x, time_layout, time_steps) for x in batches]
    wanted = _wanted_layout(model, neurons)
    if drive == "auto":
        if wanted is not None or (time_layout == "static" and time_steps is None):
            drive = "sequence"
        else:
            steps = shapes[0][0]
            first = batches[0] if time_layout != "batch-major" else batches[0].transpose(0, 1)
            if time_layout == "static":
                drive = "step"
            else:
                drive = "sequence" if _runs_all_steps(model, first, steps, neurons, neuron_layout) else "step"
    if drive == "step" and time_layout == "static" and time_steps is None:
        raise SpikeprofError("a static input driven step by step needs time_steps")
    context = torch.enable_grad() if grad else torch.no_grad()
    with context, profile(
        model, sequence="manual" if drive == "step" else "forward", strict=strict, extra_rules=extra_rules,
        module_rules=module_rules, address_bytes=address_bytes, neurons=neurons, time_layout=neuron_layout,
        count_inputs=count_inputs,
    ) as prof:
        for x, (steps, _) in zip(batches, shapes, strict=True):
            with prof._outside():
                _reset(model)
            prof.new_sequence()
            if drive == "step":
                for x_t in _step_inputs(x, time_layout, steps):
                    model(x_t)
            else:
                model(_sequence_input(x, time_layout, wanted or "time-major"))
        prof.samples = sum(b for _, b in shapes)
    return prof.result()
