"""The report's figures. Each function returns a matplotlib Figure; none saves one (the report
stage saves them as PNG).

Axis scale factors are written into the axis label (``env steps (×10³)``,
``keypoint MSE (10⁻⁶ m²)``), never as matplotlib's floating offset text: data are scaled
before they are drawn (:func:`scale_exponent`) and tick labels are plain.

This module imports matplotlib (with the non-interactive Agg backend): the package imports it
only when a report is built or a figure drawn.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Literal, cast

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.artist import Artist  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import Formatter, MaxNLocator  # noqa: E402

from posekit.report.colours import RULE_COLOURS, SPARE_COLOURS  # noqa: E402
from posekit.report.config import Statistics
from posekit.report.formatting import CURVE_LABELS, LABELS  # noqa: E402

__all__ = [
    "sweep_figure",
    "sweep_panels",
    "grouped_bars",
    "trajectory_figure",
    "learning_figure",
    "experts_figure",
    "differences_figure",
    "IQM_VISIBLE",
    "scale_exponent",
    "scaled_label",
    "close",
]

#: (legend label, the cell's first-episode ``keypoint``/``step``/``x``/``z`` rows, colour)
Series = tuple[str, pd.DataFrame, str]
_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")
_GROUP_STYLES = ("-", "--", ":", "-.")


def scale_exponent(values: Iterable[float]) -> int:
    """The power of ten (a multiple of 3) to divide ``values`` by so that ticks need no
    offset: 0 when the largest magnitude is in [0.01, 10000)."""
    finite = [abs(float(v)) for v in values if v is not None and math.isfinite(float(v))]
    top = max(finite, default=0.0)
    if top == 0:
        return 0
    e = math.floor(math.log10(top))
    return 0 if -2 <= e < 4 else 3 * math.floor(e / 3)


def scaled_label(name: str, unit: str, k: int) -> str:
    """``keypoint MSE (10⁻³ m²)``, ``env steps (×10³)``, or ``name (unit)`` when ``k`` is 0."""
    power = f"10{str(k).translate(_SUPERSCRIPT)}"
    if k == 0:
        return f"{name} ({unit})" if unit else name
    return f"{name} ({power} {unit})" if unit else f"{name} (×{power})"


def _plain(ax: Axes, axis: Literal["both", "x", "y"] = "both") -> None:
    """Tick labels without an offset or a scientific multiplier."""
    ax.ticklabel_format(axis=axis, style="plain", useOffset=False)


def _legend_below(fig: Figure, handles: list[Artist], labels: list[str], ncol: int) -> None:
    """The figure's legend, centred under its panels."""
    fig.legend(
        handles,
        labels,
        loc="upper center",
        bbox_to_anchor=(0.5, 0.0),
        ncol=ncol,
        frameon=False,
        fontsize="small",
    )


