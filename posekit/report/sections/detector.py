"""The real pose estimator's section (MediaPipe Pose on rendered bodies).

For every env with a ``detect`` artifact: how often a pose was found and at what cost, the
measured errors per keypoint (bias, jitter and its autocorrelation, missing rate, swap rate,
confidence), the real estimator's reward alignment beside that of the corruption models
fitted to it, figures of the error distributions and of the errors over one episode, and the
domain gap, stated. The numbers come from the detect artifacts' tables
(:mod:`posekit.detector`); nothing is recomputed here. Tables: ``detector_summary``,
``detector_keypoints``, ``detector_alignment``, ``detector_pitch``, ``detector_fitted``;
figures: ``fig_detector_errors``, ``fig_detector_timeline``. A report has the section when the
study has a detect artifact.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from posekit.report.blocks import BuiltReport, heading, paragraph
from posekit.report.data import StudyData
from posekit.report.plotting import pyplot
from posekit.report.sections.base import Colours, Section
from posekit.report.sections.derive import Sections

__all__ = [
    "keypoint_table",
    "summary_table",
    "alignment_table",
    "pitch_table",
    "error_figure",
    "timeline_figure",
    "SECTION",
]

HEADING = "A real pose estimator: MediaPipe Pose on the rendered bodies"
DOMAIN_GAP = (
    "MediaPipe Pose (BlazePose, the landmark model bundled with mediapipe 0.10.21) ran on "
    "offscreen renders of each env's expert in its clean evaluation episodes, from a side "
    "camera that tracks the root; its landmarks were mapped to the env's keypoints, "
    "back-projected onto the body's plane and compared with the simulator's truth "
    "(docs/detector.md). The rendered capsule body is not a person: the estimator was "
    "trained on photographs of people, so these errors measure this domain gap as much as "
    "the estimator, and say nothing directly about its errors on human video."
)


def _f(value: Any, digits: int = 3) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    return "—" if not math.isfinite(v) else f"{v:.{digits}f}"


def _pct(value: Any) -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "—"
    return "—" if not math.isfinite(v) else f"{100 * v:.0f}%"


def _stacked(detectors: dict[str, dict[str, pd.DataFrame]], name: str) -> pd.DataFrame:
    """Every env's detect table ``name`` with an ``env`` column, one under the other (empty
    when no env has it)."""
    parts = [t[name].assign(env=env) for env, t in detectors.items() if name in t]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def summary_table(
    detectors: dict[str, dict[str, pd.DataFrame]],
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One row per env: frames, poses found, detection rate, seconds per frame, mean error
    (metres, over visible unswapped keypoints but the root), swaps."""
    table = _stacked(detectors, "summary")
    if table.empty:
        return table, table
    shown = pd.DataFrame(
        {
            "env": table["env"],
            "mode": table.get("mode", ""),
            "frames": table["frames"].astype(int).astype(str),
            "pose found": [
                f"{int(f)} ({_pct(r)})" for f, r in zip(table["found"], table["detection_rate"])
            ],
            "s per frame (render + detect)": [
                f"{_f(t, 3)} ({_f(r, 3)} + {_f(d, 3)})"
                for t, r, d in zip(
                    table["seconds_per_frame"], table["render_seconds"], table["detect_seconds"]
                )
            ],
            "mean error (m)": [_f(v) for v in table.get("mean_error", [math.nan] * len(table))],
            "frames with a swap": [
                str(int(v)) if pd.notna(v) else "—"
                for v in table.get("frames_with_swap", [math.nan] * len(table))
            ],
        }
    )
    return table, shown


