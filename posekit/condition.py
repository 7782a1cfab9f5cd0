"""A study condition: a corruption and the channel it corrupts.

The reference setting corrupts only the keypoints that feed the reward (channel ``reward``,
written without a prefix). A condition may instead corrupt the keypoints the policy observes
(``observation: ...``, which needs a cell group with ``observe: keypoints``) or both
(``both: ...``). Under ``both`` the reward and the observation see the same corrupted
keypoints, one stream of draws, as they would from one pose estimator.

Example:
    >>> c = parse_condition("observation: dropout-zero p=0.3")
    >>> c.channel, c.reward.text(), c.observation.text()
    ('observation', 'clean', 'dropout-zero p=0.3')
    >>> parse_condition("reward: jitter sigma=0.05").text()
    'jitter sigma=0.05'
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from dataclasses import fields as dataclass_fields
from typing import Annotated, Literal, TypeVar

from pydantic import PlainSerializer, PlainValidator, WithJsonSchema

from posekit.corruption import Clean, Corruption, parse
from posekit.errors import PosekitError

__all__ = [
    "CHANNELS",
    "Channel",
    "Condition",
    "ConditionField",
    "Pattern",
    "PatternField",
    "parse_condition",
    "parse_pattern",
]

T = TypeVar("T")

Channel = Literal["reward", "observation", "both"]
CHANNELS: tuple[Channel, ...] = ("reward", "observation", "both")


@dataclass(frozen=True)
class Condition:
    """``corruption`` applied to ``channel``."""

    corruption: Corruption
    channel: Channel = "reward"

    @property
    def reward(self) -> Corruption:
        """What the reward's keypoints go through."""
        return self.corruption if self.channel != "observation" else Clean()

    @property
    def observation(self) -> Corruption:
        """What the observed keypoints go through."""
        return self.corruption if self.channel != "reward" else Clean()

    @property
    def observes(self) -> bool:
        """Whether the condition corrupts the observation (so needs observed keypoints)."""
        return self.channel != "reward" and self.corruption.text() != "clean"

    def text(self) -> str:
        """The canonical text form (``reward:`` is left out); :func:`parse_condition` reads it."""
        body = self.corruption.text()
        return body if self.channel == "reward" or body == "clean" else f"{self.channel}: {body}"

    def __str__(self) -> str:
        return self.text()

    @property
    def family(self) -> str:
        """The condition without its numbers: ``observation: dropout-zero``,
        ``jitter + dropout-masked``."""
        body = " + ".join(part.name for part in self.corruption.parts) or "clean"
        return body if self.channel == "reward" or body == "clean" else f"{self.channel}: {body}"

    @property
    def fields(self) -> tuple[tuple[str, float], ...]:
        """The numbers of its parts, in order: ``burst-masked p=0.3 length=10`` ->
        ``(("p", 0.3), ("length", 10.0))``."""
        return tuple(
            (f.name, float(getattr(part, f.name)))
            for part in self.corruption.parts
            # every concrete Corruption is a dataclass
            for f in dataclass_fields(part)  # type: ignore[arg-type]
            if f.name not in part.variants
        )


def _split_channel(text: str) -> tuple[str, str]:
    """``observation: dropout-zero p=0.3`` -> ``("observation", "dropout-zero p=0.3")``; a
    text with no channel is the reward's. The channel is not checked here."""
    head, sep, rest = text.partition(":")
    return (head.strip(), rest.strip()) if sep else ("reward", text.strip())


def parse_condition(text: str) -> Condition:
    """``[CHANNEL:] CORRUPTION``; raises :class:`PosekitError` on anything else."""
    if not isinstance(text, str):
        raise PosekitError(f"a condition must be a string, got {text!r}")
    channel, body = _split_channel(text)
    for known in CHANNELS:
        if channel == known:
            return Condition(parse(body), known)
    raise PosekitError(
        f"unknown channel {channel!r} in {text!r}; channels are {', '.join(CHANNELS)}"
    )