def _sweep_stats(table: pd.DataFrame, stats: Statistics | None) -> pd.DataFrame:
    """Table 2 rows (``spearman_mean``, ``spearman_ci_low``...) from sweep rows."""
    if "spearman_mean" in table.columns:
        return table
    from posekit.report.tables import table_sweep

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
        _, ax = plt.subplots(figsize=(5.5, 3.8))
    fig = cast(Figure, ax.figure)  # the axes of a Figure, never of a SubFigure, here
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
    fig, axes = plt.subplots(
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


def _series(table: pd.DataFrame) -> list[tuple[str, str, str]]:
    """(group, condition, legend label) per row; the group is named where a condition
    appears in more than one."""
    rows = table[["group", "condition"]].drop_duplicates()
    duplicated = rows["condition"].duplicated(keep=False)
    return [
        (g, c, f"{c} [{g}]" if d else c)
        for (g, c), d in zip(rows.itertuples(index=False), duplicated)
    ]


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
    series = _series(table)
    k = scale_exponent(table[f"{metric}_ci_high"].tolist() + table[f"{metric}_mean"].tolist())
    factor = 10.0**-k
    fig, ax = plt.subplots(figsize=(min(12.0, max(6.0, 0.5 * len(envs) * len(series))), 4.0))
    width = 0.8 / max(1, len(series))
    for i, (group, condition, label) in enumerate(series):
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
    _plain(ax, "y")
    ax.legend(
        title="training condition",
        frameon=False,
        fontsize="small",
        bbox_to_anchor=(1.01, 1),
        loc="upper left",
    )
    return fig


def trajectory_figure(
    reference: pd.DataFrame | None,
    root: str,
    series: list[Series],
    keypoints: Sequence[str],
    title: str,
) -> Figure:
    """x (top row) and z (bottom row) of each keypoint (a column each) against step: the
    reference and each cell's first episode.

    :param reference: the reference's ``keypoint``, ``frame``, ``x``, ``z`` rows (None: none)
    :param root: the body the keypoints are relative to (in the axis labels)
    :param series: (legend label, ``keypoint``/``step``/``x``/``z`` rows, colour) per cell
    """
    columns = len(keypoints)
    fig, axes = plt.subplots(
        2, columns, figsize=(4.6 * columns + 1.0, 5.2), sharex=True, squeeze=False
    )
    for j, keypoint in enumerate(keypoints):
        top, bottom = axes[0][j], axes[1][j]
        for ax, coord in ((top, "x"), (bottom, "z")):
            if reference is not None:
                ref = reference[reference["keypoint"] == keypoint]
                ax.plot(
                    ref["frame"],
                    ref[coord],
                    color="black",
                    linestyle="--",
                    linewidth=1.5,
                    label="reference (expert)",
                )
            for label, track, colour in series:
                kp = track[track["keypoint"] == keypoint]
                ax.plot(kp["step"], kp[coord], color=colour, linewidth=1.3, label=label)
            ax.set_ylabel(f"{coord} − {root} {coord} (m)")
            ax.grid(alpha=0.3)
            _plain(ax)
        top.set_title(f"keypoint '{keypoint}'")
        bottom.set_xlabel("step")
    fig.suptitle(title)
    handles, labels = axes[0][0].get_legend_handles_labels()
    _legend_below(fig, handles, labels, ncol=1)
    fig.tight_layout()
    return fig


def learning_figure(
    table: pd.DataFrame, env: str, columns: Sequence[str], colours: dict[str, str]
) -> Figure:
    """One panel per learning-curve column: one line per (group, condition), the mean over
    seeds, with a band from the lowest to the highest seed.

    :param table: :func:`posekit.report.tables.learning_curves` rows
    :param columns: the columns to draw (a panel each, in order)
    """
    rows = table[table["env"] == env]
    fig, axes = plt.subplots(
        1, len(columns), figsize=(4.3 * len(columns) + 0.5, 3.8), squeeze=False
    )
    k = scale_exponent(rows["timesteps"])
    groups = list(dict.fromkeys(rows["group"]))
    for ax, column in zip(axes[0], columns):
        part = rows[rows["metric"] == column]
        ky = scale_exponent(part[["mean", "min", "max"]].to_numpy().ravel())
        for group, condition, label in _series(part):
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
        _plain(ax)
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


def experts_figure(
    curves: pd.DataFrame,
    selection: pd.DataFrame,
    envs: Sequence[str],
    return_column: str,
    requested: dict[str, int | None],
) -> Figure:
    """A column per env: the expert's env return (top) and episode length (bottom) over its
    training run, and its selection evaluations with the kept model starred.

    :param curves: the experts' learning curves (``env``, ``timesteps``, ``return_column``,
        ``rollout/ep_len_mean``)
    :param selection: the selection evaluations (``env``, ``timesteps``, ``mean_return``,
        ``mean_length``, ``min_length``, ``selected``), possibly empty
    :param requested: the requested reference length per env (a dashed line)
    """
    fig, axes = plt.subplots(
        2, len(envs), figsize=(4.3 * len(envs) + 0.5, 5.6), sharex="col", squeeze=False
    )
    frames = [curves, selection]
    k = scale_exponent(
        np.concatenate(
            [f["timesteps"].to_numpy(dtype=float) for f in frames if len(f)] or [np.zeros(1)]
        )
    )
    x_factor = 10.0**-k
    for j, env in enumerate(envs):
        top, bottom = axes[0][j], axes[1][j]
        top.set_title(env)
        curve = curves[curves["env"] == env] if len(curves) else curves
        chosen = selection[selection["env"] == env] if len(selection) else selection
        if curve.empty and chosen.empty:
            top.text(
                0.5, 0.5, "no training record", ha="center", va="center", transform=top.transAxes
            )
        if len(curve):
            x = curve["timesteps"] * x_factor
            if return_column in curve:
                top.plot(x, curve[return_column], color="#3b3b3b", label="training episodes")
            if "rollout/ep_len_mean" in curve:
                bottom.plot(
                    x, curve["rollout/ep_len_mean"], color="#3b3b3b", label="training episodes"
                )
        if len(chosen):
            x = chosen["timesteps"] * x_factor
            if "mean_return" in chosen:
                spread = chosen["std_return"] if "std_return" in chosen else None
                top.errorbar(
                    x,
                    chosen["mean_return"],
                    yerr=spread,
                    color="#1f77b4",
                    marker="o",
                    markersize=3,
                    capsize=2,
                    elinewidth=0.8,
                    label="selection evaluations (mean ± std)",
                )
            for column, style, label in (
                ("mean_length", "o-", "selection evaluations (mean)"),
                ("min_length", "v:", "selection evaluations (shortest)"),
            ):
                if column in chosen:
                    bottom.plot(
                        x, chosen[column], style, color="#1f77b4", markersize=3, label=label
                    )
            kept = chosen[chosen["selected"].astype(bool)] if "selected" in chosen else chosen[:0]
            if len(kept) and "mean_return" in kept:
                top.plot(
                    kept["timesteps"] * x_factor,
                    kept["mean_return"],
                    "*",
                    color="#d62728",
                    markersize=13,
                    label="kept model",
                )
        if requested.get(env):
            bottom.axhline(
                requested[env],
                color="#d62728",
                linestyle="--",
                linewidth=1,
                label="requested reference length",
            )
        top.set_ylabel("env return")
        bottom.set_ylabel("episode length (steps)")
        bottom.set_xlabel(scaled_label("env steps", "", k))
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
            _plain(ax)
    handles: dict[str, Artist] = {}
    for ax in axes.ravel():
        for h, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, h)
    if handles:
        _legend_below(fig, list(handles.values()), list(handles), ncol=2)
    fig.tight_layout()
    return fig


