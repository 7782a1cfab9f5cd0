"""Clean evaluation of a trained policy (docs/method.md, "Evaluation and alignment").

Per episode: pose return (sum of clean pose rewards), env return, length, keypoint MSE
(mean over the episode's steps, keypoints and both coordinates of ``(p - p*_ref)^2``, step
``t`` against reference frame ``min(t, T-1)``) and its time-warped form ``keypoint_mse_dtw``
(:func:`posekit.timewarp.dtw_mse` of the episode's keypoint track against the same reference
frames, ``min(t, T-1)`` for its ``n`` steps: the mean over the DTW path's pairs ``(i, j)`` of
the mean over the ``2K`` coordinates of ``(p_i - p*_j)^2``; at most ``keypoint_mse`` up to
rounding, and 0 for a track equal to the reference), and ``keypoint_mse_horizon``, the same
mean over the reference's whole horizon ``H = max(T, n)``: the frames after an episode ended
still count, each scored with the pose the body ended in (the episode's last keypoints held
against frames ``n .. H-1``), so a policy that falls early cannot score better for it.
Across seeds a condition reports the mean and std of each seed's mean over its episodes.

What the body did, read from an evaluation's stored states (:func:`episode_outcomes`, computed
by the report, not by the evaluate stage): the root's forward ``distance`` in metres and
whether the episode ended because the body ``fell``. They tell a policy that walks from one
that stands still for the whole episode, which length and returns alone do not.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import pandas as pd

from posekit.reference import Reference
from posekit.reward import DEFAULT_ALPHA, pose_error, pose_reward
from posekit.rollout import Rollout
from posekit.timewarp import dtw_mse

__all__ = [
    "episode_metrics",
    "episode_outcomes",
    "horizon_mse",
    "summarize",
    "METRICS",
    "OUTCOMES",
]

METRICS = (
    "pose_return",
    "env_return",
    "length",
    "keypoint_mse",
    "keypoint_mse_dtw",
    "keypoint_mse_horizon",
)
#: the per-episode columns of :func:`episode_outcomes`
OUTCOMES = ("distance", "fell")


def episode_metrics(
    rollout: Rollout, reference: Reference, alpha: float = DEFAULT_ALPHA, weights: Any = None
) -> pd.DataFrame:
    """One row per episode: episode, eval_seed, pose_return, env_return, length, keypoint_mse,
    keypoint_mse_dtw, keypoint_mse_horizon."""
    targets = rollout.targets(reference)
    rewards = pose_reward(pose_error(rollout.keypoints, targets, weights), alpha)
    sq = (rollout.keypoints - targets) ** 2
    rows = []
    for i, steps in enumerate(rollout.episodes()):
        rows.append(
            {
                "episode": i,
                "eval_seed": rollout.seeds[i],
                "pose_return": float(rewards[steps].sum()),
                "env_return": float(rollout.env_reward[steps].sum()),
                "length": int(steps.stop - steps.start),
                "keypoint_mse": float(sq[steps].mean()),
                "keypoint_mse_dtw": dtw_mse(rollout.keypoints[steps], targets[steps]),
                "keypoint_mse_horizon": horizon_mse(rollout.keypoints[steps], reference.keypoints),
            }
        )
    return pd.DataFrame(rows)


def horizon_mse(track: np.ndarray, reference: np.ndarray) -> float:
    """Keypoint MSE of an episode's track ``(n, K, 2)`` over ``H = max(T, n)`` frames of the
    reference ``(T, K, 2)``: step ``t < n`` against frame ``min(t, T-1)``, and the last pose
    ``track[n-1]`` held against every frame ``n .. T-1`` the episode did not reach.

    Example:
        >>> ref = np.zeros((4, 1, 2))
        >>> track = np.array([[[0.0, 0.0]], [[1.0, 1.0]]])  # fell after 2 of 4 frames
        >>> horizon_mse(track, ref)  # (0 + 1 + 1 + 1) / 4: the last pose counts twice more
        0.75
    """
    n, horizon = len(track), max(len(reference), len(track))
    index = np.minimum(np.arange(horizon), len(reference) - 1)
    held = np.concatenate([track, np.repeat(track[-1:], horizon - n, axis=0)])
    return float(np.mean((held - reference[index]) ** 2))


def episode_outcomes(states: pd.DataFrame) -> pd.DataFrame:
    """Per episode of a stored rollout (:meth:`posekit.rollout.Rollout.state_table`), how far
    the body went and whether it fell.

    ``distance`` is the root's displacement along x (``qpos_0``: the root slide joint of
    Walker2d and Hopper, the free joint's x of Humanoid; forward is +x in all three) from the
    episode's first stored state to its last, in metres. The first stored state is the one
    after the first action, so the step from the reset state is left out (a few millimetres).
    ``fell`` is whether the env ended the episode (its health check failed), not the
    reference's end or the step limit.

    Example:
        >>> states = pd.DataFrame({
        ...     "episode": [0, 0, 0, 1, 1],
        ...     "qpos_0": [0.5, 1.0, 2.5, 0.25, -0.5],
        ...     "terminated": [False, False, False, False, True],
        ... })
        >>> episode_outcomes(states)
           episode  distance   fell
        0        0      2.00  False
        1        1     -0.75   True
    """
    by = states.groupby("episode", sort=True)
    x = by["qpos_0"]
    return pd.DataFrame(
        {
            "episode": list(by.groups),
            "distance": (x.last() - x.first()).to_numpy(dtype=float),
            "fell": by["terminated"].last().to_numpy(dtype=bool),
        }
    )


def summarize(
    per_seed: pd.DataFrame, by: list[str], metrics: Sequence[str] = METRICS
) -> pd.DataFrame:
    """Mean and std over seeds of each seed's mean over its episodes.

    :param per_seed: episode rows with a ``seed`` column and the ``by`` columns
    :return: one row per group with ``{metric}_mean``, ``{metric}_std`` and ``n_seeds``
    """
    seed_means = per_seed.groupby([*by, "seed"], sort=True)[list(metrics)].mean().reset_index()
    grouped = seed_means.groupby(by, sort=True)
    out = grouped[list(metrics)].agg(["mean", "std"])
    # agg with a list of functions makes (metric, statistic) columns
    out.columns = [f"{m}_{s}" for m, s in cast(pd.MultiIndex, out.columns)]
    out["n_seeds"] = grouped.size()
    return out.reset_index()
