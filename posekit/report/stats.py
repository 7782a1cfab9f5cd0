"""The report's statistics: sample std, bootstrap confidence intervals over seeds, and the
claim statistics of a difference between two conditions.

Every interval is :func:`scipy.stats.bootstrap` of its statistic (the mean, the interquartile
mean, the probability of improvement), with the method, level and resample count of the
study's :class:`posekit.report.config.Statistics` and a fresh generator
``numpy.random.default_rng(seed)`` per interval, so the same values always give the same
interval, whatever else the report computes. Fewer than two values give no interval (NaN).
A BCa interval that scipy cannot compute (identical values, a degenerate bootstrap
distribution) falls back to the percentile interval; :attr:`Interval.method` says which.

Differences between two conditions are paired by training seed where they share at least two
complete seeds (statistics of the per-seed differences), else unpaired (the two conditions
resampled separately). Beside the mean and its interval, a :class:`Difference` carries:

- the interquartile mean (IQM, :func:`scipy.stats.trim_mean` with 25% cut from each end) of
  the per-seed differences (paired), or the IQM of ``a`` minus the IQM of ``b`` (unpaired),
  with its bootstrap interval;
- the probability of improvement: the chance that ``a`` is better than ``b`` in the metric's
  good direction (:data:`BETTER`). Paired: the fraction of seeds where ``a`` beats ``b``;
  unpaired: the Mann-Whitney U statistic over ``n_a * n_b`` (every pair of seeds), as rliable
  defines it; ties count 1/2; with its bootstrap interval;
- a two-sided permutation test (:func:`scipy.stats.permutation_test`) of the mean difference:
  paired, random sign flips of the per-seed differences; unpaired, random reassignment of the
  pooled seeds to the two conditions. It is exact (every distinct permutation once) when
  ``Statistics.permutations`` covers them all, else Monte Carlo with that many;
- a power analysis: the fewest seeds per condition with which a two-sided t-test (paired on
  the per-seed differences, else two-sample with equal counts) at ``Statistics.alpha``
  detects a difference of the observed size with probability ``Statistics.power``, from the
  noncentral t distribution (:data:`scipy.stats.nct`), the effect size being the observed
  ``|mean| / std`` (the std of the per-seed differences, or the pooled std).

Example:
    >>> from posekit.report.config import Statistics
    >>> i = interval([1.0, 2.0, 4.0], Statistics())
    >>> (round(i.low, 3), round(i.high, 3), i.method)
    (1.0, 4.0, 'percentile')
    >>> d = difference({0: 3.0, 1: 5.0}, {0: 1.0, 1: 3.0}, Statistics())
    >>> (d.mean, d.low, d.high, d.pairing)
    (2.0, 2.0, 2.0, 'paired')
    >>> (d.poi.value, d.test.p_value, d.test.permutations, d.test.exact)
    (1.0, 0.5, 4, True)
    >>> iqm([1.0, 2.0, 3.0, 100.0])  # the middle half: 2 and 3
    2.5
    >>> seeds_for_power(1.0, paired=True, stats=Statistics())  # Cohen's d = 1: 10 pairs
    10.0
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from posekit.report.config import Statistics

__all__ = [
    "DDOF",
    "BETTER",
    "IQM_CUT",
    "Interval",
    "Estimate",
    "Permutation",
    "Power",
    "Difference",
    "interval",
    "iqm",
    "iqm_interval",
    "improvement_paired",
    "improvement_unpaired",
    "permutation",
    "power_of",
    "seeds_for_power",
    "difference",
    "sample_std",
]

#: the standard deviation the report prints: the sample std over seeds
DDOF = 1
#: the interquartile mean cuts this share of the values from each end
IQM_CUT = 0.25
#: which way each report metric improves: the keypoint MSEs (fixed-index and time-warped) are
#: errors, the rest are scores
BETTER: dict[str, Literal["higher", "lower"]] = {
    "pose_return": "higher",
    "env_return": "higher",
    "keypoint_mse": "lower",
    "keypoint_mse_dtw": "lower",
    "keypoint_mse_horizon": "lower",
    "length": "higher",
    "distance": "higher",
    "spearman": "higher",
}
_NAN = float("nan")


@dataclass(frozen=True)
class Interval:
    """A confidence interval; ``method`` is ``percentile``, ``BCa`` or ``""`` (none)."""

    low: float
    high: float
    method: str


@dataclass(frozen=True)
class Estimate:
    """A statistic's value and its bootstrap interval (``method`` as :class:`Interval`)."""

    value: float
    low: float
    high: float
    method: str


