"""Parse the text form of a condition back into a corruption object.

Grammar: ``clean``, or one or more parts joined by `` + ``, each part a name followed by
``key=value`` parameters, e.g. ``jitter sigma=0.05 + dropout-masked p=0.3``. Names:
``jitter``, ``dropout-{zero,hold,masked}``, ``burst-{zero,hold,masked}``,
``bias-{feet,arms}``, ``confidence``. ``parse(c.text()) == c`` for every corruption ``c``.

Example:
    >>> parse("dropout-zero p=0.3")
    Dropout(p=0.3, rule='zero')
    >>> parse("dropout-zero p=0.3").text()
    'dropout-zero p=0.3'
"""

from __future__ import annotations

import math
from collections.abc import Callable

from posekit.corruption.base import Clean, Corruption, compose
from posekit.corruption.bias import GROUPS, Bias
from posekit.corruption.burst import BurstDropout
from posekit.corruption.confidence import ConfidenceWeighting
from posekit.corruption.dropout import RULES, Dropout
from posekit.corruption.jitter import Jitter
from posekit.errors import PosekitError

__all__ = ["parse", "FAMILIES"]

# name -> (constructor taking the parsed numbers, the parameter names it requires)
_Factory = tuple[Callable[..., Corruption], tuple[str, ...]]
FAMILIES: dict[str, _Factory] = {
    "jitter": (lambda sigma: Jitter(sigma), ("sigma",)),
    "confidence": (lambda sigma: ConfidenceWeighting(sigma), ("sigma",)),
    **{f"dropout-{r}": ((lambda p, r=r: Dropout(p, r)), ("p",)) for r in RULES},
    **{
        f"burst-{r}": ((lambda p, length, r=r: BurstDropout(p, length, r)), ("p", "length"))
        for r in RULES
    },
    **{f"bias-{g}": ((lambda b, g=g: Bias(b, g)), ("b",)) for g in GROUPS},
}


def parse(text: str) -> Corruption:
    """Parse a condition's text form; raises :class:`PosekitError` on anything else."""
    if not isinstance(text, str):
        raise PosekitError(f"a condition must be a string, got {text!r}")
    tokens = text.split()
    if tokens == ["clean"]:
        return Clean()
    if not tokens:
        raise PosekitError("empty condition; write 'clean' for no corruption")
    parts: list[list[str]] = [[]]
    for token in tokens:
        if token == "+":
            parts.append([])
        else:
            parts[-1].append(token)
    return compose(*(_parse_part(part, text) for part in parts))


def _parse_part(tokens: list[str], text: str) -> Corruption:
    if not tokens:
        raise PosekitError(f"empty part in condition {text!r} (a '+' with nothing on one side)")
    name, *assignments = tokens
    if name not in FAMILIES:
        raise PosekitError(
            f"unknown corruption {name!r} in {text!r}; known: clean, {', '.join(FAMILIES)}"
        )
    factory, required = FAMILIES[name]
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
    return factory(**values)
