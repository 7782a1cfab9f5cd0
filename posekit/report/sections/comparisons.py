"""The comparison sections (``report.comparisons``): cells of one group and condition against
another's (an option against the reference setting), per env and metric: both sides' means
with intervals and the difference with its interval, paired by training seed.

Each comparison adds a table and a figure named after it. A report has one section per
comparison that some env has cells of both sides of a pair of (:attr:`Sections.comparisons`).
A row favours a side only when the whole interval of the difference lies on its side of 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from posekit.report.blocks import BuiltReport, heading, paragraph
from posekit.report.config import Comparison, Statistics
from posekit.report.data import StudyData
from posekit.report.formatting import LABELS, verdict, with_ci, words
from posekit.report.plotting import pyplot
from posekit.report.sections.base import Colours, Section
from posekit.report.sections.derive import Sections
from posekit.report.stats import BETTER, difference, interval

__all__ = ["comparison_tables", "comparison_text", "comparison_figure", "SECTION"]


def _per_seed(cells: pd.DataFrame, env: str, group: str, condition: str, metric: str) -> dict:
    rows = cells[
        (cells["env"] == env)
        & (cells["group"] == group)
        & (cells["condition"] == condition)
        & (cells["status"] == "ok")
    ]
    if metric not in rows.columns:
        return {}
    values = rows[metric].astype(float)
    keep = np.isfinite(values)  # a seed without the metric (an evaluation without states)
    return dict(zip(rows["seed"][keep].astype(int), values[keep]))


def comparison_tables(
    cells: pd.DataFrame, comparison: Comparison, envs: Sequence[str], stats: Statistics
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One row per env, pair and metric: both sides' mean and interval over seeds, the
    difference ``a - b`` with its interval and pairing, its verdict and whether ``a`` is the
    better side by that interval (lower MSE, higher everything else)."""
    rows = []
    for env in comparison.envs or envs:
        for pair in comparison.pairs:
            for metric in comparison.metrics:
                a = _per_seed(cells, env, pair.a.group, pair.a.condition.text(), metric)
                b = _per_seed(cells, env, pair.b.group, pair.b.condition.text(), metric)
                if not a or not b:
                    continue
                ia, ib = interval(list(a.values()), stats), interval(list(b.values()), stats)
                lower = BETTER[metric] == "lower"
                d = difference(a, b, stats, higher=not lower)
                v = verdict(d.low, d.high)
                better = {"above 0": "b" if lower else "a", "below 0": "a" if lower else "b"}
                rows.append(
                    {
                        "env": env,
                        "a": pair.a.label,
                        "b": pair.b.label,
                        "metric": metric,
                        "a_mean": float(np.mean(list(a.values()))),
                        "a_ci_low": ia.low,
                        "a_ci_high": ia.high,
                        "n_a": len(a),
                        "b_mean": float(np.mean(list(b.values()))),
                        "b_ci_low": ib.low,
                        "b_ci_high": ib.high,
                        "n_b": len(b),
                        "difference": d.mean,
                        "ci_low": d.low,
                        "ci_high": d.high,
                        "pairing": d.pairing,
                        "verdict": v,
                        "better": better.get(v, ""),
                    }
                )
    table = pd.DataFrame(rows)
    if table.empty:
        return table, table
    shown = pd.DataFrame(
        {
            "env": table["env"],
            "metric": [LABELS.get(m, m) for m in table["metric"]],
            "a": table["a"],
            "a: mean [CI]": [
                with_ci(m, lo, hi)
                for m, lo, hi in zip(table.a_mean, table.a_ci_low, table.a_ci_high)
            ],
            "b": table["b"],
            "b: mean [CI]": [
                with_ci(m, lo, hi)
                for m, lo, hi in zip(table.b_mean, table.b_ci_low, table.b_ci_high)
            ],
            "a − b [CI]": [
                with_ci(m, lo, hi)
                for m, lo, hi in zip(table.difference, table.ci_low, table.ci_high)
            ],
            "n (pairing)": [
                f"{min(x, y)} ({p or 'none'})"
                for x, y, p in zip(table.n_a, table.n_b, table.pairing)
            ],
            "better": [{"a": "a", "b": "b"}.get(w, "not settled") for w in table["better"]],
        }
    )
    return table, shown


