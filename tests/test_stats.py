"""The report's claim statistics (:mod:`posekit.report.stats`) on simulated and hand-computed
cases: the bootstrap interval's coverage, the interquartile mean, the probability of
improvement (ties 1/2), the permutation test counted by hand, the power analysis against an
independent computation and textbook values, and the differences table with unequal seed
counts per group and an unpaired fallback."""

from __future__ import annotations

import math
from typing import cast

import numpy as np
import pandas as pd
import pytest
from scipy import integrate
from scipy import stats as scipy_stats

from posekit.report.config import Statistics
from posekit.report.data import StudyData
from posekit.report.sections import Pair
from posekit.report.sections.differences import (
    DIFFERENCE_COLUMNS,
    differences,
    differences_caption,
)
from posekit.report.stats import (
    BETTER,
    difference,
    improvement_paired,
    improvement_unpaired,
    interval,
    iqm,
    iqm_interval,
    permutation,
    power_of,
    seeds_for_power,
)

# -- the bootstrap interval's coverage -------------------------------------------------------

SAMPLES = 400  # simulated studies per coverage check


def _coverage(n: int) -> float:
    """The share of ``SAMPLES`` simulated sets of ``n`` normal values (mean 2, std 1) whose
    percentile bootstrap interval of the mean, made as the report makes it (the default
    Statistics: 95%, 9,999 resamples), covers the true mean 2."""
    rng = np.random.default_rng(20240515)
    config = Statistics()
    hits = 0
    for _ in range(SAMPLES):
        i = interval(rng.normal(2.0, 1.0, n), config)
        hits += i.low <= 2.0 <= i.high
    return hits / SAMPLES


def _binomial_band(p: float) -> tuple[float, float]:
    """The central 99.9% of the observed coverage of ``SAMPLES`` draws at true coverage p."""
    low, high = scipy_stats.binom.ppf([0.0005, 0.9995], SAMPLES, p)
    return low / SAMPLES, high / SAMPLES


def _percentile_coverage(n: int, level: float = 0.95) -> float:
    """The percentile bootstrap of a normal mean is about ``mean ± z s √((n−1)/n) / √n``
    (the plug-in std), so it covers about ``P(|t_{n−1}| < z √((n−1)/n))``."""
    z = scipy_stats.norm.ppf(0.5 + level / 2)
    return float(1 - 2 * scipy_stats.t.sf(z * math.sqrt((n - 1) / n), n - 1))


def test_the_bootstrap_interval_covers_a_known_mean_at_about_the_nominal_rate():
    """n = 50 values per set: the percentile interval's known under-coverage (it uses the
    normal quantile and the plug-in std where a t interval would use t and ddof = 1) is
    about 0.8 points there (0.942 expected), well inside the binomial tolerance of 400 sets
    around 0.95 (from 0.91 to 0.9825); at n = 10 it is 4.6 points (0.904 expected, next
    test), below that band, so a test of the nominal rate there would pass or fail by the
    luck of the simulation's seed."""
    expected = _percentile_coverage(50)
    low, high = _binomial_band(0.95)
    assert 0.94 < expected < 0.95 and low + 0.02 < expected  # the choice of n, checked
    assert low <= _coverage(50) <= high


def test_with_few_seeds_the_percentile_interval_covers_less_often_than_its_level():
    """At n = 10 the percentile interval covers about 90%, not 95%: why the report reads
    intervals over 2 or 3 seeds as the spread of the seeds, not as a test."""
    expected = _percentile_coverage(10)
    assert expected == pytest.approx(0.904, abs=1e-3)
    got = _coverage(10)
    low, high = _binomial_band(expected)
    assert low <= got <= high and got < 0.95


# -- the interquartile mean ------------------------------------------------------------------


def test_the_interquartile_mean_is_the_mean_of_the_middle_half():
    assert iqm([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 100.0]) == 4.5  # 8 values: mean of 3..6
    assert iqm([10.0, 1.0, 2.0, 3.0, -50.0]) == 2.0  # 5 values: int(1.25) = 1 cut each end
    assert iqm([5.0, 1.0, 3.0]) == 3.0  # below 4 values nothing is cut: the mean
    values = np.array([0.3, 1.2, -0.4, 2.5, 0.9, 7.0])
    got = iqm_interval(values, Statistics())
    expected = scipy_stats.bootstrap(
        (values,),
        lambda x, axis: scipy_stats.trim_mean(x, 0.25, axis=axis),
        n_resamples=9999,
        method="percentile",
        rng=np.random.default_rng(0),
    ).confidence_interval
    assert got.value == pytest.approx(np.mean([0.3, 0.9, 1.2, 2.5]))
    assert (got.low, got.high, got.method) == (expected.low, expected.high, "percentile")
    assert iqm_interval(values, Statistics()) == got  # the same generator every time
    bca = iqm_interval(values, Statistics(method="BCa"))
    assert bca.method == "BCa" and bca.low <= got.value <= bca.high


