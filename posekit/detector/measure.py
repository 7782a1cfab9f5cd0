"""The estimator's errors, from the error track of :func:`posekit.detector.detection.match`.

Definitions (all per keypoint, over the rendered frames of every episode; ``e = (dx, dz)`` the
estimate minus the truth in root-relative x-z metres):

- **used frames**: frames where the keypoint is visible (a pose was found and its confidence
  is at least the visibility threshold) and its left-right pair is not swapped. Bias, jitter,
  autocorrelation and ``mean_error`` are over used frames only, so a swap counts once, as a
  swap, not as a huge jitter; ``mean_error_all`` includes the swapped frames.
- **bias**: the mean of ``dx`` and of ``dz`` (metres), and each as a fraction of the keypoint's
  segment length; ``bias_x_world`` and ``bias_z_world`` the same for the error in world x-z
  before the estimated root is subtracted (for the root: the root's own bias, which the
  root-relative biases of all the others carry).
- **segment length**: the mean over the frames of the 3-D distance between the body's centre
  and its segment partner's (:func:`posekit.detector.detection.segment_partners`: its first child
  in the body set, else its parent), in metres, from the rendered states.
- **jitter**: the standard deviation (``ddof=1``) of ``dx`` and ``dz`` after removing the bias;
  **autocorrelation**: the lag-1 autocorrelation of the de-biased error,
  ``sum(e_t e_{t+1}) / sqrt(sum(e_t^2) sum(e_{t+1}^2))`` over the pairs of consecutive rendered
  frames of one episode that are both used (the AR(1) coefficient for a stationary zero-mean
  error; at the camera rate, so it depends on the rate).
- **missing rate**: the share of frames where the keypoint is not visible (no pose, or a
  confidence under the threshold); **bursts**: the lengths of runs of consecutive missing
  rendered frames within an episode (a run cut by the episode's end counts with the length
  seen); the row ``(pose)`` does the same for frames with no pose at all.
- **confidence**: the mean of the keypoint's confidence over frames with a pose, and its
  Spearman correlation with the error there (negative: more confident, smaller error).
- **swap rate**: the share of compared frames (see :func:`~posekit.detector.detection.match`)
  in which the keypoint's pair was swapped.
- **pitch**: the same errors per bin of the torso's pitch
  (:func:`~posekit.detector.detection.torso_pitch`), bins of ``pitch_bin_degrees`` by their left
  edge; only bins with frames appear.

The root keypoint's error is 0 by construction (estimates are relative to the estimated root),
so its bias and jitter are 0 and its autocorrelation is undefined (NaN).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import cast

import numpy as np
import pandas as pd
from scipy.stats import spearmanr

from posekit.detector.detection import Detections
from posekit.errors import PosekitError

__all__ = [
    "ErrorTables",
    "TRACK_COLUMNS",
    "measure_errors",
    "lag1_autocorrelation",
    "burst_lengths",
    "detection_summary",
]

#: the columns :func:`measure_errors` needs in a track
TRACK_COLUMNS = (
    "episode",
    "step",
    "keypoint",
    "dx",
    "dz",
    "dx_world",
    "dz_world",
    "error",
    "confidence",
    "pair",
    "found",
    "visible",
    "swapped",
    "compared",
    "pitch",
    "segment",
)


@dataclass(frozen=True, eq=False)
class ErrorTables:
    """What :func:`measure_errors` returns, one table each.

    :param keypoints: one row per keypoint (the module docstring defines every column)
    :param bursts: ``keypoint``, ``length``, ``count``: runs of missing frames
    :param swaps: ``pair``, ``compared``, ``swapped``, ``rate``: per left-right pair (frames
        compared, frames swapped), and a row ``(any)``: frames with a pair compared, frames
        with at least one pair swapped
    :param pitch: ``keypoint``, ``pitch_bin``, ``frames``, ``found_rate``, ``missing_rate``,
        ``used``, ``bias_x``, ``bias_z``, ``mean_error``
    :param confidence: ``keypoint``, ``confidence_bin``, ``frames``, ``mean_error``: over
        frames with a pose, bins of 0.2 by their left edge
    """

    keypoints: pd.DataFrame
    bursts: pd.DataFrame
    swaps: pd.DataFrame
    pitch: pd.DataFrame
    confidence: pd.DataFrame


def lag1_autocorrelation(values: np.ndarray, steps: np.ndarray, episodes: np.ndarray) -> float:
    """``sum(v_t v_{t+1}) / sqrt(sum(v_t^2) sum(v_{t+1}^2))`` over the pairs of consecutive
    ``steps`` of one episode, for zero-mean ``values`` (NaN marks a frame not used): in
    [-1, 1]; NaN with fewer than 2 pairs or no variance.

    Example:
        >>> v = np.array([1.0, 1.0, -1.0, -1.0, 1.0, np.nan, 1.0])
        >>> lag1_autocorrelation(v, np.arange(7), np.zeros(7))
        0.0
    """
    values = np.asarray(values, dtype=float)
    steps = np.asarray(steps)
    episodes = np.asarray(episodes)
    order = np.lexsort((steps, episodes))
    v, s, e = values[order], steps[order], episodes[order]
    ok = np.isfinite(v)
    pair = ok[:-1] & ok[1:] & (e[:-1] == e[1:]) & (s[1:] - s[:-1] == 1)
    now, then = v[:-1][pair], v[1:][pair]
    power = float(np.sqrt(np.sum(now**2) * np.sum(then**2)))
    if pair.sum() < 2 or power <= 0:
        return float("nan")
    return float(np.sum(now * then) / power)


def burst_lengths(missing: np.ndarray, steps: np.ndarray, episodes: np.ndarray) -> list[int]:
    """Lengths of the runs of consecutive missing ``steps`` within each episode.

    Example:
        >>> burst_lengths(np.array([1, 1, 0, 1, 1, 1, 0, 1], bool), np.arange(8), np.zeros(8))
        [2, 3, 1]
        >>> burst_lengths(np.array([1, 1], bool), np.array([0, 0]), np.array([0, 1]))
        [1, 1]
    """
    missing = np.asarray(missing, dtype=bool)
    order = np.lexsort((np.asarray(steps), np.asarray(episodes)))
    m, s, e = missing[order], np.asarray(steps)[order], np.asarray(episodes)[order]
    lengths: list[int] = []
    run = 0
    for i in range(len(m)):
        continues = i > 0 and e[i] == e[i - 1] and s[i] - s[i - 1] == 1
        if not continues and run:
            lengths.append(run)
            run = 0
        if m[i]:
            run += 1
        elif run:
            lengths.append(run)
            run = 0
    if run:
        lengths.append(run)
    return lengths


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.ptp(a[ok]) == 0 or np.ptp(b[ok]) == 0:
        return float("nan")
    return float(spearmanr(a[ok], b[ok]).statistic)


def _mean(values: np.ndarray) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


def _std(values: np.ndarray) -> float:
    return float(np.std(values, ddof=1)) if len(values) > 1 else float("nan")


def _keypoint_row(group: pd.DataFrame) -> dict[str, float]:
    used = group["visible"].to_numpy(bool) & ~group["swapped"].to_numpy(bool)
    dx, dz = group["dx"].to_numpy(float), group["dz"].to_numpy(float)
    error = group["error"].to_numpy(float)
    found = group["found"].to_numpy(bool)
    segment = float(group["segment"].mean())
    bias_x, bias_z = _mean(dx[used]), _mean(dz[used])
    steps, episodes = group["step"].to_numpy(), group["episode"].to_numpy()
    centred_x = np.where(used, dx - bias_x, np.nan)
    centred_z = np.where(used, dz - bias_z, np.nan)
    compared = group["compared"].to_numpy(bool)
    swapped = group["swapped"].to_numpy(bool)
    jitter_x, jitter_z = _std(dx[used] - bias_x), _std(dz[used] - bias_z)
    mean_error = _mean(error[used])
    return {
        "segment_length": segment,
        "frames": len(group),
        "found_rate": float(found.mean()),
        "missing_rate": float(1.0 - group["visible"].mean()),
        "used": int(used.sum()),
        "bias_x": bias_x,
        "bias_z": bias_z,
        "bias_x_frac": bias_x / segment,
        "bias_z_frac": bias_z / segment,
        "bias_x_world": _mean(group["dx_world"].to_numpy(float)[used]),
        "bias_z_world": _mean(group["dz_world"].to_numpy(float)[used]),
        "jitter_x": jitter_x,
        "jitter_z": jitter_z,
        "jitter_x_frac": jitter_x / segment,
        "jitter_z_frac": jitter_z / segment,
        "autocorr_x": lag1_autocorrelation(centred_x, steps, episodes),
        "autocorr_z": lag1_autocorrelation(centred_z, steps, episodes),
        "mean_error": mean_error,
        "mean_error_frac": mean_error / segment,
        "mean_error_all": _mean(error[group["visible"].to_numpy(bool)]),
        "confidence_mean": _mean(group["confidence"].to_numpy(float)[found]),
        "confidence_error_spearman": _spearman(
            group["confidence"].to_numpy(float)[found], error[found]
        ),
        "compared": int(compared.sum()),
        "swaps": int(swapped.sum()),
        "swap_rate": float(swapped.sum() / compared.sum()) if compared.any() else float("nan"),
    }


def measure_errors(
    track: pd.DataFrame,
    *,
    visibility_threshold: float | None = None,
    pitch_bin_degrees: float = 15.0,
) -> ErrorTables:
    """Bias, jitter, autocorrelation, missing bursts, confidence, swaps and their dependence on
    the torso's pitch, from an error track (:func:`~posekit.detector.detection.match`).

    :param visibility_threshold: recompute ``visible`` as found and confidence at least this;
        ``None`` keeps the track's
    :param pitch_bin_degrees: width of the pitch bins
    :raises PosekitError: if the track lacks a column of :data:`TRACK_COLUMNS`, or is empty
    """
    missing = [c for c in TRACK_COLUMNS if c not in track.columns]
    if missing:
        raise PosekitError(f"an error track needs the columns {', '.join(missing)}")
    if track.empty:
        raise PosekitError("the error track has no rows")
    if not pitch_bin_degrees > 0:
        raise PosekitError(f"pitch_bin_degrees must be > 0, got {pitch_bin_degrees}")
    track = track.copy()
    if visibility_threshold is not None:
        if not 0.0 <= visibility_threshold <= 1.0:
            raise PosekitError(
                f"visibility_threshold must be in [0, 1], got {visibility_threshold}"
            )
        conf = track["confidence"].to_numpy(float)
        with np.errstate(invalid="ignore"):
            track["visible"] = track["found"].to_numpy(bool) & (conf >= visibility_threshold)
    names = list(dict.fromkeys(track["keypoint"]))

    rows = []
    for name in names:
        group = track[track["keypoint"] == name]
        rows.append({"keypoint": name, **_keypoint_row(group)})
    keypoints = pd.DataFrame(rows)

    bursts = []
    first = track[track["keypoint"] == names[0]]
    subjects = [("(pose)", first, ~first["found"].to_numpy(bool))]
    subjects += [
        (name, g, ~g["visible"].to_numpy(bool))
        for name in names
        for g in [track[track["keypoint"] == name]]
    ]
    for name, group, gone in subjects:
        lengths = burst_lengths(gone, group["step"].to_numpy(), group["episode"].to_numpy())
        for length, count in sorted(Counter(lengths).items()):
            bursts.append({"keypoint": name, "length": length, "count": count})
    burst_table = pd.DataFrame(bursts, columns=["keypoint", "length", "count"])

    swaps = []
    paired = track[track["pair"].astype(str) != ""]
    # both members of a pair carry its flags: count each pair on its first (right) member
    members = paired.drop_duplicates(["episode", "step", "pair"])
    for label, group in members.groupby("pair", sort=False):
        c, w = group["compared"].to_numpy(bool), group["swapped"].to_numpy(bool)
        swaps.append(
            {
                "pair": label,
                "compared": int(c.sum()),
                "swapped": int(w.sum()),
                "rate": float(w.sum() / c.sum()) if c.any() else float("nan"),
            }
        )
    per_frame = members.groupby(["episode", "step"]).agg(
        compared=("compared", "any"), swapped=("swapped", "any")
    )
    n_compared, n_swapped = int(per_frame["compared"].sum()), int(per_frame["swapped"].sum())
    swaps.append(
        {
            "pair": "(any)",
            "compared": n_compared,
            "swapped": n_swapped,
            "rate": n_swapped / n_compared if n_compared else float("nan"),
        }
    )
    swap_table = pd.DataFrame(swaps, columns=["pair", "compared", "swapped", "rate"])

    track["pitch_bin"] = np.floor(track["pitch"] / pitch_bin_degrees) * pitch_bin_degrees
    pitch_rows = []
    for (name, edge), group in track.groupby(["keypoint", "pitch_bin"], sort=False):
        used = group["visible"].to_numpy(bool) & ~group["swapped"].to_numpy(bool)
        pitch_rows.append(
            {
                "keypoint": name,
                "pitch_bin": float(cast(float, edge)),
                "frames": len(group),
                "found_rate": float(group["found"].mean()),
                "missing_rate": float(1.0 - group["visible"].mean()),
                "used": int(used.sum()),
                "bias_x": _mean(group["dx"].to_numpy(float)[used]),
                "bias_z": _mean(group["dz"].to_numpy(float)[used]),
                "mean_error": _mean(group["error"].to_numpy(float)[used]),
            }
        )
    order = {name: i for i, name in enumerate(names)}
    pitch = pd.DataFrame(pitch_rows)
    pitch = pitch.assign(_k=pitch["keypoint"].map(order))
    pitch = pitch.sort_values(["_k", "pitch_bin"]).drop(columns="_k").reset_index(drop=True)

    found = track[track["found"].to_numpy(bool)].copy()
    found["confidence_bin"] = np.clip(np.floor(found["confidence"] / 0.2) * 0.2, 0.0, 0.8).round(1)
    confidence = (
        found.groupby(["keypoint", "confidence_bin"], sort=False)
        .agg(frames=("error", "size"), mean_error=("error", "mean"))
        .reset_index()
    )
    confidence = confidence.assign(_k=confidence["keypoint"].map(order))
    confidence = (
        confidence.sort_values(["_k", "confidence_bin"]).drop(columns="_k").reset_index(drop=True)
    )
    return ErrorTables(
        keypoints=keypoints,
        bursts=burst_table,
        swaps=swap_table,
        pitch=pitch,
        confidence=confidence,
    )


def detection_summary(detections: Detections, track: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row: ``env_id``, ``mode``, ``episodes``, ``frames``, ``found``, ``detection_rate``,
    ``render_seconds`` and ``detect_seconds`` (per frame, mean), ``seconds_per_frame`` (their
    sum), and with a ``track`` also ``mean_error`` (over every used keypoint but the root),
    ``swaps`` (pair-frames swapped) and ``frames_with_swap``."""
    frames = detections.frames
    row: dict[str, object] = {
        "env_id": detections.env_id,
        "mode": detections.mode,
        "episodes": int(frames["episode"].nunique()),
        "frames": len(frames),
        "found": int(frames["found"].sum()),
        "detection_rate": detections.detection_rate,
        "render_seconds": float(frames["render_seconds"].mean()),
        "detect_seconds": float(frames["detect_seconds"].mean()),
        "seconds_per_frame": float((frames["render_seconds"] + frames["detect_seconds"]).mean()),
    }
    if track is not None:
        root = track["keypoint"].iloc[0]
        used = track["visible"].to_numpy(bool) & ~track["swapped"].to_numpy(bool)
        used &= (track["keypoint"] != root).to_numpy()
        per_frame = track.groupby(["episode", "step"])["swapped"].any()
        paired = track[track["pair"].astype(str) != ""]
        row["mean_error"] = _mean(track["error"].to_numpy(float)[used])
        row["swaps"] = int(paired.drop_duplicates(["episode", "step", "pair"])["swapped"].sum())
        row["frames_with_swap"] = int(per_frame.sum())
    return pd.DataFrame([row])
