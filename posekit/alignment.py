"""Reward alignment on matched states.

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

from posekit.corruption import Corruption, parse
from posekit.corruption.base import error_scale
from posekit.framerate import sample_and_hold, step_seconds
from posekit.keypoints import keypoint_spec
from posekit.phase import PhaseWindow, phase_errors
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
    phase: PhaseWindow | None = None,
    camera_hz: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Clean and corrupted pose rewards of every recorded state, each ``(N,)``.

    With ``phase`` both rewards are phase-aligned (each stream matched on its own keypoints);
    with ``camera_hz`` the corrupted one sees the camera's held frames (:mod:`posekit.framerate`),
    the clean one the true state at every step, as in the training wrapper.
    """
    spec = keypoint_spec(rollout.env_id)
    corruption.check(spec)
    w = check_weights(weights, spec.num_keypoints)
    targets = rollout.targets(reference)
    if phase is None:
        clean = pose_reward(pose_error(rollout.keypoints, targets, w), alpha)
    else:
        clean = np.empty(len(rollout.keypoints))
    corrupted = np.empty_like(clean)
    dt = step_seconds(rollout.env_id) if camera_hz is not None else 0.0
    unit = None if np.all(w == 1.0) else w  # as the wrapper passes them
    scale = error_scale(corruption, w, spec.num_keypoints)
    for i, steps in enumerate(rollout.episodes()):
        episode = corruption.start(spec, episode_rng(seed, i), rollout.initial[i])
        keypoints = rollout.keypoints[steps]
        seen = sample_and_hold(episode, keypoints, dt, camera_hz)
        if phase is None:
            error = pose_error(seen.keypoints, targets[steps], w, seen.confidence)
        else:
            clean[steps] = pose_reward(
                phase_errors(keypoints, reference.keypoints, phase, unit)[0], alpha
            )
            error = phase_errors(seen.keypoints, reference.keypoints, phase, unit, seen.confidence)[
                0
            ]
        if scale != 1.0:
            error = error * scale
        corrupted[steps] = pose_reward(error, alpha)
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
    phase: PhaseWindow | None = None,
    camera_hz: float | None = None,
) -> dict[str, float]:
    """:func:`alignment_metrics` of :func:`matched_rewards`."""
    return alignment_metrics(
        *matched_rewards(rollout, reference, corruption, seed, alpha, weights, phase, camera_hz)
    )


def dropout_sweep(
    rollout: Rollout,
    reference: Reference,
    rules: Sequence[str] = SWEEP_RULES,
    rates: Sequence[float] = SWEEP_RATES,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    alpha: float = DEFAULT_ALPHA,
    weights: Any = None,
    camera_rates: Sequence[float] = (),
) -> pd.DataFrame:
    """Alignment of dropout at every rule x rate x corruption seed on fixed rollouts, at the
    simulator's own rate and then at each of ``camera_rates`` (Hz; dropout per camera frame).

    :return: one row per (camera rate, rule, p, seed): env, rule, p, seed, spearman, pearson,
        kendall, mean_clean, mean_corrupted, n_steps, camera_hz (the simulator's rate
        ``1 / dt`` for its own rows) and simulator (whether the row is at the simulator's rate)
    """
    rows = []
    sim_hz = 1.0 / step_seconds(rollout.env_id)
    for camera in [None, *camera_rates]:
        for rule in rules:
            for p in rates:
                corruption = parse(f"dropout-{rule} p={float(p)!r}")
                for seed in seeds:
                    metrics = alignment(
                        rollout, reference, corruption, int(seed), alpha, weights, None, camera
                    )
                    rows.append(
                        {
                            "env": rollout.env_id,
                            "rule": rule,
                            "p": float(p),
                            "seed": int(seed),
                            **metrics,
                            "camera_hz": sim_hz if camera is None else float(camera),
                            "simulator": camera is None,
                        }
                    )
    return pd.DataFrame(rows)
