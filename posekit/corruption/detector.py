"""Corruptions from a real pose estimator's measured errors, bound at run time.

Three families name what a study's ``detect`` node measured (:mod:`posekit.detector`; the
stage is :func:`posekit.pipeline.stages.detect.run_detect`), and hold no numbers of their own:

- ``offset``: each keypoint shifted by the estimator's measured bias, its own ``(x, z)``;
- ``detector-fitted`` (``detector-fitted-{zero,hold}``): the parametric composition
  fitted to the measurement (:class:`~posekit.corruption.measured.DetectorFit`):
  ``offset + ar1 sigma= rho= + swap p= length= + burst-{rule} p= length=``; the bare name is
  the ``masked`` rule (the estimator's visibility is a confidence, which masks), and
  ``-masked`` reads as the bare name;
- ``detector-replay block=B`` (``detector-replay-{zero,hold} block=B``): the measured
  per-frame error track itself, resampled in blocks of ``B`` consecutive camera frames
  (:class:`~posekit.corruption.measured.ReplayTrack`).

Their text forms parse like any other family's, so a study's conditions can use them, and any
composition of them with other families (``detector-replay block=10 + jitter sigma=0.01``).
Unbound they cannot start: :func:`~posekit.corruption.measured.bind` turns each into the
corruption it stands for, given the detect node's fit and track (``run_train`` and ``run_align``
do this, from the cell's ``detector`` input). A study refuses them without a ``detector:``
section (:class:`posekit.pipeline.config.StudyConfig`).

**Time.** The measurement is in camera frames (``frame_seconds`` each: the detect stage renders
every ``every``-th simulator step), a corruption is called once per *call*: every simulator
step, or every camera frame of a cell with ``camera_hz``. :func:`bind` takes the seconds per
call and converts: ``q = frame_seconds / call_seconds`` calls per frame; the fit's lag-1
autocorrelation becomes ``rho ** (1 / q)`` per call, burst and swap lengths ``q`` times as
many calls (rates unchanged); the replay holds each recorded frame's error for ``q`` calls
(call ``c`` shows frame ``floor(c / q)`` of the replayed stream).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from posekit.corruption.base import (
    BindContext,
    Corruption,
    CorruptionEpisode,
    binds_to,
)
from posekit.corruption.dropout import RULES, check_rule
from posekit.corruption.measured import (
    OFFSET,
    Binding,
    BoundOffset,
    BoundReplay,
    DetectorFit,
    ReplayTrack,
    bind,
)
from posekit.errors import PosekitError
from posekit.keypoints import KeypointSpec

__all__ = [
    "DetectorPart",
    "Offset",
    "DetectorFitted",
    "DetectorReplay",
    "DetectorFit",
    "ReplayTrack",
    "BoundOffset",
    "BoundReplay",
    "Binding",
    "bind",
    "needs_detector",
    "needs_track",
    "fitted_condition",
    "replay_condition",
]


class DetectorPart(Corruption):
    """A family that stands for a detect node's measurement: bound at run time to the node's
    ``detector`` input (:meth:`bind`)."""

    binds_to: ClassVar[tuple[str, ...]] = ("detector",)

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        raise PosekitError(
            f"{self.text()!r} stands for a real pose estimator's measured errors and is bound "
            "at run time to the study's detect node (its train and align nodes get it as their "
            "'detector' input); it cannot start unbound: bind it first "
            "(posekit.corruption.measured.bind)"
        )

    @staticmethod
    def _fit(context: BindContext) -> DetectorFit:
        """The detect node's fit (its ``fitted`` table), for ``context``'s env."""
        if "fit" not in context.known:
            from posekit.detector.fit import fit_from_table

            context.known["fit"] = fit_from_table(context.table("detector", "fitted"))
        fit: DetectorFit = context.known["fit"]
        if fit.env_id != context.spec.env_id:
            raise PosekitError(
                f"the detector was measured on {fit.env_id}, not {context.spec.env_id}"
            )
        return fit

    def _offsets(self, context: BindContext) -> dict[str, list[float]]:
        """The fit's offsets by keypoint name (what a summary says of a bound offset)."""
        offsets = np.asarray(self._fit(context).offsets)
        return {name: [float(x), float(z)] for name, (x, z) in zip(context.spec.names, offsets)}


@dataclass(frozen=True)
class Offset(DetectorPart):
    """Each keypoint shifted by the estimator's measured bias (per keypoint, x and z).

    Example:
        >>> Offset().text()
        'offset'
    """

    family: ClassVar[str] = OFFSET
    examples: ClassVar[tuple[str, ...]] = (OFFSET,)

    def bind(self, context: BindContext) -> tuple[tuple[Corruption, ...], dict[str, Any]]:
        bound = BoundOffset(np.array(self._fit(context).offsets, dtype=float))
        return (bound,), {"detector_offsets": self._offsets(context)}


