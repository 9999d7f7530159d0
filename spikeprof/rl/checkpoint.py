"""Self-describing, safe checkpoints: one ``.pt`` file that rebuilds its network with no other input.

File layout (a dict of tensors and plain Python types only, so ``torch.load(weights_only=True)``
reads it)::

    {"format": "spikeprof-checkpoint", "format_version": 1,
     "variant": "ttsa", "config": {...build_from_config kwargs...},
     "scenario": "highway", "preset": "cpu",
     "meta": {"steps": ..., "seed": ..., "spikeprof_version": ..., "torch_version": ..., "date": ...},
     "state_dict": {name: tensor}}

A checkpoint is untrusted input: ``load`` only ever calls ``torch.load(..., weights_only=True)``,
whose restricted unpickler refuses anything but tensors and plain containers before any of it
runs. Every failure (missing, truncated or foreign file, a pickle that would run code, a newer
format, a config or tensor shapes that do not fit) is a one-line ``SpikeprofError``.
"""

from __future__ import annotations

import datetime as _dt
import os
import pickle
import warnings
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

import spikeprof
from spikeprof.errors import SpikeprofError
from spikeprof.files import atomic_write
from spikeprof.nets import build_from_config
from spikeprof.rl.device import resolve_device

FORMAT = "spikeprof-checkpoint"
FORMAT_VERSION = 1
_PLAIN = (type(None), bool, int, float, str)


def _check_plain(value: Any, where: str) -> None:
    """Raise SpikeprofError unless ``value`` is tensors / plain Python types all the way down."""
    # Exact types: a str subclass such as torch's TorchVersion is refused by weights_only loading.
    if type(value) in _PLAIN or isinstance(value, torch.Tensor):
        return
    if type(value) in (list, tuple):
        for i, item in enumerate(value):
            _check_plain(item, f"{where}[{i}]")
        return
    if type(value) is dict:
        for key, item in value.items():
            if type(key) not in (str, int):
                raise SpikeprofError(f"checkpoint {where} has a key of type {type(key).__name__}; use str")
            _check_plain(item, f"{where}[{key!r}]")
        return
    raise SpikeprofError(
        f"checkpoint {where} is a {type(value).__name__}; only tensors and plain Python types can be saved"
    )


def save(
    path: str | os.PathLike, model: nn.Module, *, scenario: str, preset: str, meta: Mapping[str, Any]
) -> Path:
    """Write ``model`` (built by ``spikeprof.nets.build``) and its provenance to ``path`` atomically.

    ``meta`` holds training metadata (``steps``, ``seed``, anything plain or tensors, e.g. an
    optimiser state); ``spikeprof_version``, ``torch_version`` and ``date`` (UTC, ISO 8601) are
    added unless given. Returns the path written.
    """
    for attr in ("variant", "config"):
        if not hasattr(model, attr):
            raise SpikeprofError(
                f"model has no {attr!r}: only networks from spikeprof.nets.build can be saved"
            )
    for name, value in (("scenario", scenario), ("preset", preset)):
        if not isinstance(value, str) or not value:
            raise SpikeprofError(f"checkpoint {name} must be a non-empty string, got {value!r}")
    full_meta = {
        "spikeprof_version": spikeprof.__version__,
        "torch_version": str(torch.__version__),
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        **dict(meta),
    }
    payload = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "variant": model.variant,
        "config": dict(model.config),
        "scenario": scenario,
        "preset": preset,
        "meta": full_meta,
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
    }
    _check_plain(payload["config"], "config")
    _check_plain(full_meta, "meta")

    path = Path(path)
    if not path.parent.is_dir():
        raise SpikeprofError(f"cannot write checkpoint {path}: folder {path.parent} does not exist")
    return atomic_write(path, lambda handle: torch.save(payload, handle))


# What torch's weights_only unpickler says when it meets (and refuses, before calling it) a global,
# a constructor or a call it does not allow: the file is a pickle that would run code. Every other
# failure means bytes that are not a (whole) torch file; torch's message then also mentions
# "weights_only", so that word alone tells nothing.
_REFUSED = ("unsupported global", "trying to call reduce", "can only create new object", "can only build",
            "must be imported to load")


def _read(path: Path, map_location: Any) -> Any:
    try:
        with warnings.catch_warnings():
            # torch warns about a raw pickle's protocol before refusing it; the refusal is our one
            # line. Still weights_only: nothing in the file is executed.
            warnings.filterwarnings("ignore", message=r".*pickle protocol", category=UserWarning)
            return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        if any(marker in str(exc).lower() for marker in _REFUSED):
            raise SpikeprofError(
                f"refusing to load {path}: it holds objects other than tensors and plain data "
                "(a pickle that could run code); it was not executed"
            ) from None
        raise SpikeprofError(_unreadable(path, exc)) from None
    except Exception as exc:  # torch.load fails in many ways on foreign bytes; all mean "unreadable"
        raise SpikeprofError(_unreadable(path, exc)) from None


