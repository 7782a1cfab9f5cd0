"""Reading a node's inputs back from the store: references, policies and rollouts."""

from __future__ import annotations

import gymnasium as gym

from posekit import policy, reference, rollout, wrappers
from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec
from posekit.pipeline.store import ArtifactStore


def _make_env(env_id: str) -> gym.Env:
    return gym.make(env_id)


def load_reference(store: ArtifactStore, key: str) -> reference.Reference:
    manifest = store.manifest("reference", key)
    if manifest is None:
        raise PosekitError(f"reference {key} is not in {store.url}")
    return reference.Reference.from_tables(
        manifest.params["env"],
        manifest.params["seed"],
        store.read_table("reference", key, "keypoints"),
        store.read_table("reference", key, "frames"),
    )


def load_policy(store: ArtifactStore, stage: str, key: str) -> policy.Policy:
    """An expert's or a cell's policy, with frozen VecNormalize statistics if it has them,
    nothing in its files unpickled (:func:`posekit.sb3zip.load_expert`)."""
    from posekit import sb3zip

    manifest = store.manifest(stage, key)
    if manifest is None:
        raise PosekitError(f"{stage} {key} is not in {store.url}")
    stats = None
    if "vecnormalize.pkl" in manifest.files:
        stats = store.local_path(stage, key, "vecnormalize.pkl")
    env_id = manifest.params["env"]
    observed = None
    if manifest.params.get("observe") == "keypoints":  # a cell that observed its keypoints
        space = gym.make(env_id).observation_space
        assert isinstance(space, gym.spaces.Box)
        observed = wrappers.observed_space(space, keypoint_spec(env_id).num_keypoints)
    return sb3zip.load_expert(
        store.local_path(stage, key, "model.zip"),
        env_id,
        stats,
        str(manifest.params.get("algo", "ppo")),
        observed,
    )


def load_rollout(store: ArtifactStore, key: str) -> rollout.Rollout:
    manifest = store.manifest("evaluate", key)
    if manifest is None:
        raise PosekitError(f"evaluation {key} is not in {store.url}")
    initial = store.read_table("evaluate", key, "initial")
    return rollout.Rollout.from_tables(
        manifest.params["env"],
        manifest.params["eval_seeds"],
        store.read_table("evaluate", key, "keypoints"),
        store.read_table("evaluate", key, "steps"),
        initial[["x", "z"]].to_numpy(),
    )