@dataclass(frozen=True)
class Permutation:
    """A two-sided permutation test of the mean difference.

    :param permutations: the permutations the null distribution has (every distinct one when
        ``exact``, else the random ones drawn); 0 when no test was made
    """

    p_value: float
    permutations: int
    exact: bool


@dataclass(frozen=True)
class Power:
    """The seeds per condition a two-sided t-test needs to detect the observed effect.

    :param effect: the observed effect size ``|mean difference| / std``
    :param seeds: the fewest seeds per condition (pairs, when paired) reaching the target
        power; NaN when the effect or its std is 0 or undefined, ``inf`` when more than
        ``Statistics.max_seeds`` would be needed
    """

    effect: float
    seeds: float


_NO_ESTIMATE = Estimate(_NAN, _NAN, _NAN, "")
_NO_TEST = Permutation(_NAN, 0, False)
_NO_POWER = Power(_NAN, _NAN)


@dataclass(frozen=True)
class Difference:
    """``a − b``: the mean difference, the std of per-seed differences (paired only), the
    interval and how it was made; then the claim statistics (see the module's docstring).

    :param n: pairs (paired) or the smaller of the two seed counts (unpaired)
    :param pairing: ``paired`` (by seed), ``unpaired`` or ``""`` (too few seeds)
    :param iqm: the IQM difference and its interval
    :param poi: the probability that ``a`` is better than ``b`` and its interval
    :param test: the permutation test
    :param power: the power analysis
    """

    mean: float
    std: float
    low: float
    high: float
    n: int
    n_a: int
    n_b: int
    pairing: str
    method: str
    iqm: Estimate = field(default=_NO_ESTIMATE)
    poi: Estimate = field(default=_NO_ESTIMATE)
    test: Permutation = field(default=_NO_TEST)
    power: Power = field(default=_NO_POWER)


def sample_std(values: Sequence[float] | np.ndarray) -> float:
    """The std with ``ddof`` :data:`DDOF`; NaN for fewer than two values."""
    x = np.asarray(values, dtype=float)
    return float(np.std(x, ddof=DDOF)) if len(x) > DDOF else _NAN


def iqm(values: Sequence[float] | np.ndarray) -> float:
    """The interquartile mean: :func:`scipy.stats.trim_mean` cutting :data:`IQM_CUT` from
    each end (``int(0.25 * n)`` values; none below 4 values, where it is the mean)."""
    from scipy.stats import trim_mean

    x = np.asarray(values, dtype=float)
    return float(trim_mean(x, IQM_CUT)) if len(x) else _NAN


