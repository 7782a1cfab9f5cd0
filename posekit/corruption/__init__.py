"""Corruption models of the reward channel (SPEC section 5), one family per module.

Example:
    >>> from posekit.corruption import parse
    >>> c = parse("jitter sigma=0.05 + dropout-masked p=0.3")
    >>> [part.name for part in c.parts]
    ['jitter', 'dropout-masked']
"""

from posekit.corruption.base import (
    Clean,
    Composite,
    Corruption,
    CorruptionEpisode,
    Observed,
    compose,
)
from posekit.corruption.bias import GROUPS, Bias
from posekit.corruption.burst import BurstDropout
from posekit.corruption.confidence import ConfidenceWeighting
from posekit.corruption.dropout import RULES, Dropout
from posekit.corruption.jitter import Jitter
from posekit.corruption.text import parse

__all__ = [
    "Bias",
    "BurstDropout",
    "Clean",
    "Composite",
    "ConfidenceWeighting",
    "Corruption",
    "CorruptionEpisode",
    "Dropout",
    "GROUPS",
    "Jitter",
    "Observed",
    "RULES",
    "compose",
    "parse",
]
