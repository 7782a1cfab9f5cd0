"""The outcome columns of the mitigation table and the full matrices: how far the body went
and how many evaluation episodes fell, with the sentence that says what they mean."""

from __future__ import annotations

import pandas as pd

__all__ = ["FALLS", "OUTCOMES_TEXT", "with_falls", "falls_text"]

#: the display heading of the count of evaluation episodes that fell
FALLS = "episodes that fell"
#: what the distance and falls columns mean
OUTCOMES_TEXT = (
    "Distance is how far the body's root moved forward over an evaluation episode (metres, "
    "mean over seeds of each seed's mean over its episodes; Table 1 has the reference's); "
    "episodes that fell are those the env ended because the body fell, counted over the "
    "episodes of the complete cells whose evaluation kept its states. A policy that stands "
    "still lasts the whole episode and goes nowhere: read episode length with distance beside "
    "it."
)


def with_falls(table: pd.DataFrame, cells: pd.DataFrame, by: list[str]) -> pd.DataFrame:
    """``table`` (aggregated over ``cells`` by ``by``) with ``falls`` and ``episodes``: over the
    group's complete cells whose falls are known, how many evaluation episodes fell and how
    many there were (NA for a group without any)."""
    known = cells[(cells["status"] == "ok") & cells["falls"].notna()]
    sums = known.groupby(by, sort=False).agg(falls=("falls", "sum"), episodes=("n_episodes", "sum"))
    out = table.merge(sums.reset_index(), on=by, how="left")
    return out.astype({"falls": "Int64", "episodes": "Int64"})


def falls_text(table: pd.DataFrame) -> list[str]:
    """``"9 of 15"`` per row of a :func:`with_falls` table; ``"—"`` where unknown."""
    return [
        "—" if pd.isna(n) or not n else f"{int(f)} of {int(n)}"
        for f, n in zip(table["falls"], table["episodes"])
    ]
