"""Where counts accumulate while profiling: host integers and batched device records.

Shape-only counts (dense MACs, norm/softmax/scale/elementwise/membrane ops, neuron outputs)
are Python ints, exact at any size. Value-dependent counts (MAC/AC split, non-zeros, spikes)
stay on the device; every ``FOLD_EVERY`` records they are reduced into per-layer int64
accumulators with a few bulk ops, and ``read`` moves them to the host once.

Neuron outputs are kept by reference until ``flush_spikes`` (the end of each root forward)
and then counted in one batch per layer (the T steps of a layer share a shape), which costs
far fewer small device ops than counting every call on its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from spikeprof.errors import SpikeprofError
from spikeprof.profiler import rules
from spikeprof.profiler.synaptic import FIELDS, FLOAT32_EXACT, OpTerms, finalise

FOLD_EVERY = 2048

# Host columns per layer.
OTHER_INDEX = {name: 2 * i for i, name in enumerate(rules.OTHER_COLUMNS)}  # adds at i, mults at i + 1
DENSE_MACS = 2 * len(rules.OTHER_COLUMNS)
INPUT_NUMEL = DENSE_MACS + 1
SYNAPTIC_OPS = DENSE_MACS + 2
NEURON_OUTPUTS = DENSE_MACS + 3
HOST_COLUMNS = DENSE_MACS + 4


@dataclass
class RawTotals:
    """Everything counted, as host ints: ``host[layer][column]``, ``synaptic[layer] = [macs, acs,
    input_nnz]``, ``steps[(layer, t)] = [numel, pos, neg]``."""

    host: list[list[int]]
    synaptic: list[list[int]]
    steps: dict[tuple[int, int], list[int]] = field(default_factory=dict)


class Counters:
    """Accumulators for ``n_layers`` module scopes."""

    def __init__(self, n_layers: int):
        self.n_layers = n_layers
        self.host = [[0] * HOST_COLUMNS for _ in range(n_layers)]
        self._syn_fields: dict[str, list[torch.Tensor]] = {name: [] for name in FIELDS}
        self._syn_host: list[tuple[int, int, int, int]] = []  # layer, dense MACs, a_mult, b_mult
        self._syn_acc: torch.Tensor | None = None  # (n_layers, 3): macs, acs, input nnz
        self._step_key: dict[tuple[int, int], int] = {}
        self._step_numel: list[int] = []
        self._spk_pending: dict[int, list[tuple[torch.Tensor, int, int]]] = {}  # layer -> (spk, key, version)
        self._pending_calls = 0
        self._spk_nnz: list[torch.Tensor] = []  # per neuron call: number of non-zero outputs
        self._spk_net: list[torch.Tensor] = []  # per neuron call: (+1 count) - (-1 count)
        self._spk_keys: list[int] = []
        self._spk_acc: torch.Tensor | None = None  # (n_keys, 2): +1 and -1 spikes

    def add_other(self, layer: int, column: str, adds: int, mults: int) -> None:
        row, i = self.host[layer], OTHER_INDEX[column]
        row[i] += adds
        row[i + 1] += mults

    def add_synaptic(self, layer: int, op: OpTerms) -> None:
        row = self.host[layer]
        row[DENSE_MACS] += op.dense_macs
        row[INPUT_NUMEL] += op.input_numel
        row[SYNAPTIC_OPS] += 1
        fields = self._syn_fields
        fields["a_bad"].append(op.a_bad)
        fields["b_bad"].append(op.b_bad)
        fields["a_work"].append(op.a_work)
        fields["b_work"].append(op.b_work)
        fields["ab_work"].append(op.ab_work)
        fields["input_nnz"].append(op.input_nnz)
        self._syn_host.append((layer, op.dense_macs, op.a_mult, op.b_mult))
        if len(self._syn_host) >= FOLD_EVERY:
            self._fold_synaptic()

    def add_spikes(self, layer: int, t: int, spikes: torch.Tensor) -> None:
        """One neuron call at time step ``t`` emitted ``spikes`` (counted at the next ``flush_spikes``)."""
        numel = spikes.numel()
        key = self._step_key.get((layer, t))
        if key is None:
            key = self._step_key[(layer, t)] = len(self._step_numel)
            self._step_numel.append(0)
        self._step_numel[key] += numel
        self.host[layer][NEURON_OUTPUTS] += numel
        self._spk_pending.setdefault(layer, []).append((spikes, key, spikes._version))
        self._pending_calls += 1
        if self._pending_calls >= FOLD_EVERY:
            self.flush_spikes()

    def flush_spikes(self) -> None:
        """Count the pending neuron outputs: +1s minus -1s and non-zeros per call, one batch per layer.

        ``sign`` keeps graded spikes countable; float sums of 0/+-1 values are exact (float64
        for calls of 2^24 outputs or more).
        """
        for layer, items in self._spk_pending.items():
            tensors = [spk for spk, _, _ in items]
            for spk, _, version in items:
                if spk._version != version:
                    raise SpikeprofError(
                        f"the output of spiking neuron layer {layer} was changed in place before the "
                        "profiler counted it; return a new tensor from the neuron instead"
                    )
            shape = tensors[0].shape
            groups = [tensors] if all(t.shape == shape for t in tensors) else [[t] for t in tensors]
            for group in groups:
                batch = torch.stack([t.reshape(-1) for t in group])  # (calls, outputs), a copy
                wide = torch.float64 if batch.shape[1] >= FLOAT32_EXACT else None
                sign = batch.sign_()
                self._spk_net.append(sign.sum(dim=1, dtype=wide))
                self._spk_nnz.append(sign.abs_().sum(dim=1, dtype=wide))
            self._spk_keys.extend(key for _, key, _ in items)
        self._spk_pending.clear()
        self._pending_calls = 0
        if len(self._spk_keys) >= FOLD_EVERY:
            self._fold_spikes()

    def _fold_synaptic(self) -> None:
        if not self._syn_host:
            return
        device = self._syn_fields["a_bad"][0].device
        # torch.stack promotes mixed float dtypes to float64, where these integers are exact.
        columns = {
            name: torch.stack([v.to(device) for v in values]).double()
            for name, values in self._syn_fields.items()
        }
        host = torch.tensor(self._syn_host, dtype=torch.int64)
        layers = host[:, 0].to(device)
        dense, a_mult, b_mult = (host[:, i].to(device=device, dtype=torch.float64) for i in (1, 2, 3))
        macs, acs, nnz = finalise(columns, a_mult, b_mult, dense)
        if self._syn_acc is None:
            self._syn_acc = torch.zeros(self.n_layers, 3, dtype=torch.int64, device=device)
        self._syn_acc.index_add_(0, layers, torch.stack([macs, acs, nnz], dim=1))
        self._syn_fields = {name: [] for name in FIELDS}
        self._syn_host = []

    def _fold_spikes(self) -> None:
        if not self._spk_keys:
            return
        device = self._spk_nnz[0].device
        nnz = torch.cat([v.to(device).double() for v in self._spk_nnz])
        net = torch.cat([v.to(device).double() for v in self._spk_net])
        pos_neg = torch.stack([(nnz + net) / 2, (nnz - net) / 2], dim=1).round().long()
        keys = torch.tensor(self._spk_keys, dtype=torch.int64, device=device)
        acc = torch.zeros(len(self._step_numel), 2, dtype=torch.int64, device=device)
        if self._spk_acc is not None:
            acc[: self._spk_acc.shape[0]] = self._spk_acc.to(device)
        self._spk_acc = acc.index_add_(0, keys, pos_neg)
        self._spk_nnz, self._spk_net, self._spk_keys = [], [], []

    def read(self) -> RawTotals:
        """Fold what is pending and copy the totals to the host (the only host sync)."""
        self._fold_synaptic()
        self.flush_spikes()
        self._fold_spikes()
        synaptic = self._syn_acc.tolist() if self._syn_acc is not None else [[0, 0, 0]] * self.n_layers
        spikes = self._spk_acc.tolist() if self._spk_acc is not None else []
        steps = {
            (layer, t): [self._step_numel[key], *spikes[key]] for (layer, t), key in self._step_key.items()
        }
        return RawTotals([row[:] for row in self.host], synaptic, steps)
