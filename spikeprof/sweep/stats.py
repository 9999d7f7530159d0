"""Statistics across seeds: mean, interquartile mean, stratified bootstrap confidence intervals and
the exact paired sign-flip permutation test.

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

Beside the intervals, :func:`sign_flip_test` gives a p-value for a paired difference that needs no
resampling: under "no effect" each seed's difference is as likely positive as negative, so all
2^n sign assignments of the n differences are equally likely and the p-value is exact. Its
smallest possible value is 2 / 2^n (every seed agrees in sign): 1/16 = 0.0625 at n = 5, so at
5 seeds p < 0.05 cannot happen, whatever the effect size.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

BOOTSTRAP_REPS = 10_000
BOOTSTRAP_SEED = 0
CONFIDENCE = 0.95
#: Up to this many paired seeds the sign-flip test enumerates every assignment (2^20 = 1,048,576
#: sums, 8 MiB); above it, Monte Carlo (a sweep may have up to 10,000 seeds, and aggregating it
#: should not fail for being large).
SIGN_FLIP_EXACT_MAX = 20
SIGN_FLIP_DRAWS = 100_000
SIGN_FLIP_SEED = 0
#: Two sums closer than this fraction of sum(|d|) count as tied (as ">="): the 2^n sums are
#: accumulated in another order than the observed one, so an equal sum may differ by rounding
#: (at most ~n x 2.2e-16 of sum(|d|), far below this).
SIGN_FLIP_RTOL = 1e-10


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


@dataclass(frozen=True)
class SignFlip:
    """The paired sign-flip permutation test of n per-seed differences.

    ``statistic``: the observed mean difference (unit of the metric); ``p_value``: two-sided, None
    when n = 0; ``p_min``: the smallest p this test can return at this n (2 / 2^n exact, e.g.
    1/16 = 0.0625 at n = 5; 1 / (draws + 1) by Monte Carlo), None when n = 0; ``exact``: all 2^n
    assignments enumerated (n <= :data:`SIGN_FLIP_EXACT_MAX`) rather than sampled.
    """

    statistic: float | None
    p_value: float | None
    p_min: float | None
    n: int
    exact: bool

    @property
    def at_minimum(self) -> bool:
        """True when p equals its minimum at this n: with the exact test, every seed agrees in sign."""
        return self.p_value is not None and self.n > 0 and self.p_value <= self.p_min * (1 + 1e-12)


def sign_flip_p_min(n: int, *, draws: int = SIGN_FLIP_DRAWS) -> float | None:
    """The smallest two-sided p :func:`sign_flip_test` can return for n differences: 2 / 2^n
    (exact: the observed assignment and its mirror image) up to :data:`SIGN_FLIP_EXACT_MAX`,
    else 1 / (draws + 1); None for n = 0. At n = 5 it is 2/32 = 1/16 = 0.0625."""
    if n <= 0:
        return None
    return 2.0 / 2.0**n if n <= SIGN_FLIP_EXACT_MAX else 1.0 / (draws + 1)


def sign_flip_test(differences: Sequence[float], *, draws: int = SIGN_FLIP_DRAWS,
                   seed: int = SIGN_FLIP_SEED) -> SignFlip:
    """Exact two-sided paired sign-flip permutation test of per-seed differences d_s = b_s - a_s.

    The statistic is mean(d). Under the null (no effect, differences symmetric about 0) each of the
    2^n sign assignments (+-d_1, ..., +-d_n) is equally likely, so

        p = #{assignments with |mean| >= |observed mean| (within SIGN_FLIP_RTOL)} / 2^n.

    Ties count as ">=". The observed assignment and its mirror image always count, so
    p >= 2 / 2^n: with n = 5 seeds the smallest two-sided p is 2/32 = 1/16 = 0.0625 (all five
    differences of one sign), so **p < 0.05 is impossible at n = 5**; n = 1 always gives p = 1.
    p equals that minimum exactly when every difference is non-zero and of one sign (a zero
    difference ties with its flip, doubling p). n = 0: p None; all differences 0: p = 1.
    Swapping a and b negates every d_s and leaves p unchanged.

    Up to :data:`SIGN_FLIP_EXACT_MAX` (20) differences every assignment is enumerated (no
    sampling, deterministic). Above that, ``draws`` random assignments from
    ``numpy.random.default_rng(seed)`` (deterministic too) and p = (1 + hits) / (1 + draws), the
    observed assignment counted among them so p is never 0 (Phipson & Smyth 2010).
    """
    d = np.asarray(differences, dtype=np.float64)
    if d.ndim != 1:
        raise ValueError("sign_flip_test() needs a 1-D sequence of differences")
    if draws < 1:
        raise ValueError(f"sign_flip_test() needs draws >= 1, got {draws}")
    n = len(d)
    if n == 0:
        return SignFlip(None, None, None, 0, True)
    observed = float(d.mean())
    exact = n <= SIGN_FLIP_EXACT_MAX
    p_min = sign_flip_p_min(n, draws=draws)
    scale = float(np.abs(d).sum())
    if scale == 0:  # every difference 0: every assignment ties with the observed one
        return SignFlip(observed, 1.0, p_min, n, exact)
    # Compare sums, not means (the same order, n times larger): |sum| >= |observed sum| - tol.
    threshold = abs(float(d.sum())) - SIGN_FLIP_RTOL * scale
    if exact:
        # All 2^n signed sums, doubling the list one difference at a time (O(2^n) memory).
        sums = np.zeros(1)
        for value in d:
            sums = np.concatenate((sums + value, sums - value))
        return SignFlip(observed, int((np.abs(sums) >= threshold).sum()) / 2.0**n, p_min, n, exact)
    rng = np.random.default_rng(seed)
    hits, chunk = 0, max(1, 2**20 // n)  # ~1 M signs per chunk (8 MiB as float64), whatever n is
    for start in range(0, draws, chunk):
        signs = rng.integers(0, 2, (min(chunk, draws - start), n), dtype=np.int8) * 2 - 1
        hits += int((np.abs(signs @ d) >= threshold).sum())
    return SignFlip(observed, (1 + hits) / (1 + draws), p_min, n, exact)


def paired_sign_flip(a: dict[int, float], b: dict[int, float], **kwargs: Any) -> SignFlip:
    """:func:`sign_flip_test` of ``b[s] - a[s]`` over the seeds s both have (n = 0: p None)."""
    seeds = sorted(set(a) & set(b))
    return sign_flip_test([b[s] - a[s] for s in seeds], **kwargs)
