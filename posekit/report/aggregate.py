"""Aggregation over seeds: per group, the mean, sample std and bootstrap interval of each
seed's mean over its episodes (:mod:`posekit.report.stats`).

Only complete cells (status ``ok``) enter a mean; every group keeps a row, with the number
of seeds it is over (``n_seeds``) and of its cells that are missing (``n_missing``). A metric
``m`` gives the columns ``m_mean``, ``m_std`` (``ddof=1``), ``m_ci_low``, ``m_ci_high`` and
``m_n``: the seeds whose value of ``m`` is finite, which the statistics are over (fewer than
``n_seeds`` where a metric is undefined for a seed, such as the Spearman of a constant reward).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from posekit.report.config import REPORT_METRICS, Statistics
from posekit.report.stats import interval, sample_std

__all__ = ["aggregate", "KEY", "MATRIX_METRICS", "STATS", "stat_columns"]

#: what identifies a training condition's cells across seeds
KEY = ["group", "env", "condition"]
#: the metrics of the full matrices
MATRIX_METRICS = REPORT_METRICS
#: the columns each metric gets, in order
STATS = ("mean", "std", "ci_low", "ci_high", "n")


def stat_columns(metrics: tuple[str, ...]) -> list[str]:
    return [f"{m}_{s}" for m in metrics for s in STATS]


def aggregate(
    cells: pd.DataFrame,
    by: list[str],
    metrics: tuple[str, ...] = MATRIX_METRICS,
    stats: Statistics | None = None,
) -> pd.DataFrame:
    """Mean, std and interval over ok seeds per ``by`` group, with ``n_seeds`` and ``n_missing``.

    Every group of ``cells`` gets a row, even one whose cells all failed (``n_seeds`` 0);
    rows keep the cells' order of first appearance. A seed's value is its cell's (the mean
    over its episodes); cells of one group that share a seed are averaged first.

    :param cells: one row per cell, with ``status``, ``seed`` and the metric columns
    :param by: the columns that make a group
    :param stats: how intervals are made (default: :class:`~posekit.report.config.Statistics`)
    """
    stats = stats or Statistics()
    columns = stat_columns(metrics)
    ok = cells[cells["status"] == "ok"]
    seed_means = ok.groupby([*by, "seed"], sort=True)[list(metrics)].mean().reset_index()
    per_group = dict(iter(seed_means.groupby(by, sort=False))) if len(seed_means) else {}
    rows = []
    for key, part in cells.groupby(by, sort=False):
        key = key if isinstance(key, tuple) else (key,)
        row: dict[str, object] = dict(zip(by, key))
        seeds = per_group.get(key)
        n = 0 if seeds is None else len(seeds)
        for m in metrics:
            column = (
                np.array([])
                if seeds is None
                else pd.to_numeric(seeds[m], errors="coerce").to_numpy(float, na_value=np.nan)
            )
            values = [float(v) for v in column if np.isfinite(v)]  # NA and ±inf left out
            ci = interval(values, stats)
            mean = float(np.mean(values)) if values else float("nan")
            row |= {
                f"{m}_mean": mean,
                f"{m}_std": sample_std(values),
                f"{m}_ci_low": ci.low,
                f"{m}_ci_high": ci.high,
                f"{m}_n": len(values),
            }
        row |= {"n_seeds": n, "n_missing": len(part) - n}
        rows.append(row)
    out = pd.DataFrame(rows, columns=[*by, *columns, "n_seeds", "n_missing"])
    counts = {f"{m}_n" for m in metrics} | {"n_seeds", "n_missing"}
    return out.astype({c: int if c in counts else float for c in [*columns, *counts]})
