"""What a profiling run counted: per-layer and per-time-step totals, exact integers.

All counts are totals over every call made while the profiler was active (a shared module's
calls add up in its one row); divide by ``ProfileResult.forwards`` for per-forward (per
decision) figures. Ops are attributed to the innermost running module, so the rows of a
result partition the model's work: summing a column over layers gives the model total.

* ``dense_macs``: multiply-accumulates of the dense computation (fvcore's convention: one
  MAC per multiply-add, padding positions included); FLOPs would be 2 x this, not reported.
* ``macs``: the MACs actually needed (ops with no spike operand); ``acs``: accumulates driven
  by spike operands (value-aware, see ``spikeprof.profiler.synaptic``). A spiking net's
  stateless layers run over all T steps, so its counts already include T.
* ``norm_ops``, ``softmax_ops``, ``scale_ops``, ``neuron_ops``, ``elementwise_ops``: other
  arithmetic in elementary operations (adds + multiplies; costs per op in ``rules`` and
  ``spikes``); ``other_adds`` / ``other_mults`` split their sum for the energy model.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

from spikeprof.errors import SpikeprofError, check_choice

DATAFLOWS = ("dense", "event")  # see ``spikeprof.profiler.traffic``
NORMALISATIONS = ("sample", "forward", "step", "total")
TABLES = ("layers", "steps")
#: Integer columns of ``to_frame()`` that ``per=`` divides (counts); the rest are ratios or labels.
COUNT_FIELDS = ("dense_macs", "macs", "acs", "synaptic_ops", "input_nnz", "input_numel", "norm_ops",
                "softmax_ops", "scale_ops", "neuron_ops", "elementwise_ops", "other_adds", "other_mults",
                "neuron_outputs", "spikes_pos", "spikes_neg", "events")
STEP_COUNT_FIELDS = ("neuron_outputs", "spikes_pos", "spikes_neg", "events")


def _ratio(num: int, den: int) -> float:
    return num / den if den else math.nan


class _SpikeRates:
    """Density (count_nonzero / numel, so +1 and -1 never cancel) and +1 / -1 rates; NaN without outputs."""

    spikes_pos: int
    spikes_neg: int
    neuron_outputs: int

    @property
    def density(self) -> float:
        return _ratio(self.spikes_pos + self.spikes_neg, self.neuron_outputs)

    @property
    def pos_rate(self) -> float:
        return _ratio(self.spikes_pos, self.neuron_outputs)

    @property
    def neg_rate(self) -> float:
        return _ratio(self.spikes_neg, self.neuron_outputs)

    @property
    def events_per_neuron_step(self) -> float:
        """Spike events per output: ``density`` for binary and ternary neurons; for count neurons (0..n
        spikes per step) the mean count, ``events / neuron_outputs``."""
        return _ratio(self.events, self.neuron_outputs)


@dataclass(frozen=True)
class Traffic:
    """Memory traffic of one layer, time step or model under one dataflow, in bytes by category
    (``fallback_ops``: a count of synaptic ops that fell back to the dense rule)."""

    weights: int = 0  # weights and biases read (event: also the other operand of a spike product)
    inputs: int = 0  # input activations read
    outputs: int = 0  # outputs / spikes written
    state: int = 0  # neuron membranes read + written (event: also the synaptic accumulators' RMW)
    spikes_routed: int = 0  # spike events x address bytes
    fallback_ops: int = 0

    @property
    def total(self) -> int:
        """All bytes moved (``fallback_ops`` is a count, not bytes)."""
        return self.weights + self.inputs + self.outputs + self.state + self.spikes_routed

    def __add__(self, other: Traffic) -> Traffic:
        return Traffic(*(getattr(self, f.name) + getattr(other, f.name) for f in fields(self)))


def _no_traffic() -> dict[str, Traffic]:
    return {}


@dataclass(frozen=True)
class OpGroup:
    """Element counts of one group of a layer's synaptic ops, totals over its calls (see ``Synapses``).

    ``events`` are the non-zeros of the ops' activation operands (+1 and -1 alike); ``acs`` the
    accumulates of the exact fan-outs (or coincidences); ``taps`` and the two ``lemaire_*``
    columns describe Lemaire et al.'s fan-out approximation (convolutions: per input event
    C_out / groups x prod(k) weights and membranes, C_out / groups x prod(ceil(k / s))
    accumulates, whatever the stride, padding and edges; other products: the exact fan-out).
    """

    ops: int = 0  # synaptic ops
    steps: int = 0  # time steps the ops ran (steps_per_call of each op that reads parameters; else 1)
    events: int = 0  # non-zeros of the activation operands (input events)
    acs: int = 0  # accumulates, exact (events x exact fan-out, or coincidences)
    macs: int = 0  # dense multiply-accumulates of the ops (dense_macs)
    inputs: int = 0  # activation operand elements
    outputs: int = 0  # output elements
    param_bytes: int = 0  # parameter operand bytes, bias excluded, read once per time step (dense rule)
    conv_events: int = 0  # ``events`` of the convolutions among the ops
    conv_inputs: int = 0  # ``inputs`` of the convolutions
    conv_macs: int = 0  # ``macs`` of the convolutions
    taps: int = 0  # sum over convolution ops of C_out / groups x prod(kernel)
    lemaire_weight_uses: int = 0  # convolutions: events x C_out / groups x prod(k); else ``acs``
    lemaire_acs: int = 0  # convolutions: events x C_out / groups x prod(ceil(k / s)); else ``acs``

    def __add__(self, other: OpGroup) -> OpGroup:
        return OpGroup(*(getattr(self, f.name) + getattr(other, f.name) for f in fields(self)))


@dataclass(frozen=True)
class Synapses:
    """A layer's synaptic ops in four groups, by the event dataflow's rule (``traffic``) and operands.

    ``event_*``: an activation operand is a spike tensor (binary or ternary); ``dense_*``: none is
    (real-valued inputs, the dense rule). ``*_weights``: an operand is a parameter (Linear, Conv,
    functional projections); ``*_products``: both operands are activations (attention Q K^T, A V).
    """

    event_weights: OpGroup = field(default_factory=OpGroup)
    event_products: OpGroup = field(default_factory=OpGroup)
    dense_weights: OpGroup = field(default_factory=OpGroup)
    dense_products: OpGroup = field(default_factory=OpGroup)


@dataclass(frozen=True)
class StepProfile(_SpikeRates):
    """Spike counts of one neuron layer at time step ``t``, summed over sequences and batch."""

    t: int
    neuron_outputs: int
    spikes_pos: int
    spikes_neg: int
    # {dataflow: Traffic} of this step: the neurons' state and outputs / spikes, bytes
    traffic: Mapping[str, Traffic] = field(default_factory=_no_traffic, hash=False)
    events: int = 0  # spike events: pos + neg, or the sum of a count neuron's outputs


@dataclass(frozen=True)
class LayerProfile(_SpikeRates):
    """Totals for one module (by fully-qualified name), over all its calls."""

    name: str
    kind: str  # the module's class name
    spike_kind: str | None  # "binary" / "ternary" / "count" for spiking neurons, else None
    calls: int
    neuron_steps: int  # time steps a neuron ran (calls, or T per multi-step call); 0 for other layers
    dense_macs: int = 0
    macs: int = 0
    acs: int = 0
    synaptic_ops: int = 0  # how many matmul/conv/attention ops were counted
    input_nnz: int = 0
    input_numel: int = 0
    norm_ops: int = 0
    softmax_ops: int = 0
    scale_ops: int = 0
    neuron_ops: int = 0
    elementwise_ops: int = 0
    other_adds: int = 0
    other_mults: int = 0
    neuron_outputs: int = 0
    spikes_pos: int = 0
    spikes_neg: int = 0
    events: int = 0  # spike events: pos + neg, or the sum of a count neuron's outputs
    reset_per_spike: tuple[int, int] = (0, 0)  # (adds, mults) of a neuron's reset per non-zero output
    neuron_model: str = ""  # the update model its membrane cost is counted with (``frameworks``)
    steps: tuple[StepProfile, ...] = field(default=())
    traffic: Mapping[str, Traffic] = field(default_factory=_no_traffic, hash=False)  # {dataflow: bytes}
    synapses: Synapses = field(default_factory=Synapses)  # element counts by op group (energy models)

    @property
    def other_ops(self) -> int:
        return self.other_adds + self.other_mults

    @property
    def is_neuron(self) -> bool:
        return self.spike_kind is not None

    @property
    def neurons(self) -> float:
        """Outputs per time step (layer size x batch); NaN for non-neuron layers."""
        return _ratio(self.neuron_outputs, self.neuron_steps) if self.is_neuron else math.nan


    @property
    def input_density(self) -> float:
        """Non-zero fraction of the activation operands of this layer's synaptic ops; NaN if none."""
        return _ratio(self.input_nnz, self.input_numel)


