"""Clean evaluation of a trained policy (SPEC section 7).

Per episode: pose return (sum of clean pose rewards), env return, length, keypoint MSE
(mean over the episode's steps, keypoints and both coordinates of ``(p - p*_ref)^2``, step
``t`` against reference frame ``min(t, T-1)``) and its time-warped form ``keypoint_mse_dtw``
(:func:`posekit.timewarp.dtw_mse` of the episode's keypoint track against the same reference
frames, ``min(t, T-1)`` for its ``n`` steps: the mean over the DTW path's pairs ``(i, j)`` of
the mean over the ``2K`` coordinates of ``(p_i - p*_j)^2``; at most ``keypoint_mse`` up to
rounding, and 0 for a track equal to the reference). Across seeds a condition reports the
mean and std of each seed's mean over its episodes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import pandas as pd

from posekit.reference import Reference
from posekit.reward import DEFAULT_ALPHA, pose_error, pose_reward
from posekit.rollout import Rollout
from posekit.timewarp import dtw_mse

__all__ = ["episode_metrics", "summarize", "METRICS"]

METRICS = ("pose_return", "env_return", "length", "keypoint_mse", "keypoint_mse_dtw")


def episode_metrics(
    rollout: Rollout, reference: Reference, alpha: float = DEFAULT_ALPHA, weights: Any = None
) -> pd.DataFrame:
    """One row per episode: episode, eval_seed, pose_return, env_return, length, keypoint_mse,
    keypoint_mse_dtw."""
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
            }
        )
    return pd.DataFrame(rows)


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
