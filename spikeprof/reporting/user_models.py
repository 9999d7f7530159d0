"""A user's own model as a report subject: loaded from ``FILE.py:FACTORY``, profiled on ``INPUTS.pt``.

``spikeprof profile --model FILE.py:FACTORY --inputs INPUTS.pt`` and ``spikeprof check --model ...``
go through here, as does ``spikeprof.testing``. The factory file is code the user asked to run:
it is imported as a module and ``FACTORY()`` must return an ``nn.Module``; if the file defines
``run(model, inputs)``, that drives the model instead of ``profile_model`` (its calls of the
model are one sequence: time steps count across them). ``INPUTS.pt`` is a tensor (or a list of
tensors, one per batch) saved with ``torch.save`` and read with ``weights_only=True``.

A ``ModelRun`` stands where the agents' ``RolloutProfile`` stands in the report writers and the
gate: every count is **per sample** (``decisions`` is the number of samples) and the episode
columns are empty.
"""

from __future__ import annotations

import importlib.util
import inspect
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import ProfileResult, profile, profile_model
from spikeprof.profiler.driver import INPUT_LAYOUTS, count_samples
from spikeprof.profiler.energy.models import parameter_bytes

_NO_EPISODES = {"return_mean": None, "crash_per_episode": None, "speed_mean": None}


@dataclass(frozen=True)
class ModelRun:
    """One user model profiled on its inputs (the report writers' view: see ``RolloutProfile``)."""

    name: str
    variant: str  # "snn" when it has spiking neurons, else "ann" (the reference of the energy ratios)
    result: ProfileResult
    num_steps: int
    source: dict[str, Any] = field(default_factory=dict)
    param_bytes: dict[str, int] | None = None
    scenario: str = ""
    preset: str = ""
    seed: int | None = None
    episodes: tuple = ()
    meta: dict[str, Any] = field(default_factory=dict)
    unit: str = "sample"

    @property
    def decisions(self) -> int:
        """Samples profiled (what every count is divided by)."""
        return self.result.samples or 1

    @property
    def summary(self) -> dict[str, Any]:
        return dict(_NO_EPISODES)


def model_run(
    name: str, model: nn.Module | None, result: ProfileResult, source: dict[str, Any] | None = None
) -> ModelRun:
    """A ``ModelRun`` of ``result`` (``samples`` must be known: ``profile_model`` sets it); ``model``
    places its weights for the memory estimators (None: unknown, their upper bound)."""
    if not result.samples:
        raise SpikeprofError(f"model {name!r}: the result does not say how many samples it saw "
                             "(profile it with spikeprof.profile_model)")
    return ModelRun(
        name=name,
        variant="snn" if result.neuron_layers else "ann",
        result=result,
        num_steps=max(result.time_steps, 1),
        source=dict(source or {}),
        param_bytes=parameter_bytes(model) if model is not None else None,
    )


def parse_factory(spec: str) -> tuple[Path, str]:
    """``FILE.py:FACTORY`` -> (path, factory name); one-line errors."""
    path, sep, factory = str(spec).rpartition(":")
    if not sep or not path or not factory:
        raise SpikeprofError(f"--model must be FILE.py:FACTORY, got {spec!r}")
    if not factory.isidentifier():
        raise SpikeprofError(f"--model {spec!r}: {factory!r} is not a Python name")
    file = Path(path).expanduser()
    if not file.is_file():
        raise SpikeprofError(f"--model {spec!r}: no such file: {file}")
    if file.suffix != ".py":
        raise SpikeprofError(f"--model {spec!r}: {file.name} is not a .py file")
    return file, factory


