"""The report's tables. Each returns the data table (numbers, saved as Parquet and CSV) and,
where the report shows it, its display table (text, as in the Markdown)."""

from __future__ import annotations

import pandas as pd

from posekit.report.aggregate import KEY, aggregate
from posekit.report.data import StudyData
from posekit.report.formatting import cell_text, display, mean_std
from posekit.report.sections import Mitigation

__all__ = [
    "table1_experts",
    "table2_sweep",
    "table3_mitigation",
    "table4_spearman",
    "keypoint_mse_by_condition",
    "matrix",
    "MITIGATION_METRICS",
]

#: the columns of Table 3
MITIGATION_METRICS = ("pose_return", "env_return", "keypoint_mse", "length")
_BY_CONDITION = ["group", "condition", "env"]


def table1_experts(data: StudyData) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Experts and their references; a reference shorter than requested is flagged."""
    rows = []
    for e in data.experts:
        s = e.get("summary", {})
        length = s.get("length")
        requested = s.get("requested_length", data.params.reference_length)
        short = length is not None and length < requested
        fell = bool(s.get("terminated", False))
        if e["status"] != "ok":
            note = e["reason"]
        elif short:
            note = f"SHORTER THAN REQUESTED: the expert fell after {length} of {requested} frames"
        else:
            note = "the expert fell on the last frame" if fell else ""
        rows.append(
            {
                "env": e["env"],
                "source": e["source"],
                "budget": e["budget"],
                "reference_length": length,
                "requested_length": requested,
                "reference_return": s.get("env_return"),
                "fell": fell,
                "short": short,
                "status": e["status"],
                "note": note,
            }
        )
    integers = {c: "Int64" for c in ("budget", "reference_length", "requested_length")}
    table = pd.DataFrame(rows).astype({"reference_return": float} | integers)
    shown = pd.DataFrame(
        {
            "env": table["env"],
            "source": table["source"],
            "budget (steps)": ["—" if pd.isna(b) else f"{int(b):,}" for b in table["budget"]],
            "reference frames": ["—" if pd.isna(n) else str(n) for n in table["reference_length"]],
            "requested frames": table["requested_length"].astype(str),
            "reference env return": [
                "—" if pd.isna(r) else f"{r:.1f}" for r in table["reference_return"]
            ],
            "flag": [f"⚠ {n}" if n else "" for n in table["note"]],
        }
    )
    return table, shown


def table2_sweep(sweep: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Spearman of the dropout sweep by env x rule x p: mean, std and seed count.

    :param sweep: the sweep rows (``env``, ``rule``, ``p``, ``seed``, ``spearman``)
    """
    grouped = sweep.groupby(["env", "rule", "p"], sort=False)["spearman"]
    table = grouped.agg(["mean", "std", "count"]).reset_index()
    table.columns = ["env", "rule", "p", "spearman_mean", "spearman_std", "n_seeds"]
    table = table.astype(
        {"p": float, "spearman_mean": float, "spearman_std": float, "n_seeds": int}
    )
    texts = [mean_std(r.spearman_mean, r.spearman_std, r.n_seeds, 3) for r in table.itertuples()]
    shown = table.assign(text=texts).pivot(index=["env", "rule"], columns="p", values="text")
    shown = shown.reindex(table[["env", "rule"]].drop_duplicates().apply(tuple, axis=1))
    shown.columns = [f"p = {p:g}" for p in shown.columns]
    return table, shown.reset_index()


def table3_mitigation(data: StudyData, mitigation: Mitigation) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One env's clean evaluation under the mitigation conditions of one group, in the
    conditions' order."""
    cells = data.cells
    chosen = cells[
        (cells["group"] == mitigation.group)
        & (cells["env"] == mitigation.env)
        & cells["condition"].isin(mitigation.conditions)
    ]
    order = {c: i for i, c in enumerate(mitigation.conditions)}
    table = aggregate(chosen, ["condition"], MITIGATION_METRICS)
    table = table.sort_values("condition", key=lambda c: c.map(order), kind="stable")
    table = table.reset_index(drop=True)
    return table, display(table, ["condition"], MITIGATION_METRICS)


def _outside(data: StudyData, excluded: tuple[str, ...]) -> pd.DataFrame:
    return data.cells[~data.cells["group"].isin(excluded)]


def table4_spearman(
    data: StudyData, excluded: tuple[str, ...]
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Spearman per training condition (rows) and env (columns), groups ``excluded`` left out."""
    table = aggregate(_outside(data, excluded), _BY_CONDITION, ("spearman",))
    texts = table.assign(text=[cell_text(r, "spearman") for _, r in table.iterrows()])
    shown = texts.pivot(index=["group", "condition"], columns="env", values="text")
    rows = table[["group", "condition"]].drop_duplicates().apply(tuple, axis=1)
    envs = [e for e in data.envs if e in set(table["env"])]
    shown = shown.reindex(index=list(rows), columns=envs).fillna("not run")
    return table, shown.reset_index().rename_axis(columns=None)


def keypoint_mse_by_condition(data: StudyData, excluded: tuple[str, ...]) -> pd.DataFrame:
    """Clean-evaluation keypoint MSE per training condition and env (Figure 4)."""
    return aggregate(_outside(data, excluded), _BY_CONDITION, ("keypoint_mse",))


def matrix(data: StudyData, env: str) -> pd.DataFrame:
    """Every (group, condition) of ``env``, sorted by keypoint MSE (cells all missing last)."""
    table = aggregate(data.cells[data.cells["env"] == env], KEY)
    table = table.sort_values("keypoint_mse_mean", kind="stable", na_position="last")
    return table.reset_index(drop=True)
