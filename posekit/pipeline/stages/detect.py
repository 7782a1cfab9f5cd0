"""The detect stage: a real pose estimator on renders of the expert's clean evaluation
states, the corruption model fitted to its errors, and their reward alignment."""

from __future__ import annotations

import time
from typing import Any

from posekit.errors import PosekitError
from posekit.pipeline.params import DetectParams
from posekit.pipeline.stages.base import ESTIMATOR, Inputs, Output, RunContext, Stage
from posekit.pipeline.stages.evaluate import STATES, load_rollout
from posekit.pipeline.stages.reference import load_reference
from posekit.pipeline.store import ArtifactStore, ArtifactWriter


def run_detect(
    params: DetectParams,
    inputs: Inputs,
    store: ArtifactStore,
    out: ArtifactWriter,
    run: RunContext,
) -> dict[str, Any]:
    """The real pose estimator on renders of the expert's clean evaluation states: the error
    track, its measurement, the corruption model fitted to it and the reward alignment of all
    three (the estimator, the fit, the replayed track). Tables only; no image is kept."""
    from posekit import render
    from posekit.detector import align, detection, fit, measure

    env_id = params.env
    ref = load_reference(store, inputs["reference"])
    played = load_rollout(store, inputs["evaluation"])
    states = STATES.read(store, inputs["evaluation"])
    every = render.frame_stride(env_id, params.fps)
    chosen = range(played.num_episodes if params.episodes is None else params.episodes)
    episodes = []
    for i in chosen:
        rows = states[states["episode"] == i]
        if rows.empty:
            raise PosekitError(f"evaluation {inputs['evaluation']} has no episode {i}")
        if params.max_frames is not None:
            rows = rows.iloc[: params.max_frames * every]
        episodes.append(
            render.EpisodeStates(
                qpos=rows.filter(regex=r"^qpos_\d+$").to_numpy(dtype=float),
                qvel=rows.filter(regex=r"^qvel_\d+$").to_numpy(dtype=float),
            )
        )
    total = sum(-(-len(e.qpos) // every) for e in episodes)
    began = time.perf_counter()

    def on_frame(done: int) -> None:
        if run.on_progress is not None:
            elapsed = time.perf_counter() - began
            run.on_progress(done, total, done / elapsed if elapsed > 0 else 0.0)

    detections = detection.detect(
        env_id,
        episodes,
        mode=params.mode,
        width=params.width,
        height=params.height,
        every=every,
        shadows=params.shadows,
        on_frame=on_frame,
    )
    track = detection.match(
        detections, plane=params.plane, visibility_threshold=params.visibility_threshold
    )
    tables = measure.measure_errors(track)
    summary = measure.detection_summary(detections, track)
    frame_seconds = every * render.env_dt(env_id)
    fitted = fit.fit_detector(track, tables, env_id, frame_seconds)
    replay = fit.replay_track(track, env_id, frame_seconds)
    aligned = align.detector_alignment(
        track,
        ref,
        played.initial,
        fitted,
        replay,
        seeds=params.alignment_seeds,
        blocks=params.replay_blocks,
        alpha=params.alpha,
        weights=params.weights,
    )
    written = {
        "track": track,
        "keypoints": tables.keypoints,
        "bursts": tables.bursts,
        "swaps": tables.swaps,
        "pitch": tables.pitch,
        "confidence": tables.confidence,
        "summary": summary.assign(every=every, fps=1.0 / frame_seconds),
        "fitted": fit.fitted_table(fitted, every),
        "alignment": aligned,
        "frames": detections.frames,
        "landmarks": detections.landmarks,
    }
    for name, table in TABLES.items():
        table.write(out, written[name])
    first = summary.iloc[0]
    masked = aligned[(aligned["source"] == "detector") & (aligned["rule"] == "masked")]
    return {
        "episodes": len(episodes),
        "frames": int(first["frames"]),
        "found": int(first["found"]),
        "detection_rate": float(first["detection_rate"]),
        "mean_error": float(first["mean_error"]),
        "every": every,
        "fitted": str(written["fitted"]["text"].iloc[0]),
        "spearman_masked": float(masked["spearman"].iloc[0]),
    }


#: the detect artifact's tables, by name (docs/detector.md, "The detect stage"); ``frames``
#: and ``landmarks`` are the raw per-frame output, which the report does not read
TABLES = {
    name: Output("detect", name, doc, raw=name in ("frames", "landmarks"))
    for name, doc in (
        ("track", "the estimator's matched keypoints per frame"),
        ("keypoints", "per keypoint: the error's measurement"),
        ("bursts", "runs of missed detections"),
        ("swaps", "left-right swaps"),
        ("pitch", "the camera pitch error"),
        ("confidence", "the estimator's confidence against its error"),
        ("summary", "detection rate and mean error"),
        ("fitted", "the corruption model fitted to the track"),
        ("alignment", "the reward alignment of the estimator, the fit and the replay"),
        ("frames", "raw: one row per rendered frame"),
        ("landmarks", "raw: every landmark the estimator gave"),
    )
}

#: the stage, for the registry (:data:`posekit.pipeline.stages.STAGES`)
STAGE = Stage(
    "detect",
    run_detect,
    DetectParams,
    ("evaluation", "reference"),
    ("mujoco", "gymnasium", "numpy", ESTIMATOR, "pandas", "scipy"),
    tuple(TABLES.values()),
)

#: the names of the detect artifact's tables, in order
DETECT_TABLES = tuple(TABLES)