def comparison_text(table: pd.DataFrame, comparison: Comparison, stats: Statistics) -> str:
    """Which side each interval favours, counted over envs and metrics; below 4 seeds, what
    an interval and a permutation test can say at that many."""
    if table.empty:
        return "The study has no complete cells of both sides of any pair yet."
    settled = table[table["better"] != ""]
    parts = []
    for (a, b), rows in table.groupby(["a", "b"], sort=False):
        s = settled[(settled["a"] == a) & (settled["b"] == b)]
        wins_a = [f"{r.metric} on {r.env}" for r in s.itertuples() if r.better == "a"]
        wins_b = [f"{r.metric} on {r.env}" for r in s.itertuples() if r.better == "b"]
        text = f"{a} against {b}: of {len(rows)} env and metric rows, "
        text += f"{len(wins_a)} favour {a}" + (f" ({words(wins_a)})" if wins_a else "")
        text += f", {len(wins_b)} favour {b}" + (f" ({words(wins_b)})" if wins_b else "")
        text += f" and {len(rows) - len(s)} are not settled"
        parts.append(text)
    lead = f"{comparison.explains} " if comparison.explains else ""
    text = (
        lead
        + "; ".join(parts)
        + ". A row favours a side only when the whole interval of the difference lies on its "
        "side of 0."
    )
    seeds = table[["n_a", "n_b"]].min(axis=1)
    fewest = int(seeds.min())
    if fewest < 4:
        row = table.iloc[int(np.argmin(seeds.to_numpy()))]
        if row["pairing"] == "paired":  # sign flips of at most `fewest` pairs
            floor, spread = 2 / 2**fewest, "every seed pair agrees in sign"
        else:  # splits of the pooled seeds
            n_a, n_b = int(row["n_a"]), int(row["n_b"])
            floor = 2 / math.comb(n_a + n_b, n_a)
            spread = "the few seeds of the two sides happen to separate"
        method = (
            "the percentile interval spans about the range of the per-seed differences"
            if stats.method == "percentile"
            else f"a {stats.method} interval from {fewest} values is no test either"
        )
        text += (
            f" With {fewest} seeds a side that is favoured means only that {spread}: "
            f"{method}, and no two-sided permutation p-value can be below {floor:.3g}."
        )
    return text


def comparison_figure(table: pd.DataFrame, comparison: Comparison) -> Any:
    """A panel per metric (rows) and env (columns): a bar per side of each pair, with its
    interval."""
    plt = pyplot()
    envs = list(dict.fromkeys(table["env"]))
    metrics = [m for m in comparison.metrics if m in set(table["metric"])]
    fig, axes = plt.subplots(
        len(metrics), len(envs), figsize=(3.6 * len(envs), 2.4 * len(metrics)), squeeze=False
    )
    arms = list(dict.fromkeys([*table["a"], *table["b"]]))
    colours = plt.get_cmap("tab10")
    for i, metric in enumerate(metrics):
        for j, env in enumerate(envs):
            ax = axes[i][j]
            rows = table[(table["env"] == env) & (table["metric"] == metric)]
            values: dict[str, tuple[float, float, float]] = {}
            for r in rows.itertuples():
                values[str(r.a)] = (float(r.a_mean), float(r.a_ci_low), float(r.a_ci_high))
                values[str(r.b)] = (float(r.b_mean), float(r.b_ci_low), float(r.b_ci_high))
            for arm in arms:
                if arm not in values:
                    continue
                m, lo, hi = values[arm]
                err = np.nan_to_num([[m - lo], [hi - m]], nan=0.0)
                k = arms.index(arm)
                ax.bar(k, m, color=colours(k % 10), yerr=err, capsize=3)
            ax.set_xticks([])
            if i == 0:
                ax.set_title(env)
            if j == 0:
                ax.set_ylabel(LABELS.get(metric, metric), fontsize=8)
    handles = [plt.Rectangle((0, 0), 1, 1, color=colours(k % 10)) for k in range(len(arms))]
    fig.legend(handles, arms, loc="lower center", ncol=min(3, len(arms)), fontsize=8)
    fig.tight_layout(rect=(0, 0.04 * math.ceil(len(arms) / 3), 1, 1))
    return fig


def build(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    """Each comparison across groups: its table, what it shows, its figure."""
    for comparison in s.comparisons:
        table, shown = comparison_tables(data.cells, comparison, data.envs, s.statistics)
        built.tables[comparison.name] = table
        built.add(heading(comparison.title))
        built.add(paragraph(comparison_text(table, comparison, s.statistics)))
        if table.empty:
            continue
        built.add_table(
            shown,
            f"{comparison.title}: per env and metric, each side's mean over training "
            f"seeds [{s.statistics.level:.0%} {s.statistics.method} bootstrap interval] and the "
            "difference a − b with its interval (paired by training seed where both sides "
            "have the seeds); 'better' names the side the whole interval favours (lower MSE, "
            "higher returns and lengths).",
            None,
        )
        built.add_figure(
            comparison.name,
            comparison_figure(table, comparison),
            f"{comparison.title}: one panel per metric (rows) and env (columns), a bar "
            "per side (group/condition) with its bootstrap interval over training seeds.",
            None,
        )


def present(data: StudyData, s: Sections) -> bool:
    """Whether the report has this section."""
    return bool(s.comparisons)


SECTION = Section("comparisons", present=present, build=build)
