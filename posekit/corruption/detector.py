"""Corruptions from a real pose estimator's measured errors, bound at run time.

Three families name what a study's ``detect`` node measured (:mod:`posekit.detector`; the
stage is :func:`posekit.pipeline.stages.detect.run_detect`), and hold no numbers of their own:

- ``offset``: each keypoint shifted by the estimator's measured bias, its own ``(x, z)``;
- ``detector-fitted`` (``detector-fitted-{zero,hold,masked}``): the parametric composition
  fitted to the measurement (:class:`DetectorFit`): ``offset + ar1 sigma= rho= + swap p= length=
  + burst-{rule} p= length=``; the bare name is the ``masked`` rule (the estimator's
  visibility is a confidence, which masks);
- ``detector-replay block=B`` (``detector-replay-{zero,hold,masked} block=B``): the measured
  per-frame error track itself, resampled in blocks of ``B`` consecutive camera frames
  (:class:`ReplayTrack`).

Their text forms parse like any other family's, so a study's conditions can use them, and any
composition of them with other families (``detector-replay block=10 + jitter sigma=0.01``).
Unbound they cannot start: :func:`bind` turns each into the corruption it stands for, given
the detect node's fit and track (``run_train`` and ``run_align`` do this, from the cell's
``detector`` input). A study refuses them without a ``detector:`` section
(:class:`posekit.pipeline.config.StudyConfig`).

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
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from posekit.corruption.ar1 import AR1Jitter
from posekit.corruption.base import (
    BindContext,
    Corruption,
    CorruptionEpisode,
    DrawBuffer,
    Observed,
    binds_to,
    compose,
    rng_state,
    set_rng_state,
)
from posekit.corruption.base import bind as bind_parts
from posekit.corruption.burst import BurstDropout
from posekit.corruption.dropout import apply_missing
from posekit.corruption.swap import Swap
from posekit.envs import env_profile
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

#: rounding slack of ``c / q`` when ``q`` is a whole number of calls per frame
_SLACK = 1e-9


class DetectorPart(Corruption):
    """A family that stands for a detect node's measurement: bound at run time to the node's
    ``detector`` input (:meth:`bind`)."""

    #: how missing keypoints are treated (``zero``, ``hold`` or ``masked``)
    rule: ClassVar[str] = "masked"
    binds_to: ClassVar[tuple[str, ...]] = ("detector",)

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        raise PosekitError(
            f"{self.text()!r} stands for a real pose estimator's measured errors and is bound "
            "at run time to the study's detect node (its train and align nodes get it as their "
            "'detector' input); it cannot start unbound: bind it first "
            "(posekit.corruption.detector.bind)"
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

    family: ClassVar[str] = "offset"
    examples: ClassVar[tuple[str, ...]] = ("offset",)

    def bind(self, context: BindContext) -> tuple[tuple[Corruption, ...], dict[str, Any]]:
        bound = BoundOffset(np.array(self._fit(context).offsets, dtype=float))
        return (bound,), {"detector_offsets": self._offsets(context)}


@dataclass(frozen=True)
class DetectorFitted(DetectorPart):
    """The composition fitted to the measured errors; missing keypoints ``masked``.

    Example:
        >>> DetectorFitted().text(), DetectorFittedZero().text()
        ('detector-fitted', 'detector-fitted-zero')
    """

    family: ClassVar[str] = "detector-fitted"
    examples: ClassVar[tuple[str, ...]] = ("detector-fitted",)

    def bind(self, context: BindContext) -> tuple[tuple[Corruption, ...], dict[str, Any]]:
        fit = self._fit(context)
        parts = fit.parts(self.rule, fit.frame_seconds / context.call_seconds)
        return tuple(parts), {"detector_offsets": self._offsets(context)}


@dataclass(frozen=True)
class DetectorFittedZero(DetectorFitted):
    family: ClassVar[str] = "detector-fitted-zero"
    examples: ClassVar[tuple[str, ...]] = ("detector-fitted-zero",)
    rule: ClassVar[str] = "zero"


@dataclass(frozen=True)
class DetectorFittedHold(DetectorFitted):
    family: ClassVar[str] = "detector-fitted-hold"
    examples: ClassVar[tuple[str, ...]] = ("detector-fitted-hold",)
    rule: ClassVar[str] = "hold"


@dataclass(frozen=True)
class DetectorFittedMasked(DetectorFitted):
    """The same as ``detector-fitted``, under the rule's name."""

    family: ClassVar[str] = "detector-fitted-masked"
    examples: ClassVar[tuple[str, ...]] = ("detector-fitted-masked",)
    rule: ClassVar[str] = "masked"


