"""``posekit score``: a recorded keypoint track scored against a reference
(:mod:`posekit.score`)."""

from __future__ import annotations

import math
from pathlib import Path

from posekit.errors import PosekitError
from posekit.flows.commands_common import (
    DEFAULT_STORE,
    existing_store,
    writable_folder,
    written_into,
)


def cmd_score(args) -> int:
    """Score a recorded keypoint track against a reference track, frame by frame (the coaching
    use case, offline): pose error and reward per frame, error per keypoint, a figure."""
    from posekit.phase import PhaseWindow
    from posekit.score import (
        ScoreOptions,
        align_tracks,
        load_score_config,
        parse_map,
        read_reference_artifact,
        read_track,
        score_tracks,
        write_score,
    )

    if (args.reference is None) == (args.reference_artifact is None):
        raise PosekitError(
            "give the reference as a file (REFERENCE) or as a study's reference artifact "
            "(--reference-artifact KEY [--store URL]), "
            + ("not both" if args.reference is not None else "one of them")
        )
    if args.store is not None and args.reference_artifact is None:
        raise PosekitError("--store is read only with --reference-artifact KEY")
    if args.reference_artifact is not None and args.reference_names:
        raise PosekitError("--reference-names is for a COCO JSON reference file, not an artifact")

    for flag, count in (("--phase-window", args.phase_window), ("--max-lag", args.max_lag)):
        if count is not None and count < 0:
            raise PosekitError(f"{flag} must be >= 0 frames, got {count}")
    if args.max_lag is not None and args.phase_window is None:
        raise PosekitError("--max-lag needs --phase-window (it bounds the phase-aligned index)")
    phase = None if args.phase_window is None else PhaseWindow(args.phase_window, args.max_lag)
    segment = None
    if args.scale is not None:
        ends = tuple(part.strip() for part in args.scale.split(","))
        if len(ends) != 2 or not all(ends) or ends[0] == ends[1]:
            raise PosekitError(f"--scale {args.scale!r}: expected two keypoint names, A,B")
        segment = (ends[0], ends[1])
    for flag, value in (("--alpha", args.alpha), ("--min-confidence", args.min_confidence)):
        if not math.isfinite(value) or value < 0 or (flag == "--alpha" and value == 0):
            bound = "> 0" if flag == "--alpha" else ">= 0"
            raise PosekitError(f"{flag} must be a finite number {bound}, got {value}")
    options = ScoreOptions(
        rule=args.rule,
        min_confidence=args.min_confidence,
        confidence_weighting=args.confidence_weighting,
        phase=phase,
        alpha=args.alpha,
        root=args.root,
        segment=segment,
    )
    config = load_score_config(args.config) if args.config else None
    mapping = dict(config.map) if config else {}
    mapping.update(parse_map(args.map))
    names = _names(args.names, "--names") or (config.names if config else None)
    reference_names = _names(args.reference_names, "--reference-names") or (
        config.reference_names if config else None
    )
    body_set = args.body_set or (config.body_set if config else None)
    if body_set is not None:
        from posekit.keypoints import keypoint_spec

        keypoint_spec(body_set)  # an unknown one fails here, before the files are read
    names_from = "--names" if args.names else f"names in {args.config}"
    track = read_track(args.track, names, names_from)
    reference_from = (
        "--reference-names" if args.reference_names else f"reference_names in {args.config}"
    )
    if args.reference_artifact is not None:
        store = existing_store(args.store if args.store is not None else DEFAULT_STORE)
        reference = read_reference_artifact(store, args.reference_artifact)
    else:
        reference = read_track(args.reference, reference_names, reference_from)
    track, reference = align_tracks(track, reference, mapping, body_set)
    result = score_tracks(track, reference, options)  # every check passed: now write
    out = Path(args.out)
    writable_folder(out)
    with written_into(out) as stage:
        written = write_score(result, stage)
    print(result.summary_text())
    print(f"wrote {', '.join(p.name for p in written)} to {out}")
    return 0


def _names(text: str | None, flag: str) -> list[str] | None:
    if text is None:
        return None
    names = [name.strip() for name in text.split(",")]
    if not all(names):
        raise PosekitError(f"{flag} {text!r}: expected comma-separated keypoint names, a,b,c")
    return names
