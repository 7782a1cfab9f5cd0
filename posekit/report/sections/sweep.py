"""The dropout sweep section: Spearman ρ between clean and dropout-corrupted pose rewards on
the experts' own clean evaluation states, by env, rule and dropout rate (Table 2), and a
figure panel per env.

Tables: ``sweep_raw`` (every sweep row) and ``table_sweep`` (mean, std and interval over
sweep seeds at the simulator's rate). Figure: ``fig_sweep``. Every report has the section;
without sweep rows it says so.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, cast

import pandas as pd

from posekit.report.aggregate import aggregate
from posekit.report.blocks import BuiltReport, heading, paragraph
from posekit.report.colours import RULE_COLOURS, SPARE_COLOURS
from posekit.report.config import Statistics
from posekit.report.data import StudyData
from posekit.report.formatting import cell_text
from posekit.report.plotting import pyplot
from posekit.report.sections.base import Colours, Section, always
from posekit.report.sections.derive import Sections

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "simulator_rows",
    "table_sweep",
    "sweep_figure",
    "sweep_panels",
    "sweep_caption",
    "SECTION",
]

SWEEP = "Dropout sweep"
SWEEP_TEXT = (
    "Spearman ρ between clean and dropout-corrupted pose rewards on the expert's own "
    "clean evaluation states, by env, rule and dropout rate p; over sweep seeds (corruption "
    "draws on the same expert rollouts), not training seeds."
)
SWEEP_TABLE = "Spearman ρ of the dropout sweep by env, rule and dropout rate p"
NO_SWEEP = "No sweep is available (see 'Missing or failed cells')."


def simulator_rows(sweep: pd.DataFrame) -> pd.DataFrame:
    """The sweep at the simulator's own rate (all of a sweep made before camera rates)."""
    if "simulator" not in sweep.columns:
        return sweep
    return sweep[sweep["simulator"].astype(bool)]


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


def _sweep_stats(table: pd.DataFrame, stats: Statistics | None) -> pd.DataFrame:
    """Table 2 rows (``spearman_mean``, ``spearman_ci_low``...) from sweep rows."""
    if "spearman_mean" in table.columns:
        return table
    return table_sweep(table.assign(env=table.get("env", "")), stats)[0]


def _sweep_axes(ax: Axes, rows: pd.DataFrame) -> tuple[int, int]:
    """One line per rule with its interval; returns the smallest and largest count of seeds
    a point is over."""
    for i, rule in enumerate(dict.fromkeys(rows["rule"])):
        s = rows[rows["rule"] == rule].sort_values("p")
        colour = RULE_COLOURS.get(rule, SPARE_COLOURS[i % len(SPARE_COLOURS)])
        low = (s["spearman_mean"] - s["spearman_ci_low"]).clip(lower=0).fillna(0)
        high = (s["spearman_ci_high"] - s["spearman_mean"]).clip(lower=0).fillna(0)
        ax.errorbar(
            s["p"],
            s["spearman_mean"],
            yerr=[low, high],
            color=colour,
            marker="o",
            capsize=3,
            label=rule,
        )
    rates = sorted(set(rows["p"]))
    if rates:
        ax.set_xticks(rates, [f"{r:g}" for r in rates])
    ax.set_xlabel("dropout rate p")
    ax.grid(alpha=0.3)
    counts = rows["spearman_n"] if "spearman_n" in rows.columns else rows["n_seeds"]
    return (int(counts.min()), int(counts.max())) if len(rows) else (0, 0)


def _seeds_label(counts: tuple[int, int]) -> str:
    low, high = counts
    return f"n={high}" if low == high else f"n={low} to {high}"


