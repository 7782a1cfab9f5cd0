"""The reference stage: the expert rolled out deterministically, its keypoints recorded."""

from __future__ import annotations

from typing import Any

from posekit import reference
from posekit.pipeline.params import (
    ReferenceParams,
)
from posekit.pipeline.stages.base import SIMULATION, Inputs, Output, RunContext, Stage
from posekit.pipeline.stages.loaders import _make_env, load_policy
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
    ref = reference.collect_reference(_make_env(params.env), expert, params.seed, params.length)
    out.write_table("keypoints", ref.keypoint_table())
    out.write_table("frames", ref.frame_table())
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

#: the stage, for the registry (:data:`posekit.pipeline.stages.STAGES`)
STAGE = Stage(
    "reference", run_reference, ReferenceParams, ("expert",), SIMULATION, (KEYPOINTS, FRAMES)
)
