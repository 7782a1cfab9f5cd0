"""The expert stage: a default-reward expert trained by the learner its ``algo`` names, or a
user's SB3 zip, checked and copied."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym

from posekit import policy, wrappers
from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec
from posekit.pipeline.params import (
    ExpertParams,
)
from posekit.pipeline.stages.base import SIMULATION, Inputs, Output, RunContext, Stage
from posekit.pipeline.store import ArtifactStore, ArtifactWriter

if TYPE_CHECKING:
    from posekit.training import TrainResult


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
        vecnormalize = Path(stats) if stats else None
        check_expert_files(Path(run.options.path), params.env, vecnormalize, params.algo)
        shutil.copyfile(run.options.path, MODEL.path(out))
        if run.options.vecnormalize:
            shutil.copyfile(run.options.vecnormalize, VECNORMALIZE.path(out))
        return {"source": "file", "budget": None}
    from posekit.learners import learner

    result = learner(params.algo).train(
        params, store.checkpoint_dir("expert", out.key), run.options, run.on_progress
    )
    return write_expert(result, params.budget, out)


def write_expert(result: TrainResult, budget: int | None, out: ArtifactWriter) -> dict[str, Any]:
    """Write a trained expert's artifact (the selected model, its VecNormalize statistics,
    the learning curve and the selection tables); return the node's summary."""
    from posekit.training import training_summary

    result.model.save(MODEL.path(out))  # the selected policy, with selection
    if result.vecnormalize is not None:
        result.vecnormalize.save(str(VECNORMALIZE.path(out)))
    LEARNING_CURVE.write(out, result.learning_curve)
    summary = {"source": "trained", "budget": budget, **training_summary(result)}
    if result.selection is not None and result.selection_episodes is not None:
        SELECTION.write(out, result.selection)
        SELECTION_EPISODES.write(out, result.selection_episodes)
        kept = result.selection[result.selection["selected"]].iloc[0]
        summary |= {
            "selected_timesteps": result.selected_timesteps,
            "selected_mean_return": float(kept["mean_return"]),
            "selected_mean_length": float(kept["mean_length"]),
            "selected_min_length": int(kept["min_length"]),
            "final_mean_return": float(result.selection["mean_return"].iloc[-1]),
            "n_evaluations": len(result.selection),
        }
    return summary


def load_policy(store: ArtifactStore, stage: str, key: str) -> policy.Policy:
    """An expert's or a cell's policy (``stage`` is ``expert`` or ``train``, whose artifacts
    both hold it as :data:`MODEL`'s file), with frozen VecNormalize statistics if it has them
    (:data:`VECNORMALIZE`'s), nothing in its files unpickled
    (:func:`posekit.sb3zip.load_expert`)."""
    from posekit import sb3zip

    manifest = store.manifest(stage, key)
    if manifest is None:
        raise PosekitError(f"{stage} {key} is not in {store.url}")
    env_id = manifest.params["env"]
    observed = None
    if manifest.params.get("observe") == "keypoints":  # a cell that observed its keypoints
        space = gym.make(env_id).observation_space
        assert isinstance(space, gym.spaces.Box)
        observed = wrappers.observed_space(space, keypoint_spec(env_id).num_keypoints)
    return sb3zip.load_expert(
        MODEL.of(stage).local_path(store, key),
        env_id,
        VECNORMALIZE.of(stage).local_path(store, key)
        if VECNORMALIZE.held_by(manifest.files)
        else None,
        str(manifest.params.get("algo", "ppo")),
        observed,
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