def test_an_unpaired_iqm_difference_is_the_iqm_of_a_minus_the_iqm_of_b():
    a = {0: 1.0, 1: 2.0, 2: 3.0, 3: 4.0, 4: 50.0}  # IQM 3 (2, 3, 4)
    b = {10: 0.5, 11: 1.0, 12: 3.5}  # IQM = mean = 5/3
    d = difference(a, b, Statistics())
    assert d.pairing == "unpaired" and d.iqm.value == pytest.approx(3.0 - 5.0 / 3.0)
    assert d.iqm.low <= d.iqm.value <= d.iqm.high
    assert d.mean == pytest.approx(12.0 - 5.0 / 3.0)


# -- the probability of improvement ----------------------------------------------------------


def test_the_paired_probability_of_improvement_counts_a_tie_as_half():
    diffs = [1.0, 0.0, -2.0, 3.0]  # a − b per seed: a wins, ties, loses, wins
    assert improvement_paired(diffs, Statistics()).value == (1 + 0.5 + 0 + 1) / 4
    # lower is better (keypoint MSE): a is better where a − b < 0
    assert improvement_paired(diffs, Statistics(), higher=False).value == (0 + 0.5 + 1 + 0) / 4
    a = {0: 2.0, 1: 1.0, 2: 0.0, 3: 5.0}
    b = {0: 1.0, 1: 1.0, 2: 2.0, 3: 2.0}
    d = difference(a, b, Statistics(), higher=False)
    assert d.pairing == "paired" and d.poi.value == 0.375
    assert 0.0 <= d.poi.low <= 0.375 <= d.poi.high <= 1.0
    same = improvement_paired([2.0, 2.0, 2.0], Statistics())  # a better on every seed
    assert (same.value, same.low, same.high) == (1.0, 1.0, 1.0)


def test_the_unpaired_probability_of_improvement_is_u_over_every_pair():
    a, b = [1.0, 2.0, 3.0], [2.0, 5.0]
    # pairs (a, b): (1,2) (1,5) (2,2) (2,5) (3,2) (3,5): a larger once, one tie, of 6
    got = improvement_unpaired(a, b, Statistics())
    assert got.value == pytest.approx(1.5 / 6)
    assert got.value == pytest.approx(scipy_stats.mannwhitneyu(a, b).statistic / 6)
    # lower is better: a smaller in 4 pairs, one tie
    assert improvement_unpaired(a, b, Statistics(), higher=False).value == pytest.approx(4.5 / 6)
    assert 0.0 <= got.low <= got.value <= got.high <= 1.0
    one = improvement_unpaired([3.0], b, Statistics())  # one seed: no interval
    assert one.value == 0.5 and math.isnan(one.low)


def test_the_bootstrapped_share_of_wins_is_the_mann_whitney_u_over_nm():
    from posekit.report.stats import _wins

    rng = np.random.default_rng(3)
    x, y = rng.integers(0, 4, (7, 5)).astype(float), rng.integers(0, 4, (7, 3)).astype(float)
    expected = scipy_stats.mannwhitneyu(x, y, axis=-1, method="asymptotic").statistic / 15
    np.testing.assert_allclose(_wins(x, y), expected)


# -- the permutation test --------------------------------------------------------------------


def test_a_paired_permutation_test_of_three_seeds_counts_the_8_sign_flips():
    # sums of ±1 ±2 ±3: 6, 4, 2, 0, 0, -2, -4, -6 (one per sign flip)
    got = permutation((np.array([1.0, 2.0, 3.0]),), Statistics())
    assert (got.permutations, got.exact) == (8, True)
    assert got.p_value == pytest.approx(2 * 1 / 8)  # only the observed sum 6 is >= 6
    got = permutation((np.array([-1.0, 2.0, 3.0]),), Statistics())  # sum 4: 6 and 4
    assert got.p_value == pytest.approx(2 * 2 / 8)
    got = permutation((np.array([1.0, 2.0, -3.0]),), Statistics())  # sum 0: 5 of 8 each side
    assert got.p_value == 1.0
    d = difference({0: 2.0, 1: 4.0, 2: 6.0}, {0: 1.0, 1: 2.0, 2: 3.0}, Statistics())
    assert (d.test.p_value, d.test.permutations, d.test.exact) == (0.25, 8, True)


