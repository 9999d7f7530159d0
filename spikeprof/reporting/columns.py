"""The column registry: every column of ``layers.csv``, ``timesteps.csv``, ``summary.csv``, ``energy.csv``
and ``breakeven.csv``, declared once.

Each :class:`Column` says what the value means and its unit, whether ``spikeprof check`` watches
it (``gated``: the baseline records it and the gate compares it) and whether ``report.md`` shows it
(``in_markdown``). The CSV headers, the Markdown tables and the baseline's watched metrics are all
derived from the tuples below, so adding, dropping or gating a column is a one-line change here.

Counts and energies are **per decision** (one environment step = one forward of the agent over
its T time steps), averaged over every decision of the profiled episodes; energies are in pJ.
Densities are fractions (0..1) of neuron outputs that are non-zero. An empty cell means "does not
apply" (e.g. the density of a layer without spiking neurons).

The selected energy estimators (``--energy-model``, ``reporting.energy_models``) add six columns
each to ``summary.csv`` (``estimator_columns``), named after the estimator's spec, e.g.
``energy_pj[memory:event]``; their central energy is gated.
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
    Column("spike_kind", "binary, ternary or count (0..n spikes per step) for a spiking neuron layer, "
           "else empty"),
    Column("neurons", "neuron outputs per time step, layer size x batch (spiking layers)"),
    Column("density", "fraction of the layer's neuron outputs that are non-zero, 0..1", gated=True,
           in_markdown=True),
    Column("pos_rate", "fraction of neuron outputs that are +1 spikes, 0..1"),
    Column("neg_rate", "fraction of neuron outputs that are -1 spikes (ternary), 0..1"),
    Column("events_per_neuron_step", "spike events per neuron output: the density, or for count neurons "
           "the mean spike count per neuron and step"),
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
    Column("events_per_neuron_step", "spike events per output at step t (count neurons: mean count)"),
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

# -- energy.csv: tidy, one row per model, layer (and time step), estimator and component --------

ENERGY = (
    Column("model", "the model's name"),
    Column("layer", "the module's dotted name; (net) is the whole net (the sum of its layers' rows)"),
    Column("t", "time step 0..T-1 for a spiking neuron layer, whose figure is split over its steps "
                "(outputs, spikes and traffic at t; membrane ops per neuron-step plus resets per spike); "
                "empty where it does not apply (synaptic and other layers, (net))"),
    Column("estimator", "the estimator's spec as selected with --energy-model (paper, compute, "
                        "memory:event, hardware:loihi, ...)"),
    Column("dataflow", "dense or event for a memory-traffic estimator, else empty"),
    Column("component", "the estimator's component (e.g. mac, ac, other; compute, weights, activations, "
                        "state, spikes; synaptic, neuron, routing)"),
    Column("pJ", "energy at the constants' central values, pJ per decision"),
    Column("low", "energy with every constant at its low end, pJ per decision"),
    Column("high", "energy with every constant at its high end, pJ per decision"),
)
#: Rows of a layer whose pJ, low and high are all 0 are left out; (net) rows are always written, so
#: for one model and estimator the (net) rows of a component equal the sum of its layer rows.

# -- breakeven.csv: per spiking model, spike-driven synaptic layer, (net), (whole net), estimator --

BREAKEVEN = (
    Column("model", "the spiking model's name"),
    Column("layer", "a spike-driven synaptic layer; (net): all of them at one common input density; "
                    "(whole net): the whole spiking net against the profiled ANN"),
    Column("estimator", "the estimator's spec (as --energy-model spells it)"),
    Column("dataflow", "dense or event for a memory-traffic estimator, else empty"),
    Column("versus", "counterpart: the layer(s) run densely for one step per decision (derived from the "
                     "spiking layer); else the name of the ANN model compared with"),
    Column("density", "measured input spike density of the layer(s): non-zero inputs / inputs, 0..1"),
    Column("breakeven", "input density d* at which the spiking side's energy equals the ANN side's, 0..1 "
                        "(outside: see verdict); empty: energy does not grow with density"),
    Column("breakeven_low", "the smaller of d* at every constant's low end and at its high end"),
    Column("breakeven_high", "the larger of d* at every constant's low end and at its high end"),
    Column("verdict", "breaks even (0 < d* < 1), always wins (d* >= 1), never wins (d* <= 0)"),
    Column("snn_pj", "the spiking side's energy at the measured density, pJ per decision (central)"),
    Column("ann_pj", "the ANN side's energy, pJ per decision (central)"),
    Column("floor_pj", "the spiking side's energy with no input spikes (whole net: no spikes at all), "
                       "pJ per decision (central)"),
)


def estimator_columns(spec: str) -> tuple[Column, ...]:
    """The six summary columns of one selected estimator (``spec`` as --energy-model spells it)."""
    return (
        Column(f"energy_pj[{spec}]", f"energy under estimator {spec} at central constants, pJ per decision",
               gated=True),
        Column(f"energy_pj_low[{spec}]", f"energy under {spec}, each constant at its low end, pJ/decision"),
        Column(f"energy_pj_high[{spec}]", f"energy under {spec}, each constant at its high end, pJ/decision"),
        Column(f"vs_ann[{spec}]", f"energy_pj[{spec}] / that of the first ann model profiled with it "
                                  "(1 for that model itself; empty without one)"),
        Column(f"vs_ann_low[{spec}]", "low end of the ratio with each constant both nets share at one value "
                                      "for both (every corner of their ranges; verdict.csv has the "
                                      "conservative, independent one)"),
        Column(f"vs_ann_high[{spec}]", "high end of that ratio"),
    )


def summary_table(specs: Sequence[str]) -> tuple[Column, ...]:
    """``summary.csv``'s columns with the estimators ``specs`` selected: ``SUMMARY``, then six per spec."""
    return SUMMARY + tuple(column for spec in specs for column in estimator_columns(spec))


