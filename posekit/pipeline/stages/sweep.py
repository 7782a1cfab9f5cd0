"""The sweep stage: the dropout sweep on the expert's own clean evaluation states."""

from __future__ import annotations

from typing import Any

from posekit.pipeline.params import (
    SweepParams,
)
from posekit.pipeline.stages.base import Inputs, Output, RunContext, Stage
from posekit.pipeline.stages.evaluate import load_rollout
from posekit.pipeline.stages.reference import load_reference
from posekit.pipeline.store import ArtifactStore, ArtifactWriter


def run_sweep(
    params: SweepParams,
    inputs: Inputs,
    store: ArtifactStore,
    out: ArtifactWriter,
    run: RunContext,
) -> dict[str, Any]:
    """The dropout sweep on the expert's own clean evaluation states."""
    from posekit import alignment

    ref = load_reference(store, inputs["reference"])
    played = load_rollout(store, inputs["evaluation"])
    table = alignment.dropout_sweep(
        played,
        ref,
        params.rules,
        params.rates,
        params.seeds,
        params.alpha,
        params.weights,
        params.camera_rates,
    )
    SWEEP.write(out, table)
    return {"rows": len(table)}


SWEEP = Output("sweep", "sweep", "the alignment per dropout rule, rate, seed and camera rate")

#: the stage, for the registry (:data:`posekit.pipeline.stages.STAGES`)
STAGE = Stage(
    "sweep", run_sweep, SweepParams, ("evaluation", "reference"), ("numpy", "scipy"), (SWEEP,)
)
