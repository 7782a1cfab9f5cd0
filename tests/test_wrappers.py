"""The pose-reward wrapper on the real Walker2d-v5, Hopper-v5 and Humanoid-v5."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from posekit.corruption import Observed, parse
from posekit.errors import PosekitError
from posekit.reward import pose_error, pose_reward
from posekit.wrappers import PoseRewardWrapper
from tests.conftest import NUM_KEYPOINTS

ENVS = sorted(NUM_KEYPOINTS)
INFO_KEYS = {"env_reward", "pose_reward", "pose_reward_clean", "pose_error", "pose_error_clean"}


def keypoints_of(env: PoseRewardWrapper) -> np.ndarray:
    """The true keypoints of the env's current state (set from its first reset on)."""
    assert env.keypoints is not None, "not reset yet"
    return env.keypoints


def observed_of(env: PoseRewardWrapper) -> Observed:
    """What the env's last reset or step observed."""
    assert env.observed is not None, "not reset yet"
    return env.observed


def play(env, actions, seed):
    """Reset with ``seed`` and step through ``actions``; return the per-step step() results."""
    first = env.reset(seed=seed)
    return first, [env.step(a) for a in actions]


@pytest.mark.parametrize("env_id", ENVS)
def test_replaying_the_reference_scores_one_and_truncates_at_t(env_id, short_reference):
    ref = short_reference(env_id)
    assert ref.length == 20 and not ref.terminated
    env = PoseRewardWrapper(gym.make(env_id), ref)
    _, steps = play(env, ref.actions, ref.seed)
    assert keypoints_of(env).shape == (NUM_KEYPOINTS[env_id], 2)
    for t, (_, reward, terminated, truncated, info) in enumerate(steps):
        assert set(info) >= INFO_KEYS
        assert reward == 1.0 and info["pose_reward"] == 1.0 and info["pose_reward_clean"] == 1.0
        assert info["pose_error"] == 0.0 and info["pose_error_clean"] == 0.0
        assert info["env_reward"] == pytest.approx(ref.env_reward[t], abs=0)
        assert not terminated
        assert truncated == (t == ref.length - 1)
    assert env.t == ref.length


@pytest.mark.parametrize("env_id", ENVS)
def test_observation_and_env_signals_never_change(env_id, short_reference):
    ref = short_reference(env_id)
    condition = "jitter sigma=0.05 + dropout-hold p=0.3 + bias-feet b=0.1"
    if env_id == "Humanoid-v5":
        condition += " + bias-arms b=-0.1"
    wrapped = PoseRewardWrapper(
        gym.make(env_id), ref, parse(condition), seed=3, terminate_on_reference_end=False
    )
    plain = gym.make(env_id)
    actions = np.random.default_rng(1).uniform(-0.3, 0.3, (30, ref.actions.shape[1]))
    (obs_w, _), steps_w = play(wrapped, actions, 7)
    (obs_p, _), steps_p = play(plain, actions, 7)
    np.testing.assert_array_equal(obs_w, obs_p)
    corrupted_differs = False
    for (ow, rw, tw, uw, info), (op, rp, tp, up, _) in zip(steps_w, steps_p):
        np.testing.assert_array_equal(ow, op)
        assert info["env_reward"] == rp and (tw, uw) == (tp, up)
        assert rw == info["pose_reward"]
        corrupted_differs |= info["pose_reward"] != info["pose_reward_clean"]
    assert corrupted_differs


def test_truncation_off_scores_against_the_last_frame(short_reference):
    ref = short_reference("Hopper-v5")
    env = PoseRewardWrapper(gym.make("Hopper-v5"), ref, terminate_on_reference_end=False)
    env.reset(seed=ref.seed)
    actions = np.concatenate([ref.actions, np.full((5, 3), 0.2)])
    for t, action in enumerate(actions):
        _, reward, _, truncated, info = env.step(action)
        assert not truncated
        frame = ref.keypoints[min(t, ref.length - 1)]  # t_ref = min(t, T - 1)
        assert info["pose_error_clean"] == float(pose_error(keypoints_of(env), frame))
        assert reward == float(pose_reward(info["pose_error"]))
        assert (reward == 1.0) == (t < ref.length)


def test_termination_before_the_reference_end_is_the_envs():
    from posekit.policy import ActionReplay
    from posekit.reference import collect_reference

    actions = np.ones((40, 3))
    ref = collect_reference(gym.make("Hopper-v5"), ActionReplay(actions), seed=0, length=40)
    assert ref.terminated and ref.length < 40
    env = PoseRewardWrapper(gym.make("Hopper-v5"), ref)
    _, steps = play(env, ref.actions, ref.seed)
    terminated = [s[2] for s in steps]
    assert terminated == [False] * (ref.length - 1) + [True]
    assert all(s[1] == 1.0 for s in steps)


@pytest.mark.parametrize("rule", ["zero", "hold"])
def test_p0_dropout_and_sigma0_jitter_give_the_clean_reward(rule, short_reference):
    ref = short_reference("Walker2d-v5")
    actions = np.random.default_rng(2).uniform(-0.3, 0.3, (20, 6))
    for condition in (f"dropout-{rule} p=0", "jitter sigma=0"):
        env = PoseRewardWrapper(gym.make("Walker2d-v5"), ref, parse(condition), seed=1)
        _, steps = play(env, actions, 5)
        for _, reward, _, _, info in steps:
            assert reward == info["pose_reward_clean"]
            assert info["pose_error"] == info["pose_error_clean"]


