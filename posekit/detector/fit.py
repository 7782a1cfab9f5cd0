"""Fit posekit's corruption families to a measured error track, and read a track for replay.

:func:`fit_detector` turns the measurement (:func:`posekit.detector.detection.match`'s track and
:func:`posekit.detector.measure.measure_errors`'s tables) into a
:class:`~posekit.corruption.measured.DetectorFit`, the parameters of ``detector-fitted``, in
camera frames:

- **offset**: each keypoint's bias ``(bias_x, bias_z)`` over its used frames (0 where it has
  none), one offset per keypoint (the ``offset`` family);
- **AR(1) jitter**: ``sigma`` is the root mean square of the per-keypoint, per-axis jitter over
  every keypoint (the root's, 0 by construction, included), so the expected total squared
  jitter over the body matches the measured one; ``rho`` is the lag-1 autocorrelations'
  mean weighted by each one's jitter variance (the pooled error's lag-1 autocorrelation),
  clipped to [0, 0.999];
- **missing keypoints**: ``missing_p`` the mean missing rate over the keypoints, the burst
  length the mean over every keypoint's measured runs of missing frames (``burst-{rule}``);
- **swaps**: ``swap_rate`` the share of frames with a compared pair in which a pair was
  swapped, ``swap_run`` the mean run of consecutive frames with a swap (``swap``).

:func:`fitted_table` writes the fit as the detect artifact's ``fitted`` table (one row per
keypoint, the fit's scalars repeated on every row, and the composition's text forms), and
:func:`fit_from_table` reads it back. :func:`replay_track` makes the arrays ``detector-replay``
resamples from the ``track`` table.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from posekit.corruption.measured import DetectorFit, ReplayTrack
from posekit.detector.measure import ErrorTables, burst_lengths
from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec

__all__ = ["FITTED_COLUMNS", "fit_detector", "fitted_table", "fit_from_table", "replay_track"]

#: the ``fitted`` table's columns
FITTED_COLUMNS = (
    "env",
    "keypoint",
    "offset_x",
    "offset_z",
    "sigma",
    "rho",
    "missing_p",
    "missing_length",
    "swap_rate",
    "swap_run",
    "frame_seconds",
    "every",
    "fps",
    "text",
    "text_camera",
)


def _finite(values: pd.Series | np.ndarray) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    return array[np.isfinite(array)]


def fit_detector(
    track: pd.DataFrame, tables: ErrorTables, env_id: str, frame_seconds: float
) -> DetectorFit:
    """The parameters of ``detector-fitted`` from a measured track and its tables (module
    docstring), in camera frames of ``frame_seconds`` simulated seconds."""
    names = keypoint_spec(env_id).names
    rows = tables.keypoints.set_index("keypoint")
    absent = [n for n in names if n not in rows.index]
    if absent:
        raise PosekitError(f"the measured keypoints lack {', '.join(absent)} of {env_id}")
    rows = rows.loc[list(names)]
    offsets = np.nan_to_num(rows[["bias_x", "bias_z"]].to_numpy(dtype=float), nan=0.0)

    jitter = rows[["jitter_x", "jitter_z"]].to_numpy(dtype=float)
    variances = jitter**2
    finite = _finite(variances.ravel())
    sigma = float(math.sqrt(finite.mean())) if len(finite) else 0.0
    autocorr = rows[["autocorr_x", "autocorr_z"]].to_numpy(dtype=float)
    usable = np.isfinite(autocorr) & np.isfinite(variances) & (variances > 0)
    weight = float(variances[usable].sum())
    rho = float((variances[usable] * autocorr[usable]).sum() / weight) if weight > 0 else 0.0
    rho = min(max(rho, 0.0), 0.999)

    missing = _finite(rows["missing_rate"])
    missing_p = float(missing.mean()) if len(missing) else 0.0
    bursts = tables.bursts[tables.bursts["keypoint"].isin(names)]
    count = float(bursts["count"].sum())
    missing_length = float((bursts["length"] * bursts["count"]).sum() / count) if count else 1.0

    per_frame = track.groupby(["episode", "step"], sort=True).agg(
        swapped=("swapped", "any"), compared=("compared", "any")
    )
    compared = int(per_frame["compared"].sum())
    swapped = per_frame["swapped"].to_numpy(bool)
    swap_rate = float(swapped.sum() / compared) if compared else 0.0
    index = per_frame.index
    runs = burst_lengths(
        swapped,
        index.get_level_values("step").to_numpy(),
        index.get_level_values("episode").to_numpy(),
    )
    swap_run = float(np.mean(runs)) if runs else 1.0
    return DetectorFit(
        env_id=env_id,
        offsets=offsets,
        sigma=sigma,
        rho=rho,
        missing_p=missing_p,
        missing_length=max(missing_length, 1.0),
        swap_rate=swap_rate,
        swap_run=max(swap_run, 1.0),
        frame_seconds=float(frame_seconds),
    )


def fitted_table(fit: DetectorFit, every: int) -> pd.DataFrame:
    """The ``fitted`` table: one row per keypoint (``offset_x``, ``offset_z``), the fit's
    scalars on every row, ``every`` (simulator steps per camera frame), ``fps``, and the
    composition's text under the masked rule called at every simulator step (``text``) and
    once per camera frame (``text_camera``)."""
    names = keypoint_spec(fit.env_id).names
    return pd.DataFrame(
        {
            "env": fit.env_id,
            "keypoint": list(names),
            "offset_x": fit.offsets[:, 0],
            "offset_z": fit.offsets[:, 1],
            "sigma": fit.sigma,
            "rho": fit.rho,
            "missing_p": fit.missing_p,
            "missing_length": fit.missing_length,
            "swap_rate": fit.swap_rate,
            "swap_run": fit.swap_run,
            "frame_seconds": fit.frame_seconds,
            "every": int(every),
            "fps": 1.0 / fit.frame_seconds,
            "text": fit.text("masked", every),
            "text_camera": fit.text("masked", 1),
        },
        columns=list(FITTED_COLUMNS),
    )


def fit_from_table(table: pd.DataFrame) -> DetectorFit:
    """The :class:`DetectorFit` a ``fitted`` table holds (:func:`fitted_table`)."""
    missing = [c for c in FITTED_COLUMNS if c not in table.columns]
    if missing or table.empty:
        raise PosekitError(f"not a fitted table: it lacks {', '.join(missing) or 'rows'}")
    first = table.iloc[0]
    env_id = str(first["env"])
    names = keypoint_spec(env_id).names
    rows = table.set_index("keypoint")
    if sorted(rows.index) != sorted(names):
        raise PosekitError(f"the fitted table's keypoints are not {env_id}'s")
    return DetectorFit(
        env_id=env_id,
        offsets=rows.loc[list(names), ["offset_x", "offset_z"]].to_numpy(dtype=float),
        sigma=float(first["sigma"]),
        rho=float(first["rho"]),
        missing_p=float(first["missing_p"]),
        missing_length=float(first["missing_length"]),
        swap_rate=float(first["swap_rate"]),
        swap_run=float(first["swap_run"]),
        frame_seconds=float(first["frame_seconds"]),
    )


def replay_track(track: pd.DataFrame, env_id: str, frame_seconds: float) -> ReplayTrack:
    """The arrays ``detector-replay`` resamples, from a measured track (``match``'s table).

    In a frame where a keypoint's left-right pair is swapped, the estimate labelled as it is
    of its partner: its source is the partner and its error the estimate minus the partner's
    truth, so a replayed swap exchanges the policy's own limbs and adds what the estimator
    added to them. Elsewhere the source is the keypoint itself and the error ``(dx, dz)``.
    Missing keypoints (not ``visible``) get error 0: the rule replaces them.
    """
    names = list(keypoint_spec(env_id).names)
    k = len(names)
    order = {name: i for i, name in enumerate(names)}
    if set(track["keypoint"]) != set(names):
        raise PosekitError(f"the track's keypoints are not {env_id}'s")
    t = track.assign(_k=track["keypoint"].map(order)).sort_values(
        ["episode", "step", "_k"], kind="stable"
    )
    if len(t) % k or (t.groupby(["episode", "step"]).size() != k).any():
        raise PosekitError(f"the track must have one row per frame and each of {k} keypoints")
    f = len(t) // k
    truth = t[["x", "z"]].to_numpy(dtype=float).reshape(f, k, 2)
    estimate = t[["x_hat", "z_hat"]].to_numpy(dtype=float).reshape(f, k, 2)
    visible = t["visible"].to_numpy(dtype=bool).reshape(f, k)
    swapped = t["swapped"].to_numpy(dtype=bool).reshape(f, k)
    partner = np.arange(k)
    for label in {str(p) for p in t["pair"] if str(p)}:
        right, _, left = label.partition(" / ")
        partner[order[right]], partner[order[left]] = order[left], order[right]
    source = np.where(swapped, partner[None, :], np.arange(k)[None, :])
    errors = estimate - truth[np.arange(f)[:, None], source]
    errors = np.where(visible[..., None] & np.isfinite(errors), errors, 0.0)
    episode = t["episode"].to_numpy(dtype=np.int64)[::k]
    return ReplayTrack(env_id, errors, source.astype(np.int64), visible, episode, frame_seconds)