def test_an_unpaired_permutation_test_counts_the_ways_to_split_the_seeds():
    # 5 values into 3 and 2: comb(5, 2) = 10 splits; a = {1, 2, 3}, b = {4, 5} is the most
    # extreme (3 − 1.5 = 2.5 the other way round only for a = {3, 4, 5}): 1 of 10 per side
    got = permutation((np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0])), Statistics())
    assert (got.permutations, got.exact) == (10, True)
    assert got.p_value == pytest.approx(0.2)


def test_a_permutation_test_is_monte_carlo_beyond_the_configured_count():
    d = (np.arange(1.0, 15.0),)  # 2^14 = 16,384 sign flips
    drawn = permutation(d, Statistics())
    assert (drawn.permutations, drawn.exact) == (9999, False)
    assert drawn.p_value == pytest.approx(2 / 10000)  # (0 + 1) / (9999 + 1), both sides
    exact = permutation(d, Statistics(permutations=20_000))
    assert (exact.permutations, exact.exact) == (16_384, True)
    assert exact.p_value == pytest.approx(2 / 16_384)
    assert permutation(d, Statistics()) == drawn  # seeded: the same every time


# -- the power analysis ----------------------------------------------------------------------


def _power_by_hand(effect: float, n: int, paired: bool, alpha: float = 0.05) -> float:
    """The t-test's power without scipy's noncentral t: T = (Z + δ) / √(V / df), V ~ χ²(df),
    so P(|T| > c) = E_V[Φ(−c √(V/df) + δ) + Φ(−c √(V/df) − δ)], integrated over V."""
    df = n - 1 if paired else 2 * n - 2
    delta = effect * math.sqrt(n if paired else n / 2)
    c = scipy_stats.t.ppf(1 - alpha / 2, df)

    def integrand(v: float) -> float:
        scale = c * math.sqrt(v / df)
        tails = scipy_stats.norm.cdf(-scale + delta) + scipy_stats.norm.cdf(-scale - delta)
        return float(tails * scipy_stats.chi2.pdf(v, df))

    return float(integrate.quad(integrand, 0, np.inf, limit=200)[0])


@pytest.mark.parametrize(
    ("effect", "paired", "seeds"),
    [
        (1.0, True, 10),  # paired (one-sample) t, d = 1: power 0.748 at 9, 0.803 at 10
        (0.5, False, 64),  # two-sample, d = 0.5: 64 per group (Cohen 1988, Table 2.4.1)
        (0.8, False, 26),  # two-sample, d = 0.8: 26 per group (ibid.)
        (1.0, False, 17),  # two-sample, d = 1: 17 per group
        (5.5, True, 3),  # a large effect, where scipy's nct.cdf of the lower tail is NaN
    ],
)
def test_the_power_analysis_matches_an_independent_computation(effect, paired, seeds):
    config = Statistics()
    assert seeds_for_power(effect, paired, config) == seeds
    for n, enough in ((seeds - 1, False), (seeds, True)):
        by_hand = _power_by_hand(effect, n, paired)
        assert power_of(effect, n, paired) == pytest.approx(by_hand, abs=1e-6)
        assert (by_hand >= 0.8) is enough


def test_power_is_finite_and_grows_with_the_seeds():
    for effect in (0.01, 0.3, 1.0, 5.5, 40.0):
        for paired in (True, False):
            power = np.array([power_of(effect, n, paired) for n in range(2, 60)])
            assert np.all(np.isfinite(power)) and np.all(np.diff(power) >= -1e-12)


def test_the_power_analysis_reads_the_observed_effect_and_says_when_it_cannot():
    config = Statistics()
    # paired differences 1, 2, 3: mean 2, std 1, effect 2
    d = difference({0: 1.0, 1: 2.0, 2: 3.0}, {0: 0.0, 1: 0.0, 2: 0.0}, config)
    assert d.power.effect == pytest.approx(2.0)
    assert d.power.seeds == seeds_for_power(2.0, True, config) == 5
    # unpaired: the pooled std, sqrt(((3−1)·1 + (3−1)·1) / 4) = 1
    u = difference({0: 1.0, 1: 2.0, 2: 3.0}, {5: 0.0, 6: 1.0, 7: 2.0}, config)
    assert u.pairing == "unpaired" and u.power.effect == pytest.approx(1.0)
    assert u.power.seeds == 17
    constant = difference({0: 3.0, 1: 4.0}, {0: 1.0, 1: 2.0}, config)  # std 0: n/a
    assert math.isnan(constant.power.seeds) and math.isnan(constant.power.effect)
    zero = difference({0: 1.0, 1: 3.0}, {0: 2.0, 1: 2.0}, config)  # mean 0: n/a
    assert math.isnan(zero.power.seeds)
    assert math.isnan(seeds_for_power(0.0, True, config))
    # d = 0.01 needs about 78,500 pairs: beyond the search
    assert seeds_for_power(0.01, True, config) == math.inf
    assert seeds_for_power(0.01, True, Statistics(max_seeds=100_000)) == pytest.approx(
        78_500, rel=0.01
    )


