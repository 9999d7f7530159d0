"""Ratios whose constants are shared: one value of each constant for both nets.

``Range`` arithmetic lets every constant sit anywhere in its range for each net on its own, so the
range of a ratio ``snn / ann`` pairs, say, the cheapest DRAM for the spiking net with the dearest
for the ANN: a conservative bound, wider than any one deployment. Here each constant the two
estimates share takes **one** value for both: the memory levels' energy per word
(``Context.levels``, and through them every layer's placement) and a hardware profile's figures
(``Context.hardware``). The ratio is evaluated at every corner (each constant at its low or its high
end) when there are at most ``MAX_CORNERS`` of them, else at ``SAMPLES`` seeded draws uniform in each
range (plus the two uniform corners, all-low and all-high); its range is the lowest and highest
value seen. A constant no context exposes (an estimator's own internal range) stays independent:
each evaluation then carries its interval bound, so the result is never narrower than the truth
allows.
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Callable
from dataclasses import fields, replace

from spikeprof.profiler.energy.models import Context
from spikeprof.profiler.energy.ranges import Range

MAX_CORNERS = 2**10
SAMPLES = 1024
SEED = 0

Key = tuple[str, str]  # ("level", name) or ("hardware", field)


def constants(ctx: Context) -> dict[Key, Range]:
    """The shared constants of ``ctx`` with a spread that its estimator uses: the memory levels' word
    energies where the context prices memory traffic (it has a dataflow: only the ``memory``
    estimators do), the hardware profile's figures where it has one (the chips)."""
    found: dict[Key, Range] = {}
    for level in ctx.levels if ctx.dataflow is not None else ():
        if not level.word_energy.is_exact:
            found[("level", level.name)] = level.word_energy
    if ctx.hardware is not None:
        for f in fields(ctx.hardware):
            value = getattr(ctx.hardware, f.name)
            if isinstance(value, Range) and not value.is_exact:
                found[("hardware", f.name)] = value
    return found


def pinned(ctx: Context, values: dict[Key, float]) -> Context:
    """``ctx`` with each constant of ``values`` fixed to that value (a point range), everywhere it is
    used: the level tuple and every layer's placement by level name, the hardware profile."""
    levels = {level.name: level for level in ctx.levels}
    for (kind, name), value in values.items():
        if kind == "level" and name in levels:
            levels[name] = replace(levels[name], word_energy=Range.exact(value))

    def same(mapping):
        return {layer: levels.get(level.name, level) for layer, level in mapping.items()}

    hardware = ctx.hardware
    if hardware is not None:
        hw = {name: Range.exact(value) for (kind, name), value in values.items() if kind == "hardware"}
        hardware = replace(hardware, **hw) if hw else hardware
    return replace(ctx, levels=tuple(levels[level.name] for level in ctx.levels), hardware=hardware,
                   weight_level=same(ctx.weight_level), act_level=same(ctx.act_level),
                   spike_level=same(ctx.spike_level), acc_level=same(ctx.acc_level))


def shared_ratio(snn_ctx: Context, ann_ctx: Context, total: Callable[[Context, Context], tuple[Range, Range]]
                 ) -> Range:
    """``snn / ann`` with shared constants: ``total(snn_context, ann_context)`` returns the two nets'
    energies (per decision) under the given contexts; the central value is the ratio of the central
    energies."""
    shared = {**constants(ann_ctx), **constants(snn_ctx)}
    keys = sorted(shared)
    snn, ann = total(snn_ctx, ann_ctx)
    central = snn.central / ann.central
    if not keys:  # nothing shared to pin: the interval bound (exact when both energies are)
        return snn.ratio(ann)
    if 2 ** len(keys) <= MAX_CORNERS:
        corners = itertools.product(*[(shared[k].low, shared[k].high) for k in keys])
    else:
        rng = random.Random(SEED)
        draws = [[rng.uniform(shared[k].low, shared[k].high) for k in keys] for _ in range(SAMPLES)]
        corners = [[shared[k].low for k in keys], [shared[k].high for k in keys], *draws]
    low, high = central, central
    for corner in corners:
        values = dict(zip(keys, corner, strict=True))
        s, a = total(pinned(snn_ctx, values), pinned(ann_ctx, values))
        if a.low <= 0:
            continue
        low = min(low, s.low / a.high)  # any constant left independent keeps its interval bound
        high = max(high, s.high / a.low)
    return Range(low, central, high)
