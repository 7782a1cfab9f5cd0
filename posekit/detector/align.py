"""Reward alignment of the real pose estimator, and of the models fitted to it.

On the rendered frames of the expert's clean evaluation states (the detect stage's frames), the
clean pose reward (each frame's true keypoints against the reference frame of its state) is
compared with the pose reward of the same frame computed from:

- ``detector``: the estimator's keypoints (``x_hat``, ``z_hat`` of the track, swaps and all),
  missing keypoints (no pose, or a confidence under the threshold) under each rule: ``masked``
  (left out of the error), ``zero`` (the root's position) and ``hold`` (the last value seen in
  the episode, from the reset state's keypoints);
- ``detector-fitted``: the fitted composition applied to the true keypoints of the same frames,
  called once per frame, per rule and corruption seed;
- ``detector-replay``: the measured track resampled in blocks onto the same true keypoints,
  per block, rule and corruption seed.

Each row is :func:`posekit.alignment.alignment_metrics` over the frames of every episode
pooled: Spearman, Pearson, Kendall, the two mean rewards and the frame count (``n_steps``). The
synthetic rows use :func:`posekit.alignment.alignment` on a :class:`~posekit.rollout.Rollout`
of the frames, so episode ``i`` of corruption seed ``s`` draws from ``(s, i)`` as everywhere.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from posekit.alignment import alignment, alignment_metrics
from posekit.corruption import Observed
from posekit.corruption.detector import fitted_condition, replay_condition
from posekit.corruption.dropout import RULES, apply_missing
from posekit.corruption.measured import DetectorFit, ReplayTrack, bind
from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec
from posekit.reference import Reference
from posekit.reward import DEFAULT_ALPHA, pose_error, pose_reward
from posekit.rollout import Rollout
from posekit.wrappers import check_weights

__all__ = ["ALIGNMENT_COLUMNS", "frame_rollout", "detector_alignment"]

#: the ``alignment`` table's columns
ALIGNMENT_COLUMNS = (
    "source",
    "condition",
    "rule",
    "block",
    "seed",
    "resolved",
    "spearman",
    "pearson",
    "kendall",
    "mean_clean",
    "mean_corrupted",
    "n_steps",
)


def _frames(track: pd.DataFrame, env_id: str) -> pd.DataFrame:
    names = list(keypoint_spec(env_id).names)
    order = {name: i for i, name in enumerate(names)}
    return track.assign(_k=track["keypoint"].map(order)).sort_values(
        ["episode", "step", "_k"], kind="stable"
    )


def frame_rollout(track: pd.DataFrame, env_id: str, initial: np.ndarray) -> Rollout:
    """The rendered frames of a track as a :class:`Rollout`: one row per frame, its true
    keypoints, its episode and, as ``step``, its state's index (the reference frame it is
    scored against).

    :param initial: ``(E, K, 2)`` the reset keypoints of the track's episodes ``0..E-1``
    """
    k = keypoint_spec(env_id).num_keypoints
    t = _frames(track, env_id)
    f = len(t) // k
    episode = t["episode"].to_numpy(dtype=np.int64)[::k]
    episodes = int(episode.max()) + 1
    if sorted(set(episode.tolist())) != list(range(episodes)) or len(initial) < episodes:
        raise PosekitError("the track's episodes must be 0..E-1 with a reset state each")
    return Rollout(
        env_id=env_id,
        keypoints=t[["x", "z"]].to_numpy(dtype=float).reshape(f, k, 2),
        initial=np.asarray(initial, dtype=float)[:episodes],
        episode=episode,
        step=t["frame"].to_numpy(dtype=np.int64)[::k],
        env_reward=np.zeros(f),
        seeds=tuple(range(episodes)),
    )


def _detector_rewards(
    track: pd.DataFrame,
    frames: Rollout,
    reference: Reference,
    rule: str,
    alpha: float,
    weights: Any,
) -> np.ndarray:
    """The pose reward of each frame from the estimator's own keypoints under ``rule``."""
    k = keypoint_spec(frames.env_id).num_keypoints
    t = _frames(track, frames.env_id)
    f = len(t) // k
    estimate = np.nan_to_num(t[["x_hat", "z_hat"]].to_numpy(dtype=float).reshape(f, k, 2))
    missing = ~t["visible"].to_numpy(dtype=bool).reshape(f, k)
    w = check_weights(weights, k)
    targets = frames.targets(reference)
    rewards = np.empty(f)
    for i, steps in enumerate(frames.episodes()):
        seen, _ = apply_missing(
            Observed(estimate[steps], None), missing[steps], rule, frames.initial[i]
        )
        error = pose_error(seen.keypoints, targets[steps], w, seen.confidence)
        rewards[steps] = pose_reward(error, alpha)
    return rewards


def detector_alignment(
    track: pd.DataFrame,
    reference: Reference,
    initial: np.ndarray,
    fit: DetectorFit,
    replay: ReplayTrack,
    *,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    blocks: Sequence[int] = (10,),
    rules: Sequence[str] = RULES,
    alpha: float = DEFAULT_ALPHA,
    weights: Any = None,
) -> pd.DataFrame:
    """The ``alignment`` table (module docstring): one row per source, rule (and block and
    seed for the synthetic ones), columns :data:`ALIGNMENT_COLUMNS`."""
    env_id = reference.env_id
    spec = keypoint_spec(env_id)
    frames = frame_rollout(track, env_id, initial)
    w = check_weights(weights, spec.num_keypoints)
    clean = pose_reward(pose_error(frames.keypoints, frames.targets(reference), w), alpha)
    nan = float("nan")
    rows: list[dict[str, Any]] = []
    for rule in rules:
        corrupted = _detector_rewards(track, frames, reference, rule, alpha, weights)
        rows.append(
            {
                "source": "detector",
                "condition": f"detector ({rule})",
                "rule": rule,
                "block": nan,
                "seed": nan,
                "resolved": "the estimator's keypoints",
                **alignment_metrics(clean, corrupted),
            }
        )
    synthetic: list[tuple[str, Any, float]] = [
        ("detector-fitted", fitted_condition(rule), nan) for rule in rules
    ]
    synthetic += [
        ("detector-replay", replay_condition(int(b), rule), float(b))
        for b in blocks
        for rule in rules
    ]
    for source, condition, block in synthetic:
        bound = bind(condition, spec, fit, replay, fit.frame_seconds)  # one call per frame
        for seed in seeds:
            metrics = alignment(frames, reference, bound.corruption, int(seed), alpha, weights)
            rows.append(
                {
                    "source": source,
                    "condition": condition.text(),
                    "rule": condition.rule,
                    "block": float(bound.replay_blocks[0]) if bound.replay_blocks else block,
                    "seed": float(seed),
                    "resolved": bound.text,
                    **metrics,
                }
            )
    return pd.DataFrame(rows, columns=list(ALIGNMENT_COLUMNS))