@dataclass(frozen=True)
class UnclassifiedOp:
    """An aten op with no counting rule: it ran and is *not* in any count."""

    layer: str
    op: str
    calls: int


@dataclass(frozen=True)
class ProfileResult:
    """Everything one profiler counted for one model."""

    model: str
    forwards: int
    layers: tuple[LayerProfile, ...]
    unclassified: tuple[UnclassifiedOp, ...] = ()
    samples: int | None = None  # samples profiled (``profile_model``); None: unknown
    nonfinite_layers: tuple[str, ...] = ()  # layers whose parameters hold NaN or inf (counts meaningless)

    def layer(self, name: str) -> LayerProfile:
        for layer in self.layers:
            if layer.name == name:
                return layer
        raise KeyError(f"no layer {name!r}; layers: {', '.join(lay.name for lay in self.layers)}")

    def total(self, column: str) -> int:
        """Sum of an integer column over all layers (e.g. ``"acs"``)."""
        return sum(getattr(layer, column) for layer in self.layers)

    def traffic(self, dataflow: str = "event") -> Traffic:
        """Memory traffic of the whole model under ``dataflow`` (``"dense"`` / ``"event"``), bytes."""
        check_choice("dataflow", dataflow, DATAFLOWS)
        return sum((layer.traffic.get(dataflow, Traffic()) for layer in self.layers), Traffic())

    def traffic_per_step(self, dataflow: str = "event") -> dict[int, Traffic]:
        """{time step t: neuron layers' traffic at t} under ``dataflow`` (synaptic layers have totals
        per layer only, see ``spikeprof.profiler.traffic``)."""
        check_choice("dataflow", dataflow, DATAFLOWS)
        per_step: dict[int, Traffic] = {}
        for layer in self.neuron_layers:
            for step in layer.steps:
                per_step[step.t] = per_step.get(step.t, Traffic()) + step.traffic.get(dataflow, Traffic())
        return dict(sorted(per_step.items()))

    @property
    def neuron_layers(self) -> tuple[LayerProfile, ...]:
        return tuple(layer for layer in self.layers if layer.is_neuron)

    @property
    def density(self) -> float:
        """Global spike density: all non-zero spikes / all neuron outputs, every layer and step."""
        spikes = sum(lay.spikes_pos + lay.spikes_neg for lay in self.neuron_layers)
        return _ratio(spikes, sum(lay.neuron_outputs for lay in self.neuron_layers))

    @property
    def time_steps(self) -> int:
        """Time steps of the longest neuron sequence seen (max t + 1); 0 without neurons."""
        return max((step.t + 1 for lay in self.neuron_layers for step in lay.steps), default=0)

    def divisor(self, per: str | None = None) -> int:
        """What counts are divided by for ``per`` (``NORMALISATIONS``; None: ``"sample"`` when
        ``samples`` is known, else ``"forward"``): samples, root calls (``forwards``; in a manual
        sequence one per time step), samples x ``time_steps``, or 1 (totals)."""
        per = self.default_per if per is None else check_choice("per", per, NORMALISATIONS)
        if per == "total":
            return 1
        if per == "forward":
            return max(self.forwards, 1)
        units = self.samples
        if units is None:
            raise SpikeprofError(
                f'per="{per}" needs the number of samples, which this result does not know '
                '(profile_model sets it); use per="forward" or "total"'
            )
        return max(units * (self.time_steps or 1 if per == "step" else 1), 1)

    @property
    def default_per(self) -> str:
        return "sample" if self.samples is not None else "forward"

    def to_frame(self, table: str = "layers", *, per: str | None = None):
        """A tidy ``pandas.DataFrame``: one row per layer (``"layers"``) or per neuron layer and time
        step t (``"steps"``); count columns divided by ``divisor(per)``, densities and rates as they
        are (fractions, 0..1; NaN where they do not apply)."""
        import pandas as pd

        check_choice("table", table, TABLES)
        n = self.divisor(per)
        if table == "steps":
            rows = [
                {"layer": lay.name, "t": step.t, **{f: getattr(step, f) / n for f in STEP_COUNT_FIELDS},
                 "density": step.density, "events_per_neuron_step": step.events_per_neuron_step,
                 "pos_rate": step.pos_rate, "neg_rate": step.neg_rate}
                for lay in self.neuron_layers for step in lay.steps
            ]
            return pd.DataFrame(rows, columns=["layer", "t", *STEP_COUNT_FIELDS, "density",
                                               "events_per_neuron_step", "pos_rate", "neg_rate"])
        labels = ("layer", "kind", "spike_kind", "neuron_model", "calls", "neuron_steps")
        ratios = ("density", "events_per_neuron_step", "pos_rate", "neg_rate", "input_density", "neurons")
        rows = []
        for lay in self.layers:
            row: dict = {"layer": lay.name, "kind": lay.kind, "spike_kind": lay.spike_kind or "",
                         "neuron_model": lay.neuron_model, "calls": lay.calls,
                         "neuron_steps": lay.neuron_steps}
            row.update({f: getattr(lay, f) for f in ratios})
            row.update({f: getattr(lay, f) / n for f in COUNT_FIELDS})
            rows.append(row)
        return pd.DataFrame(rows, columns=[*labels, *ratios, *COUNT_FIELDS])

    def to_csv(self, folder, *, per: str | None = None) -> list:
        """Write ``layers.csv`` and ``timesteps.csv`` (``to_frame`` tables, 10 significant digits) into
        ``folder`` (created with its parents), each atomically; returns the paths."""
        from pathlib import Path

        from spikeprof.files import atomic_write_text

        folder = Path(folder)
        if folder.exists() and not folder.is_dir():
            raise SpikeprofError(f"{folder} is a file, not a folder")
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SpikeprofError(f"cannot create {folder}: {exc.strerror or exc}") from None
        written = []
        for table, name in (("layers", "layers.csv"), ("steps", "timesteps.csv")):
            frame = self.to_frame(table, per=per)
            text = frame.to_csv(index=False, float_format="%.10g", lineterminator="\n")
            written.append(atomic_write_text(folder / name, text))
        return written

    def table(self, *, per: str | None = None) -> str:
        """A plain-text table of the layers: densities in %, counts per ``per`` (see ``divisor``)."""
        frame = self.to_frame(per=per)
        shown = frame[["layer", "kind", "spike_kind", "density", "input_density", "dense_macs", "macs",
                       "acs", "other_adds", "other_mults"]].copy()
        for column in ("density", "input_density"):
            shown[column] = [("" if math.isnan(v) else f"{100 * v:.2f} %") for v in shown[column]]
        for column in ("dense_macs", "macs", "acs", "other_adds", "other_mults"):
            shown[column] = [f"{v:,.0f}" if float(v).is_integer() else f"{v:,.2f}" for v in shown[column]]
        per = self.default_per if per is None else per
        head = f"{self.model}: counts per {per}; density = non-zero outputs / outputs"
        return head + "\n" + shown.to_string(index=False)

    def __repr__(self) -> str:
        density = self.density
        shown = "n/a" if math.isnan(density) else f"{100 * density:.2f} %"
        return (f"ProfileResult(model={self.model!r}, samples={self.samples}, forwards={self.forwards}, "
                f"layers={len(self.layers)}, neuron_layers={len(self.neuron_layers)}, density={shown}, "
                f"macs={self.total('macs')}, acs={self.total('acs')}, unclassified={len(self.unclassified)})")

    @property
    def density_max(self) -> float:
        """Highest per-layer spike density (the worst case the paper quotes); NaN without neurons."""
        densities = [lay.density for lay in self.neuron_layers if lay.neuron_outputs]
        return max(densities) if densities else math.nan
