"""The differences figure (the report's forest plot), drawn from hand-built tables: each
interval drawn once, the IQM only where it differs visibly from the mean, x tick labels that
never overlap, legible shared row labels, and a grid that fits the report's page width."""

from __future__ import annotations

import io
import itertools
import struct

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.text import Text  # noqa: E402

from posekit.report import plotting  # noqa: E402
from posekit.report.sections import differences_figure as forest  # noqa: E402
from posekit.report.sections.differences_figure import (  # noqa: E402
    IQM_VISIBLE,
    differences_figure,
)

ENVS = ("Hopper-v5", "Walker2d-v5", "HalfCheetah-v5")
GROUPS = ("main", "followup")
PAIRS = (
    ("dropout-masked p=0.3", "clean"),
    ("dropout-zero p=0.3", "clean"),
    ("dropout-masked p=0.3", "dropout-zero p=0.3"),
)
#: (metric, better, typical size of a difference): env return in the thousands
METRICS = (
    ("spearman", "higher", 0.2),
    ("env_return", "higher", 1800.0),
    ("pose_return", "higher", 40.0),
    ("keypoint_mse", "lower", 0.003),
    ("length", "higher", 350.0),
)


def _row(env, group, a, b, metric, better, mean, low, high, iqm=None, iqm_low=None, iqm_high=None):
    """A differences row; the IQM and its interval default to the mean's (fewer than 4 seeds)."""
    return {
        "env": env,
        "group": group,
        "a": a,
        "b": b,
        "metric": metric,
        "better": better,
        "n": 3,
        "mean": mean,
        "ci_low": low,
        "ci_high": high,
        "iqm": mean if iqm is None else iqm,
        "iqm_ci_low": low if iqm_low is None else iqm_low,
        "iqm_ci_high": high if iqm_high is None else iqm_high,
    }


def _study(metrics=METRICS, iqm_shift: float = 0.0) -> pd.DataFrame:
    """3 envs x 2 groups x 3 pairs x ``metrics``; with ``iqm_shift`` the main group's IQM is
    moved by that share of the difference's size (as 5 seeds with an outlier would)."""
    rows = []
    for (i, (env, group, (a, b))), (metric, better, size) in itertools.product(
        enumerate(itertools.product(ENVS, GROUPS, PAIRS)), metrics
    ):
        mean = size * ((i % 5) - 1.5) / 2
        shift = size * iqm_shift if group == "main" else 0.0
        rows.append(
            _row(env, group, a, b, metric, better, mean, mean - size / 3, mean + size / 2)
            | {"iqm": mean + shift, "iqm_ci_low": mean - size / 3 + shift}
            | {"iqm_ci_high": mean + size / 2 + shift}
        )
    return pd.DataFrame(rows)


@pytest.fixture
def draw():
    """Draws a figure from a table and closes every figure it drew."""
    drawn: list[Figure] = []

    def _draw(table: pd.DataFrame) -> Figure:
        fig = differences_figure(table)
        fig.canvas.draw()
        drawn.append(fig)
        return fig

    yield _draw
    plotting.close(drawn)


def _lines(ax: Axes, gid: str) -> list:
    return [line for line in ax.get_lines() if line.get_gid() == gid]


def _shown_x_labels(ax: Axes) -> list[Text]:
    low, high = sorted(ax.get_xlim())
    return [
        t
        for loc, t in zip(ax.get_xticks(), ax.get_xticklabels())
        if low <= loc <= high and t.get_visible() and t.get_text()
    ]