def _unreadable(path: Path, exc: Exception) -> str:
    """One line saying what kind of file ``path`` is, for a ``torch.load`` that failed with ``exc``."""
    with open(path, "rb") as handle:
        head = handle.read(4096)
    if head.startswith(b"PK\x03\x04"):  # a zip: torch's own container, or another archive
        if zipfile.is_zipfile(path) and not _has_torch_layout(path):
            return f"{path} is not a torch checkpoint: a zip archive that torch did not write"
        return f"{path} is not a readable checkpoint (truncated or damaged torch file): {_first_line(exc)}"
    if head.startswith(b"\x80"):  # a pickle: torch's legacy format, cut short or damaged
        return f"{path} is not a readable checkpoint (truncated or damaged pickle): {_first_line(exc)}"
    if not head:
        return f"{path} is not a torch checkpoint: the file is empty"
    try:
        head.decode("utf-8")
    except UnicodeDecodeError as bad:
        if bad.start < len(head) - 3:  # not just a multi-byte character cut by the 4 kB read
            return f"{path} is not a torch checkpoint: unrecognised bytes"
    return f"{path} is not a torch checkpoint: it is a text file"


def _has_torch_layout(path: Path) -> bool:
    """True when the zip at ``path`` holds ``<name>/data.pkl``, the record ``torch.save`` writes."""
    try:
        with zipfile.ZipFile(path) as archive:
            return any(name.endswith("/data.pkl") for name in archive.namelist())
    except (zipfile.BadZipFile, OSError):
        return False


def _first_line(exc: Exception, limit: int = 120) -> str:
    """The first line of torch's message, cut at ``limit`` characters (some run to hundreds)."""
    text = str(exc).strip()
    line = text.splitlines()[0] if text else type(exc).__name__
    return line if len(line) <= limit else line[: limit - 3].rstrip() + "..."


def _check_tensors(path: Path, model: nn.Module, state: Any) -> None:
    if not isinstance(state, Mapping) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise SpikeprofError(f"{path}: state_dict is not a mapping of tensors")
    expected = model.state_dict()
    missing = [k for k in expected if k not in state]
    extra = [k for k in state if k not in expected]
    if missing or extra:
        raise SpikeprofError(
            f"{path} does not fit variant {model.variant!r}: missing {missing[:3]}, unexpected {extra[:3]}"
        )
    for key, tensor in expected.items():
        if tuple(state[key].shape) != tuple(tensor.shape):
            raise SpikeprofError(
                f"{path} does not fit variant {model.variant!r}: {key} has shape {tuple(state[key].shape)} "
                f"in the file, {tuple(tensor.shape)} in the model"
            )


def _names_cuda(map_location: Any) -> bool:
    """True when ``map_location`` is a CUDA device ("cuda", "cuda:1", torch.device("cuda"))."""
    if not isinstance(map_location, (str, torch.device)):
        return False  # a dict or callable: torch applies it itself
    try:
        return torch.device(map_location).type == "cuda"
    except (RuntimeError, ValueError):
        return False  # not a device name: torch.load reports it


def load(path: str | os.PathLike, map_location: Any = "cpu") -> tuple[nn.Module, dict[str, Any]]:
    """Rebuild the network saved at ``path``; return ``(model, info)``.

    ``info`` has ``variant``, ``config``, ``scenario``, ``preset``, ``meta`` and
    ``format_version``. The model is returned in eval mode (call ``.train()`` to resume
    training) on ``map_location``.
    """
    path = Path(path)
    if path.is_dir():
        raise SpikeprofError(f"{path} is a folder, not a checkpoint file (.pt)")
    if not path.is_file():
        raise SpikeprofError(f"checkpoint not found: {path}")
    if _names_cuda(map_location):
        resolve_device("cuda")  # a one-line "CUDA is not available" instead of torch's deserialisation error
    payload = _read(path, map_location)
    if not isinstance(payload, Mapping) or payload.get("format") != FORMAT:
        raise SpikeprofError(f"{path} is not a spikeprof checkpoint (no {FORMAT!r} marker)")
    version = payload.get("format_version")
    if not isinstance(version, int) or version < 1:
        raise SpikeprofError(f"{path} has an invalid format_version {version!r}")
    if version > FORMAT_VERSION:
        raise SpikeprofError(
            f"{path} was written in checkpoint format {version}, newer than this spikeprof reads "
            f"({FORMAT_VERSION}); upgrade spikeprof"
        )
    for key in ("variant", "config", "scenario", "preset", "meta", "state_dict"):
        if key not in payload:
            raise SpikeprofError(f"{path} is an incomplete checkpoint: no {key!r}")
    if not isinstance(payload["config"], Mapping):
        raise SpikeprofError(f"{path}: config is not a mapping")
    try:
        model = build_from_config(payload["variant"], payload["config"])
    except SpikeprofError as exc:
        raise SpikeprofError(f"{path}: {exc}") from None
    _check_tensors(path, model, payload["state_dict"])
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:  # values the network cannot represent (see the modules' loaders)
        detail = " ".join(str(exc).split("\n\t")[1:]) or str(exc)
        raise SpikeprofError(f"{path}: {detail.strip()}") from None
    device = map_location if isinstance(map_location, (str, torch.device)) else None
    if device is not None:
        model.to(device)
    model.eval()
    info = {
        key: payload[key] for key in ("variant", "config", "scenario", "preset", "meta", "format_version")
    }
    return model, info
