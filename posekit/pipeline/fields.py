"""What the study config and the report config share: the base of their models (frozen, no
keys beyond the declared ones) and the checks of an env name and a condition or family text."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from posekit.condition import parse_condition
from posekit.errors import PosekitError
from posekit.keypoints import known_envs


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _is_none(value: object) -> bool:
    return value is None


def _known_env(env: str) -> str:
    if env not in known_envs():
        raise ValueError(f"unknown env {env!r}; known envs are {', '.join(known_envs())}")
    return env


def _condition_or_family(text: str) -> str:
    """A condition in its text form, or a family name (``bias-arms``: every level of it), with
    its channel as :meth:`Condition.text` writes it (``reward:`` is dropped).

    Example:
        >>> _condition_or_family("observation:  dropout-masked")
        'observation: dropout-masked'
        >>> _condition_or_family("reward: jitter")
        'jitter'
        >>> _condition_or_family("obsrvation: jitter")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: 'obsrvation: jitter': unknown channel 'obsrvation'; channels are ...
    """
    from posekit.condition import CHANNELS, split_channel
    from posekit.corruption.text import known_names, split_parts

    channel, body = split_channel(text)
    if channel not in CHANNELS:
        raise ValueError(
            f"{text!r}: unknown channel {channel!r}; channels are {', '.join(CHANNELS)}"
        )
    parts = [" ".join(tokens) for tokens in split_parts(body)]
    if all(p == "clean" or p in known_names() for p in parts):
        joined = " + ".join(parts)
        return joined if channel == "reward" or joined == "clean" else f"{channel}: {joined}"
    try:
        return parse_condition(text).text()
    except PosekitError as exc:
        raise ValueError(f"{text!r} is neither a condition nor a family: {exc}") from None
