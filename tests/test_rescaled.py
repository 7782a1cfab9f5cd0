"""dropout-rescaled: the masked mean times the sum of the weights, against the formula."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from posekit.alignment import dropout_sweep, matched_rewards
from posekit.corruption import parse
from posekit.corruption.rescaled import RescaledDropout
from posekit.errors import PosekitError
from posekit.policy import ActionReplay
from posekit.reward import pose_error
from posekit.rollout import rollout as collect_rollout
from posekit.wrappers import PoseRewardWrapper
from tests.conftest import NUM_KEYPOINTS


def test_hand_computed_error():
    # keypoint distances^2 d = (1, 4, 9, 16), weights (1, 2, 1, 0.5), keypoint 1 missing:
    # masked mean = (1*1 + 1*9 + 0.5*16) / (1 + 1 + 0.5) = 18 / 2.5 = 7.2
    # rescaled = 7.2 * (1 + 2 + 1 + 0.5) = 32.4; the clean sum is 1 + 8 + 9 + 8 = 26
    p = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [4.0, 0.0]])
    ref = np.zeros((4, 2))
    w = np.array([1.0, 2.0, 1.0, 0.5])
    visible = np.array([1.0, 0.0, 1.0, 1.0])
    masked = float(pose_error(p, ref, w, visible))
    assert masked == pytest.approx(7.2, rel=1e-8)
    from posekit.corruption.base import error_scale

    assert error_scale(RescaledDropout(0.3), w, 4) == 4.5
    assert masked * 4.5 == pytest.approx(32.4, rel=1e-8)
    # with every keypoint visible, the rescaled error is the clean sum
    full = float(pose_error(p, ref, w, np.ones(4))) * 4.5
    assert full == pytest.approx(float(pose_error(p, ref, w)), rel=1e-7)


def test_text_round_trip_and_validation():
    assert parse("dropout-rescaled p=0.3") == RescaledDropout(0.3)
    assert RescaledDropout(0.3).text() == "dropout-rescaled p=0.3"
    with pytest.raises(PosekitError, match="dropout-rescaled p must be in"):
        RescaledDropout(1.5)


def test_unbiased_for_the_clean_sum_under_random_dropout():
    # mean of the rescaled error over many draws approaches the clean sum (ratio estimator)
    rng = np.random.default_rng(0)
    p = rng.normal(size=(6, 2))
    ref = np.zeros((6, 2))
    episode = RescaledDropout(0.3).start(None, np.random.default_rng(1), p)  # type: ignore[arg-type]
    seen = episode.corrupt(np.repeat(p[None], 20_000, axis=0))
    assert seen.confidence is not None
    keep = seen.confidence.sum(axis=1) > 0
    rescaled = pose_error(seen.keypoints, ref, None, seen.confidence)[keep] * 6
    clean = float(pose_error(p, ref))
    assert np.mean(rescaled) == pytest.approx(clean, rel=0.02)


@pytest.mark.parametrize("env_id", sorted(NUM_KEYPOINTS))
def test_wrapper_reward_is_the_formula_and_masked_draws(env_id, short_reference):
    ref = short_reference(env_id)
    weights = np.linspace(0.5, 2.0, NUM_KEYPOINTS[env_id])
    rescaled = PoseRewardWrapper(
        gym.make(env_id), ref, parse("dropout-rescaled p=0.3"), weights=weights, seed=3
    )
    masked = PoseRewardWrapper(
        gym.make(env_id), ref, parse("dropout-masked p=0.3"), weights=weights, seed=3
    )
    rescaled.reset(seed=ref.seed)
    masked.reset(seed=ref.seed)
    total = float(np.sum(weights))
    for t, action in enumerate(ref.actions):
        *_, info_r = rescaled.step(action)
        *_, info_m = masked.step(action)
        seen_r, seen_m = rescaled.observed, masked.observed
        assert seen_r is not None and seen_m is not None
        assert seen_r.confidence is not None and seen_m.confidence is not None
        assert np.array_equal(seen_r.confidence, seen_m.confidence)  # the same draws
        target = ref.keypoints[min(t, ref.length - 1)]
        expected = float(pose_error(seen_r.keypoints[0], target, weights, seen_r.confidence[0]))
        assert info_r["pose_error"] == pytest.approx(expected * total, rel=1e-12)
        assert info_r["pose_error"] == pytest.approx(info_m["pose_error"] * total, rel=1e-12)
        assert info_r["pose_reward"] == pytest.approx(np.exp(-5.0 * info_r["pose_error"]))
        assert info_r["pose_error_clean"] == info_m["pose_error_clean"]


def test_alignment_equals_the_wrapper(short_reference):
    ref, other = short_reference("Hopper-v5"), short_reference("Hopper-v5", seed=5)
    rollout = _replay(other, ref)
    corruption = parse("dropout-rescaled p=0.3")
    _, offline = matched_rewards(rollout, ref, corruption, seed=7)
    env = PoseRewardWrapper(gym.make("Hopper-v5"), ref, corruption, seed=7)
    env.reset(seed=other.seed)
    online = [float(env.step(a)[1]) for a in other.actions]
    assert min(online) < 1.0  # the states differ from the reference's
    assert offline.tolist() == online


def test_sweep_accepts_the_rule(short_reference):
    ref, other = short_reference("Hopper-v5"), short_reference("Hopper-v5", seed=5)
    rollout = _replay(other, ref)
    table = dropout_sweep(rollout, ref, rules=("masked", "rescaled"), rates=(0.3,), seeds=(0,))
    assert list(table["rule"]) == ["masked", "rescaled"]
    masked, rescaled = table.set_index("rule")["mean_corrupted"]
    assert rescaled < masked  # a larger error: a smaller reward


def _replay(episode, reference):
    """The states of ``episode``'s actions from its reset seed, scored against ``reference``."""
    policy = ActionReplay(episode.actions)
    return collect_rollout(lambda: gym.make("Hopper-v5"), policy, reference, [episode.seed])