#: how far the IQM must be from the mean, as a share of its panel's x span, to be drawn: its
#: point or an end of its interval (below it the two would print over each other)
IQM_VISIBLE = 0.02
_FOREST_WIDTH = 8.0  # inches: 960 px at the report's 120 dpi, about a page's width
_FOREST_ROW = 0.32  # inches per row: two lines of row label at the font size below
_FOREST_FONT = 8.5  # points, at the saved size
_MEAN, _IQM = ("mean", "ci_low", "ci_high"), ("iqm", "iqm_ci_low", "iqm_ci_high")
#: (the columns of the point, low and high; gid; colour; line width; marker face) per estimate
_ESTIMATES = (
    (_MEAN, "mean", "#1f4e79", 2.4, "#1f4e79"),
    (_IQM, "iqm", "#d95f02", 1.3, "white"),
)


def _decimals(ticks: Sequence[float]) -> int:
    """The fewest decimals (at most 6) that write every one of ``ticks`` exactly."""
    exact = (
        d for d in range(7) if all(abs(v - round(v, d)) < 1e-9 * max(1, abs(v)) for v in ticks)
    )
    return next(exact, 6)


class _PlainFormatter(Formatter):
    """Tick labels with the decimals the axis's ticks need and thousands separators
    (``1,500``, ``0.25``, ``−2``): no offset, no scientific multiplier."""

    def __init__(self) -> None:
        self.decimals: int | None = None  # the ticks' (set_locs), else each value's own

    def set_locs(self, locs: Sequence[float]) -> None:
        self.decimals = _decimals([v for v in locs if math.isfinite(v)])

    def __call__(self, x: float, pos: int | None = None) -> str:
        decimals = _decimals([x]) if self.decimals is None else self.decimals
        value = round(x, decimals) or 0.0  # never "−0"
        return self.fix_minus(f"{value:,.{decimals}f}")


