"""Shared fixtures: short references on the real envs, and a hand-built rollout."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from posekit.policy import ActionReplay
from posekit.reference import Reference, collect_reference
from posekit.rollout import Rollout

#: env id -> keypoint count (SPEC section 2)
NUM_KEYPOINTS = {"Walker2d-v5": 7, "Hopper-v5": 4, "Humanoid-v5": 13}


def small_actions(env_id: str, length: int, seed: int = 123, scale: float = 0.1) -> np.ndarray:
    """Fixed random actions small enough that none of the three envs falls within 20 steps."""
    dim = gym.make(env_id).action_space.shape[0]
    return np.random.default_rng(seed).uniform(-scale, scale, (length, dim))


@pytest.fixture(scope="session")
def short_reference():
    """``short_reference(env_id, length=20, seed=0)``: a cached reference of fixed small actions."""
    cache: dict[tuple[str, int, int], Reference] = {}

    def make(env_id: str, length: int = 20, seed: int = 0) -> Reference:
        key = (env_id, length, seed)
        if key not in cache:
            policy = ActionReplay(small_actions(env_id, length))
            cache[key] = collect_reference(gym.make(env_id), policy, seed=seed, length=length)
        return cache[key]

    return make


@pytest.fixture
def hand_built() -> tuple[Rollout, Reference]:
    """Hopper-shaped (K=4) rollout of two episodes (3 and 2 steps) and a 2-frame reference.

    Per step, against frame ``min(step, 1)``: squared-distance sums 0, 0, 1 | 4, 1.
    """
    k = 4
    frames = np.zeros((2, k, 2))
    frames[1, 1] = (1.0, 0.0)
    kp = np.zeros((5, k, 2))
    kp[1, 1] = (1.0, 0.0)  # ep 0 step 1 == frame 1
    kp[2, 1] = (1.0, 1.0)  # ep 0 step 2 vs frame 1 (clamped): (0, 1) -> 1
    kp[3, 2] = (0.0, 2.0)  # ep 1 step 0 vs frame 0: (0, 2) -> 4
    kp[4, 1] = (1.0, 0.0)  # ep 1 step 1 vs frame 1: keypoint 3 off by (1, 0) -> 1
    kp[4, 3] = (1.0, 0.0)
    reference = Reference(
        env_id="Hopper-v5",
        seed=0,
        keypoints=frames,
        actions=np.zeros((2, 3)),
        qpos=np.zeros((2, 6)),
        qvel=np.zeros((2, 6)),
        env_reward=np.zeros(2),
    )
    rollout = Rollout(
        env_id="Hopper-v5",
        keypoints=kp,
        initial=np.zeros((2, k, 2)),
        episode=np.array([0, 0, 0, 1, 1]),
        step=np.array([0, 1, 2, 0, 1]),
        env_reward=np.array([1.0, 2.0, 3.0, 0.5, -1.0]),
        seeds=(100, 101),
    )
    return rollout, reference
