"""The corruption interface, composition and the text form of a condition.

A corruption is a small frozen object that records its parameters. It turns the policy's
clean keypoints into what the reward sees. ``start`` binds it to one episode: the returned
:class:`CorruptionEpisode` owns the episode's random generator and memory (the last value the
reward saw, for ``hold``), and maps a chunk of consecutive steps ``(N, K, 2)`` to an
:class:`Observed`. The online wrapper calls it with ``N = 1`` at every step, the alignment code
with a whole episode at once; both draw the same numbers because every component draws from
its own child generator, in step order.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, NamedTuple

import numpy as np

from posekit.errors import PosekitError
from posekit.keypoints import KeypointSpec

__all__ = [
    "FAMILIES",
    "BindContext",
    "bind",
    "binds_to",
    "Corruption",
    "CorruptionEpisode",
    "DrawBuffer",
    "Observed",
    "Clean",
    "Composite",
    "compose",
    "error_scale",
    "rng_state",
    "set_rng_state",
]


class Observed(NamedTuple):
    """What the reward sees for a chunk of steps.

    :param keypoints: corrupted keypoints, shape ``(N, K, 2)``
    :param confidence: per-keypoint visibility or confidence in [0, 1], shape ``(N, K)``, or
        ``None`` when every keypoint counts fully (the sum form of the error)
    """

    keypoints: np.ndarray
    confidence: np.ndarray | None


class CorruptionEpisode(ABC):
    """A corruption bound to one episode: a generator, and memory for stateful rules."""

    @abstractmethod
    def __call__(self, observed: Observed) -> Observed:
        """Corrupt the next ``N`` consecutive steps of the episode."""

    def corrupt(self, keypoints: np.ndarray) -> Observed:
        """Corrupt clean keypoints of shape ``(N, K, 2)`` (or ``(K, 2)`` for one step)."""
        chunk = np.asarray(keypoints, dtype=float)
        if chunk.ndim == 2:
            chunk = chunk[None]
        return self(Observed(chunk, None))

    def get_state(self) -> dict[str, Any]:
        """Everything that decides the episode's next outputs (generators, memory), copied.

        :meth:`set_state` on an episode started from the same corruption and spec (with any
        generator and initial keypoints) makes it continue exactly as this one would. A
        training checkpoint stores it (:mod:`posekit.checkpoint`).
        """
        raise PosekitError(
            f"{type(self).__name__} has no get_state(): a run using it cannot be checkpointed"
        )

    def set_state(self, state: dict[str, Any]) -> None:
        """Continue from a state :meth:`get_state` returned (see there)."""
        raise PosekitError(
            f"{type(self).__name__} has no set_state(): a run using it cannot be resumed"
        )


def rng_state(rng: np.random.Generator) -> Mapping[str, Any]:
    """A generator's full state (bit generator and buffered bits), for a checkpoint."""
    return rng.bit_generator.state


def set_rng_state(rng: np.random.Generator, state: Mapping[str, Any]) -> None:
    """Put ``rng`` back in a state :func:`rng_state` returned."""
    rng.bit_generator.state = state


#: every corruption family by its text name; a subclass of :class:`Corruption` that sets
#: ``family`` registers itself here on definition, and :func:`posekit.corruption.parse` reads it
FAMILIES: dict[str, type[Corruption]] = {}


class Corruption(ABC):
    """Base of every corruption model. Subclasses are frozen dataclasses.

    A family sets ``family``, the first word of its text form, and registers itself by being
    defined; a field named in ``variants`` is written into that word (``dropout-zero``), the
    other fields are numbers written as ``key=value`` after it, in declaration order.
    """

    #: the family's name in text forms (empty: not a family of its own)
    family: ClassVar[str] = ""
    #: text forms of instances, at least one for every name the family writes (the
    #: round-trip and code-version tests run each)
    examples: ClassVar[tuple[str, ...]] = ()
    #: at most one field encoded in the name, with its allowed values
    variants: ClassVar[dict[str, tuple[str, ...]]] = {}
    #: the variant the bare family name stands for, if any: its name is written bare
    #: (``detector-fitted`` for the ``masked`` rule), and ``family-value`` reads as the same
    bare: ClassVar[dict[str, str]] = {}
    #: the reward multiplies the corrupted error by the sum of the keypoint weights (the
    #: weighted mean over visible keypoints then has the clean sum's scale)
    rescales: ClassVar[bool] = False
    #: the node inputs this family is bound to when a node runs (:meth:`bind`); a family that
    #: names one makes its train and align nodes take that input
    binds_to: ClassVar[tuple[str, ...]] = ()

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        if "family" not in cls.__dict__:
            return
        if cls.family in FAMILIES:
            raise TypeError(f"corruption family {cls.family!r} is defined twice")
        if len(cls.variants) > 1:
            raise TypeError(f"{cls.__name__}: at most one field may be encoded in the name")
        if cls.bare and (
            set(cls.bare) != set(cls.variants)
            or any(cls.bare[f] not in values for f, values in cls.variants.items())
        ):
            raise TypeError(f"{cls.__name__}: its bare variant must be one of its variants")
        if "examples" not in cls.__dict__:
            raise TypeError(f"{cls.__name__}: a family gives its text forms as examples")
        FAMILIES[cls.family] = cls

    @property
    def name(self) -> str:
        """First word of the text form, e.g. ``jitter`` or ``dropout-zero``."""
        if self.bare and all(getattr(self, f) == v for f, v in self.bare.items()):
            return self.family
        return "-".join([self.family, *(str(getattr(self, f)) for f in self.variants)])

    @abstractmethod
    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        """Bind to one episode whose reset state has keypoints ``initial`` ``(K, 2)``."""

    def check(self, spec: KeypointSpec) -> None:
        """Raise :class:`PosekitError` if this corruption cannot apply to ``spec``'s env."""

    @property
    def parts(self) -> tuple[Corruption, ...]:
        """The components applied in order (a single corruption is its own only part)."""
        return (self,)

    def bind(self, context: BindContext) -> tuple[tuple[Corruption, ...], dict[str, Any]]:
        """The parts this one stands for once its node's inputs are known, and what the node's
        summary says of them; itself and nothing for a family that :attr:`binds_to` nothing."""
        return (self,), {}

    def text(self) -> str:
        """The stable text form, e.g. ``dropout-zero p=0.3``; :func:`parse` reads it back."""
        params = [
            f"{f.name}={_format_number(getattr(self, f.name))}"
            # every concrete Corruption is a dataclass; the abstract base is not one
            for f in fields(self)  # type: ignore[arg-type]
            if f.name not in self.variants
        ]
        return " ".join([self.name, *params])

    def __str__(self) -> str:
        return self.text()


