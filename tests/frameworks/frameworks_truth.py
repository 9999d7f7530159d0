"""Ground truth for the framework tests: what forward hooks see, counted by hand."""

from __future__ import annotations

import torch
from torch import nn


class Recorded:
    """Outputs of the neuron modules and inputs of the Linear / Conv2d modules, per call, by name."""

    def __init__(self, model: nn.Module, neuron_types: tuple[type, ...]):
        self.outputs: dict[str, list[torch.Tensor]] = {}
        self.inputs: dict[str, list[torch.Tensor]] = {}
        self.modules = dict(model.named_modules())
        self._handles = []
        for name, module in model.named_modules():
            if isinstance(module, neuron_types):
                self._handles.append(module.register_forward_hook(self._out(name)))
            elif isinstance(module, (nn.Linear, nn.Conv2d)):
                self._handles.append(module.register_forward_hook(self._in(name)))

    def _out(self, name):
        def hook(module, args, output):
            spk = output[0] if isinstance(output, tuple) else output
            self.outputs.setdefault(name, []).append(spk.detach().clone())
        return hook

    def _in(self, name):
        def hook(module, args, output):
            self.inputs.setdefault(name, []).append(args[0].detach().clone())
        return hook

    def remove(self):
        for handle in self._handles:
            handle.remove()


def step_densities(blocks: list[torch.Tensor]) -> list[float]:
    """Non-zero fraction per time step of a list of time-major step blocks (summed over calls)."""
    return [int((b != 0).sum()) / b.numel() for b in blocks]


def synaptic_acs(module: nn.Module, x: torch.Tensor) -> int:
    """Value-weighted accumulates of a Linear / Conv2d on a non-negative integer (or spike) input:
    sum over inputs of value x the number of weights it meets (the exact fan-out)."""
    if isinstance(module, nn.Linear):
        return int(x.abs().sum().item()) * module.out_features
    ones = torch.ones_like(module.weight)
    conv = nn.functional.conv2d(x.abs().double(), ones.double(), None, module.stride, module.padding,
                                module.dilation, module.groups)
    return int(conv.sum().item())


def dense_macs(module: nn.Module, x: torch.Tensor) -> int:
    if isinstance(module, nn.Linear):
        return x.numel() // module.in_features * module.in_features * module.out_features
    out = nn.functional.conv2d(x, module.weight, None, module.stride, module.padding, module.dilation,
                               module.groups)
    return out.numel() * module.weight[0].numel()