def sweep_figure(
    table: pd.DataFrame,
    env: str | None = None,
    ax: Axes | None = None,
    stats: Statistics | None = None,
) -> Figure:
    """Spearman against dropout rate, one line per rule, error bars the bootstrap interval
    over seeds (one env; :func:`sweep_panels` draws one panel per env).

    :param table: sweep rows (``rule``, ``p``, ``seed``, ``spearman``; ``env`` to select by)
        or their Table 2 aggregate
    :param env: draw only this env's rows
    :param ax: draw into these axes (default: a new figure)
    """
    if env is not None and "env" in table.columns:
        table = table[table["env"] == env]
    if ax is None:
        _, ax = pyplot().subplots(figsize=(5.5, 3.8))
    fig = cast("Figure", ax.figure)  # the axes of a Figure, never of a SubFigure, here
    rows = _sweep_stats(table, stats)
    counts = _sweep_axes(ax, rows)
    ax.set_ylabel("Spearman ρ, clean vs corrupted reward")
    ax.set_title(f"Reward alignment under keypoint dropout{f' ({env})' if env else ''}")
    if len(rows):
        ax.legend(title=f"dropout rule ({_seeds_label(counts)} seeds)", frameon=False)
    return fig


def sweep_panels(table: pd.DataFrame, envs: Sequence[str]) -> Figure:
    """One panel per env: Spearman against dropout rate, one line per rule.

    :param table: Table 2's data rows (``env``, ``rule``, ``p``, ``spearman_mean``,
        ``spearman_ci_low``, ``spearman_ci_high``, ``n_seeds``)
    :param envs: the study's envs, in order; an env without rows gets a panel that says so
    """
    fig, axes = pyplot().subplots(
        1, len(envs), figsize=(4.2 * len(envs) + 0.6, 3.8), sharey=True, squeeze=False
    )
    counts: tuple[int, int] | None = None
    for ax, env in zip(axes[0], envs):
        rows = table[table["env"] == env]
        ax.set_title(env)
        if rows.empty:
            ax.text(0.5, 0.5, "no sweep artifact", ha="center", va="center", transform=ax.transAxes)
            ax.set_xticks([])
            continue
        low, high = _sweep_axes(ax, rows)
        counts = (low, high) if counts is None else (min(counts[0], low), max(counts[1], high))
    axes[0][0].set_ylabel("Spearman ρ, clean vs corrupted reward")
    handles, labels = axes[0][0].get_legend_handles_labels()
    for ax in axes[0][1:]:
        if not handles:
            handles, labels = ax.get_legend_handles_labels()
    if handles:
        fig.legend(
            handles,
            labels,
            title=f"dropout rule ({_seeds_label(counts or (0, 0))} sweep seeds)",
            frameon=False,
            loc="center left",
            bbox_to_anchor=(1.0, 0.5),
        )
    fig.tight_layout()
    return fig


def sweep_caption(envs: list[str], missing: list[str]) -> str:
    """The sweep figure's caption: a panel per env, those without a sweep named."""
    note = f" No sweep artifact: {', '.join(missing)}." if missing else ""
    return (
        f"dropout sweep, one panel per env ({', '.join(envs)}): Spearman ρ against dropout "
        "rate p, one line per rule; error bars are the bootstrap interval of the mean over "
        f"sweep seeds.{note}"
    )


def build(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    """Table 2 at the simulator's rate and a figure panel per env."""
    data_table, shown = table_sweep(simulator_rows(data.sweep), s.statistics)
    built.tables["sweep_raw"] = data.sweep.reset_index(drop=True)
    built.tables["table_sweep"] = data_table
    built.add(heading(SWEEP), paragraph(SWEEP_TEXT))
    if not len(data_table):
        built.add(paragraph(NO_SWEEP))
        return
    built.add_table(shown, SWEEP_TABLE, "Table 2")
    envs = list(s.envs) or list(dict.fromkeys(data_table["env"]))
    missing = [e for e in envs if e not in set(data_table["env"])]
    figure = sweep_panels(data_table, envs)
    built.add_figure("fig_sweep", figure, sweep_caption(envs, missing), "Figure 2")


SECTION = Section("sweep", present=always, build=build)
