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

from dataclasses import dataclass
from dataclasses import fields as dataclass_fields
from typing import Annotated, Literal

from pydantic import PlainSerializer, PlainValidator, WithJsonSchema

from posekit.corruption import Clean, Corruption, parse
from posekit.errors import PosekitError

__all__ = [
    "CHANNELS",
    "Channel",
    "Condition",
    "ConditionField",
    "parse_condition",
    "split_channel",
]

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


def split_channel(text: str) -> tuple[str, str]:
    """``observation: dropout-zero p=0.3`` -> ``("observation", "dropout-zero p=0.3")``; a
    text with no channel is the reward's. The channel is not checked here."""
    head, sep, rest = text.partition(":")
    return (head.strip(), rest.strip()) if sep else ("reward", text.strip())


def parse_condition(text: str) -> Condition:
    """``[CHANNEL:] CORRUPTION``; raises :class:`PosekitError` on anything else."""
    if not isinstance(text, str):
        raise PosekitError(f"a condition must be a string, got {text!r}")
    channel, body = split_channel(text)
    for known in CHANNELS:
        if channel == known:
            return Condition(parse(body), known)
    raise PosekitError(
        f"unknown channel {channel!r} in {text!r}; channels are {', '.join(CHANNELS)}"
    )


def _validate(value: object) -> Condition:
    if isinstance(value, Condition):
        return value
    try:
        return parse_condition(value)  # type: ignore[arg-type]
    except PosekitError as exc:
        raise ValueError(str(exc)) from None


#: a :class:`Condition` as a field of a pydantic model: given and stored as its text form,
#: parsed once when the model is made, an object from then on
ConditionField = Annotated[
    Condition,
    PlainValidator(_validate),
    PlainSerializer(lambda condition: condition.text(), return_type=str),
    WithJsonSchema({"type": "string"}),
]
