"""The reference stage: the expert rolled out deterministically, its keypoints recorded."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from posekit import reference
from posekit.errors import PosekitError
from posekit.pipeline.params import (
    ReferenceParams,
)
from posekit.pipeline.stages.base import SIMULATION, Inputs, Output, RunContext, Stage
from posekit.pipeline.stages.expert import load_policy
from posekit.pipeline.store import ArtifactStore, ArtifactWriter


def run_reference(
    params: ReferenceParams,
    inputs: Inputs,
    store: ArtifactStore,
    out: ArtifactWriter,
    run: RunContext,
) -> dict[str, Any]:
    """Roll the expert out deterministically and record the reference frames."""
    expert = load_policy(store, "expert", inputs["expert"])
    ref = reference.collect_reference(gym.make(params.env), expert, params.seed, params.length)
    KEYPOINTS.write(out, ref.keypoint_table())
    FRAMES.write(out, ref.frame_table())
    return {
        "length": ref.length,
        "requested_length": params.length,
        "env_return": ref.env_return,
        "terminated": ref.terminated,
    }


KEYPOINTS = Output(
    "reference", "keypoints", "the reference keypoints, one row per frame and keypoint"
)
FRAMES = Output("reference", "frames", "per frame: the expert's MuJoCo state and its pelvis")


def load_reference(store: ArtifactStore, key: str) -> reference.Reference:
    """The reference of artifact ``key``, from its :data:`KEYPOINTS` and :data:`FRAMES`."""
    manifest = store.manifest("reference", key)
    if manifest is None:
        raise PosekitError(f"reference {key} is not in {store.url}")
    return reference.Reference.from_tables(
        manifest.params["env"],
        manifest.params["seed"],
        KEYPOINTS.read(store, key),
        FRAMES.read(store, key),
    )


#: the stage, for the registry (:data:`posekit.pipeline.stages.STAGES`)
STAGE = Stage(
    "reference", run_reference, ReferenceParams, ("expert",), SIMULATION, (KEYPOINTS, FRAMES)
)