@dataclass(frozen=True)
class DetectorReplay(DetectorPart):
    """The measured error track, resampled in blocks of ``block`` camera frames.

    :param block: consecutive recorded frames per block, a whole number >= 1

    Example:
        >>> DetectorReplay(10).text()
        'detector-replay block=10.0'
        >>> DetectorReplay(2.5)
        Traceback (most recent call last):
        ...
        posekit.errors.PosekitError: detector-replay block must be a whole number >= 1, got 2.5
    """

    family: ClassVar[str] = "detector-replay"
    examples: ClassVar[tuple[str, ...]] = ("detector-replay block=10.0",)

    block: float

    def __post_init__(self) -> None:
        value = self.block
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not ok or not math.isfinite(value) or value < 1 or value != int(value):
            raise PosekitError(
                f"{self.family} block must be a whole number >= 1, got {self.block!r}"
            )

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


@dataclass(frozen=True)
class DetectorReplayZero(DetectorReplay):
    family: ClassVar[str] = "detector-replay-zero"
    examples: ClassVar[tuple[str, ...]] = ("detector-replay-zero block=5.0",)
    rule: ClassVar[str] = "zero"


@dataclass(frozen=True)
class DetectorReplayHold(DetectorReplay):
    family: ClassVar[str] = "detector-replay-hold"
    examples: ClassVar[tuple[str, ...]] = ("detector-replay-hold block=5.0",)
    rule: ClassVar[str] = "hold"


@dataclass(frozen=True)
class DetectorReplayMasked(DetectorReplay):
    """The same as ``detector-replay``, under the rule's name."""

    family: ClassVar[str] = "detector-replay-masked"
    examples: ClassVar[tuple[str, ...]] = ("detector-replay-masked block=5.0",)
    rule: ClassVar[str] = "masked"


_FITTED = {"masked": DetectorFitted, "zero": DetectorFittedZero, "hold": DetectorFittedHold}
_REPLAY = {"masked": DetectorReplay, "zero": DetectorReplayZero, "hold": DetectorReplayHold}


def fitted_condition(rule: str = "masked") -> DetectorFitted:
    """``detector-fitted`` with missing keypoints under ``rule`` (the bare name for masked)."""
    return _FITTED[rule]()


def replay_condition(block: int, rule: str = "masked") -> DetectorReplay:
    """``detector-replay block=B`` with missing keypoints under ``rule``."""
    return _REPLAY[rule](float(block))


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


# -- what a detect node measured ------------------------------------------------------------
def _round(value: float, digits: int = 4) -> float:
    """``value`` to ``digits`` significant digits (the fitted texts stay readable)."""
    return float(f"{value:.{digits}g}")


def _round_up(value: float, digits: int = 4) -> float:
    """The smallest number of ``digits`` significant digits that is >= ``value``."""
    rounded = _round(value, digits)
    if rounded >= value:
        return rounded
    exponent = math.floor(math.log10(abs(value))) - digits + 1
    return _round(rounded + 10.0**exponent, digits)


