"""The expert stage: a default-reward expert trained by the learner its ``algo`` names, or a
user's SB3 zip, checked and copied."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from posekit.errors import PosekitError
from posekit.pipeline.params import (
    ExpertParams,
)
from posekit.pipeline.stages.base import SIMULATION, Inputs, Output, RunContext, Stage
from posekit.pipeline.store import ArtifactStore, ArtifactWriter


def run_expert(
    params: ExpertParams,
    inputs: Inputs,
    store: ArtifactStore,
    out: ArtifactWriter,
    run: RunContext,
) -> dict[str, Any]:
    """Train a default-reward expert with the learner its ``algo`` names, or import a user's
    SB3 PPO zip."""
    if params.source == "file":
        if run.options.path is None:
            raise PosekitError(f"expert {params.env}: a file expert needs its path")
        from posekit.sb3zip import check_expert_files

        stats = run.options.vecnormalize
        check_expert_files(Path(run.options.path), params.env, Path(stats) if stats else None)
        shutil.copyfile(run.options.path, out.file("model.zip"))
        if run.options.vecnormalize:
            shutil.copyfile(run.options.vecnormalize, out.file("vecnormalize.pkl"))
        return {"source": "file", "budget": None}
    from posekit.learners import learner

    return learner(params.algo).train(
        params, store.checkpoint_dir("expert", out.key), out, run.options, run.on_progress
    )


MODEL = Output(
    "expert", "model.zip", "the expert policy (SB3 zip), the selected one if it was selected"
)
VECNORMALIZE = Output(
    "expert", "vecnormalize.pkl", "frozen observation statistics, if it normalises", optional=True
)
LEARNING_CURVE = Output(
    "expert", "learning_curve", "mean episode return per rollout (trained experts)", optional=True
)
SELECTION = Output(
    "expert", "selection", "each selection evaluation and the one kept", optional=True
)
SELECTION_EPISODES = Output(
    "expert", "selection_episodes", "the episodes of each selection evaluation", optional=True
)

#: the stage, for the registry (:data:`posekit.pipeline.stages.STAGES`)
STAGE = Stage(
    "expert",
    run_expert,
    ExpertParams,
    (),
    SIMULATION,
    (MODEL, VECNORMALIZE, LEARNING_CURVE, SELECTION, SELECTION_EPISODES),
)
