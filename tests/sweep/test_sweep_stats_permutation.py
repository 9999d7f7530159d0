"""The exact paired sign-flip permutation test over seeds: hand-enumerated values, and compare.csv's
p_value / p_min columns from trial folders written by hand (no training)."""

from __future__ import annotations

import csv
import itertools
from pathlib import Path

import numpy as np
import pytest

from spikeprof.files import csv_text, json_text
from spikeprof.sweep import aggregate, grid, stats


def brute_force_p(d: list[float]) -> float:
    """The definition, spelled out: every sign assignment, |mean| >= |observed mean| (exact
    rational-friendly inputs only, so no tolerance is needed)."""
    observed = abs(sum(d))
    hits = sum(abs(sum(s * x for s, x in zip(signs, d, strict=True))) >= observed
               for signs in itertools.product((1, -1), repeat=len(d)))
    return hits / 2 ** len(d)


# -- the test itself ------------------------------------------------------------------------------

def test_five_seeds_all_one_sign_give_the_smallest_p_one_sixteenth():
    # Only the observed assignment and its mirror reach |mean| = mean(d): 2 / 32.
    for d in ([1.0, 2.0, 3.0, 4.0, 5.0], [-0.1, -7.0, -0.003, -2.0, -1e6]):
        test = stats.sign_flip_test(d)
        assert (test.p_value, test.p_min, test.n, test.exact) == (0.0625, 0.0625, 5, True)
        assert test.at_minimum
    assert stats.sign_flip_p_min(5) == 2 / 32 == 1 / 16


def test_five_seeds_cannot_reach_p_below_0_05():
    # Every sign pattern of five distinct magnitudes: the smallest p is 1/16 > 0.05.
    magnitudes = [0.3, 1.1, 2.0, 0.7, 5.0]
    ps = [stats.sign_flip_test([s * m for s, m in zip(signs, magnitudes, strict=True)]).p_value
          for signs in itertools.product((1, -1), repeat=5)]
    assert min(ps) == 0.0625 and all(p >= 0.0625 for p in ps)


def test_a_case_enumerated_by_hand():
    # d = [1, -2, 3]: observed sum 2 (mean 2/3). The 8 signed sums of (1, 2, 3):
    # +++ 6, ++- 0, +-+ 2, +-- -4, -++ 4, -+- -2, --+ 0, --- -6; |sum| >= 2 in 6 of them.
    test = stats.sign_flip_test([1.0, -2.0, 3.0])
    assert test.p_value == 6 / 8 and test.statistic == pytest.approx(2 / 3)
    assert test.p_min == 2 / 8 and not test.at_minimum


def test_ties_count_as_at_least_as_extreme():
    # d = [2, 1, -1]: observed sum 2. Signed sums of (2, 1, 1): 4, 2, 2, 0, 0, -2, -2, -4.
    # |sum| >= 2: 6 of 8 (the four sums of exactly +-2 are ties); "> 2" would give 2 of 8.
    assert stats.sign_flip_test([2.0, 1.0, -1.0]).p_value == 6 / 8


def test_ties_survive_float_rounding():
    # d = [0.1, 0.2, -0.3, 0.6]: observed 0.6, and -0.1 - 0.2 + 0.3 + 0.6 is 0.6 too, up to the last
    # bit. Signed sums of (0.1, 0.2, 0.3) are {0.6, 0.4, 0.2, 0, 0, -0.2, -0.4, -0.6}; with +-0.6 the
    # |sums| >= 0.6 are 1.2, 1.0, 0.8, 0.6, 0.6 on each side: 10 of 16.
    assert stats.sign_flip_test([0.1, 0.2, -0.3, 0.6]).p_value == 10 / 16


def test_swapping_a_and_b_gives_the_same_p():
    a = {0: 10.0, 1: 12.5, 2: 11.0, 3: 9.0, 4: 14.0}
    b = {0: 11.0, 1: 12.0, 2: 13.5, 3: 9.5, 4: 13.0}
    forward, backward = stats.paired_sign_flip(a, b), stats.paired_sign_flip(b, a)
    assert forward.p_value == backward.p_value and forward.p_min == backward.p_min
    assert forward.statistic == pytest.approx(-backward.statistic)


def test_one_seed_gives_p_one_and_no_seed_gives_none():
    # One difference: +d and -d have the same |mean|, both count.
    assert (stats.sign_flip_test([3.5]).p_value, stats.sign_flip_test([3.5]).p_min) == (1.0, 1.0)
    empty = stats.sign_flip_test([])
    assert (empty.p_value, empty.p_min, empty.n, empty.statistic) == (None, None, 0, None)
    assert stats.paired_sign_flip({0: 1.0}, {1: 2.0}).p_value is None  # no shared seed


def test_all_differences_zero_give_p_one():
    assert stats.sign_flip_test([0.0] * 5).p_value == 1.0
    # A zero among same-sign differences ties with its own flip: p doubles to 4 / 32.
    assert stats.sign_flip_test([1.0, 2.0, 0.0, 3.0, 4.0]).p_value == 4 / 32


@pytest.mark.parametrize("n", [2, 3, 4, 6, 8])
def test_matches_the_definition_on_integer_differences(n):
    rng = np.random.default_rng(n)
    for _ in range(5):
        d = [float(x) for x in rng.integers(-5, 6, n)]
        assert stats.sign_flip_test(d).p_value == brute_force_p(d), d