@dataclass(eq=False)
class BindContext:
    """What a node's condition is bound to when it runs: the env's keypoints, how often the
    corruption is called, and the node's inputs' tables (each read once, on first use).

    :param call_seconds: simulated seconds between two calls of the corruption (a simulator
        step, or a camera frame)
    :param read_table: ``(role, name)`` -> that input's table
    :param known: values a caller has already (the bound parts of a family cache theirs here)
    """

    spec: KeypointSpec
    call_seconds: float
    read_table: Callable[[str, str], Any]
    known: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.call_seconds > 0:
            raise PosekitError(f"seconds per call must be > 0, got {self.call_seconds}")

    def table(self, role: str, name: str) -> Any:
        """The table ``name`` of the node's ``role`` input, read once."""
        key = f"table:{role}:{name}"
        if key not in self.known:
            self.known[key] = self.read_table(role, name)
        return self.known[key]


def binds_to(corruption: Corruption) -> tuple[str, ...]:
    """The node inputs any part of ``corruption`` is bound to, sorted (empty: none)."""
    return tuple(sorted({role for part in corruption.parts for role in part.binds_to}))


def bind(corruption: Corruption, context: BindContext) -> tuple[Corruption, dict[str, Any]]:
    """``corruption`` with every part bound (:meth:`Corruption.bind`), and the node summary's
    account of it: ``resolved_condition`` (the bound text) and what the parts said (lists
    from several parts are joined in part order)."""
    parts: list[Corruption] = []
    said: dict[str, Any] = {}
    for part in corruption.parts:
        bound, summary = part.bind(context)
        parts += bound
        for key, value in summary.items():
            if isinstance(value, list):
                said.setdefault(key, []).extend(value)
            else:
                said[key] = value
    result = compose(*parts)
    return result, {"resolved_condition": result.text(), **said}


def _format_number(value: float) -> str:
    return repr(float(value))


def check_probability(name: str, value: float, *, below_one: bool = False) -> None:
    """Raise a clear error unless ``value`` is a probability (strictly below 1 if asked)."""
    _check_finite(name, value)
    if not 0.0 <= value <= 1.0 or (below_one and value >= 1.0):
        allowed = "[0, 1)" if below_one else "[0, 1]"
        raise PosekitError(f"{name} must be in {allowed}, got {value!r}")


