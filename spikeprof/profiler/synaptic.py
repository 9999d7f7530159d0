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

Deferred, batched evaluation. The hot path reads each operand once: float32 CPU ones in C
(``nonzero``), else a private copy ``|x|`` (later in-place changes cannot affect it), recorded
with the op's host integers under a *group key* (op kind, shapes, dtypes, device). ``fold``
later stacks the copies of every group (the same op site across forwards shares a key) and
computes all the terms with a few bulk ops per group, exactly: float arithmetic for the
classification (abs, sign, sums: faster on CPU than bool comparisons) and float64 sums of
0/1 values (integers exact to 2^53) before conversion to int64.
"""

from __future__ import annotations

from collections.abc import Iterable
from math import prod

import torch

from spikeprof.profiler import nonzero
from spikeprof.profiler.fanout import _lemaire_taps, _mask_coincidences, conv_fanout_map
from spikeprof.profiler.records import (
    ConvKey,
    MatmulKey,
    SynapticRecord,
    conv_key,
    matmul_key,
    op_bytes,
    synaptic_record,
)

FLOAT32_EXACT = 2**24  # float32 sums of 0/1 values are exact below this many elements


def is_spike_tensor(x: torch.Tensor) -> bool:
    """True iff the non-zero values of ``x`` share one magnitude (host bool; outside the hot path).
    One read of a float32 CPU tensor in C (``nonzero``), several PyTorch passes otherwise."""
    if x.dtype == torch.bool or x.numel() == 0:
        return True
    counted = nonzero.count(x, None)
    if counted is not None:
        return counted[0].item() == 0
    return _spike_by_torch(x)


def _spike_by_torch(x: torch.Tensor) -> bool:
    """``is_spike_tensor`` in PyTorch (any dtype, device, layout; NaN and inf: False)."""
    a = x.abs()
    return bool(((a == 0) | (a == a.max())).all())


class OperandClassifier:
    """Knows which parameters are spike tensors, and whether count tensors are event inputs here
    (``counts``: models with count neurons, sinabs', or ``profile(count_inputs=True)``)."""

    def __init__(self, params: Iterable[torch.Tensor], counts: bool = False):
        self.counts = counts
        # One host read per parameter at start-up, never in the hot path.
        self._param_spike = {}
        self.nonfinite: set[int] = set()  # storages of parameters that hold a NaN or an infinity
        for p in params:
            x, ptr = p.detach(), p.untyped_storage().data_ptr()
            counted = nonzero.count(x, None) if x.numel() else None
            if counted is not None:  # the C read: finite, and its spike test
                self._param_spike[ptr] = counted[0].item() == 0
                continue
            if x.is_floating_point() and not bool(torch.isfinite(x).all()):
                self.nonfinite.add(ptr)
            self._param_spike[ptr] = x.dtype == torch.bool or x.numel() == 0 or _spike_by_torch(x)

    def param_spike(self, x: torch.Tensor) -> bool | None:
        """True/False for a parameter (or a view of one), None for any other tensor."""
        if not self._param_spike:
            return None
        return self._param_spike.get(x.untyped_storage().data_ptr())


# Operand roles, from the classifier: dense (not counted, not classified), an input to
# classify, a parameter known to be a spike tensor (counted, not an input).
DENSE, INPUT, SPIKE_PARAM = 0, 1, 2


def operand(x: torch.Tensor | None, classifier: OperandClassifier) -> tuple[int, torch.Tensor | None]:
    """(role, private ``|x|`` copy or None) of one operand; the only device op of the hot path."""
    if x is None or x.numel() == 0:
        return DENSE, None
    param = classifier.param_spike(x)
    if param is False:
        return DENSE, None
    a = x.to(torch.float32) if x.dtype == torch.bool else x.abs()
    return (SPIKE_PARAM if param else INPUT), a


def _dtype(a: torch.Tensor | None):
    return None if a is None else a.dtype


# An operand of at least this many elements is classified and reduced at once, while it is still
# in the CPU cache (several times faster than re-reading a deferred copy later); smaller ones
# are deferred and batched, which saves the per-op dispatch cost of the small reductions.
HOT_NUMEL = 2**15


def _sum(t: torch.Tensor, dim, per_output: int) -> torch.Tensor:
    """float64 sums of a 0/1 float tensor over ``dim``, exact: float32 accumulation (several times
    faster) while each output sums fewer than 2^24 elements."""
    if per_output < FLOAT32_EXACT and t.dtype == torch.float32:
        return t.sum(dim=dim).double()
    return t.sum(dim=dim, dtype=torch.float64)


def _side(x: torch.Tensor | None, classifier: OperandClassifier, dims: tuple[int, ...] | None, hot: bool,
          counts: bool = False):
    """(role, pending value, form) of one operand: ``[bad, non-zeros over dims...]`` in one read of
    ``x`` ("native": ``nonzero.count``), else the ``|x|`` copy ("copy") or for a large operand ``(bad,
    non-zeros over dims)`` now ("reduced"); ``dims=None``: all. ``hot=False``: keep a copy (masks).
    ``counts``: a count tensor (integer magnitudes, not one magnitude) read natively is recorded as
    ``[non-zeros, |x| summed over dims...]`` ("count"): its events are its values."""
    if hot and x is not None and classifier.param_spike(x) is None:
        counted = nonzero.count_flagged(x, dims, counts)
        if counted is not None:
            out, integer = counted
            if integer and counts:
                a = x.abs()
                values = a.sum(dim=dims, dtype=torch.float64) if dims else a.sum(dtype=torch.float64)
                nnz = out[1:].sum().reshape(1)
                return INPUT, torch.cat([nnz, values.reshape(-1)]), "count"
            return INPUT, out, "native"
    role, a = operand(x, classifier)
    if a is None or not hot or a.numel() < HOT_NUMEL:
        return role, a, ("copy+" if counts and role == INPUT else "copy")
    nz = a.sign()
    if role == SPIKE_PARAM:
        bad = torch.zeros((), dtype=torch.float64, device=a.device)
    else:
        bad = torch.addcmul(a, nz, a.amax(), value=-1).sum().double()
    per_output = a.numel() if dims is None else prod(a.shape[d] for d in dims)
    sums = _sum(nz, dims, per_output)
    if counts and role == INPUT:
        is_count = (bad != 0) & (_fraction(a) == 0)
        values = a.sum(dim=dims, dtype=torch.float64) if dims else a.sum(dtype=torch.float64)
        pending = (torch.where(is_count, 0.0, bad), torch.where(is_count, values, sums), sums.sum())
        return role, pending, "reduced"
    return role, (bad, sums), "reduced"


def _fraction(a: torch.Tensor, dim=None) -> torch.Tensor:
    """Sum of the fractional parts of the magnitudes ``a`` (float64): 0 iff every one is an integer
    (each term is >= 0; NaN and inf give NaN)."""
    frac = a - a.floor()
    return (frac.sum() if dim is None else frac.sum(dim=dim)).double()


def matmul_record(
    a: torch.Tensor | None,
    b: torch.Tensor,
    classifier: OperandClassifier,
    *,
    a_shape: tuple[int, int, int] | None = None,
) -> SynapticRecord:
    """Record of a batched product ``(batch, m, k) @ (batch, k, n)``; ``a=None``: dense, ``a_shape``.

    Both operands possibly spikes: the coincidences need non-zeros of A per (batch, k) (sum over
    m) and of B per (batch, k) (sum over n); else each operand's total.
    """
    batch, m, k = a.shape if a is not None else a_shape
    n = b.shape[-1]
    both = (a is not None and a.numel() > 0 and classifier.param_spike(a) is not False) and (
        b.numel() > 0 and classifier.param_spike(b) is not False
    )
    counts = classifier.counts and not both
    ra, pa, fa = _side(a, classifier, (1,) if both else None, True, counts=counts)
    rb, pb, fb = _side(b, classifier, (2,) if both else None, True, counts=counts)
    in_numel = (a.numel() if ra == INPUT else 0) + (b.numel() if rb == INPUT else 0)
    key = matmul_key(
        kind="mm", a_role=ra, b_role=rb, shape=(batch, m, k, n), a_form=fa, b_form=fb,
        a_dtype=_pending_dtype(pa), b_dtype=_pending_dtype(pb), device=b.device,
    )  # fmt: skip
    b_item = b.element_size()
    a_item = b_item if a is None else a.element_size()
    a_act = a is None or ra == INPUT  # a=None: an activation known by its shape (SDPA's probabilities)
    a_bytes = batch * m * k * a_item
    b_bytes = b.numel() * b_item
    b_act = rb == INPUT
    params = (0 if a_act else a_bytes) + (0 if b_act else b_bytes)
    dense = batch * m * k * n
    traffic = op_bytes(
        params=params,
        inputs=(a_bytes if a_act else 0) + (b_bytes if b_act else 0),
        outputs=batch * m * n * b_item,
        a_item=a_item,
        b_item=b_item,
        out_item=b_item,
        a_act=int(a_act),
        b_act=int(b_act),
        params_once=params,
        in_elems=(batch * m * k if a_act else 0) + (b.numel() if b_act else 0),
        out_elems=batch * m * n,
        dense=dense,
        taps=0,
        tap_acs=0,
    )
    return synaptic_record(
        key=key, dense=dense, a_mult=n, b_mult=m, in_numel=in_numel, a_pending=pa, b_pending=pb,
        traffic=traffic,
    )  # fmt: skip


def _pending_dtype(p):
    return None if p is None else (p.dtype if isinstance(p, torch.Tensor) else p[1].dtype)


def _expand(v, n: int) -> tuple[int, ...]:
    v = tuple(v) if isinstance(v, (list, tuple)) else (v,)
    return v * n if len(v) == 1 else v


def conv_record(
    x: torch.Tensor,
    w: torch.Tensor,
    out_spatial: tuple[int, ...],
    stride,
    padding,
    dilation,
    transposed: bool,
    groups: int,
    classifier: OperandClassifier,
) -> SynapticRecord:
    """Record of ``aten.convolution`` (any dimensionality, groups, padding, stride, dilation).

    Dense MACs follow fvcore/``FlopCounterMode`` (padding positions included): output size x
    fan-in for a convolution, input size x fan-in for a transposed one. ACs of a spike input
    are exact: sum over non-zero inputs of (windows reading that position) x (output channels
    per group), so zero padding and stride edges are accounted for (see ``fold``).
    """
    nd = x.dim() - 2
    stride, padding, dilation = _expand(stride, nd), _expand(padding, nd), _expand(dilation, nd)
    in_spatial = tuple(x.shape[2:])
    fan_in = prod(w.shape[1:])
    dense = (x.numel() if transposed else x.shape[0] * w.shape[0] * prod(out_spatial)) * fan_in
    out_channels_per_group = w.shape[1] if transposed else w.shape[0] // groups
    # Both operands possibly spikes (rare): the coincidences need both masks, kept as copies.
    both = classifier.param_spike(w) is not False and x.numel() > 0 and w.numel() > 0
    rx, ax, fx = _side(x, classifier, (0, 1), not both, counts=classifier.counts and not both)
    rw, aw, fw = _side(w, classifier, None, not both)
    uses_per_weight = x.shape[0] * prod(in_spatial if transposed else out_spatial)
    in_numel = (x.numel() if rx == INPUT else 0) + (w.numel() if rw == INPUT else 0)
    key = conv_key(
        kind="conv", a_role=rx, b_role=rw, x_shape=tuple(x.shape), w_shape=tuple(w.shape),
        out_spatial=out_spatial, stride=stride, padding=padding, dilation=dilation,
        transposed=bool(transposed), groups=groups, a_form=fx, b_form=fw,
        a_dtype=_pending_dtype(ax), b_dtype=_pending_dtype(aw), device=x.device,
    )  # fmt: skip
    x_item, w_item = x.element_size(), w.element_size()
    x_bytes, w_bytes = x.numel() * x_item, w.numel() * w_item
    x_act, w_act = rx == INPUT, rw == INPUT
    out_channels = w.shape[1] * groups if transposed else w.shape[0]
    params = (0 if x_act else x_bytes) + (0 if w_act else w_bytes)
    out_elems = x.shape[0] * out_channels * prod(out_spatial)
    taps, tap_acs = _lemaire_taps(tuple(w.shape[2:]), stride, transposed, out_channels_per_group)
    traffic = op_bytes(
        params=params,
        inputs=(x_bytes if x_act else 0) + (w_bytes if w_act else 0),
        outputs=out_elems * x_item,
        a_item=x_item,
        b_item=w_item,
        out_item=x_item,
        a_act=int(x_act),
        b_act=int(w_act),
        params_once=params,
        in_elems=(x.numel() if x_act else 0) + (w.numel() if w_act else 0),
        out_elems=out_elems,
        dense=dense,
        taps=taps,
        tap_acs=tap_acs,
    )
    return synaptic_record(
        key=key, dense=dense, a_mult=out_channels_per_group, b_mult=uses_per_weight, in_numel=in_numel,
        a_pending=ax, b_pending=aw, traffic=traffic,
    )  # fmt: skip


def _stack(tensors: list[torch.Tensor]) -> torch.Tensor:
    return tensors[0].unsqueeze(0) if len(tensors) == 1 else torch.stack(tensors)


def _side_terms(pending: list, role: int, form: str, shape: tuple[int, ...], dims):
    """(``bad`` (R,), non-zeros summed over ``dims`` (R, ...), ``nz`` masks or None, the non-zeros (R,)
    where a record may be a count tensor, whose sums are then its values, or None), float64.
    Form ``"copy+"``: a count tensor (integer magnitudes, not one magnitude) is taken as one, bad 0."""
    counts = form == "copy+"
    r = len(pending)
    if form == "reduced":
        nnz = _stack([p[2] for p in pending]) if len(pending[0]) == 3 else None
        return _stack([p[0] for p in pending]), _stack([p[1] for p in pending]), None, nnz
    if form in ("native", "count"):  # rows [bad, sums...] (``nonzero.count``) or [non-zeros, values...]
        rows = _stack(pending)
        kept = () if dims is None else tuple(size for d, size in enumerate(shape) if d not in dims)
        if form == "count":
            return torch.zeros_like(rows[:, 0]), rows[:, 1:].reshape(r, *kept), None, rows[:, 0]
        return rows[:, 0], rows[:, 1:].reshape(r, *kept), None, None
    flat = _stack(pending).reshape(r, -1)
    nz = flat.sign()
    if role == SPIKE_PARAM:
        bad = torch.zeros(r, dtype=torch.float64, device=flat.device)
    else:
        # |x| - max|x| * sign|x| is <= 0 everywhere (exactly: distinct floats differ), so its sum
        # is 0 iff every term is 0.
        bad = torch.addcmul(flat, nz, flat.amax(dim=1, keepdim=True), value=-1).sum(dim=1).double()
    if dims is None:
        summed = _sum(nz, 1, nz.shape[1])
        values = flat.sum(dim=1, dtype=torch.float64) if counts and role == INPUT else None
    else:
        view = (r, *shape)
        over = tuple(d + 1 for d in dims)
        summed = _sum(nz.view(view), over, prod(shape[d] for d in dims))
        values = flat.view(view).sum(dim=over, dtype=torch.float64) if counts and role == INPUT else None
    if values is None:
        return bad, summed, nz, None
    is_count = (bad != 0) & (_fraction(flat, 1) == 0)
    nnz = summed.reshape(r, -1).sum(dim=1)
    grow = (r,) + (1,) * (summed.dim() - 1)
    return torch.where(is_count, 0.0, bad), torch.where(is_count.view(grow), values, summed), nz, nnz


def fold_group(key: MatmulKey | ConvKey, a_pending: list, b_pending: list) -> tuple[torch.Tensor, ...]:
    """Terms of the R records of one group, each a float64 (R,) tensor:
    ``a_bad, b_bad, a_work, b_work, ab_work, input_nnz, input_events``.

    ``*_bad`` is 0 iff that operand is a spike (or count) tensor; ``*_work`` times the host
    ``*_mult`` is its ACs if it is the only spike operand; ``ab_work`` is the ACs (coincidences) if
    both are. ``input_events``: ``input_nnz``, but a count tensor's values instead of its non-zeros.
    """
    ra, rb, device = key.a_role, key.b_role, key.device
    r = len(a_pending) if ra != DENSE else len(b_pending)
    zero = torch.zeros(r, dtype=torch.float64, device=device)
    one = torch.ones(r, dtype=torch.float64, device=device)
    a_bad = b_bad = one
    a_work = b_work = ab_work = in_nnz = a_nnz = zero
    a_count = b_count = None  # non-zeros of a count operand (its work and events are its values)
    both = ra != DENSE and rb != DENSE
    if isinstance(key, MatmulKey):
        batch, m, k, n = key.shape
        fa, fb = key.a_form, key.b_form
        if ra != DENSE:
            a_bad, a_sum, _, a_count = _side_terms(
                a_pending, ra, fa, (batch, m, k), (1,) if both else None
            )
        if rb != DENSE:
            b_bad, b_sum, _, b_count = _side_terms(
                b_pending, rb, fb, (batch, k, n), (2,) if both else None
            )
        if both:  # a_sum, b_sum: (R, batch, k) non-zeros of A and of B per inner index
            a_work, b_work = a_sum.sum(dim=(1, 2)), b_sum.sum(dim=(1, 2))
            ab_work = (a_sum * b_sum).sum(dim=(1, 2))
        else:
            if ra != DENSE:
                a_work = a_sum
            if rb != DENSE:
                b_work = b_sum
        a_nnz = a_work
    else:
        x_shape, w_shape, out_spatial = key.x_shape, key.w_shape, key.out_spatial
        stride, padding, dilation = key.stride, key.padding, key.dilation
        transposed, groups = key.transposed, key.groups
        fx, fw = key.a_form, key.b_form
        nz_x = nz_w = None
        if ra != DENSE:
            # positions: (R, spatial...) non-zeros per input position
            a_bad, positions, nz_x, a_count = _side_terms(a_pending, ra, fx, x_shape, (0, 1))
            fmap = conv_fanout_map(
                x_shape[2:], out_spatial, w_shape[2:], stride, padding, dilation, transposed, device
            )
            spatial = tuple(range(1, len(x_shape) - 1))
            a_work = (positions * fmap).sum(dim=spatial)
            a_nnz = positions.sum(dim=spatial)
        if rb != DENSE:
            b_bad, b_work, nz_w, b_count = _side_terms(b_pending, rb, fw, w_shape, None)
        if both:
            # Both operands may be spikes (rare: binary/ternary weights, or an activation used as
            # the weight): count coincidences with a real convolution of the two masks.
            ab_work = torch.stack(
                [
                    _mask_coincidences(
                        xa.view(x_shape), wb.view(w_shape), out_spatial, stride, padding, dilation,
                        transposed, groups,
                    )
                    for xa, wb in zip(nz_x, nz_w, strict=True)
                ]
            )
    in_events = zero
    if ra == INPUT:
        in_nnz, in_events = (a_nnz if a_count is None else a_count), a_nnz
    if rb == INPUT:
        b_nnz = b_work if b_count is None else b_count
        in_nnz = b_nnz if ra != INPUT else in_nnz + b_nnz
        in_events = b_work if ra != INPUT else in_events + b_work
    return a_bad, b_bad, a_work, b_work, ab_work, in_nnz, in_events


def finalise(
    terms: list[torch.Tensor], a_mult: torch.Tensor, b_mult: torch.Tensor, dense: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """MACs, ACs and input non-zeros per op (int64) from ``fold_group`` terms and host columns (float64)."""
    a_bad, b_bad, a_work, b_work, ab_work, input_nnz, _ = terms
    a = (a_bad == 0).double()
    b = (b_bad == 0).double()
    na, nb = 1 - a, 1 - b
    macs = dense * na * nb
    acs = a * b * ab_work + a * nb * a_work * a_mult + na * b * b_work * b_mult
    return macs.round().long(), acs.round().long(), input_nnz.round().long()