@dataclass(frozen=True, eq=False)
class DetectorFit:
    """The parametric model fitted to a detect node's measurement, in camera frames.

    :param env_id: the env measured
    :param offsets: ``(K, 2)`` the mean error (x, z) of each keypoint over its used frames
    :param sigma: the stationary std of the de-biased error, pooled over keypoints and axes
    :param rho: its lag-1 autocorrelation per camera frame, in [0, 1)
    :param missing_p: the share of (frame, keypoint) pairs missing, in [0, 1)
    :param missing_length: the mean run of missing frames (camera frames, >= 1)
    :param swap_rate: the share of compared frames with a swapped pair, in [0, 1)
    :param swap_run: the mean run of consecutive frames with a swapped pair (>= 1)
    :param frame_seconds: simulated seconds per camera frame
    """

    env_id: str
    offsets: np.ndarray
    sigma: float
    rho: float
    missing_p: float
    missing_length: float
    swap_rate: float
    swap_run: float
    frame_seconds: float

    def parts(self, rule: str, calls_per_frame: float) -> list[Corruption]:
        """The fitted composition's parts for one call every ``frame_seconds / q`` seconds
        (``q = calls_per_frame``): offset, ``ar1``, ``swap`` (an env with left-right pairs and
        measured swaps), ``burst-{rule}`` (measured missing keypoints)."""
        q = float(calls_per_frame)
        if not q > 0:
            raise PosekitError(f"calls per camera frame must be > 0, got {q}")
        parts: list[Corruption] = [BoundOffset(np.array(self.offsets, dtype=float))]
        sigma = self.sigma if math.isfinite(self.sigma) else 0.0
        if sigma > 0:
            rho = min(max(self.rho if math.isfinite(self.rho) else 0.0, 0.0), 0.999)
            parts.append(AR1Jitter(_round(sigma), min(_round(rho ** (1.0 / q)), 0.9999)))
        pi = self.swap_rate if math.isfinite(self.swap_rate) else 0.0
        if env_profile(self.env_id).pairs and pi > 0:
            pi = _round(min(pi, 0.999))
            # the mean swapped run in calls; a chain whose unswapped runs last >= 1 call and
            # whose bursts last >= 1 call cannot swap a share pi in runs under 1 / (1 - pi):
            # the rate is kept and the runs lengthened to that (swaps then i.i.d. per call)
            run = max(max(self.swap_run, 1.0) * q, 1.0 / (1.0 - pi))
            p = min(_round(pi / (run * (1.0 - pi))), 1.0)
            parts.append(Swap(p, max(_round(run * (1.0 - p)), 1.0)))
        missing = self.missing_p if math.isfinite(self.missing_p) else 0.0
        if missing > 0:
            p = _round(min(missing, 0.99))
            length = max(_round(max(self.missing_length, 1.0) * q), 1.0)
            if length < p / (1.0 - p):  # the onset probability would exceed 1
                length = _round_up(p / (1.0 - p))
            parts.append(BurstDropout(p, length, rule))
        return parts

    def composition(self, rule: str, calls_per_frame: float) -> Corruption:
        """:meth:`parts`, composed in that order."""
        return compose(*self.parts(rule, calls_per_frame))

    def text(self, rule: str, calls_per_frame: float) -> str:
        """The composition's text form (``offset`` stands for :attr:`offsets`).

        Example:
            >>> fit = DetectorFit("Hopper-v5", np.zeros((4, 2)), 0.05, 0.81, 0.2, 3.0,
            ...                   0.0, 1.0, 1 / 30)
            >>> fit.text("masked", 1)
            'offset + ar1 sigma=0.05 rho=0.81 + burst-masked p=0.2 length=3.0'
            >>> fit.text("zero", 2)  # two calls per frame: rho ** 0.5, bursts twice as long
            'offset + ar1 sigma=0.05 rho=0.9 + burst-zero p=0.2 length=6.0'
        """
        return self.composition(rule, calls_per_frame).text()


@dataclass(frozen=True, eq=False)
class ReplayTrack:
    """A measured error track, frame by frame, as :class:`BoundReplay` resamples it.

    :param env_id: the env measured
    :param errors: ``(F, K, 2)`` what is added to the source keypoint (0 where missing)
    :param source: ``(F, K)`` whose clean keypoint the estimate is of: the keypoint itself, or
        its left-right partner in a frame where the pair is swapped
    :param visible: ``(F, K)`` whether the keypoint was detected (a pose, and a confidence at
        least the threshold)
    :param episode: ``(F,)`` the recorded episode of each frame; an episode's frames are
        consecutive rows, in order
    :param frame_seconds: simulated seconds per camera frame
    """

    env_id: str
    errors: np.ndarray
    source: np.ndarray
    visible: np.ndarray
    episode: np.ndarray
    frame_seconds: float

    def __post_init__(self) -> None:
        f = len(self.episode)
        if f == 0:
            raise PosekitError("a replay track needs at least one frame")
        if self.errors.shape[:1] != (f,) or self.errors.shape[2:] != (2,):
            raise PosekitError(f"replay errors must be (F, K, 2) with F = {f}")
        k = self.errors.shape[1]
        if self.source.shape != (f, k) or self.visible.shape != (f, k):
            raise PosekitError(f"replay source and visible must be ({f}, {k})")
        if np.any(np.diff(self.episode) < 0):
            raise PosekitError("a replay track's frames must be in episode order")

    @property
    def num_keypoints(self) -> int:
        return int(self.errors.shape[1])

    def block_starts(self, block: int) -> tuple[np.ndarray, int]:
        """The rows a block of ``block`` frames may start at (it stays in one episode), and
        the block used: ``block``, or the longest episode's frame count if that is shorter."""
        bounds = np.flatnonzero(np.r_[True, self.episode[1:] != self.episode[:-1], True])
        lengths = np.diff(bounds)
        used = int(min(block, lengths.max()))
        starts = [
            np.arange(start, start + n - used + 1)
            for start, n in zip(bounds[:-1], lengths)
            if n >= used
        ]
        return np.concatenate(starts), used