def check_length(name: str, value: float) -> None:
    """Raise a clear error unless ``value`` is a mean run length: a finite number >= 1."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PosekitError(f"{name} must be a number, got {value!r}")
    if not value >= 1.0 or value == float("inf"):
        raise PosekitError(f"{name} must be a finite number >= 1, got {value!r}")


def check_non_negative(name: str, value: float) -> None:
    _check_finite(name, value)
    if value < 0:
        raise PosekitError(f"{name} must be >= 0, got {value!r}")


def _check_finite(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PosekitError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise PosekitError(f"{name} must be finite, got {value!r}")


class _Identity(CorruptionEpisode):
    def __call__(self, observed: Observed) -> Observed:
        return observed

    def get_state(self) -> dict[str, Any]:
        return {}

    def set_state(self, state: dict[str, Any]) -> None:
        pass


@dataclass(frozen=True)
class Clean(Corruption):
    """No corruption: the reward sees the policy's clean keypoints.

    Example:
        >>> Clean().text()
        'clean'
    """

    @property
    def name(self) -> str:
        return "clean"

    @property
    def parts(self) -> tuple[Corruption, ...]:
        return ()

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        return _Identity()


class _Chain(CorruptionEpisode):
    def __init__(self, episodes: list[CorruptionEpisode]) -> None:
        self._episodes = episodes

    def __call__(self, observed: Observed) -> Observed:
        for episode in self._episodes:
            observed = episode(observed)
        return observed

    def get_state(self) -> dict[str, Any]:
        return {"parts": [episode.get_state() for episode in self._episodes]}

    def set_state(self, state: dict[str, Any]) -> None:
        for episode, part in zip(self._episodes, state["parts"], strict=True):
            episode.set_state(part)


@dataclass(frozen=True)
class Composite(Corruption):
    """Corruptions applied in a declared order, each with its own child generator.

    Example:
        >>> from posekit.corruption import Jitter, Dropout
        >>> compose(Jitter(0.05), Dropout(0.3, "masked")).text()
        'jitter sigma=0.05 + dropout-masked p=0.3'
    """

    components: tuple[Corruption, ...]

    def __post_init__(self) -> None:
        if len(self.components) < 2:
            raise PosekitError("a Composite needs at least two parts; use compose()")
        for part in self.components:
            if isinstance(part, Composite | Clean):
                raise PosekitError("Composite parts must be single corruptions; use compose()")

    @property
    def name(self) -> str:
        return "+".join(part.name for part in self.components)

    @property
    def parts(self) -> tuple[Corruption, ...]:
        return self.components

    def check(self, spec: KeypointSpec) -> None:
        for part in self.components:
            part.check(spec)

    def text(self) -> str:
        return " + ".join(part.text() for part in self.components)

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        children = rng.spawn(len(self.components))
        return _Chain(
            [part.start(spec, child, initial) for part, child in zip(self.components, children)]
        )


def compose(*corruptions: Corruption) -> Corruption:
    """Apply ``corruptions`` in order; flattens nested composites and drops ``clean``."""
    parts = tuple(p for c in corruptions for p in c.parts)
    if not parts:
        return Clean()
    if len(parts) == 1:
        return parts[0]
    return Composite(parts)


def error_scale(corruption: Corruption, weights: np.ndarray | None, num_keypoints: int) -> float:
    """What the reward multiplies ``corruption``'s error by: the sum of the keypoint weights
    (``num_keypoints`` for unit weights) if a part of it :attr:`~Corruption.rescales`, else 1.

    Example:
        >>> from posekit.corruption import parse
        >>> error_scale(parse("dropout-rescaled p=0.3"), None, 8)
        8.0
        >>> error_scale(parse("jitter sigma=0.05 + dropout-masked p=0.3"), None, 8)
        1.0
    """
    if not any(part.rescales for part in corruption.parts):
        return 1.0
    return float(num_keypoints if weights is None else np.sum(weights))


def merge_confidence(confidence: np.ndarray | None, visible: np.ndarray) -> np.ndarray:
    """Multiply an existing confidence (or none) by a new visibility or confidence."""
    visible = visible.astype(float)
    return visible if confidence is None else confidence * visible


class DrawBuffer:
    """One episode's per-step random values, drawn a block of steps ahead, handed out in order.

    ``draw(m)`` makes the values of the next ``m`` steps, an array ``(m, ...)`` computed
    elementwise from ``m`` steps' worth of draws of the episode's generator. :meth:`take`
    returns the next ``n`` steps of them. numpy's generators fill arrays from one sequential
    stream, so the values are the same whatever the chunking: taking one step at a time (the
    online wrapper) gives exactly what one call for the whole episode gives (the alignment
    code), while sparing the generator call at every step. The blocks are read-only, so the
    views handed out cannot be changed under later steps.
    """

    #: steps drawn ahead by the first draw; each further draw doubles it, up to ``max_block``
    #: (short episodes draw little they do not use, long ones call the generator rarely)
    block = 16
    max_block = 256

    def __init__(self, draw: Callable[[int], np.ndarray]) -> None:
        self._draw = draw
        self._values: np.ndarray | None = None
        self._next = 0
        self._block = self.block

    def take(self, n: int) -> np.ndarray:
        """The values of the next ``n`` steps, ``(n, ...)`` (a read-only view)."""
        values, start = self._values, self._next
        if values is None or start + n > len(values):
            left = 0 if values is None else len(values) - start
            fresh = self._draw(max(n - left, self._block))
            self._block = min(2 * self._block, self.max_block)
            values = (
                fresh if values is None or left == 0 else np.concatenate([values[start:], fresh])
            )
            values.flags.writeable = False
            self._values, start = values, 0
        self._next = start + n
        return values[start : start + n]

    def get_state(self) -> dict[str, Any]:
        """The values drawn ahead and the position in them (the generator is its owner's)."""
        values = None if self._values is None else self._values.copy()
        return {"values": values, "next": self._next, "block": self._block}

    def set_state(self, state: dict[str, Any]) -> None:
        values = state["values"]
        if values is not None:
            values = np.array(values)
            values.flags.writeable = False
        self._values, self._next, self._block = values, int(state["next"]), int(state["block"])