def load_factory(spec: str) -> tuple[nn.Module, Callable | None]:
    """Import ``FILE.py``, call ``FACTORY()``; (the model, the file's ``run`` or None)."""
    file, factory = parse_factory(spec)
    name = f"spikeprof_user_model_{abs(hash(str(file.resolve())))}"
    try:
        module_spec = importlib.util.spec_from_file_location(name, file)
        module = importlib.util.module_from_spec(module_spec)
        sys.modules[name] = module
        module_spec.loader.exec_module(module)
    except SpikeprofError:
        raise
    except Exception as exc:  # noqa: BLE001 - the user's file: report its error in one line
        raise SpikeprofError(
            f"--model {spec!r}: importing {file.name} failed: {type(exc).__name__}: {exc}"
        ) from None
    build = getattr(module, factory, None)
    if not callable(build):
        defined = sorted(n for n, v in vars(module).items() if callable(v) and not n.startswith("_")
                         and getattr(v, "__module__", None) == name)
        raise SpikeprofError(f"--model {spec!r}: {file.name} defines no callable {factory!r}"
                             f" (it defines: {', '.join(defined) or 'nothing callable'})")
    try:
        model = build()
    except Exception as exc:  # noqa: BLE001
        raise SpikeprofError(f"--model {spec!r}: {factory}() failed: {type(exc).__name__}: {exc}") from None
    if not isinstance(model, nn.Module):
        raise SpikeprofError(
            f"--model {spec!r}: {factory}() returned {type(model).__name__}, not an nn.Module"
        )
    run = getattr(module, "run", None)
    if run is not None and not callable(run):
        raise SpikeprofError(f"--model {spec!r}: run in {file.name} is not a function")
    return model.eval(), run


def load_inputs(path: Path) -> Any:
    """The inputs saved at ``path`` (a tensor or a list / tuple of tensors), read with weights_only."""
    import pickle
    import warnings
    import zipfile

    path = Path(path).expanduser()
    if not path.is_file():
        raise SpikeprofError(f"--inputs: no such file: {path}")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            data = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError:
        raise SpikeprofError(
            f"--inputs {path} is not a tensor file saved with torch.save, or it holds objects other than "
            "tensors (read with weights_only=True)"
        ) from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, ValueError, OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise SpikeprofError(f"--inputs {path} is not a tensor file saved with torch.save: {first}") from None
    if isinstance(data, torch.Tensor):
        pass
    elif isinstance(data, (list, tuple)) and data and all(isinstance(x, torch.Tensor) for x in data):
        data = list(data)
    else:
        raise SpikeprofError(
            f"--inputs {path} holds {type(data).__name__}, not a tensor or a list of tensors"
        )
    for x in data if isinstance(data, list) else [data]:
        if x.dtype.is_complex:
            raise SpikeprofError(f"--inputs {path}: complex tensors are not model inputs")
        if x.is_floating_point() and not torch.isfinite(x).all():
            raise SpikeprofError(f"--inputs {path} holds NaN or infinite values")
    return data


def profile_user_model(
    spec: str,
    inputs_path: Path,
    *,
    time_layout: str = "time-major",
    time_steps: int | None = None,
    name: str | None = None,
    seed: int = 0,
) -> ModelRun:
    """Load ``spec`` and ``inputs_path``, profile, return the ``ModelRun`` (named after the factory file
    unless ``name`` is given). torch's generator is seeded with ``seed`` before ``FACTORY()`` and again
    before the profile, so a factory that initialises weights at random, or a model that draws (a
    Poisson encoder, dropout), gives the same numbers on every run."""
    from spikeprof.errors import check_choice

    check_choice("time-layout", time_layout, INPUT_LAYOUTS)
    inputs = load_inputs(inputs_path)
    torch.manual_seed(seed)
    model, run = load_factory(spec)
    file, factory = parse_factory(spec)
    name = name or (file.stem if factory in ("build", "model", "make_model") else f"{file.stem}-{factory}")
    source = {"model": str(spec), "inputs": str(inputs_path), "time_layout": time_layout,
              "time_steps": time_steps, "seed": seed}
    torch.manual_seed(seed)
    try:
        if run is None:
            result = profile_model(model, inputs, time_steps=time_steps, time_layout=time_layout)
        else:
            samples = count_samples(inputs, time_layout, time_steps)
            params = inspect.signature(run).parameters
            with torch.no_grad(), profile(model, sequence="manual") as prof:
                if len(params) >= 3:
                    run(model, inputs, prof.new_sequence)
                else:
                    run(model, inputs)
            prof.samples = samples
            result = prof.result()
    except SpikeprofError as exc:
        raise SpikeprofError(f"--model {spec!r}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - a model that cannot take these inputs: one line
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise SpikeprofError(
            f"--model {spec!r} failed on --inputs {inputs_path} ({time_layout}"
            f"{'' if time_steps is None else f', T = {time_steps}'}): {type(exc).__name__}: {first}"
        ) from None
    return model_run(name, model, result, source)
