"""The training-conditions section: Table 4, Spearman ρ per training condition (rows) and env
(columns), and the reward-alignment and imitation-error figures across envs.

Table: ``table_spearman``; figures: ``fig_spearman``, ``fig_keypoint_mse`` (a bar per group
and condition in each env's cluster). The excluded groups (by default the mitigation's) are
left out. A report has the section when the study has cells outside them
(:attr:`Sections.conditions`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from posekit.report.aggregate import aggregate
from posekit.report.blocks import BuiltReport, heading, paragraph
from posekit.report.config import Statistics
from posekit.report.data import StudyData
from posekit.report.formatting import cell_text, words
from posekit.report.plotting import plain, pyplot, scale_exponent, scaled_label, series
from posekit.report.sections.base import Colours, Section
from posekit.report.sections.derive import Sections

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "table_spearman",
    "keypoint_mse_by_condition",
    "grouped_bars",
    "conditions_text",
    "SECTION",
]

CONDITIONS = "Training conditions across envs"
CONDITIONS_CAPTION = "Spearman ρ by training condition and env"
SPEARMAN_CAPTION = (
    "Spearman ρ by training condition across envs; bars are means over training seeds and "
    "error bars their bootstrap interval."
)
KEYPOINT_MSE_CAPTION = (
    "clean-evaluation keypoint MSE to the reference by training condition across envs (lower "
    "imitates better); bars are means over training seeds and error bars their bootstrap "
    "interval."
)
_BY_CONDITION = ["group", "condition", "env"]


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


def grouped_bars(
    table: pd.DataFrame,
    metric: str,
    envs: list[str],
    colours: dict[str, str],
    title: str,
    name: str,
    unit: str = "",
) -> Figure:
    """One bar per (group, condition) in each env's cluster; error bars are the bootstrap
    interval over seeds.

    :param table: aggregated rows by ``group``, ``condition``, ``env`` with ``{metric}_mean``,
        ``{metric}_ci_low`` and ``{metric}_ci_high``
    :param colours: a colour per condition
    :param name: the quantity, and ``unit`` its unit (the axis label gets the scale factor)
    """
    bars = series(table)
    k = scale_exponent(table[f"{metric}_ci_high"].tolist() + table[f"{metric}_mean"].tolist())
    factor = 10.0**-k
    fig, ax = pyplot().subplots(figsize=(min(12.0, max(6.0, 0.5 * len(envs) * len(bars))), 4.0))
    width = 0.8 / max(1, len(bars))
    for i, (group, condition, label) in enumerate(bars):
        part = table[(table["group"] == group) & (table["condition"] == condition)]
        part = part.set_index("env").reindex(envs)
        mean = part[f"{metric}_mean"] * factor
        low = (mean - part[f"{metric}_ci_low"] * factor).clip(lower=0).fillna(0)
        high = (part[f"{metric}_ci_high"] * factor - mean).clip(lower=0).fillna(0)
        x = np.arange(len(envs)) - 0.4 + width * (i + 0.5)
        ax.bar(
            x,
            mean,
            width,
            yerr=[low, high],
            color=colours[condition],
            capsize=2,
            label=label,
            edgecolor="white",
            linewidth=0.5,
        )
    ax.set_xticks(np.arange(len(envs)), envs)
    ax.set_xlabel("environment")
    ax.set_ylabel(scaled_label(name, unit, k))
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    plain(ax, "y")
    ax.legend(
        title="training condition",
        frameon=False,
        fontsize="small",
        bbox_to_anchor=(1.01, 1),
        loc="upper left",
    )
    return fig


def conditions_text(excluded: tuple[str, ...]) -> str:
    """The per-condition table's paragraph, naming the groups it leaves out."""
    quoted = [f"'{g}'" for g in excluded]
    others = f" (groups other than {words(quoted)})" if excluded else ""
    return (
        "Alignment of each training condition's corrupted reward with the clean reward on the "
        f"trained policy's own clean states{others}."
    )


def build(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    """Table 4 and the two figures across envs, the excluded groups left out."""
    data_table, shown = table_spearman(data, s.excluded, s.statistics)
    built.tables["table_spearman"] = data_table
    built.add(heading(CONDITIONS), paragraph(conditions_text(s.excluded)))
    built.add_table(shown, CONDITIONS_CAPTION, "Table 4")
    envs = [e for e in data.envs if e in set(data_table["env"])]
    figure = grouped_bars(
        data_table,
        "spearman",
        envs,
        colours,
        "Reward alignment by training condition",
        "Spearman ρ, clean vs corrupted reward",
    )
    built.add_figure("fig_spearman", figure, SPEARMAN_CAPTION, "Figure 3")
    figure = grouped_bars(
        keypoint_mse_by_condition(data, s.excluded, s.statistics),
        "keypoint_mse",
        envs,
        colours,
        "Imitation error by training condition",
        "keypoint MSE to the reference",
        "m²",
    )
    built.add_figure("fig_keypoint_mse", figure, KEYPOINT_MSE_CAPTION, "Figure 4")


def present(data: StudyData, s: Sections) -> bool:
    """Whether the report has this section."""
    return bool(s.conditions)


SECTION = Section("conditions", present=present, build=build)
