"""One set of keypoint names in one order for a track and its reference: the track's names
mapped to the reference's (``--map``), optionally checked against an env's body set."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from posekit.errors import PosekitError
from posekit.score.tracks import Track


def parse_map(items: Sequence[str], option: str = "--map") -> dict[str, str | None]:
    """``["lknee=left_shin", "nose="]`` -> ``{"lknee": "left_shin", "nose": None}``."""
    out: dict[str, str | None] = {}
    for item in items:
        name, sep, target = item.partition("=")
        name, target = name.strip(), target.strip()
        if not sep or not name:
            raise PosekitError(
                f"{option} {item!r}: expected TRACK_NAME=REFERENCE_NAME (or TRACK_NAME= to drop "
                "a keypoint)"
            )
        if name in out:
            raise PosekitError(f"{option}: {name!r} is mapped twice")
        out[name] = target or None
    return out


def align_tracks(
    track: Track,
    reference: Track,
    mapping: Mapping[str, str | None] | None = None,
    body_set: str | None = None,
) -> tuple[Track, Track]:
    """Rename the track's keypoints to the reference's and put both in one order.

    A track name the mapping does not mention keeps its name (the identity mapping); one
    mapped to ``None`` is dropped. The order is the reference's, or the body set's.

    :param body_set: an env id whose keypoint bodies (:func:`posekit.keypoints.keypoint_spec`)
        the reference names must be
    :raise PosekitError: a mapped name the track lacks, two names mapped to one, keypoint sets
        that differ after mapping (naming the extra and missing names), names not in the body set
    """
    mapping = dict(mapping or {})
    unknown = [name for name in mapping if name not in track.names]
    if unknown:
        raise PosekitError(
            f"map: {', '.join(map(repr, unknown))} "
            f"{'is not a keypoint' if len(unknown) == 1 else 'are not keypoints'} of "
            f"{track.source} (its keypoints: {', '.join(track.names)})"
        )
    kept = [n for n in track.names if mapping.get(n, n)]  # None or "": dropped
    renamed = [mapping.get(n, n) or n for n in kept]
    by_target: dict[str, list[str]] = {}
    for name, target in zip(kept, renamed, strict=True):
        by_target.setdefault(target, []).append(name)
    clashes = {t: ns for t, ns in by_target.items() if len(ns) > 1}
    if clashes:
        raise PosekitError(
            "map: "
            + "; ".join(
                f"{' and '.join(map(repr, ns))} map to one name, {t!r}" for t, ns in clashes.items()
            )
        )
    extra = [n for n in renamed if n not in reference.names]
    lacking = [n for n in reference.names if n not in renamed]
    if extra or lacking:
        parts = []
        if extra:
            parts.append(f"in {track.source} but not in {reference.source}: {', '.join(extra)}")
        if lacking:
            parts.append(f"in {reference.source} but not in {track.source}: {', '.join(lacking)}")
        raise PosekitError(
            f"the keypoint sets differ after mapping: {'; '.join(parts)} (map names with --map "
            "TRACK_NAME=REFERENCE_NAME, drop one with --map TRACK_NAME=)"
        )
    order = list(reference.names)
    if body_set is not None:
        from posekit.keypoints import keypoint_spec

        bodies = keypoint_spec(body_set).names
        outside = [n for n in reference.names if n not in bodies]
        if outside:
            raise PosekitError(
                f"body set {body_set}: {', '.join(outside)} "
                f"{'is not one of its bodies' if len(outside) == 1 else 'are not its bodies'} "
                f"(its bodies: {', '.join(bodies)})"
            )
        order = [n for n in bodies if n in reference.names]
    source_of = dict(zip(renamed, kept, strict=True))
    return track.select([source_of[n] for n in order], order), reference.select(order)
