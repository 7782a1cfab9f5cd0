"""The report's figures. Each function returns a matplotlib Figure; none saves one (the report
stage saves them as PNG).

This module imports matplotlib (with the non-interactive Agg backend): the package imports it
only when a report is built or a figure drawn.
"""

from __future__ import annotations

from collections.abc import Iterable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from posekit.report.colours import RULE_COLOURS, SPARE_COLOURS  # noqa: E402

__all__ = ["sweep_figure", "grouped_bars", "trajectory_figure", "close"]

#: (legend label, the cell's first-episode track of ``step``, ``x``, ``z``, colour)
Series = tuple[str, pd.DataFrame, str]


def sweep_figure(table: pd.DataFrame, env: str | None = None, ax: Axes | None = None) -> Figure:
    """Spearman against dropout rate, one line per rule; error bars are the std over seeds.

    :param table: sweep rows (``rule``, ``p``, ``spearman``; ``env`` to select by)
    :param env: draw only this env's rows
    :param ax: draw into these axes (default: a new figure)
    """
    if env is not None and "env" in table.columns:
        table = table[table["env"] == env]
    if ax is None:
        fig, ax = plt.subplots(figsize=(5.5, 3.8))
    fig = ax.figure
    stats = table.groupby(["rule", "p"], sort=False)["spearman"].agg(["mean", "std", "count"])
    for i, rule in enumerate(dict.fromkeys(table["rule"])):
        s = stats.loc[rule].sort_index()
        colour = RULE_COLOURS.get(rule, SPARE_COLOURS[i % len(SPARE_COLOURS)])
        ax.errorbar(
            s.index, s["mean"], yerr=s["std"], color=colour, marker="o", capsize=3, label=rule
        )
    n = int(stats["count"].max()) if len(stats) else 0
    rates = sorted(set(table["p"]))
    if rates:
        ax.set_xticks(rates, [f"{r:g}" for r in rates])
    ax.set_xlabel("dropout rate p (probability a keypoint is missing at a step)")
    ax.set_ylabel("Spearman ρ, clean vs corrupted reward")
    ax.set_title(f"Reward alignment under keypoint dropout{f' ({env})' if env else ''}")
    ax.grid(alpha=0.3)
    if len(stats):
        ax.legend(title=f"dropout rule (n={n} seeds)", frameon=False)
    return fig


def grouped_bars(
    table: pd.DataFrame,
    metric: str,
    envs: list[str],
    colours: dict[str, str],
    title: str,
    ylabel: str,
) -> Figure:
    """One bar per (group, condition) in each env's cluster; error bars are the std.

    :param table: aggregated rows by ``group``, ``condition``, ``env`` with ``{metric}_mean``
        and ``{metric}_std``
    :param colours: a colour per condition
    """
    rows = table[["group", "condition"]].drop_duplicates()
    duplicated = rows["condition"].duplicated(keep=False)
    series = [
        (g, c, f"{c} [{g}]" if d else c)
        for (g, c), d in zip(rows.itertuples(index=False), duplicated)
    ]
    fig, ax = plt.subplots(figsize=(min(12.0, max(6.0, 0.5 * len(envs) * len(series))), 4.0))
    width = 0.8 / max(1, len(series))
    for i, (group, condition, label) in enumerate(series):
        part = table[(table["group"] == group) & (table["condition"] == condition)]
        part = part.set_index("env").reindex(envs)
        x = np.arange(len(envs)) - 0.4 + width * (i + 0.5)
        ax.bar(
            x,
            part[f"{metric}_mean"],
            width,
            yerr=part[f"{metric}_std"],
            color=colours[condition],
            capsize=2,
            label=label,
            edgecolor="white",
            linewidth=0.5,
        )
    ax.set_xticks(np.arange(len(envs)), envs)
    ax.set_xlabel("environment")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    if metric != "spearman":
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
    ax.legend(
        title="training condition",
        frameon=False,
        fontsize="small",
        bbox_to_anchor=(1.01, 1),
        loc="upper left",
    )
    return fig


def trajectory_figure(
    reference: pd.DataFrame | None, root: str, series: list[Series], keypoint: str, title: str
) -> Figure:
    """x and z of one keypoint against step: the reference and each cell's first episode.

    :param reference: the reference's ``frame``, ``x``, ``z`` of the keypoint (None: none)
    :param root: the body the keypoints are relative to (in the axis labels)
    :param series: (legend label, ``step``/``x``/``z`` track, colour) per trained cell
    """
    fig, axes = plt.subplots(2, 1, figsize=(6.5, 5.2), sharex=True)
    if reference is not None:
        for ax, coord in zip(axes, ("x", "z")):
            ax.plot(
                reference["frame"],
                reference[coord],
                color="black",
                linestyle="--",
                linewidth=1.5,
                label="reference (expert)",
            )
    for label, track, colour in series:
        for ax, coord in zip(axes, ("x", "z")):
            ax.plot(track["step"], track[coord], color=colour, linewidth=1.3, label=label)
    for ax, coord in zip(axes, ("x", "z")):
        ax.set_ylabel(f"{coord} − {root} {coord} (m)")
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("step")
    axes[0].set_title(f"{title}: keypoint '{keypoint}'")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=1,
        frameon=False,
        fontsize="small",
    )
    fig.tight_layout()
    return fig


def close(figures: Iterable[Figure]) -> None:
    """Release ``figures`` (pyplot keeps every figure it made until closed)."""
    for figure in figures:
        plt.close(figure)
