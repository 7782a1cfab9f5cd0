"""The render stage: an MP4 of one clean evaluation episode beside the expert's reference."""

from __future__ import annotations

import dataclasses
from typing import Any

from posekit.errors import PosekitError
from posekit.pipeline.params import (
    RenderParams,
)
from posekit.pipeline.stages.base import Inputs, Output, RunContext, Stage
from posekit.pipeline.stages.evaluate import STATES
from posekit.pipeline.stages.reference import load_reference
from posekit.pipeline.store import ArtifactStore, ArtifactWriter


def run_render(
    params: RenderParams,
    inputs: Inputs,
    store: ArtifactStore,
    out: ArtifactWriter,
    run: RunContext,
) -> dict[str, Any]:
    """An MP4 of one clean evaluation episode beside the expert's reference, re-rendered from
    the MuJoCo states both artifacts store."""
    from posekit import render

    ref = load_reference(store, inputs["reference"])
    states = STATES.read(store, inputs["evaluation"])
    episode = states[states["episode"] == params.episode]
    if episode.empty:
        raise PosekitError(f"evaluation {inputs['evaluation']} has no episode {params.episode}")
    policy = render.EpisodeStates(
        qpos=episode.filter(regex=r"^qpos_\d+$").to_numpy(dtype=float),
        qvel=episode.filter(regex=r"^qvel_\d+$").to_numpy(dtype=float),
        terminated=bool(episode["terminated"].iloc[-1]),
    )
    clip = render.write_comparison(
        CLIP.path(out),
        params.env,
        ref,
        policy,
        labels=("expert reference", params.caption),
        width=params.width,
        height=params.height,
        fps=params.fps,
        shadows=params.shadows,
    )
    return dataclasses.asdict(clip)


CLIP = Output("render", "clip.mp4", "the expert's reference beside the policy's episode")

#: the stage, for the registry (:data:`posekit.pipeline.stages.STAGES`)
STAGE = Stage(
    "render",
    run_render,
    RenderParams,
    ("evaluation", "reference"),
    ("mujoco", "gymnasium", "numpy", "pillow", "imageio", "imageio-ffmpeg"),
    (CLIP,),
)
