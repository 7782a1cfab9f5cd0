"""Parse the text form of a condition back into a corruption object.

Grammar: ``clean``, or one or more parts joined by `` + ``, each part a name followed by
``key=value`` parameters, e.g. ``jitter sigma=0.05 + dropout-masked p=0.3``. The names are
those the registered families write (:data:`posekit.corruption.base.FAMILIES`;
:func:`known_names` lists them, and each family's ``examples`` show its text forms).
``parse(c.text()) == c`` for every corruption ``c``.

Example:
    >>> parse("dropout-zero p=0.3")
    Dropout(p=0.3, rule='zero')
    >>> parse("dropout-zero p=0.3").text()
    'dropout-zero p=0.3'
"""

from __future__ import annotations

import math
from dataclasses import fields

from posekit.corruption.base import FAMILIES, Clean, Corruption, compose
from posekit.errors import PosekitError

__all__ = ["family_named", "known_names", "parse", "split_parts"]


def known_names() -> list[str]:
    """Every first word the registered families write: a family's bare variant by its bare
    name (``detector-fitted``; ``detector-fitted-masked`` parses as the same)."""
    names = []
    for family, cls in sorted(FAMILIES.items()):
        if not cls.variants or cls.bare:
            names.append(family)
        for field, values in cls.variants.items():
            names += [f"{family}-{value}" for value in values if value != cls.bare.get(field)]
    return names


def family_named(name: str) -> tuple[type[Corruption], dict[str, str]] | None:
    """The registered family that writes its first word as ``name``, with its variant."""
    for family, cls in FAMILIES.items():
        if (not cls.variants or cls.bare) and name == family:
            return cls, dict(cls.bare)
        for field, values in cls.variants.items():
            for value in values:
                if name == f"{family}-{value}":
                    return cls, {field: value}
    return None


def _numbers(cls: type[Corruption]) -> tuple[str, ...]:
    """The fields a family's text form gives as ``key=NUMBER``, in declaration order."""
    # every registered family is a dataclass; the abstract base ``Corruption`` is not one
    return tuple(f.name for f in fields(cls) if f.name not in cls.variants)  # type: ignore[arg-type]


def parse(text: str) -> Corruption:
    """Parse a condition's text form; raises :class:`PosekitError` on anything else."""
    if not isinstance(text, str):
        raise PosekitError(f"a condition must be a string, got {text!r}")
    parts = split_parts(text)
    if parts == [["clean"]]:
        return Clean()
    if parts == [[]]:
        raise PosekitError("empty condition; write 'clean' for no corruption")
    return compose(*(_parse_part(part, text) for part in parts))


def split_parts(text: str) -> list[list[str]]:
    """The tokens of each `` + ``-joined part: ``"jitter sigma=0.1 + swap"`` ->
    ``[["jitter", "sigma=0.1"], ["swap"]]`` (nothing is checked here)."""
    parts: list[list[str]] = [[]]
    for token in text.split():
        if token == "+":
            parts.append([])
        else:
            parts[-1].append(token)
    return parts


def _parse_part(tokens: list[str], text: str) -> Corruption:
    if not tokens:
        raise PosekitError(f"empty part in condition {text!r} (a '+' with nothing on one side)")
    name, *assignments = tokens
    found = family_named(name)
    if found is None:
        raise PosekitError(
            f"unknown corruption {name!r} in {text!r}; known: clean, {', '.join(known_names())}"
        )
    cls, variant = found
    required = _numbers(cls)
    values: dict[str, float] = {}
    for assignment in assignments:
        key, sep, raw = assignment.partition("=")
        if not sep or key not in required:
            raise PosekitError(
                f"bad parameter {assignment!r} for {name} in {text!r}; "
                f"it takes {' '.join(k + '=NUMBER' for k in required)}"
            )
        if key in values:
            raise PosekitError(f"parameter {key} given twice for {name} in {text!r}")
        try:
            value = float(raw)
        except ValueError:
            raise PosekitError(f"{key}={raw!r} in {text!r} is not a number") from None
        if not math.isfinite(value):
            raise PosekitError(f"{key}={raw!r} in {text!r} must be finite")
        values[key] = value
    absent = [k for k in required if k not in values]
    if absent:
        raise PosekitError(f"{name} in {text!r} needs {' '.join(k + '=NUMBER' for k in absent)}")
    return cls(**values, **variant)
