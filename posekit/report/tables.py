"""The report's tables. Each returns the data table (numbers, saved as Parquet and CSV) and,
where the report shows it, its display table (text, as in the Markdown).

Data tables hold numbers only, never run-dependent text (dates, durations, URLs): the same
input artifacts give the same tables."""

from __future__ import annotations

import math
from typing import Any

import pandas as pd

from posekit.report.aggregate import KEY, aggregate
from posekit.report.config import Statistics
from posekit.report.data import StudyData
from posekit.report.formatting import (
    DIGITS,
    LABELS,
    _decimals,
    cell_text,
    display,
    mean_std,
    steps,
)
from posekit.report.sections import Mitigation, Pair
from posekit.report.stats import BETTER, difference

__all__ = [
    "table_experts",
    "table_sweep",
    "table_mitigation",
    "table_spearman",
    "keypoint_mse_by_condition",
    "matrix",
    "differences",
    "DIFFERENCE_COLUMNS",
    "power_heading",
    "learning_curves",
    "expert_return_column",
    "MITIGATION_METRICS",
    "FALLS",
    "with_falls",
    "falls_text",
]

#: the columns of Table 3
MITIGATION_METRICS = ("pose_return", "env_return", "keypoint_mse", "length", "distance")
#: the display heading of the count of evaluation episodes that fell
FALLS = "episodes that fell"
_BY_CONDITION = ["group", "condition", "env"]
_NAN = float("nan")


def _selected(data: StudyData, expert: dict) -> tuple[int | None, int | None]:
    """The kept model's step and the number of selection evaluations that ran, where
    recorded: the rows of the selection table (loaded for the env's own expert only), else
    the count in the expert's summary."""
    summary = expert.get("expert_summary", {})
    chosen = summary.get("selected_timesteps")
    env, own = expert["env"], not expert.get("other", False)
    sel = data.selection[data.selection["env"] == env] if own and len(data.selection) else None
    evaluations = len(sel) if sel is not None and len(sel) else summary.get("n_evaluations")
    if chosen is None and sel is not None and evaluations and "selected" in sel.columns:
        kept = sel[sel["selected"].astype(bool)]
        chosen = int(kept["timesteps"].iloc[0]) if len(kept) else None
    return (None if chosen is None else int(chosen)), evaluations


def _selection_every(expert: dict) -> int | None:
    """The steps between the expert's selection evaluations (None: no selection)."""
    selection = (expert.get("expert_params") or {}).get("selection") or {}
    return selection.get("every")


def _rollout_steps(expert: dict) -> int | None:
    """The steps of one PPO rollout of the expert's training run (None: not PPO, or not
    recorded)."""
    params = expert.get("expert_params") or {}
    if params.get("algo", "ppo") != "ppo" or expert.get("source") != "train":
        return None
    return (params.get("ppo") or {}).get("n_steps")


def _kept_text(source: str, status: str, chosen: int | None, evaluations: int | None) -> str:
    if source == "file":
        return "the user's file"
    if chosen is None:
        return "—" if status != "ok" else "the final model (no selection recorded)"
    of = f" (best of {evaluations} evaluations)" if evaluations else ""
    return f"step {chosen:,}{of}"