# -- bound forms --------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class BoundOffset(Corruption):
    """``offset`` bound to its offsets ``(K, 2)``: keypoint ``k`` moves by ``offsets[k]``."""

    offsets: np.ndarray

    @property
    def name(self) -> str:
        return Offset.family

    def text(self) -> str:
        return Offset.family

    def check(self, spec: KeypointSpec) -> None:
        if np.shape(self.offsets) != (spec.num_keypoints, 2):
            raise PosekitError(
                f"offset: {np.shape(self.offsets)} offsets for {spec.env_id}'s "
                f"{spec.num_keypoints} keypoints"
            )

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        self.check(spec)
        return _OffsetEpisode(np.array(self.offsets, dtype=float))


class _OffsetEpisode(CorruptionEpisode):
    def __init__(self, offsets: np.ndarray) -> None:
        self.offsets = offsets

    def __call__(self, observed: Observed) -> Observed:
        return Observed(observed.keypoints + self.offsets, observed.confidence)

    def get_state(self) -> dict[str, Any]:
        return {}

    def set_state(self, state: dict[str, Any]) -> None:
        pass


@dataclass(frozen=True, eq=False)
class BoundReplay(Corruption):
    """``detector-replay`` bound to a measured track.

    An episode replays the track in blocks: block ``b`` starts at a recorded frame drawn
    uniformly from the rows a whole block fits in (within one recorded episode,
    :meth:`ReplayTrack.block_starts`), one uniform draw of the episode's generator per block,
    in order. Replayed frame ``j`` (call ``c`` shows ``j = floor(c / calls_per_frame)``) is
    recorded frame ``start_b + j mod B`` of block ``b = j // B``. A call's keypoint ``k`` is
    the clean keypoint ``source[k]`` of that frame plus its recorded error; where the frame did
    not detect the keypoint, the condition's rule treats it as missing (``hold`` remembers
    from the reset state's keypoints).
    """

    condition: DetectorReplay
    track: ReplayTrack
    calls_per_frame: float
    starts: np.ndarray = field(init=False, repr=False)
    block: int = field(init=False)

    def __post_init__(self) -> None:
        if not self.calls_per_frame > 0:
            raise PosekitError(f"calls per camera frame must be > 0, got {self.calls_per_frame}")
        starts, used = self.track.block_starts(int(self.condition.block))
        object.__setattr__(self, "starts", starts)
        object.__setattr__(self, "block", used)

    @property
    def name(self) -> str:
        return self.condition.name

    def text(self) -> str:
        return self.condition.text()

    def check(self, spec: KeypointSpec) -> None:
        if spec.env_id != self.track.env_id or spec.num_keypoints != self.track.num_keypoints:
            raise PosekitError(
                f"{self.text()}: the track was measured on {self.track.env_id}, not {spec.env_id}"
            )

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        self.check(spec)
        return _ReplayEpisode(self, rng, np.array(initial, dtype=float))


