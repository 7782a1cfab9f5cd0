"""What the report's figures share: pyplot, axis scale factors, plain ticks and legends.

Each section draws its own figures (:mod:`posekit.report.sections`); every figure function
returns a matplotlib Figure and none saves one (the report stage saves them as PNG).

Axis scale factors are written into the axis label (``env steps (×10³)``,
``keypoint MSE (10⁻⁶ m²)``), never as matplotlib's floating offset text: data are scaled
before they are drawn (:func:`scale_exponent`) and tick labels are plain.

matplotlib is imported when a figure is drawn, not with the package: :func:`pyplot` imports
it (with the non-interactive Agg backend), and every figure of the report draws through it.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from functools import cache
from types import ModuleType
from typing import TYPE_CHECKING, Literal

import pandas as pd

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "pyplot",
    "scale_exponent",
    "scaled_label",
    "plain",
    "legend_below",
    "series",
    "close",
]

_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


@cache
def pyplot() -> ModuleType:
    """``matplotlib.pyplot`` on the Agg backend, imported on the first call."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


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


def plain(ax: Axes, axis: Literal["both", "x", "y"] = "both") -> None:
    """Tick labels without an offset or a scientific multiplier."""
    ax.ticklabel_format(axis=axis, style="plain", useOffset=False)


def legend_below(fig: Figure, handles: list[Artist], labels: list[str], ncol: int) -> None:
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


def series(table: pd.DataFrame) -> list[tuple[str, str, str]]:
    """(group, condition, legend label) per row; the group is named where a condition
    appears in more than one."""
    rows = table[["group", "condition"]].drop_duplicates()
    duplicated = rows["condition"].duplicated(keep=False)
    return [
        (g, c, f"{c} [{g}]" if d else c)
        for (g, c), d in zip(rows.itertuples(index=False), duplicated)
    ]


def close(figures: Iterable[Figure]) -> None:
    """Release ``figures`` (pyplot keeps every figure it made until closed)."""
    plt = pyplot()
    for figure in figures:
        plt.close(figure)