def _png_width(fig: Figure) -> int:
    """The width in pixels of ``fig`` saved as the report saves it."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120, bbox_inches="tight")
    return struct.unpack(">I", buffer.getvalue()[16:20])[0]


def test_each_interval_is_drawn_once_where_the_iqm_equals_the_mean(draw):
    table = _study()
    fig = draw(table)
    rows = len(ENVS) * len(GROUPS) * len(PAIRS)
    for ax in fig.axes:
        assert len(_lines(ax, "mean")) == len(_lines(ax, "mean-interval")) == rows
        assert _lines(ax, "iqm") == _lines(ax, "iqm-interval") == []
        # nothing else but the line at 0 and a rule between envs
        assert len([line for line in ax.get_lines() if line.get_gid() is None]) == len(ENVS)
    # the legend names only what is drawn
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == ["mean difference, bootstrap interval"]


def test_the_iqm_is_drawn_where_it_differs_from_the_mean_and_only_there(draw):
    # the main group's IQM is off by 10% of a difference's size: several % of the span
    fig = draw(_study(iqm_shift=0.1))
    rows = len(ENVS) * len(PAIRS)  # the main group's
    for ax in fig.axes:
        assert len(_lines(ax, "iqm")) == len(_lines(ax, "iqm-interval")) == rows
        means = {round(line.get_ydata()[0], 6) for line in _lines(ax, "mean")}
        for line in _lines(ax, "iqm"):  # just below its mean, in the mean's row
            assert round(line.get_ydata()[0] + 0.3, 6) in means
    (legend,) = fig.legends
    assert len(legend.get_texts()) == 2


def test_the_iqm_rule_compares_its_point_and_interval_with_a_share_of_the_span(draw):
    base = ("Hopper-v5", "main")
    rows = [
        # a span of 100 (from -50 to 50): the IQM off by 1 (1%) is not drawn
        _row(*base, "x", "clean", "env_return", "higher", 0.0, -50.0, 50.0, iqm=1.0),
        # the IQM's point as the mean's, its interval's end off by 10: drawn
        _row(*base, "y", "clean", "env_return", "higher", 0.0, -10.0, 10.0, iqm_high=20.0),
        # no interval at all (fewer than 2 seeds), the points apart: drawn, without interval
        _row(*base, "z", "clean", "env_return", "higher", 5.0, float("nan"), float("nan"), 15.0),
    ]
    assert 1.0 < IQM_VISIBLE * 100 < 10.0  # the rows straddle the threshold
    (ax,) = draw(pd.DataFrame(rows)).axes
    labels = [t.get_text() for t in ax.get_yticklabels()]
    assert labels == [f"Hopper-v5 · main\n{a} − clean" for a in "zyx"]  # first row on top
    assert sorted(round(line.get_ydata()[0]) for line in _lines(ax, "iqm")) == [0, 1]
    assert len(_lines(ax, "iqm-interval")) == 1 and len(_lines(ax, "mean-interval")) == 2


def test_no_two_x_tick_labels_of_a_panel_overlap(draw):
    for metrics in (METRICS[:4], METRICS):  # a 2 x 2 and a 2 x 3 grid
        fig = draw(_study(metrics, iqm_shift=0.1))
        for ax in fig.axes:
            labels = _shown_x_labels(ax)
            assert len(labels) >= 2, ax.get_title()
            boxes = [t.get_window_extent() for t in labels]
            for one, other in itertools.combinations(boxes, 2):
                assert not one.overlaps(other), (ax.get_title(), [t.get_text() for t in labels])
            assert ax.xaxis.get_offset_text().get_text() == ""
    # env return is written in full, with thousands separators
    (env_return,) = [ax for ax in fig.axes if ax.get_title().startswith("env return")]
    assert any("," in t.get_text() for t in _shown_x_labels(env_return))


def test_too_many_x_ticks_are_thinned_until_they_do_not_overlap():
    fig, ax = plt.subplots(figsize=(1.2, 1.0))
    try:
        ax.set_xlim(-9000, 9000)
        forest._x_ticks(ax, 12)
        fig.canvas.draw()
        assert forest._x_labels_overlap(ax)  # 1.2 inches cannot hold "−9,000" ... "9,000"
        forest._untangle_x_ticks(fig, ax, 12)
        boxes = [t.get_window_extent() for t in _shown_x_labels(ax)]
        assert len(boxes) >= 2
        assert not any(a.overlaps(b) for a, b in itertools.combinations(boxes, 2))
    finally:
        plt.close(fig)


def test_row_labels_are_legible_and_on_the_first_panel_of_each_grid_row(draw):
    fig = draw(_study())
    assert len(fig.axes) == 5
    expected = [f"{e} · {g}\n{a} − {b}" for e, g, (a, b) in itertools.product(ENVS, GROUPS, PAIRS)]
    for ax in fig.axes:
        first = ax.get_subplotspec().colspan.start == 0
        shown = [t for t in ax.get_yticklabels() if t.get_visible() and t.get_text()]
        assert [t.get_text() for t in shown] == (expected[::-1] if first else [])
        assert all(t.get_fontsize() >= 8 for t in ax.get_yticklabels())
    # every text of the figure, at its saved size
    texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text()]
    assert texts and min(t.get_fontsize() for t in texts) >= 8


def test_the_panels_fit_the_report_page(draw):
    for metrics, shape in ((METRICS[:1], (1, 1)), (METRICS[:4], (2, 2)), (METRICS, (2, 3))):
        fig = draw(_study(metrics))
        grid = fig.axes[0].get_subplotspec().get_gridspec()
        assert (grid.nrows, grid.ncols) == shape
        assert _png_width(fig) <= 1000


def test_a_row_without_a_value_says_so(draw):
    nan = float("nan")
    rows = [
        _row("Hopper-v5", "main", "x", "clean", "spearman", "higher", 0.1, 0.0, 0.2),
        _row("Hopper-v5", "main", "y", "clean", "spearman", "higher", nan, nan, nan),
    ]
    (ax,) = draw(pd.DataFrame(rows)).axes
    assert len(_lines(ax, "mean")) == 1
    assert "no value" in [t.get_text() for t in ax.texts]


def test_tick_labels_are_plain_with_thousands_separators():
    formatter = forest.plain_formatter()
    assert formatter.format_ticks([-1000.0, 0.0, 1000.0, 2500.0]) == [
        "\N{MINUS SIGN}1,000",
        "0",
        "1,000",
        "2,500",
    ]
    assert formatter.format_ticks([-0.25, 5e-17, 0.25, 0.5]) == [
        "\N{MINUS SIGN}0.25",
        "0.00",
        "0.25",
        "0.50",
    ]
