"""Aggregation over seeds: per group, the mean and std of each seed's mean over episodes.

Only complete cells (status ``ok``) enter a mean; every group keeps a row, with the number
of seeds it is over (``n_seeds``) and of its cells that are missing (``n_missing``).
"""

from __future__ import annotations

import pandas as pd

from posekit.evaluation import summarize

__all__ = ["aggregate", "KEY", "MATRIX_METRICS"]

#: what identifies a training condition's cells across seeds
KEY = ["group", "env", "condition"]
#: the metrics of the full matrices (Table 5)
MATRIX_METRICS = ("pose_return", "env_return", "keypoint_mse", "length", "spearman")


def aggregate(
    cells: pd.DataFrame, by: list[str], metrics: tuple[str, ...] = MATRIX_METRICS
) -> pd.DataFrame:
    """Mean and std over ok seeds per ``by`` group, with ``n_seeds`` and ``n_missing``.

    Every group of ``cells`` gets a row, even one whose cells all failed (``n_seeds`` 0);
    rows keep the cells' order of first appearance.

    :param cells: one row per cell, with ``status`` and the metric columns
    :param by: the columns that make a group
    """
    groups = cells[by].drop_duplicates().reset_index(drop=True)
    ok = cells[cells["status"] == "ok"]
    out = groups.copy()
    for m in metrics:
        out[f"{m}_mean"], out[f"{m}_std"] = float("nan"), float("nan")
    if len(ok):
        stats = summarize(ok, by, tuple(metrics))
        out = groups.merge(stats, on=by, how="left")
    counts = cells.groupby(by, sort=False).size().rename("n_cells").reset_index()
    out = out.merge(counts, on=by, how="left")
    out["n_seeds"] = out.get("n_seeds", pd.Series(0, index=out.index)).fillna(0).astype(int)
    out["n_missing"] = (out.pop("n_cells") - out["n_seeds"]).astype(int)
    stats_columns = [f"{m}_{s}" for m in metrics for s in ("mean", "std")]
    ordered = [*by, *stats_columns, "n_seeds", "n_missing"]
    return out[ordered].astype({c: float for c in stats_columns})
