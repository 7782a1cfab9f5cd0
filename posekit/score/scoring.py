"""Scoring a track against a reference frame by frame: the options, the rules for missing
keypoints, and the per-frame and per-keypoint tables of the result.

Choices (docs/method.md, "Scoring a recorded track"):

- Coordinates are used as the files give them (pixels, metres: both files must share units);
  optionally each frame is made relative to a root keypoint, and each track is divided by its
  own median length of a named segment (the frames where both ends are seen).
- A track keypoint is missing at a frame when its row is absent, or its confidence is below
  ``min_confidence`` (default 0: only absent keypoints are missing). With a root, a frame
  whose root is missing has all its keypoints missing. Frame numbers may have gaps: a frame
  between the first and the last that has no row has every keypoint missing.
- The reference must hold every keypoint in every frame from its first to its last (its
  confidence is not used).
- Rules: ``zero`` puts a missing keypoint at (0, 0); ``hold`` keeps the last value seen, and
  before a keypoint is first seen it holds its first seen value (a keypoint never seen is an
  error); ``masked`` leaves it out of the error, which becomes the weighted mean over the
  visible keypoints. ``zero`` and ``hold`` use the sum form, as the study's reward does.
- A frame whose weighted mean has nothing to average (under ``masked``, no visible keypoint;
  with confidence weighting, also every keypoint that enters at confidence 0) is not scored:
  its error and reward are NaN, not the reward formula's 0 and 1, and it is left out of the
  means. A track with no scored frame is an error.
- Confidence weighting (off by default) uses the weighted-mean form with ``c_k`` the track's
  confidence; a filled-in keypoint weighs 1 under ``zero`` (a zeroed keypoint is meant to
  cost) and the confidence it was held with under ``hold``.
- Indexing: fixed (track frame ``t``, counted from the track's first frame, against reference
  frame ``min(t, T - 1)``) or phase-aligned (:class:`posekit.phase.PhaseWindow`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from posekit.corruption.base import Observed
from posekit.corruption.dropout import apply_missing, check_rule
from posekit.errors import PosekitError
from posekit.phase import PhaseWindow, phase_errors
from posekit.reward import DEFAULT_ALPHA, pose_error, pose_reward
from posekit.score.problems import Problems, plural
from posekit.score.tracks import Track


@dataclass(frozen=True)
class ScoreOptions:
    """How a track is scored.

    :param rule: ``zero``, ``hold`` or ``masked`` (module docstring)
    :param min_confidence: a present keypoint whose confidence is below this is missing
    :param confidence_weighting: weight each keypoint by the track's confidence (weighted-mean
        form)
    :param phase: a phase window for phase-aligned indexing; ``None``: fixed indexing
    :param alpha: reward sharpness, ``r = exp(-alpha * E)``
    :param root: subtract this keypoint from every keypoint, per frame
    :param segment: divide each track by its median length of this segment (two keypoints)
    """

    rule: str = "masked"
    min_confidence: float = 0.0
    confidence_weighting: bool = False
    phase: PhaseWindow | None = None
    alpha: float = DEFAULT_ALPHA
    root: str | None = None
    segment: tuple[str, str] | None = None

    def __post_init__(self) -> None:
        check_rule(self.rule)
        if not (math.isfinite(self.min_confidence) and self.min_confidence >= 0):
            raise PosekitError(
                f"min confidence must be a finite number >= 0, got {self.min_confidence}"
            )
        if not (math.isfinite(self.alpha) and self.alpha > 0):
            raise PosekitError(f"alpha must be a finite number > 0, got {self.alpha}")
        if self.segment is not None and (
            len(self.segment) != 2 or self.segment[0] == self.segment[1]
        ):
            raise PosekitError(f"a scale segment is two distinct keypoints, got {self.segment}")

    @property
    def indexing(self) -> str:
        if self.phase is None:
            return "fixed index"
        lag = "" if self.phase.max_lag is None else f", max lag {self.phase.max_lag}"
        return f"phase-aligned (window {self.phase.window}{lag})"


@dataclass(frozen=True)
class ScoreResult:
    """Per-frame and per-keypoint tables of one scored track, and what produced them.

    ``per_frame``: ``frame`` (the track's), ``reference_frame`` (the reference's frame it was
    scored against), ``error``, ``reward`` (both NaN at a frame that is not scored),
    ``visible`` (keypoints not missing).
    ``per_keypoint``: ``keypoint``, ``mse`` (mean squared distance ``||p - p*||^2`` over the
    frames where the keypoint enters the error: all of them under ``zero`` and ``hold``, its
    visible ones under ``masked``; NaN if none), ``missing`` (frames), ``missing_rate``,
    ``mean_confidence`` (over the frames the file holds it; NaN if none).
    """

    per_frame: pd.DataFrame
    per_keypoint: pd.DataFrame
    options: ScoreOptions
    track: str
    reference: str
    reference_frames: int

    @property
    def unscored(self) -> np.ndarray:
        """``(N,)``: the frames not scored (NaN error)."""
        return self.per_frame["error"].isna().to_numpy()

    def unscored_notes(self) -> list[str]:
        """Why frames are not scored, one sentence per cause (empty when every frame is)."""
        unscored = self.unscored
        nothing = unscored & (self.per_frame["visible"] == 0).to_numpy()
        notes = []
        if nothing.any():
            n = int(nothing.sum())
            notes.append(
                f"{plural(n, 'frame')} had no visible keypoint and {'is' if n == 1 else 'are'} "
                "not scored"
            )
        weightless = int((unscored & ~nothing).sum())
        if weightless:
            notes.append(
                f"{plural(weightless, 'frame')} had only keypoints of confidence 0 (no weight "
                f"with confidence weighting) and {'is' if weightless == 1 else 'are'} not scored"
            )
        return notes

    def summary(self) -> dict[str, Any]:
        """The summary numbers; the means are over the scored frames only."""
        frames = len(self.per_frame)
        missing = int(self.per_keypoint["missing"].sum())
        scored = self.per_frame[~self.unscored]
        return {
            "track": self.track,
            "reference": self.reference,
            "frames": frames,
            "frames_scored": len(scored),
            "reference_frames": self.reference_frames,
            "rule": self.options.rule,
            "indexing": self.options.indexing,
            "mean_error": float(scored["error"].mean()) if len(scored) else math.nan,
            "mean_reward": float(scored["reward"].mean()) if len(scored) else math.nan,
            "missing_rate": missing / (frames * len(self.per_keypoint)),
            "frames_nothing_visible": int((self.per_frame["visible"] == 0).sum()),
        }

    def summary_text(self) -> str:
        s = self.summary()
        weighting = ", confidence-weighted" if self.options.confidence_weighting else ""
        some = s["frames_scored"] < s["frames"]
        count = f"{s['frames_scored']} of {s['frames']}" if some else str(s["frames"])
        over = f" (over the {plural(s['frames_scored'], 'scored frame')})" if some else ""
        lines = [
            f"scored {count} frames of {s['track']} against {s['reference_frames']} "
            f"frames of {s['reference']} (rule {s['rule']}{weighting}, {s['indexing']}, "
            f"alpha {self.options.alpha:g})",
            f"mean error {s['mean_error']:.6g}, mean reward {s['mean_reward']:.4f}{over}, "
            f"missing rate {100 * s['missing_rate']:.1f}% of keypoint-frames",
        ]
        lines += [
            f"{note} (NaN error and reward in per_frame, left out of the means)"
            for note in self.unscored_notes()
        ]
        blind = int(((self.per_frame["visible"] == 0).to_numpy() & ~self.unscored).sum())
        if blind:  # zero and hold score them on filled-in keypoints
            lines.append(
                f"{blind} frame(s) with no keypoint visible (scored on "
                f"{'zeroed' if s['rule'] == 'zero' else 'held'} keypoints)"
            )
        return "\n".join(lines)


def _check_reference(reference: Track) -> None:
    absent = ~reference.present
    if not absent.any():
        return
    problems = Problems(
        f"{reference.source}: a reference must hold every keypoint in every frame from its "
        f"first ({reference.frames[0]}) to its last ({reference.frames[-1]}):"
    )
    for k in np.flatnonzero(absent.any(axis=0)):
        frames = reference.frames[absent[:, k]]
        shown = ", ".join(str(f) for f in frames[:10])
        more = f" and {len(frames) - 10} more" if len(frames) > 10 else ""
        problems.add(f"keypoint {reference.names[k]!r} is missing in frames {shown}{more}")
    problems.raise_if_any()


def _segment_length(xy: np.ndarray, seen: np.ndarray, a: int, b: int, source: str) -> float:
    both = seen[:, a] & seen[:, b]
    if not both.any():
        raise PosekitError(f"{source}: the scale segment's two keypoints are never both seen")
    length = float(np.median(np.linalg.norm(xy[both, a] - xy[both, b], axis=-1)))
    if not length > 0:
        raise PosekitError(f"{source}: the scale segment's median length is 0")
    return length


def _nothing_scored(source: str, options: ScoreOptions, nothing_visible: bool) -> str:
    """Why no frame of ``source`` can be scored, in one line."""
    if nothing_visible:
        above = f" with confidence >= {options.min_confidence:g}" if options.min_confidence else ""
        why = f"no frame has a visible keypoint{above}"
    else:
        why = "every frame's keypoints weigh 0 (confidence 0, with --confidence-weighting)"
    return (
        f"{source}: no frame can be scored: {why}, and rule {options.rule} leaves such a frame "
        "unscored" + (" (--rule zero or hold scores it)" if options.rule == "masked" else "")
    )


def score_tracks(track: Track, reference: Track, options: ScoreOptions) -> ScoreResult:
    """Score ``track`` against ``reference`` frame by frame (both as :func:`align_tracks`
    returns them: the same keypoint names in the same order).

    A frame whose weighted mean has nothing to average (under ``masked``, no keypoint
    visible) is not scored: NaN error and reward.

    :raise PosekitError: besides the checks above, no frame can be scored
    """
    if track.names != reference.names:
        raise PosekitError(
            f"{track.source} and {reference.source} have different keypoints "
            f"({', '.join(track.names)} vs {', '.join(reference.names)}): align them first"
        )
    _check_reference(reference)
    names = track.names
    for name in [options.root, *(options.segment or ())]:
        if name is not None and name not in names:
            raise PosekitError(
                f"{name!r} (--root / --scale) is not a keypoint of both tracks "
                f"(their keypoints: {', '.join(names)})"
            )
    n, k = track.xy.shape[:2]
    conf = np.nan_to_num(track.confidence, nan=0.0)
    missing = ~track.present | (conf < options.min_confidence)
    xy, ref = track.xy.copy(), reference.xy.copy()
    if options.root is not None:
        r = names.index(options.root)
        missing |= missing[:, r : r + 1]
        xy -= xy[:, r : r + 1]
        ref -= ref[:, r : r + 1]
    if options.segment is not None:
        a, b = (names.index(s) for s in options.segment)
        xy /= _segment_length(xy, ~missing, a, b, track.source)
        ref /= _segment_length(ref, np.ones(ref.shape[:2], bool), a, b, reference.source)
    xy = np.where(missing[..., None], 0.0, xy)  # finite everywhere; the rule decides the rest
    conf = np.where(missing, 0.0, conf)
    zeros = np.zeros((k, 2))
    mask: np.ndarray | None
    if options.rule == "hold":
        seen = ~missing
        never = [names[i] for i in np.flatnonzero(~seen.any(axis=0))]
        if never:
            raise PosekitError(
                f"{track.source}: {', '.join(never)} never seen"
                + (
                    f" with confidence >= {options.min_confidence:g}"
                    if options.min_confidence
                    else ""
                )
                + ": hold has no value to hold (use --rule zero or masked)"
            )
        stacked = np.concatenate([xy, conf[..., None]], axis=-1)  # hold the confidence too
        first = np.argmax(seen, axis=0)
        held, _ = apply_missing(Observed(stacked, None), missing, "hold", stacked[first, range(k)])
        p, weight = held.keypoints[..., :2], held.keypoints[..., 2]
        mask = weight if options.confidence_weighting else None
    elif options.rule == "zero":
        p = apply_missing(Observed(xy, None), missing, "zero", zeros)[0].keypoints
        mask = np.where(missing, 1.0, conf) if options.confidence_weighting else None
    else:
        observed = Observed(xy, conf if options.confidence_weighting else None)
        p, mask = xy, apply_missing(observed, missing, "masked", zeros)[0].confidence
    visible = (~missing).sum(axis=1)
    # a weighted mean over nothing (masked with no keypoint visible, or every weight 0) is no
    # score: the reward's formula would call it a perfect 0
    unscored = np.zeros(n, bool) if mask is None else ~(np.sum(mask, axis=1) > 0)
    if unscored.all():
        raise PosekitError(_nothing_scored(track.source, options, bool((visible == 0).all())))
    if options.phase is None:
        index = np.minimum(np.arange(n), len(reference) - 1)
        errors = pose_error(p, ref[index], None, mask)
    else:
        errors, index = phase_errors(p, ref, options.phase, None, mask)
    errors = np.where(unscored, np.nan, errors)
    per_frame = pd.DataFrame(
        {
            "frame": track.frames,
            "reference_frame": reference.frames[index],
            "error": errors,
            "reward": pose_reward(errors, options.alpha),
            "visible": visible,
        }
    )
    sq = np.sum((p - ref[index]) ** 2, axis=-1)
    enters = ~missing if options.rule == "masked" else np.ones_like(missing)
    counted = enters.sum(axis=0)
    present = track.present
    in_file = present.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mse = np.where(counted > 0, np.sum(np.where(enters, sq, 0.0), axis=0) / counted, np.nan)
        mean_confidence = np.where(
            in_file > 0, np.sum(np.where(present, track.confidence, 0.0), axis=0) / in_file, np.nan
        )
    per_keypoint = pd.DataFrame(
        {
            "keypoint": list(names),
            "mse": mse,
            "missing": missing.sum(axis=0),
            "missing_rate": missing.mean(axis=0),
            "mean_confidence": mean_confidence,
        }
    )
    return ScoreResult(
        per_frame, per_keypoint, options, track.source, reference.source, len(reference)
    )
