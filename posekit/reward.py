"""The pose error and the pose reward (and its masked form).

Sum form:            ``E = sum_k w_k ||p~_k - p*_k||^2``
Weighted-mean form:  ``E = sum_k c_k w_k ||p~_k - p*_k||^2 / (sum_k c_k w_k + eps)``
                     where ``c_k`` is a visibility mask (masked dropout) or a confidence.
Reward:              ``r = exp(-alpha * E)``

Example:
    >>> import numpy as np
    >>> p = np.array([[0.0, 0.0], [1.0, 0.0]])
    >>> ref = np.array([[0.0, 0.0], [0.0, 0.0]])
    >>> float(pose_error(p, ref))
    1.0
    >>> round(float(pose_error(p, ref, mask=np.array([1.0, 1.0]))), 6)
    0.5
    >>> round(float(pose_reward(pose_error(p, ref), alpha=5.0)), 6)
    0.006738
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "pose_error",
    "pose_reward",
    "squared_distances",
    "step_error",
    "DEFAULT_ALPHA",
    "MASK_EPS",
]

DEFAULT_ALPHA = 5.0
MASK_EPS = 1e-8


def pose_error(
    keypoints: np.ndarray,
    reference: np.ndarray,
    weights: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    eps: float = MASK_EPS,
) -> np.ndarray:
    """Pose error of keypoints ``(..., K, 2)`` against reference keypoints of the same shape.

    :param weights: per-keypoint weights ``w_k``, shape ``(K,)``; ones by default
    :param mask: visibility or confidence ``c_k`` in [0, 1], shape ``(..., K)``; when given,
        the error is the weighted mean over keypoints instead of the weighted sum
    :param eps: keeps the weighted mean finite when every keypoint is masked out
    :return: the error, shape ``(...)``
    """
    sq = np.sum((keypoints - reference) ** 2, axis=-1)
    w = np.ones(sq.shape[-1]) if weights is None else np.asarray(weights, dtype=float)
    if mask is None:
        return np.sum(w * sq, axis=-1)
    cw = np.asarray(mask, dtype=float) * w
    return np.sum(cw * sq, axis=-1) / (np.sum(cw, axis=-1) + eps)


def pose_reward(error: np.ndarray | float, alpha: float = DEFAULT_ALPHA) -> np.ndarray:
    """``exp(-alpha * error)``, in (0, 1]."""
    return np.exp(-alpha * np.asarray(error, dtype=float))


# One step at a time (the wrapper's hot path). These give exactly the numbers of
# ``pose_error`` for a single ``(K, 2)`` step, with fewer and cheaper numpy calls: numpy sums a
# length-2 axis as ``a0 + a1`` (its pairwise sum starts from -0.0, and -0.0 + a0 == a0), the
# keypoint sums are the same ``np.add.reduce`` calls ``np.sum`` makes, and unit weights are
# skipped (``1.0 * x == x``). tests/test_reward.py checks the equality bit for bit.


def squared_distances(keypoints: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``||p~_k - p*_k||^2`` per keypoint of x-z keypoints ``(..., K, 2)``, shape ``(..., K)``."""
    d = keypoints - reference
    d *= d
    return d[..., 0] + d[..., 1]


def step_error(
    sq: np.ndarray,
    weights: np.ndarray | None = None,
    mask: np.ndarray | None = None,
    eps: float = MASK_EPS,
) -> float:
    """The pose error of one step from its :func:`squared_distances` ``(K,)``.

    :param weights: ``(K,)`` float weights, or ``None`` for unit weights
    :param mask: ``(K,)`` float visibility or confidence, or ``None`` for the sum form
    :return: ``float(pose_error(...))`` of the same step, exactly
    """
    if mask is None:
        return float(_sum(sq if weights is None else weights * sq))
    cw = mask if weights is None else mask * weights
    return float(_sum(cw * sq)) / (float(_sum(cw)) + eps)


_sum = np.add.reduce
