"""Corruption models of the reward channel, one family per module (docs/method.md).

Example:
    >>> from posekit.corruption import parse
    >>> c = parse("jitter sigma=0.05 + dropout-masked p=0.3")
    >>> [part.name for part in c.parts]
    ['jitter', 'dropout-masked']

A family is registered by defining it: a module of this package that defines a subclass of
:class:`Corruption` with a ``family`` is imported here by discovery, and the class registers
itself in :data:`FAMILIES`, which the parser looks names up in. Every registered family class
is exported here under its class name (``from posekit.corruption import Swap``), found at
run time; code that a type checker reads imports a family from its module
(``from posekit.corruption.swap import Swap``).
"""

import importlib
import pkgutil

from posekit.corruption.base import (
    FAMILIES,
    Clean,
    Composite,
    Corruption,
    CorruptionEpisode,
    Observed,
    compose,
)
from posekit.corruption.bias import GROUPS
from posekit.corruption.dropout import RULES
from posekit.corruption.text import known_names, parse

for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")
globals().update({cls.__name__: cls for cls in FAMILIES.values()})

__all__ = [
    "Clean",
    "Composite",
    "Corruption",
    "CorruptionEpisode",
    "FAMILIES",
    "GROUPS",
    "Observed",
    "RULES",
    "compose",
    "known_names",
    "parse",
    *sorted(cls.__name__ for cls in FAMILIES.values()),
]