def test_deterministic():
    d = [0.3, -1.2, 2.5, 0.8, -0.1]
    assert stats.sign_flip_test(d) == stats.sign_flip_test(d)
    big = list(np.linspace(-1.0, 3.0, 25))  # above 20 seeds: seeded Monte Carlo
    assert stats.sign_flip_test(big, draws=2000) == stats.sign_flip_test(big, draws=2000)


def test_twenty_seeds_are_exact_and_above_that_monte_carlo_agrees():
    exact = stats.sign_flip_test([1.0] * 20)
    assert exact.exact and exact.p_value == 2 / 2**20 == exact.p_min
    d = np.random.default_rng(3).normal(0.2, 1.0, 21)
    sampled = stats.sign_flip_test(d)
    assert not sampled.exact and sampled.p_min == 1 / (stats.SIGN_FLIP_DRAWS + 1)
    # The exact p of these 21 differences, by the same doubling enumeration (2^21 sums).
    sums = np.zeros(1)
    for x in d:
        sums = np.concatenate((sums + x, sums - x))
    want = np.mean(np.abs(sums) >= abs(d.sum()) - 1e-9)
    # 100,000 draws: standard error sqrt(p (1 - p) / 1e5) <= 0.0016.
    assert sampled.p_value == pytest.approx(want, abs=0.01)


# -- compare.csv -----------------------------------------------------------------------------------

EPISODE = ("episode", "seed", "return", "length", "crashed", "crashes", "mean_speed")
# Per seed 0..4: ttsa returns 1 more than ssa on every seed; density differences mixed in sign.
DENSITY = {"ssa": [0.20, 0.22, 0.18, 0.25, 0.21], "ttsa": [0.10, 0.25, 0.12, 0.20, 0.19]}


def fake_trial(folder: Path, variant: str, seed: int) -> None:
    """A finished trial's files as a sweep writes them (numbers made up, no training)."""
    (folder / "profile").mkdir(parents=True)
    (folder / "trial.json").write_text(json_text({"trial": folder.name, "status": "done", "attempts": 1}))
    offset = 1.0 if variant == "ttsa" else 0.0
    episodes = [dict(zip(EPISODE, (i, i, 10.0 + seed + i + offset, 30, 0, 0, 20.0), strict=True))
                for i in range(2)]
    (folder / "evaluate.csv").write_text(csv_text(episodes, EPISODE))
    (folder / "eval.csv").write_text(csv_text([{"step": 100, "return_mean": 9.0 + seed}],
                                              ("step", "return_mean")))
    density = DENSITY[variant][seed]
    summary = {"density_mean": density, "density_max": 0.5, "dense_macs": 100, "macs": 100, "acs": 0,
               "other_ops": 5, "energy_pj": 460.0}
    (folder / "profile" / "summary.csv").write_text(csv_text([summary], tuple(summary)))
    (folder / "profile" / "layers.csv").write_text(csv_text([{"layer": "fc1", "density": density}],
                                                            ("layer", "density")))


def fake_sweep(out: Path, seeds: str) -> Path:
    spec = grid.make_spec("ssa,ttsa", seeds, "highway", "cpu", 2)
    grid.write_spec(out, spec)
    for trial in spec.trials:
        fake_trial(grid.trial_folder(out, trial), trial.variant, trial.seed)
    return out


def compare_rows(out: Path) -> dict[str, dict[str, str]]:
    with open(out / "compare.csv", newline="") as handle:
        reader = csv.DictReader(handle)
        assert tuple(reader.fieldnames) == aggregate.COMPARE_COLUMNS
        return {row["metric"]: row for row in reader}


def test_compare_csv_carries_the_sign_flip_p_beside_its_minimum(tmp_path):
    out = fake_sweep(tmp_path / "sweep", "0-4")
    aggregate.aggregate(out)
    rows = compare_rows(out)
    # Return: +1 on all five seeds -> the smallest p, 1/16; the bootstrap interval is [1, 1].
    ret = rows["return_mean"]
    assert (ret["n"], ret["p_value"], ret["p_min"], ret["excludes_zero"]) == ("5", "0.0625", "0.0625", "true")
    # Crash rate 0 everywhere: every difference 0 -> p = 1.
    assert float(rows["crash_rate"]["p_value"]) == 1.0
    # Density: d = [-0.10, +0.03, -0.06, -0.05, -0.02] (ttsa - ssa); one seed disagrees.
    d = [t - s for s, t in zip(DENSITY["ssa"], DENSITY["ttsa"], strict=True)]
    density = rows["density_mean"]
    assert float(density["p_value"]) == pytest.approx(stats.sign_flip_test(d).p_value, rel=1e-9)
    assert float(density["p_value"]) > float(density["p_min"]) == 0.0625


def test_one_paired_seed_reports_p_one_and_no_interval(tmp_path):
    out = fake_sweep(tmp_path / "sweep", "0")
    aggregate.aggregate(out)
    ret = compare_rows(out)["return_mean"]
    assert (ret["n"], ret["ci_low"], ret["p_value"], ret["p_min"]) == ("1", "", "1", "1")


def test_every_compare_column_is_described():
    assert all(column.doc for column in aggregate.COMPARE)
    doc = {column.name: column.doc for column in aggregate.COMPARE}
    assert "0.0625" in doc["p_min"] and "impossible" in doc["p_min"]
