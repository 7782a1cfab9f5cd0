"""The trajectory figures: keypoints' x and z against step in the first evaluation episode,
the expert's reference beside one trained cell per condition (``report.trajectories``).

A figure is not a section of its own: it follows the section its ``after`` names, whether or
not the study has that section (:meth:`Sections.following`), under a heading of its own. It is
named as configured (``fig_walker_feet``, ``fig_humanoid_arm`` by default) and drawn when
its env has cells of each of its conditions; a condition without a complete cell is named in
the caption.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import pandas as pd

from posekit.pipeline.stages import evaluate as evaluate_stage
from posekit.pipeline.stages import reference as reference_stage
from posekit.report.blocks import BuiltReport, heading, paragraph
from posekit.report.data import StudyData
from posekit.report.formatting import words
from posekit.report.plotting import legend_below, plain, pyplot
from posekit.report.sections.base import Colours
from posekit.report.sections.derive import Trajectory

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "add_trajectory",
    "trajectory_figure",
    "trajectory_heading",
    "trajectory_caption",
    "trajectory_not_drawn",
]

#: (legend label, the cell's first-episode ``keypoint``/``step``/``x``/``z`` rows, colour)
Series = tuple[str, pd.DataFrame, str]


def pick_cell(data: StudyData, env: str, condition: str, groups: list[str]) -> pd.Series | None:
    """The complete cell of ``env`` and ``condition`` in the first of ``groups`` that has
    one, lowest seed first; None if no group has one."""
    cells = data.cells
    for group in groups:
        found = cells[
            (cells["env"] == env)
            & (cells["condition"] == condition)
            & (cells["group"] == group)
            & (cells["status"] == "ok")
        ]
        if len(found):
            return found.sort_values("seed", kind="stable").iloc[0]
    return None


def reference_track(
    data: StudyData, env: str, keypoints: list[str]
) -> tuple[pd.DataFrame | None, str]:
    """The reference's ``keypoint``, ``frame``, ``x``, ``z`` rows of ``keypoints`` (None
    without a reference), and the name of the root body the keypoints are relative to."""
    key = data.inputs[f"reference/{env}"]
    if not data.store.exists("reference", key):
        return None, "root"
    frames = reference_stage.KEYPOINTS.read(data.store, key)
    root = str(frames["keypoint"].iloc[0])  # keypoints are root-relative, root first
    chosen = frames[frames["keypoint"].isin(keypoints)]
    return chosen.sort_values(["keypoint", "frame"], kind="stable"), root


def episode_track(data: StudyData, label: str, keypoints: list[str]) -> pd.DataFrame:
    """``keypoint``, ``step``, ``x``, ``z`` rows of ``keypoints`` in the first evaluation
    episode of cell ``label``."""
    kp = evaluate_stage.KEYPOINTS.read(data.store, data.inputs[f"evaluate/{label}"])
    chosen = kp[(kp["episode"] == 0) & kp["keypoint"].isin(keypoints)]
    return chosen.sort_values(["keypoint", "step"], kind="stable")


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
    fig, axes = pyplot().subplots(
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
            plain(ax)
        top.set_title(f"keypoint '{keypoint}'")
        bottom.set_xlabel("step")
    fig.suptitle(title)
    handles, labels = axes[0][0].get_legend_handles_labels()
    legend_below(fig, handles, labels, ncol=1)
    fig.tight_layout()
    return fig


def trajectory_heading(t: Trajectory) -> str:
    return f"{t.env} {t.title}"


def trajectory_caption(t: Trajectory, absent: list[str]) -> str:
    """The caption; ``absent`` are the conditions without a complete cell to draw."""
    missing = f" Not drawn (no complete cell): {', '.join(absent)}." if absent else ""
    bodies = words([k.replace("_", " ") for k in t.keypoints])
    noun = "keypoint" if len(t.keypoints) == 1 else "keypoints (a column each)"
    return (
        f"{t.env} {bodies} {noun}: x (top) and z (bottom) relative to the {t.root} against step "
        f"in the first evaluation episode, {t.shows}.{missing}"
    )


def trajectory_not_drawn(t: Trajectory) -> str:
    return (
        f"The {t.env} {t.title} figure is not drawn: the study has no complete {t.env} cells "
        f"with {' or '.join(t.conditions)}."
    )


def add_trajectory(data: StudyData, built: BuiltReport, t: Trajectory, colours: Colours) -> None:
    """Figure ``t`` under its heading; a sentence instead where no condition of it has a
    complete cell."""
    built.add(heading(trajectory_heading(t), 3))
    picks = [(c, pick_cell(data, t.env, c, list(t.groups))) for c in t.conditions]
    found = [(c, p) for c, p in picks if p is not None]
    if not found:
        built.add(paragraph(trajectory_not_drawn(t)))
        return
    reference, root = reference_track(data, t.env, list(t.keypoints))
    series = [
        (
            f"trained with {c} ({p['group']}, seed {p['seed']})",
            episode_track(data, p["label"], list(t.keypoints)),
            colours[c],
        )
        for c, p in found
    ]
    figure = trajectory_figure(
        reference, root, series, t.keypoints, f"{t.env}, first evaluation episode"
    )
    absent = [c for c, p in picks if p is None]
    built.add_figure(t.name, figure, trajectory_caption(t, absent), t.reference)
