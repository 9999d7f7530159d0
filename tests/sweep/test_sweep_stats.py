"""Mean, IQM and the stratified bootstrap: hand-derived values."""

from __future__ import annotations

import numpy as np
import pytest

from spikeprof.sweep import stats


def test_iqm_cuts_a_quarter_from_each_end():
    # n = 8: floor(8/4) = 2 cut from each end -> mean of 3, 4, 5, 6.
    assert stats.iqm([100, 1, 2, 3, 4, 5, 6, -50]) == pytest.approx((2 + 3 + 4 + 5) / 4)
    # n = 5: one from each end -> mean of the middle three.
    assert stats.iqm([10, 0, 1, 2, 3]) == pytest.approx(2.0)
    # n < 4 trims nothing: the mean.
    assert stats.iqm([1, 2, 9]) == pytest.approx(4.0)


def test_iqm_of_rows_trims_each_row():
    rows = np.array([[1, 2, 3, 100], [0, 0, 4, 4]], dtype=float)
    assert stats.iqm(rows, axis=1).tolist() == [2.5, 2.0]


@pytest.mark.parametrize("values", [[3.0, 7.0], [3.0, 7.0, 4.0]])
def test_with_three_values_or_fewer_the_interval_of_the_mean_is_their_range(values):
    # P(a resample is all the minimum) = 1/n^n >= 1/27 > 2.5 %: both percentiles land on the extremes.
    est = stats.estimate(values)
    assert (est.low, est.high) == (min(values), max(values))
    assert est.value == pytest.approx(np.mean(values)) and est.n == len(values)


def test_with_many_values_the_interval_is_narrower_than_the_range():
    values = [float(v) for v in range(20)]
    est = stats.estimate(values)
    assert est.value == pytest.approx(9.5)
    assert 0 < est.low < est.value < est.high < 19
    # The mean of 20 draws has sd 5.77/sqrt(20) = 1.29: a 95 % interval of about +-2.5.
    assert est.high - est.low == pytest.approx(2 * 1.96 * np.std(values) / np.sqrt(20), rel=0.1)


def test_resampling_is_stratified():
    # Within each stratum the values are equal, so every stratified resample has mean 0.5 exactly;
    # an unstratified bootstrap would spread from 0 to 1.
    est = stats.estimate([0.0, 0.0, 1.0, 1.0], strata=["a", "a", "b", "b"])
    assert (est.low, est.value, est.high) == (0.5, 0.5, 0.5)
    loose = stats.estimate([0.0, 0.0, 1.0, 1.0])
    assert loose.low < 0.5 < loose.high


def test_bootstrap_is_seeded_and_deterministic():
    values = [1.0, 5.0, 2.0, 8.0, 3.0, 9.0]
    assert stats.estimate(values) == stats.estimate(values)
    assert stats.estimate(values, seed=1) != stats.estimate(values, seed=2)


def test_paired_difference_uses_the_shared_seeds_and_b_minus_a():
    a = {0: 10.0, 1: 12.0, 2: 11.0, 7: 99.0}
    b = {0: 13.0, 1: 13.0, 2: 15.0}
    diff = stats.paired_difference(a, b)
    # Differences 3, 1, 4 (seed 7 has no pair): mean 8/3, interval = range [1, 4].
    assert (diff.n, diff.value, diff.low, diff.high) == (3, pytest.approx(8 / 3), 1.0, 4.0)
    assert diff.excludes_zero
    assert not stats.paired_difference({0: 1.0, 1: 2.0}, {0: 2.0, 1: 1.0}).excludes_zero  # -1, +1
    assert stats.paired_difference({0: 1.0}, {1: 2.0}) is None
