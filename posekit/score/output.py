"""The figure of a score and the files ``posekit score`` writes; matplotlib is imported when
the figure is drawn."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from posekit.score.scoring import ScoreResult

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def score_figure(result: ScoreResult) -> Figure:
    """The error per frame over time (top) and each keypoint's mean squared distance, its
    missing rate written above its bar (bottom)."""
    from matplotlib.figure import Figure

    from posekit.report.colours import RULE_COLOURS
    from posekit.report.plotting import scale_exponent, scaled_label

    fig = Figure(figsize=(7.5, 7.0), layout="constrained")
    top, bottom = fig.subplots(2, 1)
    colour = RULE_COLOURS.get(result.options.rule, "#1f77b4")
    frame = result.per_frame
    e = scale_exponent(frame["error"])
    frames = frame["frame"].to_numpy()
    shown = frame["error"].to_numpy() / 10.0**e
    top.plot(frames, shown, color=colour, lw=1.2)  # NaN (not scored) breaks the line
    unscored = result.unscored
    if unscored.any():
        # a scored frame with no scored neighbour has no segment to draw: mark it
        before = np.concatenate([[True], unscored[:-1]])
        after = np.concatenate([unscored[1:], [True]])
        alone = ~unscored & before & after
        top.plot(frames[alone], shown[alone], ls="none", marker="o", ms=3, color=colour)
        starts = np.flatnonzero(unscored & ~np.concatenate([[False], unscored[:-1]]))
        ends = np.flatnonzero(unscored & ~np.concatenate([unscored[1:], [False]]))
        for i, (a, b) in enumerate(zip(starts, ends, strict=True)):
            top.axvspan(
                frames[a] - 0.5,
                frames[b] + 0.5,
                color="0.85",
                lw=0,
                zorder=0,
                label="; ".join(result.unscored_notes()) if i == 0 else None,
            )
        top.legend(loc="upper right", fontsize=7, framealpha=0.9)
    top.set_xlabel("track frame")
    top.set_ylabel(scaled_label("pose error", "units²", e))
    top.ticklabel_format(axis="both", style="plain", useOffset=False)
    weighting = ", confidence-weighted" if result.options.confidence_weighting else ""
    top.set_title(
        f"{Path(result.track).name} vs {Path(result.reference).name}: rule "
        f"{result.options.rule}{weighting}, {result.options.indexing}",
        fontsize="medium",
    )
    table = result.per_keypoint
    m = scale_exponent(table["mse"])
    bars = bottom.bar(table["keypoint"], np.nan_to_num(table["mse"] / 10.0**m), color=colour)
    bottom.bar_label(
        bars, labels=[f"{100 * r:.0f}% missing" for r in table["missing_rate"]], fontsize=7
    )
    bottom.set_title("per keypoint, over the frames it enters the error", fontsize="medium")
    bottom.set_ylabel(scaled_label("mean squared distance", "units²", m))
    bottom.ticklabel_format(axis="y", style="plain", useOffset=False)
    bottom.tick_params(axis="x", labelrotation=45, labelsize=8)
    return fig


def write_score(result: ScoreResult, out: str | Path) -> list[Path]:
    """Write ``per_frame`` and ``per_keypoint`` as CSV and Parquet, and ``score.png``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, table in (("per_frame", result.per_frame), ("per_keypoint", result.per_keypoint)):
        for suffix in ("csv", "parquet"):
            path = out / f"{name}.{suffix}"
            if suffix == "csv":
                table.to_csv(path, index=False)
            else:
                table.to_parquet(path, index=False)
            written.append(path)
    figure = score_figure(result)
    figure.savefig(out / "score.png", dpi=120)
    written.append(out / "score.png")
    return written