def table_experts(data: StudyData) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Experts, the model kept from their training run, and their references; a reference
    shorter than requested is flagged."""
    rows = []
    for e in data.experts:
        s = e.get("summary", {})
        length = s.get("length")
        requested = s.get("requested_length", data.params.reference_length)
        short = length is not None and length < requested
        fell = bool(s.get("terminated", False))
        chosen, evaluations = _selected(data, e)
        if e["status"] != "ok":
            note = e["reason"]
        elif short:
            note = f"SHORTER THAN REQUESTED: the expert fell after {length} of {requested} frames"
        else:
            note = "the expert fell on the last frame" if fell else ""
        rows.append(
            {
                "env": e["env"],
                "expert_seed": e.get("expert_seed"),
                "other": bool(e.get("other", False)),
                "algo": e.get("algo", "ppo"),
                "deviation": e.get("deviation", ""),
                "source": e["source"],
                "budget": e["budget"],
                "selected_timesteps": chosen,
                "selection_evaluations": evaluations,
                "selection_every": _selection_every(e),
                "rollout_steps": _rollout_steps(e),
                "reference_length": length,
                "requested_length": requested,
                "reference_return": s.get("env_return"),
                "reference_distance": e.get("distance", _NAN),
                "fell": fell,
                "short": short,
                "status": e["status"],
                "note": note,
            }
        )
    integers: dict[str, Any] = {
        c: "Int64"
        for c in (
            "budget",
            "selected_timesteps",
            "selection_evaluations",
            "selection_every",
            "rollout_steps",
            "reference_length",
            "requested_length",
        )
    }
    table = pd.DataFrame(rows).astype(
        {"reference_return": float, "reference_distance": float}
        | integers
        | {"expert_seed": "Int64"}
    )
    kept = [
        _kept_text(source, status, None if pd.isna(c) else int(c), None if pd.isna(n) else n)
        for source, status, c, n in zip(
            table["source"],
            table["status"],
            table["selected_timesteps"],
            table["selection_evaluations"],
        )
    ]
    shown = pd.DataFrame(
        {
            "env": table["env"],
            "learner": [a.upper() for a in table["algo"]],
            "training seed": ["—" if pd.isna(s) else str(s) for s in table["expert_seed"]],
            "source": table["source"],
            "budget (steps)": [steps(b) for b in table["budget"]],
            "kept model": kept,
            "reference frames": ["—" if pd.isna(n) else str(n) for n in table["reference_length"]],
            "requested frames": table["requested_length"].astype(str),
            "reference env return": [
                "—" if pd.isna(r) else f"{r:.1f}" for r in table["reference_return"]
            ],
            "reference distance (m)": [
                "—" if pd.isna(d) else f"{d:.2f}" for d in table["reference_distance"]
            ],
            "flag": [
                "; ".join(t for t in (f"⚠ {n}" if n else "", f"deviation: {d}" if d else "") if t)
                for n, d in zip(table["note"], table["deviation"])
            ],
        }
    )
    return table, shown


def table_sweep(
    sweep: pd.DataFrame, stats: Statistics | None = None
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Spearman of the dropout sweep by env x rule x p: mean, std, interval over sweep seeds.

    :param sweep: the sweep rows (``env``, ``rule``, ``p``, ``seed``, ``spearman``)
    """
    by = ["env", "rule", "p"]
    table = aggregate(sweep.assign(status="ok"), by, ("spearman",), stats).drop(columns="n_missing")
    table = table.astype({"p": float})
    texts = [cell_text(row, "spearman") for _, row in table.iterrows()]
    shown = table.assign(text=texts).pivot(index=["env", "rule"], columns="p", values="text")
    shown = shown.reindex(table[["env", "rule"]].drop_duplicates().apply(tuple, axis=1))
    shown.columns = [f"p = {p:g}" for p in shown.columns]
    return table, shown.reset_index()


