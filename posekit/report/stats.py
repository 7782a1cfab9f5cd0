"""The report's statistics: sample std and bootstrap confidence intervals over seeds.

Every interval is :func:`scipy.stats.bootstrap` of the mean, with the method, level and
resample count of the study's :class:`posekit.config.Statistics` and a fresh generator
``numpy.random.default_rng(seed)`` per interval, so the same values always give the same
interval, whatever else the report computes. Fewer than two values give no interval (NaN).
A BCa interval that scipy cannot compute (identical values, a degenerate bootstrap
distribution) falls back to the percentile interval; :attr:`Interval.method` says which.

Differences between two conditions are paired by training seed where they share at least two
complete seeds (the interval of the mean of per-seed differences), else unpaired (the two
conditions resampled separately, the interval of the difference of their means).

Example:
    >>> from posekit.config import Statistics
    >>> i = interval([1.0, 2.0, 4.0], Statistics())
    >>> (round(i.low, 3), round(i.high, 3), i.method)
    (1.0, 4.0, 'percentile')
    >>> d = difference({0: 3.0, 1: 5.0}, {0: 1.0, 1: 3.0}, Statistics())
    >>> (d.mean, d.low, d.high, d.pairing)
    (2.0, 2.0, 2.0, 'paired')
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from posekit.config import Statistics

__all__ = ["DDOF", "Interval", "Difference", "interval", "difference", "sample_std"]

#: the standard deviation the report prints: the sample std over seeds
DDOF = 1
_NAN = float("nan")


@dataclass(frozen=True)
class Interval:
    """A confidence interval; ``method`` is ``percentile``, ``BCa`` or ``""`` (none)."""

    low: float
    high: float
    method: str


@dataclass(frozen=True)
class Difference:
    """``a − b``: the mean difference, the std of per-seed differences (paired only), the
    interval and how it was made.

    :param n: pairs (paired) or the smaller of the two seed counts (unpaired)
    :param pairing: ``paired`` (by seed), ``unpaired`` or ``""`` (too few seeds)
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


def sample_std(values: Sequence[float] | np.ndarray) -> float:
    """The std with ``ddof`` :data:`DDOF`; NaN for fewer than two values."""
    x = np.asarray(values, dtype=float)
    return float(np.std(x, ddof=DDOF)) if len(x) > DDOF else _NAN


def _mean(x: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(x, axis=axis)


def _mean_difference(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(x, axis=axis) - np.mean(y, axis=axis)


def _bootstrap(data: tuple[np.ndarray, ...], statistic, stats: Statistics) -> Interval:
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


def interval(values: Sequence[float] | np.ndarray, stats: Statistics) -> Interval:
    """The bootstrap interval of the mean of ``values`` (NaN values dropped)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return Interval(_NAN, _NAN, "")
    if np.all(x == x[0]):  # every resample has the same mean
        return Interval(float(x[0]), float(x[0]), stats.method)
    return _bootstrap((x,), _mean, stats)


def _finite(values: Mapping[int, float]) -> dict[int, float]:
    return {s: float(v) for s, v in values.items() if v is not None and math.isfinite(v)}


def difference(a: Mapping[int, float], b: Mapping[int, float], stats: Statistics) -> Difference:
    """``a − b`` of two conditions' per-seed values (seed -> value; NaN values dropped).

    Paired by seed when at least two seeds have both; else unpaired when each has at least
    two seeds; else the difference of means without std or interval.
    """
    a, b = _finite(a), _finite(b)
    shared = sorted(set(a) & set(b))
    if not a or not b:
        return Difference(_NAN, _NAN, _NAN, _NAN, 0, len(a), len(b), "", "")
    if len(shared) >= 2:
        d = np.array([a[s] - b[s] for s in shared])
        i = interval(d, stats)
        return Difference(
            float(d.mean()),
            sample_std(d),
            i.low,
            i.high,
            len(d),
            len(a),
            len(b),
            "paired",
            i.method,
        )
    x, y = np.array(list(a.values())), np.array(list(b.values()))
    mean = float(x.mean() - y.mean())
    if len(x) < 2 or len(y) < 2:
        return Difference(mean, _NAN, _NAN, _NAN, min(len(x), len(y)), len(x), len(y), "", "")
    std = _NAN  # no per-seed differences to take a std of
    if np.all(x == x[0]) and np.all(y == y[0]):
        i = Interval(mean, mean, stats.method)
    else:
        i = _bootstrap((x, y), _mean_difference, stats)
    return Difference(
        mean, std, i.low, i.high, min(len(x), len(y)), len(x), len(y), "unpaired", i.method
    )
