"""Every per-env table covers the same envs as the keypoint body sets: adding an env means
editing each of them, and this test names the one that was missed."""

from __future__ import annotations

import pytest

from posekit import keypoints, render
from posekit.corruption import swap
from tests.conftest import NUM_KEYPOINTS


def _tables() -> dict[str, set[str]]:
    tables = {
        "posekit.render._CAMERAS (the env's camera)": set(render._CAMERAS),
        "posekit.corruption.swap.PAIRS (left/right keypoint pairs)": set(swap.PAIRS),
        "tests.conftest.NUM_KEYPOINTS": set(NUM_KEYPOINTS),
    }
    try:
        from posekit.detector import landmarks
    except ImportError:  # the detector extra is not installed: its table cannot be read
        return tables
    tables["posekit.detector.landmarks.LANDMARK_TABLE (pose-estimator landmarks)"] = set(
        landmarks.LANDMARK_TABLE
    )
    return tables


@pytest.mark.parametrize("table", sorted(_tables()))
def test_every_per_env_table_has_exactly_the_envs_with_keypoints(table):
    envs = set(keypoints.known_envs())
    have = _tables()[table]
    assert have == envs, (
        f"{table}: missing {sorted(envs - have)}, extra {sorted(have - envs)} "
        "(an env is added to every per-env table: docs/architecture.md)"
    )


def test_each_tables_keypoints_are_the_envs_own():
    """A swap pair and a landmark recipe name keypoints of the env's own body set."""
    for env in keypoints.known_envs():
        bodies = set(keypoints.keypoint_spec(env).names)
        assert {b for pair in swap.PAIRS[env] for b in pair} <= bodies, env
        assert NUM_KEYPOINTS[env] == len(bodies), env
        try:
            from posekit.detector import landmarks
        except ImportError:
            continue
        assert set(landmarks.LANDMARK_TABLE[env]) == bodies, env
