"""``python -m posekit.detector``: run MediaPipe Pose on rendered states and print its errors.

States are random-action episodes (:func:`posekit.detector.detection.random_episodes`) unless
``--expert`` names an SB3 zip, whose deterministic episodes from seeds ``--seed``, ``--seed``
+ 1, ... (:func:`posekit.detector.detection.collect_episodes`) are rendered instead. For each env
and mode it prints the detection rate, the seconds per frame and, per keypoint, the mean
error, bias, jitter, missing rate and swaps; ``--out DIR`` writes every table as CSV (the
track and the detections' tables as Parquet too).

Example::

    python -m posekit.detector --env Humanoid-v5 --frames 60 --out /tmp/detector
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from posekit.errors import PosekitError
from posekit.keypoints import known_envs
from posekit.policy import Policy

#: the per-keypoint columns printed
_SHOWN = [
    "keypoint",
    "used",
    "missing_rate",
    "mean_error",
    "bias_x",
    "bias_z",
    "jitter_x",
    "jitter_z",
    "autocorr_z",
    "confidence_mean",
    "swap_rate",
]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m posekit.detector",
        description="MediaPipe Pose on rendered states: detection rate, time and errors.",
    )
    parser.add_argument("--env", action="append", choices=known_envs(), help="repeatable")
    parser.add_argument("--frames", type=int, default=60, help="rendered frames per env")
    parser.add_argument(
        "--mode", action="append", choices=("tracking", "per-frame"), help="default: both"
    )
    parser.add_argument("--width", type=int, default=480)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--fps", type=float, default=30.0, help="camera rate (frame stride)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scale", type=float, default=0.3, help="random actions' scale")
    parser.add_argument("--expert", type=Path, help="SB3 zip (one --env): render its rollout")
    parser.add_argument("--vecnormalize", type=Path, help="the expert's VecNormalize .pkl")
    parser.add_argument("--visibility", type=float, default=0.5, help="visibility threshold")
    parser.add_argument("--out", type=Path, help="write the tables here")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from posekit.detector.detection import collect_episodes, detect, match, random_episodes
    from posekit.detector.measure import detection_summary, measure_errors
    from posekit.render import frame_stride

    envs = args.env or list(known_envs())
    modes = args.mode or ["tracking", "per-frame"]
    if args.expert is not None and len(envs) != 1:
        print("error: --expert needs exactly one --env", file=sys.stderr)
        return 2
    pd.set_option("display.width", 200)
    summaries = []
    try:
        for env_id in envs:
            every = frame_stride(env_id, args.fps)
            if args.expert is not None:
                from posekit.sb3zip import load_expert

                expert = load_expert(args.expert, env_id, args.vecnormalize)

                def the_expert(episode: int, policy: Policy = expert) -> Policy:
                    return policy

                episodes = collect_episodes(
                    env_id, args.frames, the_expert, every=every, seed=args.seed
                )
                source = f"expert {args.expert}"
            else:
                episodes = random_episodes(
                    env_id, args.frames, every=every, seed=args.seed, scale=args.scale
                )
                source = f"random actions x{args.scale}"
            lengths = [len(e.qpos) for e in episodes]
            print(f"== {env_id}: {source}, episodes of {lengths} steps, every {every}")
            for mode in modes:
                found = detect(
                    env_id, episodes, mode=mode, width=args.width, height=args.height, every=every
                )
                track = match(found, visibility_threshold=args.visibility)
                tables = measure_errors(track)
                summary = detection_summary(found, track).assign(source=source)
                summaries.append(summary)
                print(f"-- {mode}")
                print(summary.drop(columns="source").to_string(index=False))
                print(tables.keypoints[_SHOWN].round(3).to_string(index=False))
                print(tables.swaps.to_string(index=False))
                if args.out is not None:
                    folder = args.out / env_id / mode
                    folder.mkdir(parents=True, exist_ok=True)
                    summary.to_csv(folder / "summary.csv", index=False)
                    for name in ("keypoints", "bursts", "swaps", "pitch", "confidence"):
                        getattr(tables, name).to_csv(folder / f"{name}.csv", index=False)
                    track.to_parquet(folder / "track.parquet", index=False)
                    track.to_csv(folder / "track.csv", index=False)
                    for name in ("frames", "landmarks", "truth"):
                        getattr(found, name).to_parquet(folder / f"{name}.parquet", index=False)
    except PosekitError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if args.out is not None and summaries:
        pd.concat(summaries, ignore_index=True).to_csv(args.out / "summary.csv", index=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
