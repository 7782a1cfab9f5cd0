"""What a detect node measured, and the corruptions the detector families bind to.

:class:`DetectorFit` is the parametric model fitted to the measurement and
:class:`ReplayTrack` the measured per-frame error track; the bound forms
(:class:`BoundOffset`, :class:`BoundReplay`) and the compositions a fit expands to are what a
cell's wrapper starts once its ``offset``, ``detector-fitted`` or ``detector-replay`` parts
(:mod:`posekit.corruption.detector`) are bound by :func:`bind`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from posekit.corruption.ar1 import AR1Jitter
from posekit.corruption.base import (
    BindContext,
    Corruption,
    CorruptionEpisode,
    DrawBuffer,
    Observed,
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
    "OFFSET",
    "DetectorFit",
    "ReplayTrack",
    "ReplayPart",
    "BoundOffset",
    "BoundReplay",
    "Binding",
    "bind",
]

#: the family name of the estimator's measured bias, bound or not
OFFSET = "offset"

#: rounding slack of ``c / q`` when ``q`` is a whole number of calls per frame
_SLACK = 1e-9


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
        return OFFSET

    def text(self) -> str:
        return OFFSET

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


class ReplayPart(Protocol):
    """What a bound replay reads of the part it binds: the block of recorded frames asked,
    the rule for undetected keypoints, and its name and text form."""

    @property
    def block(self) -> float: ...

    @property
    def rule(self) -> str: ...

    @property
    def name(self) -> str: ...

    def text(self) -> str: ...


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

    condition: ReplayPart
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
