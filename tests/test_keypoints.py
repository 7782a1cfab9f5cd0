"""Keypoints: root-relative x-z body centres from data.xpos."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from posekit.errors import PosekitError
from posekit.keypoints import (
    KeypointExtractor,
    KeypointSpec,
    keypoint_spec,
    known_envs,
    mujoco_env,
)
from tests.conftest import NUM_KEYPOINTS


def test_known_envs():
    assert set(known_envs()) == set(NUM_KEYPOINTS)


@pytest.mark.parametrize("env_id", sorted(NUM_KEYPOINTS))
def test_extractor_is_root_relative_xz_of_xpos(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    for _ in range(3):
        env.step(env.action_space.sample())
    extractor = KeypointExtractor(env)
    spec = extractor.spec
    assert spec.num_keypoints == NUM_KEYPOINTS[env_id]
    model, data = mujoco_env(env).model, mujoco_env(env).data
    xpos = np.array([data.xpos[model.body(name).id] for name in spec.names])
    expected = (xpos - xpos[0])[:, [0, 2]]

    kp = extractor(env)
    assert kp.shape == (NUM_KEYPOINTS[env_id], 2)
    np.testing.assert_array_equal(kp, expected)
    np.testing.assert_array_equal(kp[0], [0.0, 0.0])  # the root itself
    np.testing.assert_array_equal(extractor.read(data), kp)
    np.testing.assert_array_equal(extractor.from_xpos(data.xpos), kp)


def test_keypoints_are_a_copy_not_a_view_of_the_simulation():
    env = gym.make("Hopper-v5")
    env.reset(seed=0)
    extractor = KeypointExtractor(env)
    before = extractor(env)
    kept = before.copy()
    env.step(np.ones(3))
    np.testing.assert_array_equal(before, kept)
    assert not np.array_equal(extractor(env), kept)


def test_groups():
    assert keypoint_spec("Walker2d-v5").group_indices("feet") == (3, 6)
    assert keypoint_spec("Hopper-v5").group_indices("feet") == (3,)
    humanoid = keypoint_spec("Humanoid-v5")
    assert humanoid.group_indices("feet") == (5, 8)
    assert humanoid.group_indices("arms") == (9, 10, 11, 12)
    assert humanoid.root == "torso"


def test_unknown_env_names_it_and_lists_known():
    with pytest.raises(PosekitError) as err:
        keypoint_spec("Ant-v5")
    message = str(err.value)
    assert "Ant-v5" in message
    for env_id in NUM_KEYPOINTS:
        assert env_id in message


def test_extractor_on_env_without_body_set():
    with pytest.raises(PosekitError, match="InvertedPendulum-v5.*known envs are Walker2d-v5"):
        KeypointExtractor(gym.make("InvertedPendulum-v5"))


def test_unknown_body_names_it_and_lists_bodies():
    with pytest.raises(PosekitError) as err:
        keypoint_spec("Hopper-v5").index("head")
    message = str(err.value)
    assert "'head'" in message and "Hopper-v5" in message
    assert "torso, thigh, leg, foot" in message


def test_body_missing_from_model_lists_model_bodies():
    spec = KeypointSpec("Hopper-v5", ("torso", "head"))
    with pytest.raises(PosekitError) as err:
        KeypointExtractor(gym.make("Hopper-v5"), spec)
    message = str(err.value)
    assert "head" in message and "torso" in message and "foot" in message


def test_unknown_group_names_it_and_lists_groups():
    with pytest.raises(PosekitError) as err:
        keypoint_spec("Walker2d-v5").group_indices("arms")
    message = str(err.value)
    assert "'arms'" in message and "Walker2d-v5" in message and "feet" in message
    with pytest.raises(PosekitError, match="no groups"):
        KeypointSpec("X-v0", ("a",)).group_indices("feet")
