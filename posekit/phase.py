"""The phase-aligned reference index: the reward follows the policy within a bounded window.

The reference setting scores step ``t`` against frame ``min(t, T - 1)`` (fixed index). With a
phase window ``w``, step ``t`` is scored against the best-matching frame ``i`` in
``[j, j + w]`` (clipped to the reference), where ``j`` is the frame matched at the previous
step (``0`` before the first): the index only moves forward, at most ``w`` frames per step, so
a policy that runs a little behind or ahead is scored on its pose, not on its timing. "Best"
is the smallest pose error of what the reward sees (so a corrupted stream is matched on its
own keypoints); ties keep the earlier frame.

``max_lag`` optionally ties the index to the clock as well: the window is intersected with
``[t - max_lag, t + max_lag]`` (a policy cannot stall on an early frame, nor race ahead of the
clock), and where the intersection is empty the nearest frame of ``[t - max_lag, ...]`` is
used. ``None`` (the default) is the plain forward-only window above.

:class:`PhaseTracker` does one step at a time (the training wrapper); :func:`phase_errors`
does a whole episode (alignment, ``posekit score``) with the same tracker, so both give the
same numbers bit for bit.

Example:
    >>> import numpy as np
    >>> ref = np.arange(5.0).reshape(5, 1, 1).repeat(2, axis=2)  # frame i sits at (i, i)
    >>> delayed = ref[[0, 0, 1, 2, 3]]  # the same motion one frame late
    >>> errors, index = phase_errors(delayed, ref, PhaseWindow(window=2))
    >>> index.tolist(), errors.tolist()
    ([0, 0, 1, 2, 3], [0.0, 0.0, 0.0, 0.0, 0.0])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posekit.errors import PosekitError
from posekit.reward import MASK_EPS, pose_error

__all__ = ["PhaseWindow", "PhaseTracker", "phase_errors"]


@dataclass(frozen=True)
class PhaseWindow:
    """How far the reference index may move per step, and how far from the clock.

    :param window: frames the index may advance per step (``w``; 0 keeps it where it is)
    :param max_lag: if given, the index stays within this many frames of the step count
    """

    window: int
    max_lag: int | None = None

    def __post_init__(self) -> None:
        if self.window < 0:
            raise PosekitError(f"phase window must be >= 0 frames, got {self.window}")
        if self.max_lag is not None and self.max_lag < 0:
            raise PosekitError(f"phase max_lag must be >= 0 frames, got {self.max_lag}")

    def bounds(self, j: int, t: int, last: int) -> tuple[int, int]:
        """Candidate frames ``lo..hi`` (inclusive) at step ``t`` after matching frame ``j``."""
        lo, hi = j, min(j + self.window, last)
        if self.max_lag is not None:
            lo = max(lo, min(t - self.max_lag, last))
            hi = max(lo, min(hi, t + self.max_lag))
        return lo, hi


class PhaseTracker:
    """The phase-aligned index of one episode, a step at a time.

    :param reference: reference keypoints ``(T, K, 2)``
    :param window: the :class:`PhaseWindow`
    :param weights: per-keypoint weights ``(K,)`` or ``None``
    """

    def __init__(
        self, reference: np.ndarray, window: PhaseWindow, weights: np.ndarray | None = None
    ) -> None:
        self.reference = np.asarray(reference, dtype=float)
        self.window = window
        self.weights = weights
        self.last = self.reference.shape[0] - 1
        self.reset()

    def reset(self) -> None:
        self.j, self.t = 0, 0

    def step(
        self, keypoints: np.ndarray, confidence: np.ndarray | None = None
    ) -> tuple[int, float]:
        """Match one step's keypoints ``(K, 2)``; return the frame matched and its error."""
        lo, hi = self.window.bounds(self.j, self.t, self.last)
        errors = pose_error(
            keypoints[None],
            self.reference[lo : hi + 1],
            self.weights,
            None if confidence is None else confidence[None],
            MASK_EPS,
        )
        best = int(np.argmin(errors))
        self.j, self.t = lo + best, self.t + 1
        return self.j, float(errors[best])


def phase_errors(
    keypoints: np.ndarray,
    reference: np.ndarray,
    window: PhaseWindow,
    weights: np.ndarray | None = None,
    confidence: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Phase-aligned pose errors of one episode's steps ``(N, K, 2)``.

    :param confidence: per-step visibility or confidence ``(N, K)``, or ``None``
    :return: the error ``(N,)`` and the reference frame each step was matched to ``(N,)``
    """
    tracker = PhaseTracker(reference, window, weights)
    n = len(keypoints)
    errors, index = np.empty(n), np.empty(n, dtype=np.int64)
    for t in range(n):
        index[t], errors[t] = tracker.step(
            keypoints[t], None if confidence is None else confidence[t]
        )
    return errors, index