def _parsed(kind: type[T], parse: Callable[[str], T]) -> Callable[[object], T]:
    """A pydantic validator: a ``kind`` as given, or ``parse`` of a text (its errors as
    ``ValueError``, which pydantic reports with the field's place)."""

    def validate(value: object) -> T:
        if isinstance(value, kind):
            return value
        try:
            return parse(value)  # type: ignore[arg-type]
        except PosekitError as exc:
            raise ValueError(str(exc)) from None

    return validate


#: a :class:`Condition` as a field of a pydantic model: given and stored as its text form,
#: parsed once when the model is made, an object from then on
ConditionField = Annotated[
    Condition,
    PlainValidator(_parsed(Condition, parse_condition)),
    PlainSerializer(lambda condition: condition.text(), return_type=str),
    WithJsonSchema({"type": "string"}),
]


@dataclass(frozen=True)
class Pattern:
    """A condition, or a family standing for every condition of it (``bias-arms`` for each
    ``bias-arms b=...``, ``observation: dropout-masked``), as a report config names them.

    :param text: the canonical text (:meth:`Condition.text`, or :attr:`Condition.family`'s
        form for a family)
    :param condition: the condition; ``None`` for a family
    :param channel: the channel it names
    :param families: the name of each of its parts as its family writes it
        (``detector-fitted-zero``, ``jitter``), in order; none for ``clean``
    """

    text: str
    condition: Condition | None
    channel: Channel
    families: tuple[str, ...]

    def matches(self, condition: Condition) -> bool:
        """Whether ``condition`` is this one, or of this family.

        Example:
            >>> family = parse_pattern("bias-arms")
            >>> family.matches(parse_condition("bias-arms b=0.1")), family.condition
            (True, None)
            >>> parse_pattern("dropout-zero p=0.3").matches(parse_condition("dropout-zero p=0.5"))
            False
        """
        return condition.text() == self.text or condition.family == self.text

    def __str__(self) -> str:
        return self.text


def parse_pattern(text: str) -> Pattern:
    """A condition in its text form, or a family name with its channel, as
    :class:`Pattern`; raises :class:`PosekitError` on anything else.

    Example:
        >>> family = parse_pattern("observation:  dropout-masked")
        >>> family.text, family.channel, family.families
        ('observation: dropout-masked', 'observation', ('dropout-masked',))
        >>> parse_pattern("reward: jitter sigma=0.05").condition
        Condition(corruption=Jitter(sigma=0.05), channel='reward')
        >>> parse_pattern("obsrvation: jitter")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        posekit.errors.PosekitError: 'obsrvation: jitter': unknown channel 'obsrvation'; ...
    """
    from posekit.corruption.text import family_named, split_parts

    if not isinstance(text, str):
        raise PosekitError(f"a condition or family must be a string, got {text!r}")
    channel, body = _split_channel(text)
    if channel not in CHANNELS:
        raise PosekitError(
            f"{text!r}: unknown channel {channel!r}; channels are {', '.join(CHANNELS)}"
        )
    parts = [" ".join(tokens) for tokens in split_parts(body)]
    if parts == ["clean"]:
        return Pattern("clean", parse_condition("clean"), "reward", ())
    names = []
    for part in parts:  # a family's name as it writes it: a bare variant by its bare name
        found = family_named(part)
        if found is not None:
            cls, variant = found
            names.append(cls.family if cls.bare and variant == cls.bare else part)
    if len(names) == len(parts):
        joined = " + ".join(names)
        text = joined if channel == "reward" else f"{channel}: {joined}"
        return Pattern(text, None, channel, tuple(names))
    try:
        condition = parse_condition(text)
    except PosekitError as exc:
        raise PosekitError(f"{text!r} is neither a condition nor a family: {exc}") from None
    written = tuple(part.name for part in condition.corruption.parts)
    return Pattern(condition.text(), condition, condition.channel, written)


#: a :class:`Pattern` as a field of a pydantic model, given and stored as its text
PatternField = Annotated[
    Pattern,
    PlainValidator(_parsed(Pattern, parse_pattern)),
    PlainSerializer(lambda pattern: pattern.text, return_type=str),
    WithJsonSchema({"type": "string"}),
]