def table_mitigation(
    data: StudyData, mitigation: Mitigation, stats: Statistics | None = None
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One env's clean evaluation under the mitigation conditions of one group, in the
    conditions' order."""
    cells = data.cells
    chosen = cells[
        (cells["group"] == mitigation.group)
        & (cells["env"] == mitigation.env)
        & cells["condition"].isin(mitigation.conditions)
    ]
    order = {c: i for i, c in enumerate(mitigation.conditions)}
    table = aggregate(chosen, ["condition"], MITIGATION_METRICS, stats)
    table = with_falls(table, chosen, ["condition"])
    table = table.sort_values("condition", key=lambda c: c.map(order), kind="stable")
    table = table.reset_index(drop=True)
    shown = display(table, ["condition"], MITIGATION_METRICS)
    return table, shown.assign(**{FALLS: falls_text(table)})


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


def _outside(data: StudyData, excluded: tuple[str, ...]) -> pd.DataFrame:
    return data.cells[~data.cells["group"].isin(excluded)]


def table_spearman(
    data: StudyData, excluded: tuple[str, ...], stats: Statistics | None = None
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Spearman per training condition (rows) and env (columns), groups ``excluded`` left out."""
    table = aggregate(_outside(data, excluded), _BY_CONDITION, ("spearman",), stats)
    texts = table.assign(text=[cell_text(r, "spearman") for _, r in table.iterrows()])
    shown = texts.pivot(index=["group", "condition"], columns="env", values="text")
    rows = table[["group", "condition"]].drop_duplicates().apply(tuple, axis=1)
    envs = [e for e in data.envs if e in set(table["env"])]
    shown = shown.reindex(index=list(rows), columns=envs).fillna("not run")
    return table, shown.reset_index().rename_axis(columns=None)


def keypoint_mse_by_condition(
    data: StudyData, excluded: tuple[str, ...], stats: Statistics | None = None
) -> pd.DataFrame:
    """Clean-evaluation keypoint MSE per training condition and env."""
    return aggregate(_outside(data, excluded), _BY_CONDITION, ("keypoint_mse",), stats)


def matrix(data: StudyData, env: str, stats: Statistics | None = None) -> pd.DataFrame:
    """Every (group, condition) of ``env``, sorted by keypoint MSE (cells all missing last)."""
    cells = data.cells[data.cells["env"] == env]
    table = with_falls(aggregate(cells, KEY, stats=stats), cells, KEY)
    table = table.sort_values("keypoint_mse_mean", kind="stable", na_position="last")
    return table.reset_index(drop=True)


def _per_seed(data: StudyData, env: str, group: str, condition: str, metric: str) -> dict:
    ok = data.ok()
    part = ok[(ok["env"] == env) & (ok["group"] == group) & (ok["condition"] == condition)]
    return part.groupby("seed", sort=True)[metric].mean().to_dict()


def _difference_digits(row: pd.Series, digits: int | None) -> int | None:
    """Decimals of a difference's numbers: ``digits``, else from its spread (a difference
    near 0 takes its decimals from its std and interval, not from its mean)."""
    if digits is not None:
        return digits
    spread = [abs(v) for v in (row["mean"], row["std"], row["ci_low"], row["ci_high"])]
    top = max((v for v in spread if math.isfinite(v)), default=0.0)
    return None if top < 1e-3 else _decimals(top)


def _difference_text(row: pd.Series, digits: int | None) -> str:
    """``0.530 ± 0.100 [0.430, 0.630] (n=3 paired)``; unpaired: no std; too few: the mean."""
    counts = f"n={int(row['n_a'])} vs {int(row['n_b'])}"
    if not row["n"]:
        return f"— ({counts})"
    n = int(row["n"]) if row["pairing"] else 1  # no pairing: too few seeds for an interval
    digits = _difference_digits(row, digits)
    text = mean_std(row["mean"], row["std"], n, digits, row["ci_low"], row["ci_high"])
    text = text[: text.rindex(" (")]
    if row["pairing"] == "paired":
        return f"{text} (n={n} paired)"
    return f"{text} ({counts}{', unpaired' if row['pairing'] else ''})"


def _iqm_text(row: pd.Series, digits: int | None) -> str:
    """``0.512 [0.430, 0.630]``, in the decimals of the mean difference beside it."""
    if not row["n"] or not math.isfinite(row["iqm"]):
        return "—"
    n = int(row["n"]) if row["pairing"] else 1  # no pairing: no interval
    low, high = row["iqm_ci_low"], row["iqm_ci_high"]
    text = mean_std(row["iqm"], _NAN, n, _difference_digits(row, digits), low, high)
    return text[: text.rindex(" (")]


def _improvement_text(row: pd.Series) -> str:
    """``0.67 [0.33, 1.00]``: a probability, two decimals."""
    if not math.isfinite(row["poi"]):
        return "—"
    text = f"{row['poi']:.2f}"
    if math.isfinite(row["poi_ci_low"]) and math.isfinite(row["poi_ci_high"]):
        text += f" [{row['poi_ci_low']:.2f}, {row['poi_ci_high']:.2f}]"
    return text


def _test_text(row: pd.Series) -> str:
    """``0.25 (exact, 8)`` or ``0.0002 (Monte Carlo, 9,999)``; ``—`` without a test."""
    if not row["permutations"] or not math.isfinite(row["p_value"]):
        return "—"
    kind = "exact" if row["exact"] else "Monte Carlo"
    return f"{row['p_value']:.3g} ({kind}, {int(row['permutations']):,})"


def _power_text(seeds: float, max_seeds: int) -> str:
    """``10``; ``> 10000`` beyond the search; ``n/a`` for no effect or no spread."""
    if math.isnan(seeds):
        return "n/a"
    if math.isinf(seeds):
        return f"> {max_seeds}"
    return f"{int(seeds):,}"


#: the data table of :func:`differences`, in order
DIFFERENCE_COLUMNS = [
    "env",
    "group",
    "a",
    "b",
    "metric",
    "better",
    "pairing",
    "n",
    "n_a",
    "n_b",
    "mean",
    "std",
    "ci_low",
    "ci_high",
    "ci_method",
    "iqm",
    "iqm_ci_low",
    "iqm_ci_high",
    "iqm_ci_method",
    "poi",
    "poi_ci_low",
    "poi_ci_high",
    "poi_ci_method",
    "p_value",
    "permutations",
    "exact",
    "effect_size",
    "power_seeds",
]


def power_heading(stats: Statistics) -> str:
    """The display column of the power analysis: ``seeds for 80% power``."""
    return f"seeds for {stats.power:.0%} power"


def differences(
    data: StudyData, pairs: tuple[Pair, ...], stats: Statistics | None = None
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``a − b`` per pair and metric: paired by training seed where the seeds match, with the
    claim statistics of :mod:`posekit.report.stats`.

    The data table has one row per (env, group, a, b, metric) with ``better`` (which way the
    metric improves), ``pairing``, ``n`` (pairs, or the smaller seed count when unpaired),
    ``n_a``, ``n_b``, ``mean``, ``std`` (of the per-seed differences, ``ddof=1``; NaN
    unpaired), ``ci_low``, ``ci_high``, ``ci_method``; the IQM difference ``iqm`` and its
    interval (``iqm_ci_*``); the probability that ``a`` is better than ``b`` in the metric's
    good direction, ``poi``, and its interval (``poi_ci_*``); the two-sided permutation test's
    ``p_value``, its number of ``permutations`` and whether it was ``exact``; the observed
    ``effect_size`` (``|mean| / std``) and ``power_seeds``, the seeds per condition the power
    analysis asks for (NaN: no effect or no spread; ``inf``: more than
    ``Statistics.max_seeds``).

    The display table has one row per (env, group, difference, metric).
    """
    stats = stats or Statistics()
    rows = []
    for p in pairs:
        for m in p.metrics:
            a = _per_seed(data, p.env, p.group, p.a, m)
            b = _per_seed(data, p.env, p.group, p.b, m)
            d = difference(a, b, stats, higher=BETTER[m] == "higher")
            rows.append(
                {
                    "env": p.env,
                    "group": p.group,
                    "a": p.a,
                    "b": p.b,
                    "metric": m,
                    "better": BETTER[m],
                    "pairing": d.pairing,
                    "n": d.n,
                    "n_a": d.n_a,
                    "n_b": d.n_b,
                    "mean": d.mean,
                    "std": d.std,
                    "ci_low": d.low,
                    "ci_high": d.high,
                    "ci_method": d.method,
                    "iqm": d.iqm.value,
                    "iqm_ci_low": d.iqm.low,
                    "iqm_ci_high": d.iqm.high,
                    "iqm_ci_method": d.iqm.method,
                    "poi": d.poi.value,
                    "poi_ci_low": d.poi.low,
                    "poi_ci_high": d.poi.high,
                    "poi_ci_method": d.poi.method,
                    "p_value": d.test.p_value,
                    "permutations": d.test.permutations,
                    "exact": d.test.exact,
                    "effect_size": d.power.effect,
                    "power_seeds": d.power.seeds,
                }
            )
    table = pd.DataFrame(rows, columns=DIFFERENCE_COLUMNS)
    floats = [
        "mean",
        "std",
        "ci_low",
        "ci_high",
        "iqm",
        "iqm_ci_low",
        "iqm_ci_high",
        "poi",
        "poi_ci_low",
        "poi_ci_high",
        "p_value",
        "effect_size",
        "power_seeds",
    ]
    table = table.astype({c: float for c in floats})
    table = table.astype({c: int for c in ("n", "n_a", "n_b", "permutations")})
    table = table.astype({"exact": bool})
    shown_rows = []
    for _, r in table.iterrows():
        digits = DIGITS.get(r["metric"])
        shown_rows.append(
            {
                "env": r["env"],
                "group": r["group"],
                "difference": f"{r['a']} − {r['b']}",
                "metric": LABELS.get(r["metric"], r["metric"]),
                "better": r["better"],
                "Δ mean ± std [CI]": _difference_text(r, digits),
                "Δ IQM [CI]": _iqm_text(r, digits),
                "P(a better) [CI]": _improvement_text(r),
                "permutation p": _test_text(r),
                power_heading(stats): _power_text(r["power_seeds"], stats.max_seeds),
            }
        )
    columns = ["env", "group", "difference", "metric", "better", "Δ mean ± std [CI]"]
    columns += ["Δ IQM [CI]", "P(a better) [CI]", "permutation p", power_heading(stats)]
    shown = pd.DataFrame(shown_rows, columns=columns)
    return table, shown


def expert_return_column(curves: pd.DataFrame) -> str:
    """The experts' env-return column: posekit's own, else SB3's ``ep_rew_mean``."""
    own = "rollout/ep_env_return_mean"
    return own if own in curves.columns and curves[own].notna().any() else "rollout/ep_rew_mean"


def learning_curves(curves: pd.DataFrame, columns: tuple[str, ...]) -> pd.DataFrame:
    """Per env, group, condition, column and step: mean, lowest and highest over seeds.

    :param curves: the cells' learning curves (:attr:`StudyData.curves`)
    :param columns: the learning-curve columns to aggregate (those present are)
    """
    by = [*KEY, "timesteps"]
    out_columns = [*KEY, "metric", "timesteps", "mean", "min", "max", "n_seeds"]
    present = [c for c in columns if c in curves.columns]
    if curves.empty or not present:
        return pd.DataFrame(columns=out_columns)
    long = curves.melt(id_vars=[*by, "seed"], value_vars=present, var_name="metric")
    long = long.dropna(subset=["value"])
    grouped = long.groupby([*KEY, "metric", "timesteps"], sort=False)["value"]
    table = grouped.agg(["mean", "min", "max", "count"]).reset_index()
    table = table.rename(columns={"count": "n_seeds"})
    # the cells' order (as the study lists them), then the columns' order, then steps
    first = curves[KEY].drop_duplicates().reset_index(drop=True)
    rank = {tuple(r): i for i, r in enumerate(first.itertuples(index=False))}
    table["_rank"] = [rank[k] for k in zip(*(table[c] for c in KEY))]
    table["_metric"] = table["metric"].map({c: i for i, c in enumerate(present)})
    table = table.sort_values(["_rank", "_metric", "timesteps"], kind="stable")
    return table.reset_index(drop=True)[out_columns].astype(
        {"timesteps": int, "mean": float, "min": float, "max": float, "n_seeds": int}
    )