LAYER_COLUMNS = names(LAYER)
TIMESTEP_COLUMNS = names(TIMESTEP)
SUMMARY_COLUMNS = names(SUMMARY)
ENERGY_COLUMNS = names(ENERGY)
BREAKEVEN_COLUMNS = names(BREAKEVEN)

# -- verdict.csv: one row per spiking model and scenario / estimator -------------------------------

VERDICT = (
    Column("model", "the spiking model's name"),
    Column("baseline", "the ANN it is compared with (the first ann variant profiled)"),
    Column("scenario", "a deployment scenario (spikeprof energy-models lists them; or a user FILE.json) or "
                       "an estimator spec that prices both nets"),
    Column("kind", "deployment (each net on its own platform), formula, same chip (the ANN charged on "
                   "the spiking chip: not a deployment) or estimator (one estimator for both nets)"),
    Column("snn_platform", "where the spiking net is priced (dataflow, precision, weight reads)"),
    Column("ann_platform", "where the ANN is priced"),
    Column("weight_reuse", "accelerator sides: how often weights are read (call, step, stationary)"),
    Column("precision", "the precision of both nets (fp32, fp16, int8, int4; chip: the chip's own "
                        "formats), SNN/ANN where they differ"),
    Column("ratio", "spiking energy / ANN energy per decision at the central constants (x)"),
    Column("ratio_low", "the lowest ratio with each shared constant (memory levels, chip figures) at one "
                        "value for both nets, over every corner of their ranges (x)"),
    Column("ratio_high", "the highest such ratio (x)"),
    Column("ratio_independent_low", "the ratio's low end with every constant free for each net on its own "
                                    "(interval arithmetic: conservative) (x)"),
    Column("ratio_independent_high", "its high end (x)"),
    Column("snn_uj", "the spiking net's energy per decision at the central constants, uJ"),
    Column("ann_uj", "the ANN's energy per decision at the central constants, uJ"),
    Column("breakeven_density", "input spike density (0..1) at which the whole spiking net costs what the "
                                "ANN does (the (whole net) line of breakeven.csv); empty when none"),
    Column("verdict", "wins (ratio_high < 1), loses (ratio_low > 1) or depends (the shared-constant range "
                      "straddles 1)"),
    Column("note", "why this pairing (bit-matched, as trained, not a deployment, ...)"),
)
VERDICT_COLUMNS = names(VERDICT)
#: What the gate watches: per layer, and per model (the baseline's "layers" and "global").
LAYER_GATED = gated(LAYER)
SUMMARY_GATED = gated(SUMMARY)
LAYER_MARKDOWN = in_markdown(LAYER)
SUMMARY_MARKDOWN = in_markdown(SUMMARY)