def _grid(panels: int) -> tuple[int, int]:
    """(rows, columns) of a grid of ``panels``: at most 3 columns, the fewest rows, then the
    fewest empty cells (4 panels: 2 x 2; 5: 2 x 3)."""
    columns = min(
        range(1, min(3, panels) + 1),
        key=lambda c: (math.ceil(panels / c), c * math.ceil(panels / c) - panels),
    )
    return math.ceil(panels / columns), columns


def _finite(value: object) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value)


def _iqm_differs(row: pd.Series, span: float) -> bool:
    """Whether the row's IQM is drawn: its point, or an end of its interval, is more than
    :data:`IQM_VISIBLE` of ``span`` from the mean's (values missing on either side are not
    compared)."""
    return _finite(row["iqm"]) and any(
        _finite(row[m]) and _finite(row[q]) and abs(row[m] - row[q]) > IQM_VISIBLE * span
        for m, q in zip(_MEAN, _IQM)
    )


def _forest_panel(ax: Axes, part: pd.DataFrame, position: dict[tuple, int]) -> bool:
    """One metric's rows of ``part`` at their ``position``; returns whether an IQM is drawn."""
    finite = [v for v in part[[*_MEAN, *_IQM]].to_numpy(dtype=float).ravel() if math.isfinite(v)]
    span = max(finite + [0.0]) - min(finite + [0.0])
    k = scale_exponent(finite)
    drawn = False
    for _, r in part.iterrows():
        y = position[(r["env"], r["group"], r["a"], r["b"])]
        if not _finite(r["mean"]):
            ax.text(
                0.5,
                y,
                "no value",
                ha="center",
                va="center",
                color="grey",
                fontsize=_FOREST_FONT,
                transform=ax.get_yaxis_transform(),
            )
            continue
        iqm = _iqm_differs(r, span)
        drawn |= iqm
        for (point, low, high), gid, colour, width, face in _ESTIMATES[: 1 + iqm]:
            at = y + (0.0 if not iqm else 0.15 if gid == "mean" else -0.15)
            if _finite(r[low]) and _finite(r[high]):
                ends = [r[low] * 10.0**-k, r[high] * 10.0**-k]
                ax.plot(
                    ends,
                    [at, at],
                    color=colour,
                    lw=width,
                    solid_capstyle="butt",
                    gid=f"{gid}-interval",
                )
            ax.plot([r[point] * 10.0**-k], [at], "o", color=colour, mfc=face, ms=5, gid=gid)
    ax.axvline(0.0, color="grey", lw=0.8, zorder=0)
    better = part["better"].iloc[0] if len(part) else ""
    metric = part["metric"].iloc[0] if len(part) else ""
    ax.set_title(f"{LABELS.get(metric, metric)}\n{better} is better", fontsize=_FOREST_FONT + 0.5)
    ax.set_xlabel(scaled_label("a − b", "", k), fontsize=_FOREST_FONT)
    ax.tick_params(labelsize=_FOREST_FONT)
    ax.grid(axis="x", alpha=0.3)
    return drawn


def _x_ticks(ax: Axes, bins: int) -> None:
    ax.xaxis.set_major_locator(MaxNLocator(nbins=bins, steps=[1, 2, 2.5, 5, 10]))
    ax.xaxis.set_major_formatter(_PlainFormatter())


def _x_labels_overlap(ax: Axes) -> bool:
    """Whether two of the x tick labels ``ax`` shows overlap (after a draw)."""
    low, high = sorted(ax.get_xlim())
    boxes = [
        t.get_window_extent()
        for loc, t in zip(ax.get_xticks(), ax.get_xticklabels())
        if low <= loc <= high and t.get_visible() and t.get_text()
    ]
    return any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1 :])