class _ReplayEpisode(CorruptionEpisode):
    def __init__(self, model: BoundReplay, rng: np.random.Generator, memory: np.ndarray) -> None:
        self.model, self.rng, self.memory = model, rng, memory
        self.calls = 0
        #: the block the last call was in (-1: none yet) and its first recorded row
        self.block_index, self.block_start = -1, 0
        self._draws = DrawBuffer(lambda m: rng.random(m))

    def __call__(self, observed: Observed) -> Observed:
        keypoints, confidence = observed
        n = keypoints.shape[0]
        if n == 0:
            return observed
        model, track = self.model, self.model.track
        calls = self.calls + np.arange(n)
        frames = np.floor(calls / model.calls_per_frame + _SLACK).astype(np.int64)
        blocks, offsets = frames // model.block, frames % model.block
        fresh = int(blocks[-1]) - self.block_index
        if fresh > 0:  # one uniform draw per new block, in order
            u = self._draws.take(fresh)
            count = len(model.starts)
            new_starts = model.starts[np.minimum((u * count).astype(np.int64), count - 1)]
            which = blocks - (self.block_index + 1)  # -1: the block already under way
            start = np.where(which < 0, self.block_start, new_starts[np.clip(which, 0, None)])
        else:
            start = np.full(n, self.block_start, dtype=np.int64)
        rows = start + offsets
        self.calls += n
        self.block_index, self.block_start = int(blocks[-1]), int(start[-1])
        source = track.source[rows]
        steps = np.arange(n)[:, None]
        moved = keypoints[steps, source] + track.errors[rows]
        if confidence is not None:
            confidence = confidence[steps, source]
        out, self.memory = apply_missing(
            Observed(moved, confidence), ~track.visible[rows], model.condition.rule, self.memory
        )
        return out

    def get_state(self) -> dict[str, Any]:
        return {
            "rng": rng_state(self.rng),
            "draws": self._draws.get_state(),
            "calls": self.calls,
            "block_index": self.block_index,
            "block_start": self.block_start,
            "memory": self.memory.copy(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        set_rng_state(self.rng, state["rng"])  # the draw buffer draws from this same generator
        self._draws.set_state(state["draws"])
        self.calls = int(state["calls"])
        self.block_index, self.block_start = int(state["block_index"]), int(state["block_start"])
        self.memory = np.array(state["memory"], dtype=float)


# -- binding ------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Binding:
    """A condition's corruption with every detector part bound, and what it resolved to.

    :param corruption: what a wrapper or the alignment code starts
    :param text: its text form (``offset`` stands for :attr:`offsets`)
    :param offsets: the offsets by keypoint name, where an ``offset`` part is bound
    :param replay_blocks: the block each replay part uses (shorter than asked where no
        recorded episode has that many frames)
    """

    corruption: Corruption
    text: str
    offsets: dict[str, list[float]] | None = None
    replay_blocks: tuple[int, ...] = ()

    def summary(self) -> dict[str, Any]:
        """What a train or align node's summary says of the binding."""
        out: dict[str, Any] = {"resolved_condition": self.text}
        if self.offsets is not None:
            out["detector_offsets"] = self.offsets
        if self.replay_blocks:
            out["replay_blocks"] = list(self.replay_blocks)
        return out


def bind(
    corruption: Corruption,
    spec: KeypointSpec,
    fit: DetectorFit,
    track: ReplayTrack | None,
    call_seconds: float,
) -> Binding:
    """``corruption`` with ``offset``, ``detector-fitted`` and ``detector-replay`` parts
    replaced by what they stand for: ``fit`` and ``track`` (needed only with a replay part),
    for a corruption called every ``call_seconds`` simulated seconds.

    Example:
        >>> from posekit.corruption import parse
        >>> from posekit.keypoints import keypoint_spec
        >>> fit = DetectorFit("Hopper-v5", np.zeros((4, 2)), 0.05, 0.81, 0.2, 3.0,
        ...                   0.0, 1.0, 0.032)
        >>> bind(parse("detector-fitted-hold"), keypoint_spec("Hopper-v5"), fit, None,
        ...      0.008).text
        'offset + ar1 sigma=0.05 rho=0.9487 + burst-hold p=0.2 length=12.0'
    """

    def no_tables(role: str, name: str) -> Any:
        raise PosekitError(f"binding was given no {role} table {name!r}")

    context = BindContext(spec, call_seconds, no_tables, {"fit": fit, "track": track})
    bound, said = bind_parts(corruption, context)
    return Binding(
        bound,
        said["resolved_condition"],
        said.get("detector_offsets"),
        tuple(said.get("replay_blocks", ())),
    )