@dataclass(frozen=True)
class DetectorFitted(DetectorPart):
    """The composition fitted to the measured errors.

    :param rule: how missing keypoints are treated (``zero``, ``hold`` or ``masked``); the
        bare name is ``masked`` (the estimator's visibility is a confidence, which masks)

    Example:
        >>> DetectorFitted().text(), DetectorFitted("zero").text()
        ('detector-fitted', 'detector-fitted-zero')
    """

    family: ClassVar[str] = "detector-fitted"
    examples: ClassVar[tuple[str, ...]] = (
        "detector-fitted",
        "detector-fitted-zero",
        "detector-fitted-hold",
    )
    variants: ClassVar[dict[str, tuple[str, ...]]] = {"rule": RULES}
    bare: ClassVar[dict[str, str]] = {"rule": "masked"}

    rule: str = "masked"

    def __post_init__(self) -> None:
        check_rule(self.rule)

    def bind(self, context: BindContext) -> tuple[tuple[Corruption, ...], dict[str, Any]]:
        fit = self._fit(context)
        parts = fit.parts(self.rule, fit.frame_seconds / context.call_seconds)
        return tuple(parts), {"detector_offsets": self._offsets(context)}


@dataclass(frozen=True)
class DetectorReplay(DetectorPart):
    """The measured error track, resampled in blocks of ``block`` camera frames.

    :param block: consecutive recorded frames per block, a whole number >= 1
    :param rule: how undetected keypoints are treated (``zero``, ``hold`` or ``masked``); the
        bare name is ``masked``

    Example:
        >>> DetectorReplay(10).text(), DetectorReplay(5, "hold").text()
        ('detector-replay block=10.0', 'detector-replay-hold block=5.0')
        >>> DetectorReplay(2.5)
        Traceback (most recent call last):
        ...
        posekit.errors.PosekitError: detector-replay block must be a whole number >= 1, got 2.5
    """

    family: ClassVar[str] = "detector-replay"
    examples: ClassVar[tuple[str, ...]] = (
        "detector-replay block=10.0",
        "detector-replay-zero block=5.0",
        "detector-replay-hold block=5.0",
    )
    variants: ClassVar[dict[str, tuple[str, ...]]] = {"rule": RULES}
    bare: ClassVar[dict[str, str]] = {"rule": "masked"}

    block: float
    rule: str = "masked"

    def __post_init__(self) -> None:
        value = self.block
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not ok or not math.isfinite(value) or value < 1 or value != int(value):
            raise PosekitError(f"{self.name} block must be a whole number >= 1, got {self.block!r}")
        check_rule(self.rule)

    def bind(self, context: BindContext) -> tuple[tuple[Corruption, ...], dict[str, Any]]:
        if "track" not in context.known:
            from posekit.detector.fit import replay_track

            table = context.table("detector", "track")
            frame_seconds = self._fit(context).frame_seconds
            context.known["track"] = replay_track(table, context.spec.env_id, frame_seconds)
        track: ReplayTrack | None = context.known["track"]
        if track is None:
            raise PosekitError(f"{self.text()} needs the detect node's measured track")
        if track.env_id != context.spec.env_id:
            raise PosekitError(
                f"the track was measured on {track.env_id}, not {context.spec.env_id}"
            )
        replay = BoundReplay(self, track, track.frame_seconds / context.call_seconds)
        return (replay,), {"replay_blocks": [replay.block]}


def fitted_condition(rule: str = "masked") -> DetectorFitted:
    """``detector-fitted`` with missing keypoints under ``rule`` (the bare name for masked)."""
    return DetectorFitted(rule)


def replay_condition(block: int, rule: str = "masked") -> DetectorReplay:
    """``detector-replay block=B`` with missing keypoints under ``rule``."""
    return DetectorReplay(float(block), rule)


def needs_detector(corruption: Corruption) -> bool:
    """Whether any part of ``corruption`` stands for a detect node's measurement.

    Example:
        >>> from posekit.corruption import parse
        >>> needs_detector(parse("jitter sigma=0.1 + detector-replay block=5"))
        True
        >>> needs_detector(parse("swap p=0.1 length=2"))
        False
    """
    return "detector" in binds_to(corruption)


def needs_track(corruption: Corruption) -> bool:
    """Whether binding ``corruption`` needs the measured track (a replay part)."""
    return any(isinstance(part, DetectorReplay) for part in corruption.parts)
