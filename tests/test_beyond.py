"""Options beyond the reference setting: phase-aligned index, camera rate, observation channel
and hybrid reward, on the real envs. Each is checked against a hand-derived case
and against the reference setting's own numbers where it must reduce to them."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from posekit.alignment import matched_rewards
from posekit.checkpoint import env_state, set_env_state
from posekit.condition import parse_condition
from posekit.corruption import Clean, parse
from posekit.errors import ConfigError, PosekitError
from posekit.framerate import camera_frames, captures, step_seconds
from posekit.phase import PhaseTracker, PhaseWindow, phase_errors
from posekit.pipeline.config import StudyConfig
from posekit.reward import pose_error
from posekit.rollout import Rollout
from posekit.wrappers import Hybrid, PoseRewardWrapper
from tests.conftest import NUM_KEYPOINTS


def keypoints_of(env: PoseRewardWrapper) -> np.ndarray:
    assert env.keypoints is not None, "not reset yet"
    return env.keypoints.copy()


def plain_dim(env_id: str) -> int:
    space = gym.make(env_id).observation_space
    assert isinstance(space, gym.spaces.Box)
    return space.shape[0]


def run(env: PoseRewardWrapper, actions: np.ndarray, seed: int = 0) -> dict[str, list]:
    """Reset with ``seed``, play ``actions``; per step: obs, reward, info, keypoints, observed."""
    obs, _ = env.reset(seed=seed)
    out: dict[str, list] = {"obs": [obs], "reward": [], "info": [], "keypoints": [], "seen": []}
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out["obs"].append(obs)
        out["reward"].append(reward)
        out["info"].append(info)
        out["keypoints"].append(keypoints_of(env))
        out["seen"].append(env.observed)
        if terminated or truncated:
            break
    return out


def actions(env_id: str, n: int, seed: int = 1) -> np.ndarray:
    space = gym.make(env_id).action_space
    assert isinstance(space, gym.spaces.Box)
    return np.random.default_rng(seed).uniform(space.low, space.high, (n, *space.shape)) * 0.3


# -- phase-aligned index ----------------------------------------------------------------


def test_a_delayed_replay_scores_zero_phase_aligned_and_a_large_error_fixed(short_reference):
    ref = short_reference("Hopper-v5", length=60)
    k = 5
    delayed = ref.keypoints[np.r_[np.zeros(k, dtype=int), np.arange(ref.length - k)]]
    errors, index = phase_errors(delayed, ref.keypoints, PhaseWindow(window=2))
    fixed = pose_error(delayed, ref.keypoints)
    assert np.all(errors <= 1e-24)  # the delayed frame itself lies in every window
    assert index.tolist() == [0] * k + list(range(ref.length - k))
    # fixed index compares frame t - k with frame t: the motion of k steps, far from zero
    assert fixed[k:].mean() > 1e3 * max(errors.max(), 1e-12)
    assert fixed[k:].mean() == pytest.approx(
        np.mean(
            [np.sum((ref.keypoints[t - k] - ref.keypoints[t]) ** 2) for t in range(k, ref.length)]
        )
    )


def test_the_phase_index_moves_forward_within_its_window_only():
    ref = np.arange(10.0)[:, None, None].repeat(2, axis=2)  # frame i at (i, i)
    # a track that jumps far ahead: the index may advance at most w = 2 frames per step
    track = np.full((4, 1, 2), 9.0)
    _, index = phase_errors(track, ref, PhaseWindow(window=2))
    assert index.tolist() == [2, 4, 6, 8]
    # a track that goes back: the index never moves back
    _, index = phase_errors(ref[[3, 3, 1, 0]], ref, PhaseWindow(window=3))
    assert index.tolist() == [3, 3, 3, 3]
    # max_lag ties the index to the clock: standing on frame 0 it is pulled along
    _, index = phase_errors(ref[[0] * 6], ref, PhaseWindow(window=1, max_lag=2))
    assert index.tolist() == [0, 0, 0, 1, 2, 3]
    with pytest.raises(PosekitError, match="window must be >= 0"):
        PhaseWindow(window=-1)


def test_the_wrapper_phase_aligned_reward_equals_the_offline_one_bit_for_bit(short_reference):
    ref = short_reference("Walker2d-v5", length=40)
    window = PhaseWindow(window=3)
    env = PoseRewardWrapper(
        gym.make("Walker2d-v5"), ref, parse("dropout-masked p=0.3"), seed=7, phase=window
    )
    got = run(env, actions("Walker2d-v5", 40))
    keypoints = np.array(got["keypoints"])
    clean, _ = phase_errors(keypoints, ref.keypoints, window)
    assert [i["pose_error_clean"] for i in got["info"]] == clean.tolist()
    seen = np.concatenate([s.keypoints for s in got["seen"]])
    confidence = np.concatenate([s.confidence for s in got["seen"]])
    corrupted, _ = phase_errors(seen, ref.keypoints, window, None, confidence)
    assert [i["pose_error"] for i in got["info"]] == corrupted.tolist()
    # and the alignment stage computes the same stream from the recorded states
    rollout = _one_episode(ref, keypoints)
    a, b = matched_rewards(rollout, ref, parse("dropout-masked p=0.3"), 7, phase=window)
    assert a.tolist() == [i["pose_reward_clean"] for i in got["info"]]
    assert b.tolist() == [i["pose_reward"] for i in got["info"]]


def _one_episode(ref, keypoints: np.ndarray) -> Rollout:
    """The recorded states of one episode from ``reset(seed=0)`` (as the align stage reads)."""
    n = len(keypoints)
    steps = np.arange(n)
    return Rollout(
        ref.env_id,
        keypoints,
        _initial(ref, 0)[None],
        np.zeros(n, np.int64),
        steps,
        np.zeros(n),
        (0,),
    )


def _initial(ref, seed: int) -> np.ndarray:
    env = PoseRewardWrapper(gym.make(ref.env_id), ref)
    env.reset(seed=seed)
    return keypoints_of(env)


# -- camera rate --------------------------------------------------------------------------


def test_sample_and_hold_at_a_quarter_of_the_simulator_rate_is_a_staircase(short_reference):
    ref = short_reference("Hopper-v5", length=30)
    dt = step_seconds("Hopper-v5")
    assert dt == pytest.approx(0.008)
    hz = 1.0 / (4 * dt)  # 31.25 Hz: a camera frame every 4 simulator steps
    assert camera_frames(9, dt, hz).tolist() == [0, 0, 0, 0, 1, 1, 1, 1, 2]
    env = PoseRewardWrapper(gym.make("Hopper-v5"), ref, camera_hz=hz)
    got = run(env, actions("Hopper-v5", 30))
    keypoints = np.array(got["keypoints"])
    held = np.concatenate([s.keypoints for s in got["seen"]])
    expected = keypoints[(np.arange(len(keypoints)) // 4) * 4]
    assert np.array_equal(held, expected)
    # the reward scores the held keypoints; the clean reward scores the true state
    for t, info in enumerate(got["info"]):
        target = ref.keypoints[t]
        assert info["pose_error"] == pytest.approx(pose_error(expected[t], target), rel=1e-12)
        assert info["pose_error_clean"] == pytest.approx(
            pose_error(keypoints[t], target), rel=1e-12
        )


def test_dropout_applies_per_camera_frame_online_as_offline(short_reference):
    ref = short_reference("Walker2d-v5", length=50)
    condition = parse("dropout-zero p=0.5")
    env = PoseRewardWrapper(gym.make("Walker2d-v5"), ref, condition, seed=3, camera_hz=30.0)
    got = run(env, actions("Walker2d-v5", 50))
    seen = np.concatenate([s.keypoints for s in got["seen"]])
    frames = camera_frames(len(seen), step_seconds("Walker2d-v5"), 30.0)
    # within a camera frame the reward sees one and the same (corrupted) pose
    for f in np.unique(frames):
        steps = np.flatnonzero(frames == f)
        assert all(np.array_equal(seen[steps[0]], seen[s]) for s in steps)
    assert len(captures(frames)) < len(frames) / 3  # 30 Hz against 125 Hz
    keypoints = np.array(got["keypoints"])
    rollout = _one_episode(ref, keypoints)
    clean, corrupted = matched_rewards(rollout, ref, condition, 3, camera_hz=30.0)
    assert corrupted.tolist() == [i["pose_reward"] for i in got["info"]]
    assert clean.tolist() == [i["pose_reward_clean"] for i in got["info"]]


def test_at_the_simulator_rate_the_camera_changes_nothing(short_reference):
    ref = short_reference("Hopper-v5", length=30)
    condition = parse("jitter sigma=0.05 + dropout-hold p=0.3")
    plain = run(
        PoseRewardWrapper(gym.make("Hopper-v5"), ref, condition, seed=2), actions("Hopper-v5", 30)
    )
    sim_hz = 1.0 / step_seconds("Hopper-v5")
    camera = run(
        PoseRewardWrapper(gym.make("Hopper-v5"), ref, condition, seed=2, camera_hz=sim_hz),
        actions("Hopper-v5", 30),
    )
    assert camera["reward"] == plain["reward"]
    assert [i["pose_error"] for i in camera["info"]] == [i["pose_error"] for i in plain["info"]]


# -- observation channel ----------------------------------------------------------------


@pytest.mark.parametrize("env_id", sorted(NUM_KEYPOINTS))
def test_an_observation_condition_leaves_the_reward_clean(env_id, short_reference):
    ref = short_reference(env_id, length=20)
    k = NUM_KEYPOINTS[env_id]
    condition = parse_condition("observation: dropout-zero p=0.5")
    env = PoseRewardWrapper(
        gym.make(env_id),
        ref,
        condition.corruption,
        seed=1,
        observe="keypoints",
        channel=condition.channel,
    )
    width = plain_dim(env_id)
    assert env.observation_space.shape == (width + 3 * k,)
    got = run(env, actions(env_id, 20))
    for info in got["info"]:
        assert info["pose_error"] == info["pose_error_clean"]
        assert info["pose_reward"] == info["pose_reward_clean"]
    observed = np.array([o[width:] for o in got["obs"][1:]])
    keypoints = np.array(got["keypoints"]).reshape(len(observed), -1)
    zeroed = observed[:, : 2 * k] != keypoints
    assert zeroed.any()  # the policy saw dropped keypoints as (0, 0)
    assert np.all(observed[:, : 2 * k][zeroed] == 0.0)
    assert np.all(observed[:, 2 * k :] == 1.0)  # zero-imputation gives no visibility
    # the reset observation carries the clean reset keypoints
    assert np.array_equal(got["obs"][0][width : width + 2 * k], _initial(ref, 0).ravel())


def test_a_reward_condition_leaves_the_observed_keypoints_clean(short_reference):
    ref = short_reference("Walker2d-v5", length=20)
    k = NUM_KEYPOINTS["Walker2d-v5"]
    env = PoseRewardWrapper(
        gym.make("Walker2d-v5"), ref, parse("dropout-masked p=0.5"), seed=1, observe="keypoints"
    )
    got = run(env, actions("Walker2d-v5", 20))
    width = plain_dim("Walker2d-v5")
    for obs, kp in zip(got["obs"][1:], got["keypoints"]):
        assert np.array_equal(obs[width : width + 2 * k], kp.ravel())
        assert np.all(obs[width + 2 * k :] == 1.0)
    assert any(i["pose_error"] != i["pose_error_clean"] for i in got["info"])


def test_both_channels_see_the_same_corrupted_keypoints(short_reference):
    ref = short_reference("Walker2d-v5", length=20)
    k = NUM_KEYPOINTS["Walker2d-v5"]
    env = PoseRewardWrapper(
        gym.make("Walker2d-v5"),
        ref,
        parse("dropout-masked p=0.5"),
        seed=1,
        observe="keypoints",
        channel="both",
    )
    got = run(env, actions("Walker2d-v5", 20))
    width = plain_dim("Walker2d-v5")
    for obs, seen in zip(got["obs"][1:], got["seen"]):
        visibility = seen.confidence[0]
        assert np.array_equal(obs[width + 2 * k :], visibility)
        shown = obs[width : width + 2 * k].reshape(k, 2)
        assert np.all(shown[visibility == 0] == 0.0)  # a masked keypoint is not leaked
        assert np.array_equal(shown[visibility > 0], seen.keypoints[0][visibility > 0])
    with pytest.raises(PosekitError, match="needs observe='keypoints'"):
        PoseRewardWrapper(gym.make("Walker2d-v5"), ref, Clean(), channel="observation")


def test_channels_parse_and_a_study_refuses_an_unobserved_observation_condition():
    assert parse_condition("both: jitter sigma=0.05").text() == "both: jitter sigma=0.05"
    assert parse_condition("observation: clean").text() == "clean"
    with pytest.raises(PosekitError, match="unknown channel 'camera'"):
        parse_condition("camera: jitter sigma=0.05")
    study: dict = {
        "name": "t",
        "envs": ["Hopper-v5"],
        "seeds": [0],
        "groups": [{"name": "g", "budget": 10, "conditions": ["observation: jitter sigma=0.1"]}],
    }
    with pytest.raises(ConfigError, match="corrupt the observation, which needs observe"):
        StudyConfig.from_dict(study)
    study["groups"][0]["observe"] = "keypoints"
    assert StudyConfig.from_dict(study).cells()[0].observe == "keypoints"


# -- hybrid reward ------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", sorted(NUM_KEYPOINTS))
def test_a_hybrid_reward_with_no_task_weight_is_the_pose_reward_bit_for_bit(
    env_id, short_reference
):
    ref = short_reference(env_id, length=20)
    condition = parse("dropout-masked p=0.3")
    plain = run(PoseRewardWrapper(gym.make(env_id), ref, condition, seed=4), actions(env_id, 20))
    hybrid = run(
        PoseRewardWrapper(gym.make(env_id), ref, condition, seed=4, hybrid=Hybrid(1.0, 0.0, 5.0)),
        actions(env_id, 20),
    )
    assert hybrid["reward"] == plain["reward"]
    weighted = run(
        PoseRewardWrapper(gym.make(env_id), ref, condition, seed=4, hybrid=Hybrid(0.5, 2.0, 4.0)),
        actions(env_id, 20),
    )
    for r, info in zip(weighted["reward"], weighted["info"]):
        assert r == 0.5 * info["pose_reward"] + 2.0 * info["env_reward"] / 4.0


# -- exact resume -------------------------------------------------------------------------


def test_every_option_resumes_exactly_from_a_mid_episode_state(short_reference):
    ref = short_reference("Walker2d-v5", length=60)
    env = PoseRewardWrapper(
        gym.make("Walker2d-v5"),
        ref,
        parse("jitter sigma=0.05 + dropout-hold p=0.3"),
        seed=5,
        phase=PhaseWindow(window=2, max_lag=10),
        camera_hz=30.0,
        hybrid=Hybrid(1.0, 0.1, 5.0),
        observe="keypoints",
        channel="both",
    )
    acts = actions("Walker2d-v5", 30)
    env.reset(seed=0)
    for a in acts[:13]:  # stop inside a camera frame
        env.step(a)
    state = env_state(env)
    first = [env.step(a) for a in acts[13:]]
    set_env_state(env, state)
    again = [env.step(a) for a in acts[13:]]
    for (o1, r1, *_, i1), (o2, r2, *_, i2) in zip(first, again):
        assert np.array_equal(o1, o2) and r1 == r2 and i1 == i2


def test_a_state_from_a_wrapper_with_other_phase_options_is_refused(short_reference):
    ref = short_reference("Hopper-v5", length=20)
    plain = PoseRewardWrapper(gym.make("Hopper-v5"), ref)
    phased = PoseRewardWrapper(gym.make("Hopper-v5"), ref, phase=PhaseWindow(window=2))
    for wrapper in (plain, phased):
        wrapper.reset(seed=0)
    with pytest.raises(PosekitError, match="without a phase-aligned index"):
        phased.set_state(plain.get_state())
    with pytest.raises(PosekitError, match="with a phase-aligned index"):
        plain.set_state(phased.get_state())


def test_the_tracker_state_is_only_j_and_t():
    ref = np.arange(6.0)[:, None, None].repeat(2, axis=2)
    tracker = PhaseTracker(ref, PhaseWindow(window=1))
    tracker.step(ref[1])
    assert (tracker.j, tracker.t) == (1, 1)
    tracker.reset()
    assert (tracker.j, tracker.t) == (0, 0)


def test_a_cell_that_observes_its_keypoints_loads_with_that_observation(short_reference, tmp_path):
    """A stored cell trained on keypoint observations loads (read without unpickling) with
    the wrapper's observation space, not the env's, and acts on what the wrapper observes."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    from posekit.pipeline.stages import load_policy
    from posekit.pipeline.store import ArtifactStore
    from posekit.wrappers import PoseRewardWrapper

    env = PoseRewardWrapper(
        gym.make("Hopper-v5"), short_reference("Hopper-v5"), observe="keypoints"
    )
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, seed=0, device="cpu")
    store = ArtifactStore(tmp_path / "store")
    with store.writer("train", "k") as out:
        model.save(out.file("model.zip"))
        out.commit(params={"env": "Hopper-v5", "observe": "keypoints"})
    policy = load_policy(store, "train", "k")
    obs, _ = env.reset(seed=0)
    assert isinstance(policy, PPO)
    assert policy.observation_space.shape == env.observation_space.shape != (11,)
    action, _ = policy.predict(obs, deterministic=True)
    expected, _ = model.predict(obs, deterministic=True)
    assert action.shape == (3,) and (action == expected).all()
