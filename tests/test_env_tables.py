"""Every registered env has every part posekit needs, and everything per env reads from the
registry: adding an env is one profile (docs/architecture.md)."""

from __future__ import annotations

import gymnasium as gym
import pytest

from posekit import keypoints, render
from posekit.envs import ENVS, CameraSpec, EnvProfile, env_profile
from posekit.errors import PosekitError
from tests.conftest import NUM_KEYPOINTS


@pytest.mark.parametrize("env_id", list(ENVS))
def test_every_registered_env_has_every_part(env_id):
    profile = env_profile(env_id)
    assert profile.bodies and profile.bodies[0] == "torso"
    assert isinstance(profile.camera, CameraSpec)
    assert set(profile.landmarks) == set(profile.bodies)
    model = keypoints.mujoco_env(gym.make(env_id)).model
    bodies = {model.body(i).name for i in range(model.nbody)}
    assert set(profile.bodies) <= bodies, "a keypoint body the MuJoCo model does not have"
    # every per-env reader answers from the profile
    assert keypoints.keypoint_spec(env_id).names == profile.bodies
    assert render.default_camera(env_id) is profile.camera
    assert NUM_KEYPOINTS[env_id] == len(profile.bodies)


def test_a_profile_that_names_a_body_it_lacks_or_misses_a_recipe_is_refused():
    camera = CameraSpec(distance=3.0)
    recipe: dict[str, tuple[tuple[str, float], ...]] = {"torso": (("nose", 1.0),)}
    with pytest.raises(PosekitError, match="groups or pairs name bodies it lacks"):
        EnvProfile("X-v0", ("torso",), {"feet": ("foot",)}, (), camera, recipe)
    with pytest.raises(PosekitError, match="landmark recipes for"):
        EnvProfile("X-v0", ("torso", "foot"), {}, (), camera, recipe)
    with pytest.raises(PosekitError, match="do not sum to 1"):
        EnvProfile("X-v0", ("torso",), {}, (), camera, {"torso": (("nose", 0.5),)})


def test_an_unregistered_env_is_named_with_the_known_ones():
    with pytest.raises(PosekitError, match="no profile for env 'Ant-v5'; known envs are Walker2d"):
        keypoints.keypoint_spec("Ant-v5")