def test_hold_across_episodes_uses_each_episodes_own_reset_keypoints(short_reference):
    ref = short_reference("Hopper-v5")
    env = PoseRewardWrapper(gym.make("Hopper-v5"), ref, parse("dropout-hold p=1"))
    actions = np.random.default_rng(0).uniform(-0.5, 0.5, (20, 3))
    resets = []
    for seed in (11, 12):
        env.reset(seed=seed)
        resets.append(keypoints_of(env).copy())
        for a in actions:
            _, _, _, truncated, info = env.step(a)
            np.testing.assert_array_equal(observed_of(env).keypoints[0], resets[-1])
            assert info["pose_error"] == float(pose_error(resets[-1], ref.keypoints[env.t - 1]))
            if truncated:
                break
    assert not np.array_equal(resets[0], resets[1])


def test_seed_reproduces_rewards_and_another_seed_differs(short_reference):
    ref = short_reference("Walker2d-v5")
    actions = np.random.default_rng(3).uniform(-0.3, 0.3, (20, 6))
    condition = parse("jitter sigma=0.05 + dropout-masked p=0.3")

    def rewards(seed):
        env = PoseRewardWrapper(gym.make("Walker2d-v5"), ref, condition, seed=seed)
        out: list[float] = []
        for episode_seed in (0, 1):  # two episodes: (seed, 0) and (seed, 1) generators
            _, steps = play(env, actions, episode_seed)
            out.extend(s[1] for s in steps)
        return out

    assert rewards(4) == rewards(4)
    assert rewards(4) != rewards(5)


def test_weights_are_used(short_reference):
    ref = short_reference("Hopper-v5")
    weights = np.array([1.0, 2.0, 0.0, 3.0])
    env = PoseRewardWrapper(gym.make("Hopper-v5"), ref, weights=weights, alpha=2.0)
    actions = np.random.default_rng(4).uniform(-0.5, 0.5, (20, 3))
    env.reset(seed=0)
    for t, a in enumerate(actions):
        _, reward, _, _, info = env.step(a)
        expected = float(pose_error(keypoints_of(env), ref.keypoints[t], weights))
        assert info["pose_error_clean"] == expected
        assert reward == float(pose_reward(expected, 2.0))


def test_bad_arguments(short_reference):
    walker_ref, hopper_ref = short_reference("Walker2d-v5"), short_reference("Hopper-v5")
    with pytest.raises(PosekitError, match="reference is for Hopper-v5 but the env is Walker2d-v5"):
        PoseRewardWrapper(gym.make("Walker2d-v5"), hopper_ref)
    with pytest.raises(PosekitError, match="'arms' for Walker2d-v5; it has feet"):
        PoseRewardWrapper(gym.make("Walker2d-v5"), walker_ref, parse("bias-arms b=0.1"))
    with pytest.raises(PosekitError, match="weights must be 7 finite non-negative numbers"):
        PoseRewardWrapper(gym.make("Walker2d-v5"), walker_ref, weights=[1.0, 2.0])
    with pytest.raises(PosekitError, match="weights must be 7"):
        PoseRewardWrapper(gym.make("Walker2d-v5"), walker_ref, weights=[-1.0] + [1.0] * 6)
    with pytest.raises(PosekitError, match="'InvertedPendulum-v5'; known envs are"):
        PoseRewardWrapper(gym.make("InvertedPendulum-v5"), walker_ref)


@pytest.mark.parametrize("env_id", ENVS)
@pytest.mark.parametrize("weighted", [False, True])
def test_each_steps_numbers_are_the_batch_formulas_bit_for_bit(env_id, weighted, short_reference):
    """The wrapper's per-step arithmetic (few numpy calls) against ``pose_error`` and
    ``pose_reward`` on what the corruption let the reward see, for every kind of corruption."""
    from tests.test_corruption import CONDITIONS

    ref = short_reference(env_id)
    k = NUM_KEYPOINTS[env_id]
    w = np.linspace(0.5, 2.0, k) if weighted else None
    # the reference's own actions (error 0 at first), then small random ones past its end
    rng = np.random.default_rng(0)
    actions = np.concatenate([ref.actions, rng.uniform(-0.3, 0.3, (10, ref.actions.shape[1]))])
    for condition in CONDITIONS:
        env = PoseRewardWrapper(
            gym.make(env_id),
            ref,
            parse(condition),
            weights=w,
            seed=5,
            terminate_on_reference_end=False,
        )
        env.reset(seed=ref.seed)
        for t, action in enumerate(actions):
            _, reward, terminated, truncated, info = env.step(action)
            frame = ref.keypoints[min(t, ref.length - 1)]
            seen = observed_of(env)
            assert info["pose_error_clean"] == float(pose_error(keypoints_of(env), frame, w))
            assert info["pose_error"] == float(
                pose_error(
                    seen.keypoints[0],
                    frame,
                    w,
                    None if seen.confidence is None else seen.confidence[0],
                )
            )
            assert reward == info["pose_reward"] == float(pose_reward(info["pose_error"]))
            assert info["pose_reward_clean"] == float(pose_reward(info["pose_error_clean"]))
            if terminated or truncated:
                break