def _mean(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(x, axis=axis)


def _mean_difference(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(x, axis=axis) - np.mean(y, axis=axis)


def _iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    from scipy.stats import trim_mean

    return trim_mean(x, IQM_CUT, axis=axis)


def _iqm_difference(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    return _iqm(x, axis) - _iqm(y, axis)


def _wins(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    """The share of pairs (x_i, y_j) with x_i > y_j, ties 1/2 (``U / (n m)``)."""
    x, y = np.moveaxis(x, axis, -1), np.moveaxis(y, axis, -1)
    gap = x[..., :, None] - y[..., None, :]
    return np.mean((gap > 0) + 0.5 * (gap == 0), axis=(-2, -1))


def _bootstrap(data: tuple[np.ndarray, ...], statistic: Callable, stats: Statistics) -> Interval:
    """scipy's interval of ``statistic`` on ``data``; BCa falls back to percentile."""
    from scipy.stats import bootstrap

    methods = [stats.method] if stats.method == "percentile" else [stats.method, "percentile"]
    for method in methods:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # degenerate data: handled below
            result = bootstrap(
                data,
                statistic,
                n_resamples=stats.resamples,
                confidence_level=stats.level,
                method=method,
                rng=np.random.default_rng(stats.seed),
            )
        low, high = (float(v) for v in result.confidence_interval)
        if math.isfinite(low) and math.isfinite(high):
            return Interval(low, high, method)
    return Interval(_NAN, _NAN, "")


def _clean(values: Sequence[float] | np.ndarray) -> np.ndarray:
    x = np.asarray(values, dtype=float)
    return x[np.isfinite(x)]


def interval(values: Sequence[float] | np.ndarray, stats: Statistics) -> Interval:
    """The bootstrap interval of the mean of ``values`` (NaN values dropped)."""
    x = _clean(values)
    if len(x) < 2:
        return Interval(_NAN, _NAN, "")
    if np.all(x == x[0]):  # every resample has the same mean
        return Interval(float(x[0]), float(x[0]), stats.method)
    return _bootstrap((x,), _mean, stats)


def iqm_interval(values: Sequence[float] | np.ndarray, stats: Statistics) -> Estimate:
    """The IQM of ``values`` (NaN values dropped) and its bootstrap interval."""
    x = _clean(values)
    if len(x) < 2:
        return Estimate(iqm(x), _NAN, _NAN, "")
    value = iqm(x)
    if np.all(x == x[0]):
        return Estimate(value, value, value, stats.method)
    i = _bootstrap((x,), _iqm, stats)
    return Estimate(value, i.low, i.high, i.method)


def _oriented(x: np.ndarray, higher: bool) -> np.ndarray:
    """Values that are larger where better: negated when lower is better."""
    return x if higher else -x


def improvement_paired(
    differences: Sequence[float] | np.ndarray, stats: Statistics, higher: bool = True
) -> Estimate:
    """P(a better than b) from per-seed differences ``a − b``: the fraction of seeds where
    ``a`` is better (larger when ``higher``, else smaller), a tie counting 1/2, with the
    bootstrap interval of that fraction (the mean of the per-seed 1, 1/2 or 0)."""
    d = _oriented(_clean(differences), higher)
    if not len(d):
        return _NO_ESTIMATE
    wins = (d > 0) + 0.5 * (d == 0)
    i = interval(wins, stats)
    return Estimate(float(wins.mean()), i.low, i.high, i.method)


def improvement_unpaired(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    stats: Statistics,
    higher: bool = True,
) -> Estimate:
    """P(a better than b) over every pair of seeds: the Mann-Whitney U statistic of ``a``
    over ``n_a * n_b`` (of the values negated when lower is better; ties 1/2), as rliable's
    probability of improvement, with its bootstrap interval (each side resampled on its
    own) when each side has at least two values."""
    from scipy.stats import mannwhitneyu

    x, y = _oriented(_clean(a), higher), _oriented(_clean(b), higher)
    if not len(x) or not len(y):
        return _NO_ESTIMATE
    value = float(mannwhitneyu(x, y, method="asymptotic").statistic / (len(x) * len(y)))
    if len(x) < 2 or len(y) < 2:
        return Estimate(value, _NAN, _NAN, "")
    if np.all(x == x[0]) and np.all(y == y[0]):
        return Estimate(value, value, value, stats.method)
    i = _bootstrap((x, y), _wins, stats)
    return Estimate(value, i.low, i.high, i.method)


def permutation(data: tuple[np.ndarray, ...], stats: Statistics) -> Permutation:
    """The two-sided permutation test of the mean difference.

    :param data: ``(d,)``, the per-seed differences (paired: the null distribution flips the
        sign of each, ``2**n`` distinct flips), or ``(a, b)``, two conditions' values
        (unpaired: the pooled values reassigned, ``comb(n_a + n_b, n_a)`` distinct ways)
    """
    from scipy.stats import permutation_test

    statistic: Callable[..., np.ndarray]
    if len(data) == 1:
        count = 2 ** len(data[0])
        kind, statistic = "samples", _mean
    else:
        count = math.comb(len(data[0]) + len(data[1]), len(data[0]))
        kind, statistic = "independent", _mean_difference
    result = permutation_test(
        data,
        statistic,
        permutation_type=kind,
        vectorized=True,
        n_resamples=stats.permutations,
        alternative="two-sided",
        rng=np.random.default_rng(stats.seed),
    )
    exact = count <= stats.permutations
    return Permutation(float(result.pvalue), count if exact else stats.permutations, exact)


def power_of(effect: float, n: int, paired: bool, alpha: float = 0.05) -> float:
    """The power of a two-sided t-test at level ``alpha`` with ``n`` seeds per condition
    against the effect size ``effect`` (Cohen's d): paired (one-sample t on ``n``
    differences, ``n − 1`` degrees of freedom, noncentrality ``d √n``) or two-sample
    (``2n − 2`` degrees of freedom, noncentrality ``d √(n/2)``).

    Both tails are upper tails: ``P(T < −c)`` for noncentrality δ is ``P(T > c)`` for −δ.
    (scipy 1.17's ``nct.cdf(−c, df, δ)`` is NaN for a large δ, where that tail is ~0.)"""
    from scipy.stats import nct, t

    df = n - 1 if paired else 2 * n - 2
    noncentrality = abs(effect) * math.sqrt(n if paired else n / 2)
    critical = t.ppf(1 - alpha / 2, df)
    upper, lower = nct.sf(critical, df, [noncentrality, -noncentrality])
    return float(upper + lower)


def seeds_for_power(effect: float, paired: bool, stats: Statistics) -> float:
    """The fewest seeds per condition (from 2) whose two-sided t-test at ``stats.alpha`` has
    power at least ``stats.power`` against ``effect``: NaN for an effect of 0 or undefined,
    ``inf`` beyond ``stats.max_seeds``. Power grows with n, so the search bisects."""
    if not math.isfinite(effect) or effect == 0:
        return _NAN

    def enough(n: int) -> bool:
        return power_of(effect, n, paired, stats.alpha) >= stats.power

    low, high = 1, 2  # low: known too few (or below the least), high: the next to try
    while not enough(high):
        if high >= stats.max_seeds:
            return math.inf
        low, high = high, min(2 * high, stats.max_seeds)
    while high - low > 1:
        middle = (low + high) // 2
        low, high = (low, middle) if enough(middle) else (middle, high)
    return float(high)


def _power(mean: float, std: float, paired: bool, stats: Statistics) -> Power:
    if not (math.isfinite(mean) and math.isfinite(std)) or mean == 0 or std == 0:
        return Power(_NAN, _NAN)
    effect = abs(mean) / std
    return Power(effect, seeds_for_power(effect, paired, stats))


def _pooled_std(x: np.ndarray, y: np.ndarray) -> float:
    dof = len(x) + len(y) - 2
    if dof < 1:
        return _NAN
    squares = (len(x) - 1) * np.var(x, ddof=1) + (len(y) - 1) * np.var(y, ddof=1)
    return float(math.sqrt(squares / dof))


def _finite(values: Mapping[int, float]) -> dict[int, float]:
    return {s: float(v) for s, v in values.items() if v is not None and math.isfinite(v)}


def difference(
    a: Mapping[int, float], b: Mapping[int, float], stats: Statistics, higher: bool = True
) -> Difference:
    """``a − b`` of two conditions' per-seed values (seed -> value; NaN values dropped).

    Paired by seed when at least two seeds have both (seeds only one side has are left out);
    else unpaired when each has at least two seeds; else the difference of means (and of
    IQMs, and the probability of improvement) without std, interval, test or power.

    :param higher: whether larger values of the metric are better (:data:`BETTER`): the
        probability of improvement is that of ``a`` being better than ``b`` in that sense
    """
    a, b = _finite(a), _finite(b)
    shared = sorted(set(a) & set(b))
    if not a or not b:
        return Difference(_NAN, _NAN, _NAN, _NAN, 0, len(a), len(b), "", "")
    if len(shared) >= 2:
        d = np.array([a[s] - b[s] for s in shared])
        i = interval(d, stats)
        std = sample_std(d)
        return Difference(
            float(d.mean()),
            std,
            i.low,
            i.high,
            len(d),
            len(a),
            len(b),
            "paired",
            i.method,
            iqm=iqm_interval(d, stats),
            poi=improvement_paired(d, stats, higher),
            test=permutation((d,), stats),
            power=_power(float(d.mean()), std, True, stats),
        )
    x, y = np.array(list(a.values())), np.array(list(b.values()))
    mean = float(x.mean() - y.mean())
    poi = improvement_unpaired(x, y, stats, higher)
    if len(x) < 2 or len(y) < 2:
        iqm_point = Estimate(iqm(x) - iqm(y), _NAN, _NAN, "")
        n = min(len(x), len(y))
        return Difference(mean, _NAN, _NAN, _NAN, n, len(x), len(y), "", "", iqm_point, poi)
    std = _NAN  # no per-seed differences to take a std of
    if np.all(x == x[0]) and np.all(y == y[0]):
        i = Interval(mean, mean, stats.method)
        middle = iqm(x) - iqm(y)
        iqm_estimate = Estimate(middle, middle, middle, stats.method)
    else:
        i = _bootstrap((x, y), _mean_difference, stats)
        j = _bootstrap((x, y), _iqm_difference, stats)
        iqm_estimate = Estimate(iqm(x) - iqm(y), j.low, j.high, j.method)
    return Difference(
        mean,
        std,
        i.low,
        i.high,
        min(len(x), len(y)),
        len(x),
        len(y),
        "unpaired",
        i.method,
        iqm=iqm_estimate,
        poi=poi,
        test=permutation((x, y), stats),
        power=_power(mean, _pooled_std(x, y), False, stats),
    )