# -- the differences table -------------------------------------------------------------------


class _Cells:
    """The part of :class:`StudyData` the differences table reads: its cells."""

    def __init__(self, cells: pd.DataFrame) -> None:
        self.cells = cells

    def ok(self) -> pd.DataFrame:
        return self.cells[self.cells["status"] == "ok"]


def _cells(group: str, condition: str, seeds: list[int], mse: list[float]) -> list[dict]:
    return [
        {
            "env": "Hopper-v5",
            "group": group,
            "condition": condition,
            "seed": s,
            "status": "ok",
            "keypoint_mse": m,
            "pose_return": 100.0 - 10 * m,
        }
        for s, m in zip(seeds, mse)
    ]


def test_the_differences_table_takes_any_number_of_seeds_per_group():
    rows = (
        # five seeds: masked better (lower MSE) on every seed
        _cells("five", "dropout-masked p=0.3", [0, 1, 2, 3, 4], [1.0, 1.2, 0.9, 1.1, 1.4])
        + _cells("five", "dropout-zero p=0.3", [0, 1, 2, 3, 4], [2.0, 2.5, 1.9, 2.2, 2.1])
        # three seeds
        + _cells("three", "dropout-masked p=0.3", [0, 1, 2], [1.0, 2.0, 1.5])
        + _cells("three", "dropout-zero p=0.3", [0, 1, 2], [1.5, 1.8, 2.5])
        # one side has fewer seeds, 3 shared: paired on those 3
        + _cells("partial", "dropout-masked p=0.3", [0, 1, 2, 3, 4], [1.0, 1.1, 1.2, 9.0, 9.0])
        + _cells("partial", "dropout-zero p=0.3", [0, 1, 2], [2.0, 2.4, 2.0])
        # one side has fewer seeds, none shared with the other: unpaired
        + _cells("mixed", "dropout-masked p=0.3", [0, 1, 2], [1.0, 1.1, 1.2])
        + _cells("mixed", "dropout-zero p=0.3", [3, 4], [2.0, 2.4])
        # one side has a single seed: a difference without interval, test or power
        + _cells("single", "dropout-masked p=0.3", [0, 1, 2], [1.0, 1.1, 1.2])
        + _cells("single", "dropout-zero p=0.3", [3], [2.0])
    )
    data = cast(StudyData, _Cells(pd.DataFrame(rows)))
    metrics = ("keypoint_mse", "pose_return")
    pairs = tuple(
        Pair("Hopper-v5", g, "dropout-masked p=0.3", "dropout-zero p=0.3", metrics)
        for g in ("five", "three", "partial", "mixed", "single")
    )
    config = Statistics()
    table, shown = differences(data, pairs, config)
    assert list(table.columns) == DIFFERENCE_COLUMNS

    def t(group: str, metric: str) -> pd.Series:
        return table[(table["group"] == group) & (table["metric"] == metric)].iloc[0]

    mse = table[table["metric"] == "keypoint_mse"]
    assert list(mse["group"]) == ["five", "three", "partial", "mixed", "single"]
    assert list(mse["pairing"]) == ["paired", "paired", "paired", "unpaired", ""]
    assert tuple(t("five", "keypoint_mse")[["n", "n_a", "n_b"]]) == (5, 5, 5)
    assert tuple(t("three", "keypoint_mse")[["n", "n_a", "n_b"]]) == (3, 3, 3)
    assert tuple(t("partial", "keypoint_mse")[["n", "n_a", "n_b"]]) == (3, 5, 3)
    assert t("partial", "keypoint_mse")["mean"] == pytest.approx(-1.0333333)  # seeds 0-2
    assert tuple(t("mixed", "keypoint_mse")[["n", "n_a", "n_b"]]) == (2, 3, 2)
    assert tuple(t("single", "keypoint_mse")[["n", "n_a", "n_b"]]) == (1, 3, 1)

    five = t("five", "keypoint_mse")
    diffs = np.array([-1.0, -1.3, -1.0, -1.1, -0.7])
    assert five["better"] == "lower" and five["mean"] == pytest.approx(diffs.mean())
    assert five["iqm"] == pytest.approx(np.mean([-1.1, -1.0, -1.0]))  # 5 values: 1 cut
    assert five["poi"] == 1.0  # masked has the lower MSE on every seed
    assert (five["permutations"], five["exact"]) == (32, True)
    assert five["p_value"] == pytest.approx(2 / 32)  # every sign negative: 1 of 32 per side
    effect = abs(diffs.mean()) / np.std(diffs, ddof=1)
    assert five["effect_size"] == pytest.approx(effect)
    assert five["power_seeds"] == seeds_for_power(effect, True, config)
    # pose return = 100 − 10 · MSE: higher is better, the same winner
    assert t("five", "pose_return")["better"] == "higher"
    assert t("five", "pose_return")["poi"] == 1.0

    mixed = t("mixed", "keypoint_mse")
    assert mixed["poi"] == 1.0 and np.isnan(mixed["std"])
    assert (mixed["permutations"], mixed["exact"]) == (math.comb(5, 2), True)
    assert mixed["p_value"] == pytest.approx(0.2)  # the most extreme of 10 splits, each side
    single = t("single", "keypoint_mse")
    assert single["permutations"] == 0 and np.isnan(single["p_value"])
    assert np.isnan(single["power_seeds"]) and single["poi"] == 1.0

    assert list(shown.columns) == [
        "env",
        "group",
        "difference",
        "metric",
        "better",
        "Δ mean ± std [CI]",
        "Δ IQM [CI]",
        "P(a better) [CI]",
        "permutation p",
        "seeds for 80% power",
    ]
    assert len(shown) == len(table) == 10

    def s(group: str, column: str) -> str:
        rows = shown[(shown["group"] == group) & (shown["metric"] == "keypoint MSE (m²)")]
        return str(rows[column].iloc[0])

    assert s("five", "permutation p") == "0.0625 (exact, 32)"
    assert s("single", "permutation p") == "—"
    assert s("partial", "Δ mean ± std [CI]").endswith("(n=3 paired)")
    assert s("single", "seeds for 80% power") == "n/a"
    assert s("single", "Δ mean ± std [CI]").endswith("(n=3 vs 1)")
    assert s("mixed", "Δ mean ± std [CI]").endswith("(n=3 vs 2, unpaired)")
    assert s("five", "P(a better) [CI]") == "1.00 [1.00, 1.00]"

    caption = differences_caption(table, config)
    assert "two-sided" in caption and "exact in every row" in caption and "8 to 32" in caption
    assert "80% power" in caption and "α = 0.05" in caption and "lower keypoint MSE" in caption


