"""The learning-curves section: per env with cells, a figure of the training cells' learning
curves (``report.learning_curves``: a panel per column), one line per group and condition.

Table: ``learning_curves`` (per condition and step: mean, lowest and highest seed); figures:
``fig_learning_{env}``. A report has the section when the study has cells; it adds nothing
where no training node stored a learning curve (artifacts made before training nodes stored
one).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import pandas as pd

from posekit.report.aggregate import KEY
from posekit.report.blocks import BuiltReport, heading
from posekit.report.data import StudyData
from posekit.report.formatting import CURVE_LABELS, words
from posekit.report.plotting import plain, pyplot, scale_exponent, scaled_label, series
from posekit.report.sections.base import Colours, Section
from posekit.report.sections.derive import Sections

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["learning_curves", "learning_figure", "learning_caption", "SECTION"]

LEARNING = "Learning curves"
_GROUP_STYLES = ("-", "--", ":", "-.")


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


def learning_figure(
    table: pd.DataFrame, env: str, columns: Sequence[str], colours: dict[str, str]
) -> Figure:
    """One panel per learning-curve column: one line per (group, condition), the mean over
    seeds, with a band from the lowest to the highest seed.

    :param table: :func:`learning_curves` rows
    :param columns: the columns to draw (a panel each, in order)
    """
    rows = table[table["env"] == env]
    fig, axes = pyplot().subplots(
        1, len(columns), figsize=(4.3 * len(columns) + 0.5, 3.8), squeeze=False
    )
    k = scale_exponent(rows["timesteps"])
    groups = list(dict.fromkeys(rows["group"]))
    for ax, column in zip(axes[0], columns):
        part = rows[rows["metric"] == column]
        ky = scale_exponent(part[["mean", "min", "max"]].to_numpy().ravel())
        for group, condition, label in series(part):
            line = part[(part["group"] == group) & (part["condition"] == condition)]
            x = line["timesteps"] * 10.0**-k
            n = int(line["n_seeds"].max())
            style = _GROUP_STYLES[groups.index(group) % len(_GROUP_STYLES)]
            colour = colours.get(condition, "#777777")
            ax.plot(
                x,
                line["mean"] * 10.0**-ky,
                color=colour,
                linestyle=style,
                linewidth=1.3,
                marker="o" if len(line) <= 12 else None,
                markersize=3,
                label=f"{label} (n={n})",
            )
            if n > 1:
                ax.fill_between(
                    x,
                    line["min"] * 10.0**-ky,
                    line["max"] * 10.0**-ky,
                    color=colour,
                    alpha=0.15,
                    linewidth=0,
                )
        name = CURVE_LABELS.get(column, column)
        ax.set_title(name)
        ax.set_ylabel(scaled_label(name, "", ky))
        ax.set_xlabel(scaled_label("env steps", "", k))
        ax.grid(alpha=0.3)
        plain(ax)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.suptitle(f"{env}: learning curves (training episodes)")
    fig.legend(
        handles,
        labels,
        title="training condition (seeds)",
        loc="center left",
        bbox_to_anchor=(1.0, 0.5),
        frameon=False,
        fontsize="small",
    )
    fig.tight_layout()
    return fig


def learning_caption(env: str, columns: list[str]) -> str:
    names = words([CURVE_LABELS.get(c, c) for c in columns])
    return (
        f"{env} learning curves: {names} of training episodes (SB3's mean over its last 100 "
        "episodes) against env steps, a panel each. The reward trained on is the condition's "
        "corrupted pose reward; the clean pose return scores the same episodes with clean "
        "keypoints. One line per training condition: the mean over seeds, shaded from the "
        "lowest to the highest seed; line style tells groups apart."
    )


def build(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    """A figure per env whose cells stored a learning curve; nothing without one."""
    table = learning_curves(data.curves, s.curves)
    envs = [e for e in s.matrix_envs if e in set(table["env"])]
    if not envs:
        return  # no training node stored a learning curve
    built.tables["learning_curves"] = table
    built.add(heading(LEARNING))
    for env in envs:
        columns = [c for c in s.curves if c in set(table[table["env"] == env]["metric"])]
        figure = learning_figure(table, env, columns, colours)
        built.add_figure(f"fig_learning_{env}", figure, learning_caption(env, columns), None)


def present(data: StudyData, s: Sections) -> bool:
    """Whether the report has this section."""
    return bool(s.matrix_envs)


SECTION = Section("learning", present=present, build=build)
