"""The align stage: the clean against the corrupted reward on a policy's own clean
evaluation states."""

from __future__ import annotations

from typing import Any

import pandas as pd

from posekit.pipeline.params import (
    AlignParams,
)
from posekit.pipeline.stages.base import Inputs, Output, RunContext, Stage
from posekit.pipeline.stages.conditions import _bound_condition, _phase
from posekit.pipeline.stages.evaluate import load_rollout
from posekit.pipeline.stages.reference import load_reference
from posekit.pipeline.store import ArtifactStore, ArtifactWriter


def run_align(
    params: AlignParams,
    inputs: Inputs,
    store: ArtifactStore,
    out: ArtifactWriter,
    run: RunContext,
) -> dict[str, Any]:
    """Clean vs corrupted reward on the policy's own clean evaluation states."""
    from posekit import alignment

    ref = load_reference(store, inputs["reference"])
    played = load_rollout(store, inputs["evaluation"])
    condition, binding = _bound_condition(
        params.condition, inputs, store, params.env, params.camera_hz
    )
    metrics = alignment.alignment(
        played,
        ref,
        condition.reward,
        params.seed,
        params.alpha,
        params.weights,
        _phase(params.phase),
        params.camera_hz,
    )
    ALIGNMENT.write(out, pd.DataFrame([metrics]))
    return metrics | binding


ALIGNMENT = Output("align", "alignment", "the clean-vs-corrupted reward alignment of one cell")

#: the stage, for the registry (:data:`posekit.pipeline.stages.STAGES`)
STAGE = Stage(
    "align",
    run_align,
    AlignParams,
    ("evaluation", "reference", "detector?"),
    ("numpy", "scipy"),
    (ALIGNMENT,),
)
