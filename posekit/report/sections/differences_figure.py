"""The differences section's figure: a forest plot of the differences a claim rests on, a
panel per metric and a row per env, group and pair ``a − b``, the mean difference with its
bootstrap interval and, where it differs visibly, the interquartile mean with its interval.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import pandas as pd

from posekit.report.formatting import LABELS
from posekit.report.plotting import pyplot, scale_exponent, scaled_label

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.ticker import Formatter

__all__ = ["differences_figure", "plain_formatter", "IQM_VISIBLE"]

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


def _tick_decimals(ticks: Sequence[float]) -> int:
    """The fewest decimals (at most 6) that write every one of ``ticks`` exactly."""
    exact = (
        d for d in range(7) if all(abs(v - round(v, d)) < 1e-9 * max(1, abs(v)) for v in ticks)
    )
    return next(exact, 6)


def plain_formatter() -> Formatter:
    """A tick formatter with the decimals the axis's ticks need and thousands separators
    (``1,500``, ``0.25``, ``−2``): no offset, no scientific multiplier."""
    from matplotlib.ticker import Formatter

    class PlainFormatter(Formatter):
        def __init__(self) -> None:
            self.decimals: int | None = None  # the ticks' (set_locs), else each value's own

        def set_locs(self, locs: Sequence[float]) -> None:
            self.decimals = _tick_decimals([v for v in locs if math.isfinite(v)])

        def __call__(self, x: float, pos: int | None = None) -> str:
            decimals = _tick_decimals([x]) if self.decimals is None else self.decimals
            value = round(x, decimals) or 0.0  # never "−0"
            return self.fix_minus(f"{value:,.{decimals}f}")

    return PlainFormatter()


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
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(nbins=bins, steps=[1, 2, 2.5, 5, 10]))
    ax.xaxis.set_major_formatter(plain_formatter())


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

    :param table: :func:`posekit.report.sections.differences.differences` rows (``env``,
        ``group``, ``a``, ``b``, ``metric``, ``better``, ``mean``, ``ci_low``, ``ci_high``,
        ``iqm``, ``iqm_ci_low``, ``iqm_ci_high``)
    """
    from matplotlib.lines import Line2D

    plt = pyplot()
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
