"""Reward alignment on matched states (SPEC section 8).

On the states of a clean deterministic rollout, compute the clean pose reward and the
corrupted pose reward of the same state, and how well the corrupted one ranks states like the
clean one: Spearman (primary), Pearson, Kendall's tau, and the two means.

The corruption draws for episode ``i`` come from the same ``(seed, i)`` generator as the
training wrapper's, so the corrupted stream here equals the one a wrapper produces online.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from posekit.corruption import Corruption, Dropout
from posekit.keypoints import keypoint_spec
from posekit.reference import Reference
from posekit.reward import DEFAULT_ALPHA, pose_error, pose_reward
from posekit.rollout import Rollout
from posekit.wrappers import check_weights, episode_rng

__all__ = ["matched_rewards", "alignment_metrics", "alignment", "dropout_sweep", "SWEEP_RATES"]

SWEEP_RULES = ("zero", "masked", "hold")
SWEEP_RATES = (0.1, 0.2, 0.3, 0.5, 0.7)


def matched_rewards(
    rollout: Rollout,
    reference: Reference,
    corruption: Corruption,
    seed: int,
    alpha: float = DEFAULT_ALPHA,
    weights: Any = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Clean and corrupted pose rewards of every recorded state, each ``(N,)``."""
    spec = keypoint_spec(rollout.env_id)
    corruption.check(spec)
    w = check_weights(weights, spec.num_keypoints)
    targets = rollout.targets(reference)
    clean = pose_reward(pose_error(rollout.keypoints, targets, w), alpha)
    corrupted = np.empty_like(clean)
    for i, steps in enumerate(rollout.episodes()):
        episode = corruption.start(spec, episode_rng(seed, i), rollout.initial[i])
        seen = episode.corrupt(rollout.keypoints[steps])
        corrupted[steps] = pose_reward(
            pose_error(seen.keypoints, targets[steps], w, seen.confidence), alpha
        )
    return clean, corrupted


def alignment_metrics(clean: np.ndarray, corrupted: np.ndarray) -> dict[str, float]:
    """Rank and linear agreement of two reward streams over pooled steps.

    A constant stream has no ranking: its correlations are NaN (reported, never dropped).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        constant = np.ptp(clean) == 0 or np.ptp(corrupted) == 0
        nan = float("nan")
        return {
            "spearman": nan if constant else float(stats.spearmanr(clean, corrupted).statistic),
            "pearson": nan if constant else float(stats.pearsonr(clean, corrupted).statistic),
            "kendall": nan if constant else float(stats.kendalltau(clean, corrupted).statistic),
            "mean_clean": float(np.mean(clean)),
            "mean_corrupted": float(np.mean(corrupted)),
            "n_steps": int(len(clean)),
        }


def alignment(
    rollout: Rollout,
    reference: Reference,
    corruption: Corruption,
    seed: int,
    alpha: float = DEFAULT_ALPHA,
    weights: Any = None,
) -> dict[str, float]:
    """:func:`alignment_metrics` of :func:`matched_rewards`."""
    return alignment_metrics(*matched_rewards(rollout, reference, corruption, seed, alpha, weights))


def dropout_sweep(
    rollout: Rollout,
    reference: Reference,
    rules: Sequence[str] = SWEEP_RULES,
    rates: Sequence[float] = SWEEP_RATES,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    alpha: float = DEFAULT_ALPHA,
    weights: Any = None,
) -> pd.DataFrame:
    """Alignment of dropout at every rule x rate x corruption seed on fixed rollouts.

    :return: one row per (rule, p, seed): env, rule, p, seed, spearman, pearson, kendall,
        mean_clean, mean_corrupted, n_steps
    """
    rows = []
    for rule in rules:
        for p in rates:
            corruption = Dropout(float(p), rule)
            for seed in seeds:
                metrics = alignment(rollout, reference, corruption, int(seed), alpha, weights)
                rows.append(
                    {
                        "env": rollout.env_id,
                        "rule": rule,
                        "p": float(p),
                        "seed": int(seed),
                        **metrics,
                    }
                )
    return pd.DataFrame(rows)
