"""Value-aware counting of synaptic ops: matrix products, convolutions, fused attention.

For every product the count is decided *per operand*, on device, without a host sync:

* an operand is a **spike tensor** when all its non-zero values have one magnitude c:
  binary {0, 1} and ternary {-1, 0, 1} spikes (a -1 drives an accumulate too: a
  subtraction), and spikes scaled by a constant, {0, +-c} (snnTorch's graded spikes; SDPA's
  reference path multiplies Q and K by sqrt(scale) before the product): a constant factor
  folds into the weights, each event is still one accumulate. The test is exact:
  ``sum(|x| - max|x| * sign(|x|)) == 0`` (every term is <= 0, and a sum of non-positive
  floats is 0 only if every term is; NaN and inf fail it). Parameters (and views of them)
  are classified once when the profiler starts, from the whole parameter's values, so
  weights cost nothing per call. A
  tensor that merely happens to hold such values (an all-zero ReLU output, a constant
  tensor) counts as spikes too; ``input_density`` in the report shows such cases.
* neither operand a spike -> every dense multiply-accumulate is a MAC;
* exactly one a spike -> ACs = nnz(spike operand) x its fan-out (the other operand's free
  dimension for a product; for a convolution, the exact number of output windows that read
  each input position, padding and stride included, times the output channels per group);
* both spikes -> ACs = coincidences, the (i, k, j) with both factors non-zero
  (``sum_k nnz(col k of A) * nnz(row k of B)``).

The hot path uses only float arithmetic (abs, sign, sums: several times faster on CPU than
comparisons producing bool tensors) and records, per op, a few 0-d device tensors
(``OpTerms``); the MAC/AC split is computed from them in bulk (``finalise``), exactly, in
float64 (integers exact to 2^53) before conversion to int64.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from math import prod

import torch

FLOAT32_EXACT = 2**24  # float32 sums of 0/1 values are exact below this many elements


def is_spike_tensor(x: torch.Tensor) -> bool:
    """True iff the non-zero values of ``x`` share one magnitude (host bool; outside the hot path)."""
    if x.dtype == torch.bool or x.numel() == 0:
        return True
    a = x.abs()
    return bool(((a == 0) | (a == a.max())).all())


@dataclass
class OpTerms:
    """One synaptic op's counting terms (0-d device tensors) and host integers.

    ``*_bad`` is 0 iff that operand is a spike tensor; ``*_work`` times the host ``*_mult`` is
    its ACs if it is the only spike operand; ``ab_work`` is the ACs (coincidences) if both are.
    """

    a_bad: torch.Tensor
    b_bad: torch.Tensor
    a_work: torch.Tensor
    b_work: torch.Tensor
    ab_work: torch.Tensor
    input_nnz: torch.Tensor
    a_mult: int
    b_mult: int
    dense_macs: int
    input_numel: int


class OperandClassifier:
    """Knows which parameters are spike tensors; device constants for 'nothing to count'."""

    def __init__(self, params: Iterable[torch.Tensor]):
        # One host read per parameter at start-up, never in the hot path.
        self._param_spike = {p.untyped_storage().data_ptr(): is_spike_tensor(p.detach()) for p in params}
        self._consts: dict[torch.device, tuple[torch.Tensor, torch.Tensor]] = {}

    def param_spike(self, x: torch.Tensor) -> bool | None:
        """True/False for a parameter (or a view of one), None for any other tensor."""
        if not self._param_spike:
            return None
        return self._param_spike.get(x.untyped_storage().data_ptr())

    def consts(self, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
        """(zero, one) as float64 0-d tensors on ``device``."""
        c = self._consts.get(device)
        if c is None:
            c = self._consts[device] = (
                torch.zeros((), dtype=torch.float64, device=device),
                torch.ones((), dtype=torch.float64, device=device),
            )
        return c


class _Side:
    """One operand: ``nz`` (float 0/1 non-zero mask) and ``bad`` (0 iff spike), or nothing.

    ``nz`` is None for a known-dense operand (a non-spike parameter, or the softmax output in
    fused attention); it is then neither classified nor counted as an input.
    """

    __slots__ = ("nz", "bad", "is_input")

    def __init__(
        self, x: torch.Tensor | None, classifier: OperandClassifier, zero: torch.Tensor, one: torch.Tensor
    ):
        self.nz: torch.Tensor | None = None
        self.bad = one
        self.is_input = False
        if x is None or x.numel() == 0:
            return
        param = classifier.param_spike(x)
        if param is False:
            return
        if x.dtype == torch.bool:
            x = x.to(torch.float32)
        a = x.abs()
        self.nz = a.sign()
        if param is True:
            self.bad = zero
        else:
            # |x| - max|x| * sign|x| is <= 0 everywhere (exactly: distinct floats differ), so its
            # sum is 0 iff every term is 0.
            self.bad = torch.addcmul(a, self.nz, a.amax(), value=-1).sum()
            self.is_input = True


def _total(t: torch.Tensor, dim=None) -> torch.Tensor:
    """Sum of a 0/1 float tensor, exact (float64 accumulation for very large tensors)."""
    dtype = torch.float64 if t.numel() >= FLOAT32_EXACT else None
    return t.sum(dtype=dtype) if dim is None else t.sum(dim=dim, dtype=dtype)


def matmul_terms(
    a: torch.Tensor | None,
    b: torch.Tensor,
    classifier: OperandClassifier,
    *,
    a_shape: tuple[int, int, int] | None = None,
) -> OpTerms:
    """Terms of a batched product ``(batch, m, k) @ (batch, k, n)``; ``a=None``: dense, ``a_shape``."""
    batch, m, k = a.shape if a is not None else a_shape
    n = b.shape[-1]
    zero, one = classifier.consts(b.device)
    sa, sb = _Side(a, classifier, zero, one), _Side(b, classifier, zero, one)
    a_work = b_work = ab_work = in_nnz = zero
    col_a = row_b = None
    need_coincidences = sa.nz is not None and sb.nz is not None
    if sa.nz is not None:
        if need_coincidences:
            col_a = _total(sa.nz, dim=1)  # (batch, k): non-zeros of A per inner index
            a_work = col_a.sum()
        else:
            a_work = _total(sa.nz)
        if sa.is_input:
            in_nnz = a_work
    if sb.nz is not None:
        if need_coincidences:
            row_b = _total(sb.nz, dim=2)  # (batch, k)
            b_work = row_b.sum()
        else:
            b_work = _total(sb.nz)
        if sb.is_input:
            in_nnz = b_work if in_nnz is zero else in_nnz + b_work
    if need_coincidences:
        ab_work = (col_a.double() * row_b.double()).sum()
    in_numel = (a.numel() if sa.is_input else 0) + (b.numel() if sb.is_input else 0)
    return OpTerms(sa.bad, sb.bad, a_work, b_work, ab_work, in_nnz, n, m, batch * m * k * n, in_numel)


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


def _expand(v, n: int) -> tuple[int, ...]:
    v = tuple(v) if isinstance(v, (list, tuple)) else (v,)
    return v * n if len(v) == 1 else v


def conv_terms(
    x: torch.Tensor,
    w: torch.Tensor,
    out: torch.Tensor,
    stride,
    padding,
    dilation,
    transposed: bool,
    groups: int,
    classifier: OperandClassifier,
) -> OpTerms:
    """Terms of ``aten.convolution`` (any dimensionality, groups, padding, stride, dilation).

    Dense MACs follow fvcore/``FlopCounterMode`` (padding positions included): output size x
    fan-in for a convolution, input size x fan-in for a transposed one. ACs of a spike input
    are exact: sum over non-zero inputs of (windows reading that position) x (output channels
    per group), so zero padding and stride edges are accounted for.
    """
    nd = x.dim() - 2
    kernel = tuple(w.shape[2:])
    stride, padding, dilation = _expand(stride, nd), _expand(padding, nd), _expand(dilation, nd)
    in_spatial, out_spatial = tuple(x.shape[2:]), tuple(out.shape[2:])
    dense = (x if transposed else out).numel() * w[0].numel()
    out_channels_per_group = w.shape[1] if transposed else w.shape[0] // groups
    zero, one = classifier.consts(x.device)
    sx, sw = _Side(x, classifier, zero, one), _Side(w, classifier, zero, one)
    a_work = b_work = ab_work = in_nnz = zero
    if sx.nz is not None:
        positions = _total(sx.nz, dim=(0, 1))  # (spatial...): non-zeros per input position
        fmap = conv_fanout_map(
            in_spatial, out_spatial, kernel, stride, padding, dilation, transposed, x.device
        )
        a_work = (positions.double() * fmap).sum()
        if sx.is_input:
            in_nnz = positions.sum()
    if sw.nz is not None:
        b_work = _total(sw.nz)
        if sw.is_input:
            in_nnz = b_work if in_nnz is zero else in_nnz + b_work
        if sx.nz is not None:
            # Both operands may be spikes (rare: binary/ternary weights, or an activation used as
            # the weight): count coincidences with a real convolution of the two masks.
            ab_work = _mask_coincidences(
                sx.nz, sw.nz, out_spatial, stride, padding, dilation, transposed, groups
            )
    uses_per_weight = x.shape[0] * prod(in_spatial if transposed else out_spatial)
    in_numel = (x.numel() if sx.is_input else 0) + (w.numel() if sw.is_input else 0)
    return OpTerms(
        sx.bad,
        sw.bad,
        a_work,
        b_work,
        ab_work,
        in_nnz,
        out_channels_per_group,
        uses_per_weight,
        dense,
        in_numel,
    )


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


FIELDS = ("a_bad", "b_bad", "a_work", "b_work", "ab_work", "input_nnz")


def finalise(
    columns: dict[str, torch.Tensor], a_mult: torch.Tensor, b_mult: torch.Tensor, dense: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """MACs, ACs and input non-zeros per op (int64) from stacked ``FIELDS`` and host columns (float64)."""
    a = (columns["a_bad"] == 0).double()
    b = (columns["b_bad"] == 0).double()
    na, nb = 1 - a, 1 - b
    macs = dense * na * nb
    acs = (
        a * b * columns["ab_work"] + a * nb * columns["a_work"] * a_mult + na * b * columns["b_work"] * b_mult
    )
    return macs.round().long(), acs.round().long(), columns["input_nnz"].double().round().long()
