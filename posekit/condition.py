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
from typing import Literal

from posekit.corruption import Clean, Corruption, parse
from posekit.errors import PosekitError

__all__ = ["CHANNELS", "Channel", "Condition", "parse_condition"]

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
        body = self.corruption.text()
        return body if self.channel == "reward" or body == "clean" else f"{self.channel}: {body}"


def parse_condition(text: str) -> Condition:
    """``[CHANNEL:] CORRUPTION``; raises :class:`PosekitError` on anything else."""
    if not isinstance(text, str):
        raise PosekitError(f"a condition must be a string, got {text!r}")
    head, sep, rest = text.partition(":")
    if not sep:
        return Condition(parse(text))
    for channel in CHANNELS:
        if head.strip() == channel:
            return Condition(parse(rest.strip()), channel)
    raise PosekitError(
        f"unknown channel {head.strip()!r} in {text!r}; channels are {', '.join(CHANNELS)}"
    )
