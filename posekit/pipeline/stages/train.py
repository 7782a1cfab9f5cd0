"""The train stage: PPO on one cell's (corrupted) pose reward."""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np

from posekit import wrappers
from posekit.errors import PosekitError
from posekit.pipeline.params import (
    TrainParams,
)
from posekit.pipeline.stages import expert
from posekit.pipeline.stages.base import SIMULATION, Inputs, Output, RunContext, Stage
from posekit.pipeline.stages.conditions import _bound_condition, _phase
from posekit.pipeline.stages.reference import load_reference
from posekit.pipeline.store import ArtifactStore, ArtifactWriter


def run_train(
    params: TrainParams,
    inputs: Inputs,
    store: ArtifactStore,
    out: ArtifactWriter,
    run: RunContext,
) -> dict[str, Any]:
    """Train PPO on the (corrupted) pose reward of one cell."""
    from posekit import training

    ref = load_reference(store, inputs["reference"])
    condition, binding = _bound_condition(
        params.condition, inputs, store, params.env, params.camera_hz
    )
    hybrid = params.hybrid

    def make_env() -> gym.Env:
        return wrappers.PoseRewardWrapper(
            gym.make(params.env),
            ref,
            condition.corruption,
            alpha=params.alpha,
            weights=params.weights,
            seed=params.seed,
            terminate_on_reference_end=params.terminate_on_reference_end,
            phase=_phase(params.phase),
            camera_hz=params.camera_hz,
            hybrid=None
            if hybrid is None
            else wrappers.Hybrid(w_pose=hybrid.w_pose, w_task=hybrid.w_task, scale=hybrid.scale),
            observe=params.observe,
            channel=condition.channel,
        )

    result = training.train_ppo(
        make_env,
        params.budget,
        params.seed,
        params.ppo.sb3_kwargs(),
        checkpoint_dir=store.checkpoint_dir("train", out.key),
        checkpoint_every=run.options.checkpoint_every,
        log_every=run.options.log_every,
        label=run.options.label,
        on_progress=run.on_progress,
        tensorboard_log=run.options.tensorboard,
        tb_log_name=run.options.label,
    )
    finite = all(np.isfinite(p.detach().numpy()).all() for p in result.model.policy.parameters())
    if not finite:
        raise PosekitError(f"training of {run.options.label} diverged: NaN in policy parameters")
    result.model.save(MODEL.path(out))
    LEARNING_CURVE.write(out, result.learning_curve)
    summary = training.training_summary(result)
    return summary | binding


#: the same file as an expert's policy (:func:`posekit.pipeline.stages.expert.load_policy`)
MODEL = dataclasses.replace(expert.MODEL.of("train"), doc="the cell's PPO policy (SB3 zip)")
LEARNING_CURVE = Output("train", "learning_curve", "mean episode returns per rollout")

#: the stage, for the registry (:data:`posekit.pipeline.stages.STAGES`)
STAGE = Stage(
    "train", run_train, TrainParams, ("reference", "detector?"), SIMULATION, (MODEL, LEARNING_CURVE)
)
