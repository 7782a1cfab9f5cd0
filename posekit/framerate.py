"""Sample and hold at a camera rate: which camera frame each simulator step belongs to.

A simulator step lasts ``dt`` seconds (8 ms in Walker2d-v5 and Hopper-v5, 15 ms in
Humanoid-v5); a camera at ``hz`` frames per second captures frame ``f`` at the first step
``t`` with ``floor(t * dt * hz) == f`` and its keypoints are held until the next frame. Step 0
(the first step after a reset) always captures. At or above the simulator's own rate every
step captures.

Example:
    >>> camera_frames(9, dt=0.01, hz=25.0).tolist()  # a frame every 4 steps
    [0, 0, 0, 0, 1, 1, 1, 1, 2]
    >>> captures(camera_frames(9, dt=0.01, hz=25.0)).tolist()
    [0, 4, 8]
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np

from posekit.corruption import CorruptionEpisode, Observed

__all__ = ["camera_frame", "camera_frames", "captures", "sample_and_hold", "step_seconds"]

# t * dt * hz lands a rounding error below an integer where it should be one (0.008 * 125)
_SLACK = 1e-9


def camera_frame(t: int, dt: float, hz: float | None) -> int:
    """The camera frame of step ``t`` (``t`` itself when ``hz`` is ``None``)."""
    return t if hz is None else math.floor(t * (dt * hz) + _SLACK)


def camera_frames(n: int, dt: float, hz: float | None) -> np.ndarray:
    """:func:`camera_frame` of steps ``0..n-1``, ``(n,)``."""
    return np.array([camera_frame(t, dt, hz) for t in range(n)], dtype=np.int64)


def _new_frame(frames: np.ndarray) -> np.ndarray:
    """Whether each step starts a camera frame, ``(n,)`` bool."""
    return np.r_[True, frames[1:] != frames[:-1]]


def captures(frames: np.ndarray) -> np.ndarray:
    """The steps at which a new camera frame is captured (the first step of each frame)."""
    return np.flatnonzero(_new_frame(frames))


def sample_and_hold(
    episode: CorruptionEpisode, keypoints: np.ndarray, dt: float, hz: float | None
) -> Observed:
    """What a camera at ``hz`` gives the reward for one episode's steps ``(N, K, 2)``: the
    corruption applied to the captured frames in order, each held until the next capture."""
    if hz is None:
        return episode.corrupt(keypoints)
    new = _new_frame(camera_frames(len(keypoints), dt, hz))
    which = np.cumsum(new) - 1  # the capture each step holds
    seen = episode.corrupt(keypoints[np.flatnonzero(new)])
    confidence = None if seen.confidence is None else seen.confidence[which]
    return Observed(seen.keypoints[which], confidence)


@cache
def step_seconds(env_id: str) -> float:
    """The duration of one simulator step of ``env_id`` (``env.unwrapped.dt``)."""
    import gymnasium as gym

    env = gym.make(env_id)
    try:
        return float(env.unwrapped.dt)  # type: ignore[attr-defined]
    finally:
        env.close()