def test_a_power_analysis_beyond_its_search_says_so():
    # differences of mean 0.01 and std about 1: some 78,500 pairs
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 1.0, 6)
    noise = (noise - noise.mean()) / noise.std(ddof=1) + 0.01
    rows = _cells("g", "dropout-masked p=0.3", list(range(6)), list(noise))
    rows += _cells("g", "dropout-zero p=0.3", list(range(6)), [0.0] * 6)
    data = cast(StudyData, _Cells(pd.DataFrame(rows)))
    pair = Pair("Hopper-v5", "g", "dropout-masked p=0.3", "dropout-zero p=0.3", ("keypoint_mse",))
    table, shown = differences(data, (pair,), Statistics())
    assert table["power_seeds"].iloc[0] == math.inf
    assert shown["seeds for 80% power"].iloc[0] == "> 10000"
    few = Statistics(permutations=99)  # 2^6 = 64 sign flips: exact
    assert "exact in every row (every distinct permutation once: 64)" in (
        differences_caption(differences(data, (pair,), few)[0], few)
    )
    rows = _cells("g", "dropout-masked p=0.3", list(range(7)), list(np.arange(7.0)))
    rows += _cells("g", "dropout-zero p=0.3", list(range(7)), [0.0] * 7)
    data = cast(StudyData, _Cells(pd.DataFrame(rows)))
    table, _ = differences(data, (pair,), few)  # 2^7 = 128 > 99: Monte Carlo
    assert not table["exact"].iloc[0] and table["permutations"].iloc[0] == 99
    assert "Monte Carlo in every row (99 random permutations" in differences_caption(table, few)


def test_every_report_metric_has_a_direction():
    from posekit.report.config import REPORT_METRICS

    assert set(REPORT_METRICS) <= set(BETTER) and BETTER["keypoint_mse"] == "lower"
