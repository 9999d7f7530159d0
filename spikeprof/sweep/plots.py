"""A sweep's figures (PNG), drawn from :class:`spikeprof.sweep.aggregate.SweepTables`.

* ``return_crash.png``: greedy return per episode and crash rate (fraction of episodes with a
  crash) per variant: one dot per seed, the mean with its 95 % bootstrap interval;
* ``density_per_layer.png``: per spiking variant, each spiking layer's spike density (%) across
  seeds: mean and 95 % interval, one x scale for every variant;
* ``energy_vs_return.png``: compute energy per decision (µJ, layerwise, fp32 table; log axis)
  against return: one dot per seed and, per variant, a cross at the means whose arms are the two
  95 % intervals (a log energy axis when the energies span more than a factor 3).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from spikeprof.reporting.figures import Target, new_figure, save_png

if TYPE_CHECKING:
    from spikeprof.sweep.aggregate import SweepTables

ENERGY_METRIC = "energy_pj"


def _colour(tables: SweepTables, variant: str) -> str:
    return f"C{tables.spec.variants.index(variant) % 10}"


def _estimate(tables: SweepTables, variant: str, metric: str) -> dict[str, Any] | None:
    return next((r for r in tables.aggregate if r["variant"] == variant and r["metric"] == metric), None)


def _arms(row: dict[str, Any], low: str, high: str, scale: float = 1.0) -> list[list[float]]:
    """Errorbar arms (below, above) of ``row["mean"]``; none when the row has no interval (one seed)."""
    if row[low] is None:
        return [[0.0], [0.0]]
    return [[(row["mean"] - row[low]) * scale], [(row[high] - row["mean"]) * scale]]


def _jitter(i: int, n: int) -> float:
    """A fixed horizontal offset of the i-th of n seed dots (no randomness: same bytes each time)."""
    return 0.0 if n < 2 else -0.15 + 0.3 * i / (n - 1)


SEED_LEGEND = "dots: seeds; bars: mean and 95 % bootstrap CI over seeds"


def _title(tables: SweepTables, legend: str = SEED_LEGEND) -> str:
    spec = tables.spec
    return (f"{spec.scenario}, {spec.preset} preset, {spec.dqn.total_timesteps} training steps, "
            f"{spec.episodes} greedy episodes per trial\n{legend}")


def _no_data(fig: Any, target: Target, title: str, what: str) -> None:
    fig.suptitle(title, fontsize=9)
    fig.text(0.5, 0.5, what, ha="center", va="center")
    save_png(fig, target)


def plot_return_crash(target: Target, tables: SweepTables) -> None:
    """``return_crash.png`` (see the module docstring)."""
    variants = list(tables.spec.variants)
    _, fig = new_figure(max(6.0, 1.6 * len(variants) + 3.0), 3.8)
    if not tables.done():
        return _no_data(fig, target, _title(tables), "no finished trials")
    panels = (("return_mean", "return per episode (reward units)"),
              ("crash_rate", "crash rate (fraction of episodes with a crash)"))
    for k, (metric, label) in enumerate(panels):
        ax = fig.add_subplot(1, 2, k + 1)
        for x, variant in enumerate(variants):
            done = tables.done(variant)
            colour = _colour(tables, variant)
            ax.scatter([x + _jitter(i, len(done)) for i in range(len(done))], [r[metric] for r in done],
                       s=14, color=colour, alpha=0.6, zorder=2)
            est = _estimate(tables, variant, metric)
            if est is not None:
                ax.errorbar([x + 0.32], [est["mean"]], yerr=_arms(est, "mean_ci_low", "mean_ci_high"),
                            fmt="s", color=colour, capsize=4, markersize=5, zorder=3)
        ax.set_xticks(range(len(variants)), [f"{v}\n(n={len(tables.done(v))})" for v in variants])
        ax.set_xlim(-0.6, len(variants) - 0.4)
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
        if metric == "crash_rate":
            ax.set_ylim(-0.05, 1.05)
    fig.suptitle(_title(tables), fontsize=9)
    fig.tight_layout()
    save_png(fig, target)


def plot_density_per_layer(target: Target, tables: SweepTables) -> None:
    """``density_per_layer.png`` (see the module docstring)."""
    spiking = [v for v in tables.spec.variants if any(r["variant"] == v for r in tables.layers)]
    most = max((sum(r["variant"] == v for r in tables.layers) for v in spiking), default=4)
    _, fig = new_figure(4.2 * max(len(spiking), 1) + 1.5, 1.6 + 0.3 * most)
    if not spiking:
        return _no_data(fig, target, _title(tables), "no finished trial of a spiking variant")
    # One x scale for every panel: the variants are compared side by side.
    right = max(100 * (r["ci_high"] if r["ci_high"] is not None else r["mean"]) for r in tables.layers
                if r["variant"] in spiking)
    shared = None
    for k, variant in enumerate(spiking):
        ax = fig.add_subplot(1, len(spiking), k + 1, sharex=shared)
        shared = shared or ax
        rows = [r for r in tables.layers if r["variant"] == variant]
        ys = range(len(rows))
        means = [100 * r["mean"] for r in rows]
        arms = [_arms(r, "ci_low", "ci_high", 100) for r in rows]
        err = [[a[0][0] for a in arms], [a[1][0] for a in arms]]
        ax.barh(list(ys), means, xerr=err, color=_colour(tables, variant), alpha=0.75, capsize=3)
        ax.set_yticks(list(ys), [r["layer"] for r in rows], fontsize=7)
        ax.invert_yaxis()
        ax.set_xlim(0, max(1.1 * right, 1.0))
        ax.set_xlabel("spike density (% of the layer's outputs)")
        n = max(r["n"] for r in rows)
        ax.set_title(f"{variant} (n={n} seed{'' if n == 1 else 's'})", fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    legend = "bars: mean spike density over seeds; whiskers: 95 % bootstrap CI"
    fig.suptitle(_title(tables, legend), fontsize=9)
    fig.tight_layout()
    save_png(fig, target)


def plot_energy_vs_return(target: Target, tables: SweepTables) -> None:
    """``energy_vs_return.png`` (see the module docstring)."""
    _, fig = new_figure(6.4, 4.4)
    if not any(r.get(ENERGY_METRIC) is not None for r in tables.done()):
        return _no_data(fig, target, _title(tables), f"no finished trial with {ENERGY_METRIC}")
    ax = fig.add_subplot(1, 1, 1)
    for variant in tables.spec.variants:
        done = [r for r in tables.done(variant) if r.get(ENERGY_METRIC) is not None]
        if not done:
            continue
        colour = _colour(tables, variant)
        ax.scatter([r[ENERGY_METRIC] / 1e6 for r in done], [r["return_mean"] for r in done], s=16,
                   color=colour, alpha=0.6, label=f"{variant} (n={len(done)})")
        energy, ret = _estimate(tables, variant, ENERGY_METRIC), _estimate(tables, variant, "return_mean")
        x, y = energy["mean"] / 1e6, ret["mean"]
        ax.errorbar([x], [y], xerr=_arms(energy, "mean_ci_low", "mean_ci_high", 1e-6),
                    yerr=_arms(ret, "mean_ci_low", "mean_ci_high"), fmt="+", color=colour,
                    capsize=4, markersize=10, elinewidth=1.2)
    energies = [r[ENERGY_METRIC] for r in tables.done() if r.get(ENERGY_METRIC) is not None]
    log_axis = max(energies) > 3 * min(energies) > 0
    if log_axis:  # an ANN and spiking nets differ by far more than seeds do
        from matplotlib.ticker import LogFormatter

        ax.set_xscale("log")
        ax.xaxis.set_major_formatter(LogFormatter(labelOnlyBase=False))
        ax.xaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False, minor_thresholds=(2, 0.4)))
    ax.set_xlabel("compute energy per decision (µJ, fp32, layerwise" + ("; log scale)" if log_axis else ")"))
    ax.set_ylabel("return per episode (reward units)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(_title(tables), fontsize=8)
    fig.tight_layout()
    save_png(fig, target)


FIGURES = (
    ("return_crash.png", plot_return_crash),
    ("density_per_layer.png", plot_density_per_layer),
    ("energy_vs_return.png", plot_energy_vs_return),
)
