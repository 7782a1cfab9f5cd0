"""The evaluate stage: deterministic clean episodes of a policy, with per-episode metrics
and per-step keypoints and states."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd

from posekit import evaluation, rollout
from posekit.errors import PosekitError
from posekit.pipeline.params import (
    EvaluateParams,
)
from posekit.pipeline.stages.base import SIMULATION, Inputs, Output, RunContext, Stage
from posekit.pipeline.stages.expert import load_policy
from posekit.pipeline.stages.reference import load_reference
from posekit.pipeline.store import ArtifactStore, ArtifactWriter


def run_evaluate(
    params: EvaluateParams,
    inputs: Inputs,
    store: ArtifactStore,
    out: ArtifactWriter,
    run: RunContext,
) -> dict[str, Any]:
    """Deterministic clean episodes of a policy; per-episode metrics and per-step keypoints."""
    ref = load_reference(store, inputs["reference"])
    stage = "expert" if "expert" in inputs else "train"
    pol = load_policy(store, stage, inputs[stage])
    env_id = params.env
    played = rollout.rollout(
        lambda: gym.make(env_id),
        pol,
        ref,
        params.eval_seeds,
        params.terminate_on_reference_end,
        params.observe,
    )
    metrics = evaluation.episode_metrics(played, ref, params.alpha, params.weights)
    EPISODES.write(out, metrics)
    KEYPOINTS.write(out, played.to_table())
    STEPS.write(out, played.step_table())
    STATES.write(out, played.state_table())
    k = played.initial.shape[1]
    initial = pd.DataFrame(
        {
            "episode": np.repeat(np.arange(played.num_episodes), k),
            "x": played.initial[:, :, 0].ravel(),
            "z": played.initial[:, :, 1].ravel(),
        }
    )
    INITIAL.write(out, initial)
    return {m: float(metrics[m].mean()) for m in evaluation.METRICS}


EPISODES = Output("evaluate", "episodes", "one row per clean evaluation episode with its metrics")
KEYPOINTS = Output("evaluate", "keypoints", "the policy's keypoints per episode and step")
STEPS = Output("evaluate", "steps", "per episode and step: reward terms and root position")
STATES = Output("evaluate", "states", "per episode and step: the MuJoCo state (qpos, qvel)")
INITIAL = Output("evaluate", "initial", "each episode's initial keypoints (x, z)")


def load_rollout(store: ArtifactStore, key: str) -> rollout.Rollout:
    """The evaluation episodes of artifact ``key``, from its :data:`KEYPOINTS`, :data:`STEPS`
    and :data:`INITIAL`."""
    manifest = store.manifest("evaluate", key)
    if manifest is None:
        raise PosekitError(f"evaluation {key} is not in {store.url}")
    initial = INITIAL.read(store, key)
    return rollout.Rollout.from_tables(
        manifest.params["env"],
        manifest.params["eval_seeds"],
        KEYPOINTS.read(store, key),
        STEPS.read(store, key),
        initial[["x", "z"]].to_numpy(),
    )


#: the stage, for the registry (:data:`posekit.pipeline.stages.STAGES`)
STAGE = Stage(
    "evaluate",
    run_evaluate,
    EvaluateParams,
    ("expert|train", "reference"),
    (*SIMULATION, "dtaidistance"),
    (EPISODES, KEYPOINTS, STEPS, STATES, INITIAL),
)
