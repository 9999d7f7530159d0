"""Where counts accumulate while profiling: host integers and batched device records.

Shape-only counts (dense MACs, norm/softmax/scale/elementwise/membrane ops, neuron outputs)
are Python ints, exact at any size. Value-dependent counts (MAC/AC split, non-zeros, spikes)
are deferred: synaptic ops leave operand copies or counts grouped by op site (``synaptic``),
neuron outputs are counted at once (``nonzero``) or kept by reference, by layer and shape. When
``FOLD_EVERY`` records or ``FOLD_BYTES`` of held tensors are pending (or on ``read``) they
are reduced into per-layer int64 device accumulators with a few bulk ops per group: the same
op site or neuron layer across many forwards is one batch, which costs far fewer small device
ops than counting every call on its own. ``read`` moves the totals to the host once.

Memory traffic (``traffic``): the dense-dataflow bytes are host ints per layer; the event
dataflow's are extra columns of the same synaptic fold; a neuron's bytes per step are host ints.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import torch

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import nonzero, rules
from spikeprof.profiler.records import SynapticRecord
from spikeprof.profiler.synaptic import FLOAT32_EXACT, finalise, fold_group
from spikeprof.profiler.traffic import FOLD_COLUMNS, event_terms

FOLD_EVERY = 2048  # pending records (synaptic ops + neuron calls)
FOLD_BYTES = 64 * 2**20  # pending held tensors, bytes
# Records are stacked into batches of at most this many elements (one oversized record alone):
# small batches stay in the CPU cache, where each elementwise pass is about twice as fast.
BATCH_ELEMENTS = 2**16


def _held(pending) -> torch.Tensor:
    """The largest tensor a pending operand holds: its copy, or its reduced non-zero counts."""
    return pending if isinstance(pending, torch.Tensor) else pending[1]


def _batches(items: list, numel: int) -> list[slice]:
    """Slices of ``items`` (each ``numel`` elements) for batches of at most ``BATCH_ELEMENTS``."""
    step = max(1, BATCH_ELEMENTS // max(numel, 1))
    return [slice(i, i + step) for i in range(0, len(items), step)]

# Host columns per layer (private: the hot path adds into plain lists; ``read`` names them).
_OTHER_INDEX = {name: 2 * i for i, name in enumerate(rules.OTHER_COLUMNS)}  # adds at i, mults at i + 1
_DENSE_MACS = 2 * len(rules.OTHER_COLUMNS)
_INPUT_NUMEL = _DENSE_MACS + 1
_SYNAPTIC_OPS = _DENSE_MACS + 2
_NEURON_OUTPUTS = _DENSE_MACS + 3
_BYTES = _DENSE_MACS + 4  # dense-dataflow weights (bias included, x steps), inputs, outputs; bias bytes
_HOST_COLUMNS = _BYTES + 4


class LayerTotals(NamedTuple):
    """Everything counted for one module row, as host ints."""

    other: dict[str, tuple[int, int]]  # column of ``rules.OTHER_COLUMNS`` -> (adds, mults)
    dense_macs: int
    input_numel: int
    synaptic_ops: int
    neuron_outputs: int
    macs: int
    acs: int
    input_nnz: int
    dense_bytes: tuple[int, int, int, int]  # synaptic weights (bias included), inputs, outputs; bias
    event_bytes: tuple[int, ...]  # ``traffic.event_terms`` columns, summed


class StepTotals(NamedTuple):
    """Spike counts of one neuron row at one time step."""

    numel: int
    pos: int
    neg: int
    nbytes: int  # outputs x itemsize
    events: int | None = None  # count neurons: the sum of the outputs (None: pos + neg)


@dataclass
class RawTotals:
    """``layers[row]``, and ``steps[(row, t)]`` for the neuron rows and time steps seen."""

    layers: list[LayerTotals]
    steps: dict[tuple[int, int], StepTotals] = field(default_factory=dict)


@dataclass(slots=True)
class _SynGroup:
    """Pending records of one group key, column-wise (in record order)."""

    layers: list[int] = field(default_factory=list)
    dense: list[int] = field(default_factory=list)
    a_mult: list[int] = field(default_factory=list)
    b_mult: list[int] = field(default_factory=list)
    a_pending: list = field(default_factory=list)
    b_pending: list = field(default_factory=list)
    op_bytes: list = field(default_factory=list)  # ``records.OpBytes`` rows, params x steps per call


@dataclass(slots=True)
class _SpikeGroup:
    """Pending neuron outputs of one (layer, shape, steps per call, device)."""

    spikes: list[torch.Tensor] = field(default_factory=list)
    step_keys: list[int] = field(default_factory=list)
    versions: list[int] = field(default_factory=list)


class Counters:
    """Accumulators for ``n_layers`` module scopes.

    ``outside()``: a context in which the folds' own device ops run uncounted (the dispatch
    mode's ``outside`` while profiling, else nothing). ``modules[row]``: the module of each row,
    whose ``steps_per_call`` (absent = 1) scales the weight reads of its synaptic ops.
    """

    def __init__(
        self,
        n_layers: int,
        outside: Callable[[], contextlib.AbstractContextManager],
        modules: Sequence[object] | None = None,
    ):
        self.n_layers = n_layers
        self.modules = modules
        self.host = [[0] * _HOST_COLUMNS for _ in range(n_layers)]
        self.outside = outside
        self._pending = 0  # records not yet folded
        self._pending_bytes = 0
        self._syn_groups: dict[tuple, _SynGroup] = {}
        self._syn_acc: torch.Tensor | None = None  # (n_layers, 3): macs, acs, input nnz
        self._step_key: dict[tuple[int, int], int] = {}
        self._step_numel: list[int] = []
        self._step_bytes: list[int] = []
        self._step_pos: list[int] = []  # +1 and -1 spikes counted on the host (``nonzero.spike_counts``)
        self._step_neg: list[int] = []
        self._step_events: dict[int, int] = {}  # count neurons: sum of the outputs per step key
        self._spk_pending: dict[tuple, _SpikeGroup] = {}
        self._spk_acc: torch.Tensor | None = None  # (n_keys, 2): +1 and -1 spikes

    def add_other(self, layer: int, column: str, adds: int, mults: int) -> None:
        row, i = self.host[layer], _OTHER_INDEX[column]
        row[i] += adds
        row[i + 1] += mults

    def add_synaptic(self, layer: int, record: SynapticRecord, bias_bytes: int = 0) -> None:
        """One synaptic op (``synaptic.matmul_record`` / ``conv_record``), with ``bias_bytes`` of bias."""
        row = self.host[layer]
        row[_DENSE_MACS] += record.dense
        row[_INPUT_NUMEL] += record.in_numel
        row[_SYNAPTIC_OPS] += 1
        op_bytes = record.traffic
        steps = 1 if self.modules is None else self.modules[layer].__dict__.get("steps_per_call", 1)
        if steps != 1:
            if type(steps) is not int or steps < 1:
                raise SpikeprofError(
                    f"layer {layer} ({type(self.modules[layer]).__name__}) has steps_per_call={steps!r}; "
                    "it must be a positive int"
                )
            op_bytes = (steps * op_bytes.params, *op_bytes[1:])  # a plain tuple: _replace is slow
        row[_BYTES] += op_bytes[0] + steps * bias_bytes
        row[_BYTES + 1] += op_bytes[1]
        row[_BYTES + 2] += op_bytes[2]
        row[_BYTES + 3] += steps * bias_bytes
        group = self._syn_groups.get(record.key)
        if group is None:
            group = self._syn_groups[record.key] = _SynGroup()
        group.layers.append(layer)
        group.dense.append(record.dense)
        group.a_mult.append(record.a_mult)
        group.b_mult.append(record.b_mult)
        group.op_bytes.append(op_bytes)
        nbytes = 0
        if record.a_pending is not None:
            group.a_pending.append(record.a_pending)
            nbytes += _held(record.a_pending).nbytes
        if record.b_pending is not None:
            group.b_pending.append(record.b_pending)
            nbytes += _held(record.b_pending).nbytes
        self._pending += 1
        self._pending_bytes += nbytes
        if self._pending >= FOLD_EVERY or self._pending_bytes >= FOLD_BYTES:
            self.fold()

    def add_spikes(
        self, layer: int, t: int, spikes: torch.Tensor, steps: int = 1
    ) -> tuple[bool, bool] | None:
        """A neuron call emitted ``spikes`` for time steps ``t .. t + steps - 1``, stacked along dim 0
        in equal blocks (counted now or at the next fold). Returns (non-zero magnitudes differ, some
        output is negative) when counted now, else None."""
        numel = spikes.numel()
        per_step = numel // steps
        step_bytes = per_step * spikes.element_size()
        keys = []
        for step in range(t, t + steps):
            key = self._step_key.get((layer, step))
            if key is None:
                key = self._step_key[(layer, step)] = len(self._step_numel)
                self._step_numel.append(0)
                self._step_bytes.append(0)
                self._step_pos.append(0)
                self._step_neg.append(0)
            self._step_numel[key] += per_step
            self._step_bytes[key] += step_bytes
            keys.append(key)
        self.host[layer][_NEURON_OUTPUTS] += numel
        counted = nonzero.spike_counts(spikes, steps)
        if counted is not None:  # counted now, in one read: nothing to hold for the fold
            nzs, negs, multivalued = counted
            for key, nz, neg in zip(keys, nzs, negs, strict=True):
                self._step_pos[key] += nz - neg
                self._step_neg[key] += neg
            return multivalued, any(negs)
        group_key = (layer, spikes.shape, steps, spikes.device)
        group = self._spk_pending.get(group_key)
        if group is None:
            group = self._spk_pending[group_key] = _SpikeGroup()
        group.spikes.append(spikes)
        group.step_keys.extend(keys)
        group.versions.append(spikes._version)
        self._pending += 1
        self._pending_bytes += numel * spikes.element_size()
        if self._pending >= FOLD_EVERY or self._pending_bytes >= FOLD_BYTES:
            self.fold()
        return None

    def add_events(self, layer: int, t: int, sums: torch.Tensor) -> None:
        """Count neuron ``layer``'s events (sums of its outputs) at steps ``t, t + 1, ...`` (after
        ``add_spikes`` of the same call)."""
        for step, value in enumerate(sums.tolist(), start=t):
            key = self._step_key[(layer, step)]
            self._step_events[key] = self._step_events.get(key, 0) + round(value)

    def fold(self) -> None:
        """Count everything pending into the device accumulators (no host sync)."""
        with self.outside():
            self._fold_spikes()
            self._fold_synaptic()
        self._pending = 0
        self._pending_bytes = 0

    def _fold_synaptic(self) -> None:
        if not self._syn_groups:
            return
        terms: list[list[torch.Tensor]] = [[] for _ in range(7)]
        host: list[list[int]] = [[], [], [], []]  # layer, dense MACs, a_mult, b_mult; in fold order
        op_bytes: list = []
        device = next(iter(self._syn_groups)).device
        for key, group in self._syn_groups.items():
            a_copies, b_copies = group.a_pending, group.b_pending
            numel = (_held(a_copies[0]).numel() if a_copies else 0) + (
                _held(b_copies[0]).numel() if b_copies else 0
            )
            for part in _batches(group.layers, numel):
                values = fold_group(key, a_copies[part], b_copies[part])
                for column, value in zip(terms, values, strict=True):
                    column.append(value.to(device))
            columns = (group.layers, group.dense, group.a_mult, group.b_mult)
            for column, values in zip(host, columns, strict=True):
                column.extend(values)
            op_bytes.extend(group.op_bytes)
        self._syn_groups = {}
        host_cols = torch.tensor(host, dtype=torch.int64)
        layers = host_cols[0].to(device)
        dense, a_mult, b_mult = (host_cols[i].to(device=device, dtype=torch.float64) for i in (1, 2, 3))
        cat = [torch.cat(column) if len(column) > 1 else column[0] for column in terms]
        macs, acs, nnz = finalise(cat, a_mult, b_mult, dense)
        traffic = event_terms(cat, a_mult, b_mult, torch.tensor(op_bytes, dtype=torch.float64).to(device))
        counts = torch.cat([torch.stack([macs, acs, nnz], dim=1), traffic.round().long()], dim=1)
        if self._syn_acc is None:
            self._syn_acc = torch.zeros(self.n_layers, counts.shape[1], dtype=torch.int64, device=device)
        self._syn_acc.index_add_(0, layers, counts.to(self._syn_acc.device))

    def _fold_spikes(self) -> None:
        """Count pending neuron outputs: +1s minus -1s and non-zeros per step of each call, batched
        by layer, shape and steps per call.

        ``sign`` keeps graded spikes countable; float sums of 0/+-1 values are exact (float64
        for calls of 2^24 outputs or more).
        """
        if not self._spk_pending:
            return
        nets, nnzs, keys = [], [], []
        device = None
        for (layer, _, steps, dev), group in self._spk_pending.items():
            tensors = group.spikes
            for spk, version in zip(tensors, group.versions, strict=True):
                if spk._version != version:
                    raise SpikeprofError(
                        f"the output of spiking neuron layer {layer} was changed in place before the "
                        "profiler counted it; return a new tensor from the neuron instead"
                    )
            device = device or dev
            per_step = tensors[0].numel() // steps
            wide = torch.float64 if per_step >= FLOAT32_EXACT else None
            for part in _batches(tensors, tensors[0].numel()):
                batch = torch.stack(tensors[part]).view(-1, per_step)  # (calls x steps, outputs), a copy
                sign = batch.sign_()
                nets.append(sign.sum(dim=1, dtype=wide).to(device=device, dtype=torch.float64))
                nnzs.append(sign.abs_().sum(dim=1, dtype=wide).to(device=device, dtype=torch.float64))
            keys.extend(group.step_keys)
        self._spk_pending = {}
        nnz, net = torch.cat(nnzs), torch.cat(nets)
        pos_neg = torch.stack([(nnz + net) / 2, (nnz - net) / 2], dim=1).round().long()
        index = torch.tensor(keys, dtype=torch.int64, device=device)
        acc = torch.zeros(len(self._step_numel), 2, dtype=torch.int64, device=device)
        if self._spk_acc is not None:
            acc[: self._spk_acc.shape[0]] = self._spk_acc.to(device)
        self._spk_acc = acc.index_add_(0, index, pos_neg)

    def read(self) -> RawTotals:
        """Fold what is pending and copy the totals to the host (the only host sync)."""
        self.fold()
        width = 3 + FOLD_COLUMNS
        synaptic = self._syn_acc.tolist() if self._syn_acc is not None else [[0] * width] * self.n_layers
        spikes = self._spk_acc.tolist() if self._spk_acc is not None else []
        spikes += [[0, 0]] * (len(self._step_numel) - len(spikes))  # steps only the host counted
        steps = {
            (layer, t): StepTotals(
                self._step_numel[key],
                spikes[key][0] + self._step_pos[key],
                spikes[key][1] + self._step_neg[key],
                self._step_bytes[key],
                self._step_events.get(key),
            )
            for (layer, t), key in self._step_key.items()
        }
        layers = [
            LayerTotals(
                {col: (row[i], row[i + 1]) for col, i in _OTHER_INDEX.items()},
                row[_DENSE_MACS],
                row[_INPUT_NUMEL],
                row[_SYNAPTIC_OPS],
                row[_NEURON_OUTPUTS],
                *syn[:3],
                tuple(row[_BYTES : _BYTES + 4]),
                tuple(syn[3:]),
            )
            for row, syn in zip(self.host, synaptic, strict=True)
        ]
        return RawTotals(layers, steps)