def keypoint_table(
    detectors: dict[str, dict[str, pd.DataFrame]],
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One row per env and keypoint: bias, jitter, lag-1 autocorrelation, missing and swap
    rates, mean confidence (the columns of :func:`posekit.detector.measure.measure_errors`)."""
    table = _stacked(detectors, "keypoints")
    if table.empty:
        return table, table
    shown = pd.DataFrame(
        {
            "env": table["env"],
            "keypoint": table["keypoint"],
            "bias x, z (m)": [f"{_f(x)}, {_f(z)}" for x, z in zip(table.bias_x, table.bias_z)],
            "bias / segment": [
                f"{_f(x, 2)}, {_f(z, 2)}" for x, z in zip(table.bias_x_frac, table.bias_z_frac)
            ],
            "jitter x, z (m)": [
                f"{_f(x)}, {_f(z)}" for x, z in zip(table.jitter_x, table.jitter_z)
            ],
            "lag-1 autocorr. x, z": [
                f"{_f(x, 2)}, {_f(z, 2)}" for x, z in zip(table.autocorr_x, table.autocorr_z)
            ],
            "missing": [_pct(v) for v in table.missing_rate],
            "swapped": [_pct(v) for v in table.swap_rate],
            "confidence (ρ with error)": [
                f"{_f(c, 2)} ({_f(r, 2)})"
                for c, r in zip(table.confidence_mean, table.confidence_error_spearman)
            ],
        }
    )
    return table, shown


def alignment_table(
    detectors: dict[str, dict[str, pd.DataFrame]],
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The real estimator's reward alignment beside the fitted models', per env."""
    table = _stacked(detectors, "alignment")
    if table.empty:
        return table, table
    keys = [c for c in ("env", "source", "condition", "rule") if c in table.columns]
    metrics = [c for c in ("spearman", "pearson", "kendall") if c in table.columns]
    by = [c for c in keys]
    grouped = table.groupby(by, sort=False)
    rows = []
    for key, part in grouped:
        key = key if isinstance(key, tuple) else (key,)
        row = dict(zip(by, key))
        for m in metrics:
            values = part[m].to_numpy(float)
            row[m] = (
                _f(values.mean())
                if len(values) == 1
                else f"{_f(np.nanmean(values))} ± {_f(np.nanstd(values, ddof=1))} (n={len(values)})"
            )
        for n in ("n_steps", "frames", "n"):
            if n in part.columns:
                row["frames"] = str(int(part[n].iloc[0]))
                break
        rows.append(row)
    return table, pd.DataFrame(rows)


def pitch_table(
    detectors: dict[str, dict[str, pd.DataFrame]],
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """How the errors depend on the torso's pitch: per env and pitch bin, the frames, the
    share with a pose, the mean missing rate over keypoints and the mean error over the
    keypoints' used frames (weighted by their counts)."""
    rows = []
    for env, tables in detectors.items():
        pitch = tables.get("pitch")
        if pitch is None or pitch.empty:
            continue
        for bin_, part in pitch.groupby("pitch_bin", sort=True):
            used = part["used"].to_numpy(float)
            errors = part["mean_error"].to_numpy(float)
            ok = np.isfinite(errors) & (used > 0)
            rows.append(
                {
                    "env": env,
                    "pitch_bin": float(str(bin_)),
                    "frames": int(part["frames"].max()),
                    "found_rate": float(part["found_rate"].mean()),
                    "missing_rate": float(part["missing_rate"].mean()),
                    "mean_error": float(np.average(errors[ok], weights=used[ok]))
                    if ok.any()
                    else math.nan,
                }
            )
    table = pd.DataFrame(rows)
    if table.empty:
        return table, table
    shown = pd.DataFrame(
        {
            "env": table["env"],
            "torso pitch (°, bin from)": [f"{b:g}" for b in table["pitch_bin"]],
            "frames": table["frames"].astype(str),
            "pose found": [_pct(v) for v in table["found_rate"]],
            "keypoints missing": [_pct(v) for v in table["missing_rate"]],
            "mean error (m)": [_f(v) for v in table["mean_error"]],
        }
    )
    return table, shown


def error_figure(detectors: dict[str, dict[str, pd.DataFrame]]) -> Any:
    """Per env: the distribution of each keypoint's error over the frames it was visible and
    unswapped (box plots, metres), with the swapped frames' errors as crosses."""
    envs = [env for env, t in detectors.items() if "track" in t]
    fig, axes = pyplot().subplots(len(envs), 1, figsize=(9, 2.8 * len(envs)), squeeze=False)
    for ax, env in zip(axes[:, 0], envs):
        track = detectors[env]["track"]
        names = list(dict.fromkeys(track["keypoint"]))
        used = track[track["visible"].astype(bool) & ~track["swapped"].astype(bool)]
        data = [used.loc[used["keypoint"] == k, "error"].to_numpy(float) for k in names]
        ax.boxplot([d if len(d) else [np.nan] for d in data], showfliers=False)
        swapped = track[track["swapped"].astype(bool)]
        for i, k in enumerate(names):
            e = swapped.loc[swapped["keypoint"] == k, "error"].to_numpy(float)
            if len(e):
                ax.plot(np.full(len(e), i + 1), e, "x", color="C3", ms=3, alpha=0.5)
        ax.set_xticks(range(1, len(names) + 1))
        ax.set_xticklabels(names, rotation=30, fontsize=7)
        ax.set_ylabel("error (m)")
        ax.set_title(env, fontsize=9)
    fig.tight_layout()
    return fig


def timeline_figure(detectors: dict[str, dict[str, pd.DataFrame]]) -> Any:
    """Per env, its first rendered episode: each keypoint's error against step (x top, z
    bottom), missing frames left blank and swapped frames marked."""
    envs = [env for env, t in detectors.items() if "track" in t]
    fig, axes = pyplot().subplots(2, len(envs), figsize=(4.6 * len(envs), 5.2), squeeze=False)
    for j, env in enumerate(envs):
        track = detectors[env]["track"]
        first = track[track["episode"] == track["episode"].min()]
        for k, (name, rows) in enumerate(first.groupby("keypoint", sort=False)):
            visible = rows["visible"].astype(bool).to_numpy()
            for i, column in enumerate(("dx", "dz")):
                y = np.where(visible, rows[column].to_numpy(float), np.nan)
                axes[i][j].plot(rows["step"], y, lw=0.8, color=f"C{k % 10}", label=name)
                s = rows["swapped"].astype(bool).to_numpy()
                if s.any():
                    axes[i][j].plot(rows["step"][s], y[s], "x", color=f"C{k % 10}", ms=3)
        axes[0][j].set_title(f"{env}, episode {int(first['episode'].min())}", fontsize=9)
        axes[0][j].set_ylabel("x error (m)")
        axes[1][j].set_ylabel("z error (m)")
        axes[1][j].set_xlabel("rendered camera frame")
        axes[0][j].legend(fontsize=5, ncol=3)
    fig.tight_layout()
    return fig


def build(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    """The real estimator's section: summary, per-keypoint errors, alignment, figures."""
    detectors = data.detectors
    built.add(heading(HEADING), paragraph(DOMAIN_GAP))
    for name, make, caption in (
        (
            "detector_summary",
            summary_table,
            "the estimator on each env's rendered expert frames: frames rendered, frames in which"
            " it found a pose, seconds per frame, the mean keypoint error over visible, unswapped"
            " keypoints (the root's is 0 by construction) and frames with a left-right swap.",
        ),
        (
            "detector_keypoints",
            keypoint_table,
            "the estimator's errors per keypoint (estimate minus truth, root-relative x-z, "
            "metres): bias (mean offset, and as a fraction of the segment length), jitter (std "
            "after the bias, ddof = 1) and its lag-1 autocorrelation at the camera rate, over "
            "visible and unswapped frames; missing (no pose, or visibility under the threshold); "
            "swapped (share of compared frames); mean visibility and its Spearman correlation "
            "with the error (docs/detector.md defines each).",
        ),
        (
            "detector_alignment",
            alignment_table,
            "reward alignment on the rendered frames of the expert's clean evaluation episodes: "
            "Spearman (Pearson, Kendall) between the clean pose reward and the pose reward from "
            "the real estimator's keypoints, and from the corruption models fitted to it "
            "(detector-fitted, detector-replay; mean ± std over corruption seeds).",
        ),
        (
            "detector_pitch",
            pitch_table,
            "the estimator's errors by the torso's pitch (bins of 15°, by their left edge; only "
            "bins with frames): frames, the share with a pose, the mean share of keypoints "
            "missing, and the mean error over visible, unswapped keypoints.",
        ),
    ):
        table, shown = make(detectors)
        built.tables[name] = table
        if len(shown):
            built.add_table(shown, caption, None)
    fitted = [t["fitted"].assign(env=env) for env, t in detectors.items() if "fitted" in t]
    if fitted:
        table = pd.concat(fitted, ignore_index=True)
        built.tables["detector_fitted"] = table
        first = table.drop_duplicates("env")
        built.add_table(
            pd.DataFrame(
                {"env": first["env"], "detector-fitted (per simulator step)": first["text"]}
            ),
            "the corruption model fitted to each env's measured errors: per-keypoint offsets "
            "(the measured biases, table detector_fitted), AR(1) jitter, left-right swaps and "
            "burst dropout, in the condition grammar (docs/detector.md).",
            None,
        )
    if any("track" in t for t in detectors.values()):
        built.add_figure(
            "fig_detector_errors",
            error_figure(detectors),
            "the real estimator's keypoint errors, one panel per env: a box per keypoint over "
            "its visible, unswapped frames (quartiles, whiskers at 1.5 IQR, outliers not "
            "drawn); crosses are the errors in swapped frames.",
            None,
        )
        built.add_figure(
            "fig_detector_timeline",
            timeline_figure(detectors),
            "the real estimator's error over time in each env's first rendered episode: x "
            "(top) and z (bottom) error per keypoint against the rendered camera frame (the "
            "track's `step`: every `every`-th simulator step); gaps are frames where the "
            "keypoint was missing, crosses swapped frames.",
            None,
        )


def present(data: StudyData, s: Sections) -> bool:
    """Whether the report has this section."""
    return bool(data.detectors)


SECTION = Section("detector", present=present, build=build)
