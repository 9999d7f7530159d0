"""Which torch device a command runs on: the one check, with the one message, for every command."""

from __future__ import annotations

import torch

from spikeprof.errors import SpikeprofError, check_choice

DEVICES = ("auto", "cpu", "cuda")
EXPLICIT_DEVICES = ("cpu", "cuda")  # for commands that take no "auto"


def resolve_device(device: str, choices: tuple[str, ...] = DEVICES) -> torch.device:
    """``auto`` -> cuda when available, else cpu; ``cuda`` on a machine without CUDA is a one-line error."""
    check_choice("device", device, choices)
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and not torch.cuda.is_available():
        raise SpikeprofError("device 'cuda' requested but CUDA is not available here; use --device cpu")
    return torch.device(device)