def _untangle_x_ticks(fig: Figure, ax: Axes, bins: int) -> None:
    """Fewer x ticks, down to 2 intervals, then slanted, then upright labels, until no two
    overlap."""
    for fewer in range(bins - 1, 1, -1):
        if not _x_labels_overlap(ax):
            return
        _x_ticks(ax, fewer)
        fig.canvas.draw()
    for rotation in (30, 90):
        if not _x_labels_overlap(ax):
            return
        ax.tick_params(axis="x", labelrotation=rotation)
        fig.canvas.draw()


def differences_figure(table: pd.DataFrame) -> Figure:
    """A forest plot of the differences a claim rests on: a panel per metric (a grid of at
    most 3 columns, the report's page width), a row per env, group and pair ``a − b``
    (labelled on the grid's first column; the panels share rows), the line at 0 no difference.

    Each row draws the mean difference with its bootstrap interval (filled marker, thick
    line). The interquartile mean (IQM) with its interval (hollow marker, thin line, just
    below) is drawn only where it differs visibly from the mean: where its value or either end
    of its interval is more than :data:`IQM_VISIBLE` (2%) of the panel's x span from the
    mean's. Below 4 seeds (paired, or in each condition) the IQM cuts nothing, equals the mean
    and so is never drawn. A row without a value says so.

    Each panel's values are scaled by a power of ten (:func:`scale_exponent`) written into
    its axis label; tick labels are plain with thousands separators, as many as fit without
    overlapping. Lines carry a ``gid``: ``mean``, ``mean-interval``, ``iqm``, ``iqm-interval``.

    :param table: :func:`posekit.report.tables.differences` rows (``env``, ``group``, ``a``,
        ``b``, ``metric``, ``better``, ``mean``, ``ci_low``, ``ci_high``, ``iqm``,
        ``iqm_ci_low``, ``iqm_ci_high``)
    """
    metrics = list(dict.fromkeys(table["metric"]))
    rows = list(dict.fromkeys(zip(table["env"], table["group"], table["a"], table["b"])))
    if not metrics:
        fig = plt.figure(figsize=(_FOREST_WIDTH, 1.0))
        fig.text(0.5, 0.5, "no differences", ha="center", va="center", fontsize=_FOREST_FONT)
        return fig
    grid_rows, columns = _grid(len(metrics))
    fig, axes = plt.subplots(
        grid_rows,
        columns,
        figsize=(_FOREST_WIDTH, grid_rows * (0.9 + _FOREST_ROW * len(rows)) + 0.4),
        sharey=True,
        squeeze=False,
        layout="constrained",
    )
    panels = list(axes.ravel()[: len(metrics)])
    for ax in axes.ravel()[len(metrics) :]:
        ax.remove()
    position = {key: len(rows) - 1 - i for i, key in enumerate(rows)}
    bins = 5 if columns < 3 else 4
    iqm = False
    for ax, metric in zip(panels, metrics):
        iqm |= _forest_panel(ax, table[table["metric"] == metric], position)
        for above, below in zip(rows, rows[1:]):
            if above[0] != below[0]:  # a rule between envs
                ax.axhline(position[below] + 0.5, color="#cccccc", lw=0.6, zorder=0)
        _x_ticks(ax, bins)
    panels[0].set_yticks(range(len(rows)), [f"{e} · {g}\n{a} − {b}" for e, g, a, b in rows][::-1])
    panels[0].set_ylim(-0.6, len(rows) - 0.4)
    handles = [
        Line2D([], [], color=colour, lw=width, marker="o", ms=5, mfc=face)
        for _, _, colour, width, face in _ESTIMATES
    ]
    labels = ["mean difference, bootstrap interval", "IQM, where it differs from the mean"]
    fig.legend(
        handles[: 1 + iqm],
        labels[: 1 + iqm],
        loc="outside lower center",
        ncol=2,
        frameon=False,
        fontsize=_FOREST_FONT,
    )
    fig.canvas.draw()
    for ax in panels:
        _untangle_x_ticks(fig, ax, bins)
    return fig


def close(figures: Iterable[Figure]) -> None:
    """Release ``figures`` (pyplot keeps every figure it made until closed)."""
    for figure in figures:
        plt.close(figure)
