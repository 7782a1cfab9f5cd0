"""The pose error (sum, weighted, masked / weighted-mean forms) and the reward exp(-alpha E)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from posekit.reward import (
    DEFAULT_ALPHA,
    MASK_EPS,
    pose_error,
    pose_reward,
    squared_distances,
    step_error,
)

# Two keypoints; squared distances to the reference: (1^2 + 2^2) = 5 and (2^2 + 1^2) = 5.
P = np.array([[1.0, 2.0], [3.0, 0.0]])
REF = np.array([[0.0, 0.0], [1.0, 1.0]])


def test_sum_form_by_hand():
    assert float(pose_error(P, REF)) == 10.0
    assert float(pose_error(np.array([[1.0, 2.0], [0.0, 0.0]]), np.zeros((2, 2)))) == 5.0
    assert float(pose_error(REF, REF)) == 0.0


def test_weighted_sum_by_hand():
    assert float(pose_error(P, REF, weights=np.array([2.0, 0.5]))) == 2 * 5 + 0.5 * 5  # 12.5
    assert float(pose_error(P, REF, weights=np.array([0.0, 1.0]))) == 5.0


def test_masked_weighted_mean_by_hand():
    w = np.array([2.0, 0.5])
    # only keypoint 0 visible: (2 * 5) / (2 + eps)
    assert float(pose_error(P, REF, w, mask=np.array([1.0, 0.0]))) == pytest.approx(
        10.0 / (2.0 + MASK_EPS), rel=1e-15
    )
    # both visible: (10 + 2.5) / (2.5 + eps)
    assert float(pose_error(P, REF, w, mask=np.array([1.0, 1.0]))) == pytest.approx(
        12.5 / (2.5 + MASK_EPS), rel=1e-15
    )
    # confidences: (0.5 * 2 * 5 + 0.25 * 0.5 * 5) / (0.5 * 2 + 0.25 * 0.5 + eps)
    got = float(pose_error(P, REF, w, mask=np.array([0.5, 0.25])))
    assert got == pytest.approx((5.0 + 0.625) / (1.125 + MASK_EPS), rel=1e-15)


def test_masked_with_nothing_visible_is_zero_not_nan():
    assert float(pose_error(P, REF, mask=np.zeros(2))) == 0.0


def test_reward_by_hand():
    assert DEFAULT_ALPHA == 5.0
    assert float(pose_reward(0.0)) == 1.0
    assert float(pose_reward(0.3)) == pytest.approx(math.exp(-1.5), rel=1e-15)
    assert float(pose_reward(10.0, alpha=0.1)) == pytest.approx(math.exp(-1.0), rel=1e-15)
    assert float(pose_reward(pose_error(P, REF))) == pytest.approx(math.exp(-50.0), rel=1e-15)
    r = pose_reward(np.array([0.0, 1.0, 2.0]), alpha=2.0)
    np.testing.assert_allclose(r, np.exp([0.0, -2.0, -4.0]), rtol=1e-15)


def test_batched_shapes():
    rng = np.random.default_rng(0)
    kp, ref = rng.normal(size=(6, 5, 3, 2)), rng.normal(size=(6, 5, 3, 2))
    e = pose_error(kp, ref)
    assert e.shape == (6, 5)
    assert float(e[2, 4]) == float(pose_error(kp[2, 4], ref[2, 4]))
    assert pose_error(kp, ref, mask=np.ones((6, 5, 3))).shape == (6, 5)


def test_masked_all_visible_is_sum_over_weight_total():
    rng = np.random.default_rng(1)
    for k in (1, 2, 4, 7, 13):
        kp, ref, w = rng.normal(size=(20, k, 2)), rng.normal(size=(20, k, 2)), rng.random(k) + 0.1
        masked = pose_error(kp, ref, w, mask=np.ones((20, k)))
        np.testing.assert_allclose(masked, pose_error(kp, ref, w) / w.sum(), rtol=1e-7)


@pytest.mark.parametrize("k", [1, 2, 4, 7, 8, 13, 20])
def test_step_helpers_equal_pose_error_bit_for_bit(k):
    """The wrapper's per-step path must give exactly the batch formula's numbers."""
    rng = np.random.default_rng(k)
    for _ in range(200):
        scale = 10.0 ** rng.uniform(-4, 2)
        kp, ref = rng.normal(size=(k, 2)) * scale, rng.normal(size=(k, 2)) * scale
        w = rng.random(k) * 3
        visible = (rng.random(k) < 0.6).astype(float)
        conf = rng.random(k)
        sq = squared_distances(kp, ref)
        assert sq.shape == (k,)
        assert step_error(sq) == float(pose_error(kp, ref))
        assert step_error(sq, w) == float(pose_error(kp, ref, w))
        assert step_error(sq, None, visible) == float(pose_error(kp, ref, None, visible))
        assert step_error(sq, w, conf) == float(pose_error(kp, ref, w, conf))
        assert step_error(sq, w, np.zeros(k)) == 0.0
