"""Statistics across seeds: mean, interquartile mean and stratified bootstrap confidence intervals.

As recommended by Agarwal et al. (NeurIPS 2021, "Deep RL at the edge of the statistical
precipice", the rliable library): report the interquartile mean (IQM) beside the mean, and 95 %
percentile confidence intervals from a *stratified* bootstrap: each resample draws, within every
stratum (a task; here a scenario), as many runs as it has, with replacement. A sweep covers one
scenario, so it has one stratum and this is the plain percentile bootstrap over seeds.

Deterministic: the resamples come from ``numpy.random.default_rng(seed)`` (``BOOTSTRAP_SEED``),
drawn once per call and shared by every statistic of that call.

Small samples, worth knowing: with n <= 3 values every 95 % interval of the mean is the range
[min, max] (all-minimum resamples alone have probability 1/n^n >= 1/27 > 2.5 %), and the IQM of
n < 4 values trims nothing (it is the mean).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

BOOTSTRAP_REPS = 10_000
BOOTSTRAP_SEED = 0
CONFIDENCE = 0.95


def iqm(values: Sequence[float] | np.ndarray, axis: int = -1) -> np.ndarray | float:
    """Interquartile mean: the mean after cutting ``floor(n / 4)`` values from each end (as
    ``scipy.stats.trim_mean(values, 0.25)``, which rliable uses)."""
    data = np.sort(np.asarray(values, dtype=np.float64), axis=axis)
    n = data.shape[axis]
    if n == 0:
        raise ValueError("iqm() needs at least one value")
    cut = n // 4
    kept = np.take(data, np.arange(cut, n - cut), axis=axis)
    return kept.mean(axis=axis)


def _mean(values: np.ndarray, axis: int = -1) -> np.ndarray:
    return values.mean(axis=axis)


STATISTICS: dict[str, Callable[..., np.ndarray | float]] = {"mean": _mean, "iqm": iqm}


@dataclass(frozen=True)
class Estimate:
    """A statistic of n values and its bootstrap confidence interval (``low`` .. ``high``)."""

    value: float
    low: float
    high: float
    n: int

    @property
    def excludes_zero(self) -> bool:
        """True when the interval lies entirely above or entirely below 0."""
        return self.low > 0 or self.high < 0


def bootstrap_indices(strata: Sequence[object], reps: int = BOOTSTRAP_REPS,
                      seed: int = BOOTSTRAP_SEED) -> np.ndarray:
    """``(reps, n)`` indices into the n values whose strata are ``strata``: in each resample, every
    stratum's positions are refilled with draws (with replacement) from that stratum alone."""
    strata = list(strata)
    rng = np.random.default_rng(seed)
    out = np.empty((reps, len(strata)), dtype=np.int64)
    for stratum in sorted(set(map(str, strata))):
        members = np.array([i for i, s in enumerate(strata) if str(s) == stratum])
        out[:, members] = members[rng.integers(0, len(members), (reps, len(members)))]
    return out


def estimate(values: Sequence[float], statistic: str = "mean", *, strata: Sequence[object] | None = None,
             reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED,
             confidence: float = CONFIDENCE) -> Estimate:
    """``statistic`` ("mean" or "iqm") of ``values`` with its percentile bootstrap interval.

    ``strata``: one label per value (default: all in one stratum). One value: the interval is
    that value.
    """
    data = np.asarray(values, dtype=np.float64)
    if data.ndim != 1 or len(data) == 0:
        raise ValueError("estimate() needs a non-empty 1-D sequence of values")
    fn = STATISTICS[statistic]
    point = float(fn(data))
    idx = bootstrap_indices(strata if strata is not None else [0] * len(data), reps, seed)
    dist = fn(data[idx], axis=1)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(dist, [tail, 100 - tail])
    return Estimate(point, float(low), float(high), len(data))


def paired_difference(a: dict[int, float], b: dict[int, float], *, reps: int = BOOTSTRAP_REPS,
                      seed: int = BOOTSTRAP_SEED, confidence: float = CONFIDENCE) -> Estimate | None:
    """Mean of ``b[s] - a[s]`` over the seeds s both have, with the bootstrap interval of the
    per-seed differences (pairs resampled together); None when they share no seed."""
    seeds = sorted(set(a) & set(b))
    if not seeds:
        return None
    return estimate([b[s] - a[s] for s in seeds], "mean", reps=reps, seed=seed, confidence=confidence)
