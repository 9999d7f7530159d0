"""Exact fan-outs of convolutions: how many output windows read each input position (padding, stride
and dilation included), Lemaire et al.'s per-event approximation, and the coincidences of two spike
masks (``synaptic`` uses them to turn non-zero counts into accumulates)."""

from __future__ import annotations

from functools import lru_cache
from math import prod

import torch


@lru_cache(maxsize=256)
def _fanout_1d(size_in: int, size_out: int, k: int, stride: int, pad: int, dil: int, transposed: bool):
    """How many (output position, kernel tap) pairs read each input position along one axis."""
    fan = [0] * size_in
    if not transposed:
        for o in range(size_out):
            for tap in range(k):
                i = o * stride - pad + tap * dil
                if 0 <= i < size_in:
                    fan[i] += 1
    else:
        for i in range(size_in):
            for tap in range(k):
                o = i * stride - pad + tap * dil
                if 0 <= o < size_out:
                    fan[i] += 1
    return tuple(fan)


_fanout_maps: dict[tuple, torch.Tensor] = {}


def conv_fanout_map(
    in_spatial: tuple[int, ...],
    out_spatial: tuple[int, ...],
    kernel: tuple[int, ...],
    stride: tuple[int, ...],
    padding: tuple[int, ...],
    dilation: tuple[int, ...],
    transposed: bool,
    device: torch.device,
) -> torch.Tensor:
    """float64 map over input positions: output windows that read each position (exact, separable)."""
    key = (in_spatial, out_spatial, kernel, stride, padding, dilation, transposed, device)
    fmap = _fanout_maps.get(key)
    if fmap is None:
        fmap = torch.ones((), dtype=torch.float64)
        for axis in range(len(in_spatial)):
            fan = _fanout_1d(
                in_spatial[axis],
                out_spatial[axis],
                kernel[axis],
                stride[axis],
                padding[axis],
                dilation[axis],
                transposed,
            )
            fmap = fmap.unsqueeze(-1) * torch.tensor(fan, dtype=torch.float64)
        fmap = _fanout_maps[key] = fmap.to(device)
    return fmap


@lru_cache(maxsize=256)
def _lemaire_taps(kernel: tuple[int, ...], stride: tuple[int, ...], transposed: bool, per_group: int):
    """Lemaire et al.'s fan-out of one input event of a convolution, from its geometry alone:
    (weights read and membranes touched, C_out/groups x prod(k); accumulates, C_out/groups x
    prod(ceil(k / s)), or prod(k) for a transposed one), whatever the padding and the edges."""
    taps = per_group * prod(kernel)
    if transposed:
        return taps, taps
    return taps, per_group * prod(-(-k // s) for k, s in zip(kernel, stride, strict=True))


def _mask_coincidences(
    x_nz, w_nz, out_spatial, stride, padding, dilation, transposed, groups
) -> torch.Tensor:
    """Number of (input, weight) pairs with both non-zero that meet in some output (float64, exact)."""
    fn = torch.nn.functional
    nd = x_nz.dim() - 2
    xm, wm = x_nz.to(torch.float64), w_nz.to(torch.float64)
    if transposed:
        kernel, in_spatial = w_nz.shape[2:], x_nz.shape[2:]
        # The output_padding that makes conv_transpose reproduce the op's output size.
        output_padding = tuple(
            o - (i - 1) * s + 2 * p - d * (k - 1) - 1
            for o, i, s, p, d, k in zip(
                out_spatial, in_spatial, stride, padding, dilation, kernel, strict=True
            )
        )
        conv = (fn.conv_transpose1d, fn.conv_transpose2d, fn.conv_transpose3d)[nd - 1]
        both = conv(xm, wm, None, stride, padding, output_padding, groups, dilation)
    else:
        conv = (fn.conv1d, fn.conv2d, fn.conv3d)[nd - 1]
        both = conv(xm, wm, None, stride, padding, dilation, groups)
    return both.sum()
