"""The column registry: every column of ``layers.csv``, ``timesteps.csv`` and ``summary.csv``, declared once.

Each :class:`Column` says what the value means and its unit, whether ``spikeprof check`` watches
it (``gated``: the baseline records it and the gate compares it) and whether ``report.md`` shows it
(``in_markdown``). The CSV headers, the Markdown tables and the baseline's watched metrics are all
derived from the tuples below, so adding, dropping or gating a column is a one-line change here.

Counts and energies are **per decision** (one environment step = one forward of the agent over
its T time steps), averaged over every decision of the profiled episodes; energies are in pJ.
Densities are fractions (0..1) of neuron outputs that are non-zero. An empty cell means "does not
apply" (e.g. the density of a layer without spiking neurons).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Column:
    """One column of a report table: its name, meaning (with unit), and who reads it."""

    name: str
    doc: str
    gated: bool = False  # watched by `spikeprof check` (recorded in the baseline)
    in_markdown: bool = False  # shown in report.md


def names(columns: Sequence[Column]) -> tuple[str, ...]:
    """The names of ``columns``, in order."""
    return tuple(column.name for column in columns)


def gated(columns: Sequence[Column]) -> tuple[str, ...]:
    """The names of the columns the ``check`` gate watches, in table order."""
    return tuple(column.name for column in columns if column.gated)


def in_markdown(columns: Sequence[Column]) -> tuple[str, ...]:
    """The names of the columns ``report.md`` shows, in table order."""
    return tuple(column.name for column in columns if column.in_markdown)


# -- op counts: the profiler's per-layer counters, per decision (same names as its LayerProfile) ---

COUNTS = (
    Column("dense_macs", "multiply-accumulates of the dense computation, per decision", in_markdown=True),
    Column("macs", "MACs actually needed (ops with no spike operand), per decision", in_markdown=True),
    Column("acs", "accumulates driven by spike operands, per decision", in_markdown=True),
    Column("norm_ops", "normalisation arithmetic ops, per decision"),
    Column("softmax_ops", "softmax arithmetic ops, per decision"),
    Column("scale_ops", "scaling ops (e.g. attention scale), per decision"),
    Column("neuron_ops", "membrane updates of spiking neurons, per decision"),
    Column("elementwise_ops", "other elementwise arithmetic ops, per decision"),
    Column("other_ops", "sum of the five counts above (adds + multiplies), per decision", in_markdown=True),
)
#: The names of ``COUNTS``: the attributes of a profiled layer that ``layers.csv`` divides per decision.
COUNT_COLUMNS = names(COUNTS)

_ENERGY_PARTS = (
    Column("energy_mac_pj", "energy of the MACs, pJ per decision"),
    Column("energy_ac_pj", "energy of the ACs, pJ per decision"),
    Column("energy_other_pj", "energy of the other arithmetic ops, pJ per decision"),
)

# -- layers.csv: one row per model and layer ------------------------------------------------------

LAYER = (
    Column("model", "the model's name (its checkpoint's file name without .pt)", in_markdown=True),
    Column("variant", "network variant (ann, ssa, ttsa, dqn-4frame, ...)"),
    Column("layer", "the module's dotted name; (root) is the model's own forward", in_markdown=True),
    Column("kind", "the module's class name", in_markdown=True),
    Column("spike_kind", "binary or ternary for a spiking neuron layer, else empty"),
    Column("neurons", "neuron outputs per time step, layer size x batch (spiking layers)"),
    Column("density", "fraction of the layer's neuron outputs that are non-zero, 0..1", gated=True,
           in_markdown=True),
    Column("pos_rate", "fraction of neuron outputs that are +1 spikes, 0..1"),
    Column("neg_rate", "fraction of neuron outputs that are -1 spikes (ternary), 0..1"),
    Column("input_density", "fraction of the layer's inputs that are non-zero, 0..1", in_markdown=True),
    *COUNTS,
    *_ENERGY_PARTS,
    Column("energy_pj", "the layer's compute energy, pJ per decision", gated=True, in_markdown=True),
)

# -- timesteps.csv: one row per model, spiking layer and time step --------------------------------

TIMESTEP = (
    Column("model", "the model's name"),
    Column("layer", "the spiking neuron layer's dotted name"),
    Column("t", "time step, 0..T-1 within a decision"),
    Column("density", "fraction of the layer's outputs at step t that are non-zero, 0..1"),
    Column("pos_rate", "fraction that are +1 spikes at step t, 0..1"),
    Column("neg_rate", "fraction that are -1 spikes at step t, 0..1"),
)

# -- summary.csv / summary.json: one row per model ------------------------------------------------

SUMMARY = (
    Column("model", "the model's name", in_markdown=True),
    Column("variant", "network variant", in_markdown=True),
    Column("scenario", "the scenario profiled on (highway, roundabout)"),
    Column("preset", "observation preset of the checkpoint"),
    Column("num_steps", "T, time steps per decision (1 for an ANN)"),
    Column("episodes", "greedy episodes profiled", in_markdown=True),
    Column("decisions", "decisions (environment steps) over all episodes"),
    Column("return_mean", "mean episode return, reward units per episode", in_markdown=True),
    Column("crash_rate", "crashes per episode", in_markdown=True),
    Column("speed_mean", "mean ego speed, m/s"),
    Column("density_mean", "global spike density over all neuron outputs, 0..1", gated=True,
           in_markdown=True),
    Column("density_max", "highest per-layer spike density, 0..1", gated=True, in_markdown=True),
    Column("dense_macs", "dense MACs of the model, per decision", in_markdown=True),
    Column("macs", "MACs done, per decision", in_markdown=True),
    Column("acs", "ACs done, per decision", in_markdown=True),
    Column("other_ops", "other arithmetic ops, per decision"),
    *_ENERGY_PARTS,
    Column("energy_pj", "layerwise compute energy, pJ per decision", gated=True, in_markdown=True),
    Column("energy_pj_paper", "the paper's appendix estimate (FLOPs x E x T x density), pJ per decision",
           gated=True, in_markdown=True),
    Column("energy_pj_episode", "layerwise compute energy, pJ per episode"),
    Column("energy_vs_ann", "energy_pj / that of the first ann model profiled with it", in_markdown=True),
    Column("energy_table", "the energy table's name (fp32, fp16, int32, int8, or a file's)"),
    Column("unclassified_ops", "calls of ops the profiler has no rule for (listed in summary.json)"),
)

LAYER_COLUMNS = names(LAYER)
TIMESTEP_COLUMNS = names(TIMESTEP)
SUMMARY_COLUMNS = names(SUMMARY)
#: What the gate watches: per layer, and per model (the baseline's "layers" and "global").
LAYER_GATED = gated(LAYER)
SUMMARY_GATED = gated(SUMMARY)
LAYER_MARKDOWN = in_markdown(LAYER)
SUMMARY_MARKDOWN = in_markdown(SUMMARY)
