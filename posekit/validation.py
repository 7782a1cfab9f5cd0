"""How a study config is checked beyond its types, and how a validation error is shown: one
line per error, with the field's path and the nearest allowed key."""

from __future__ import annotations

import difflib
import types
from typing import Any, Union, get_args, get_origin

from pydantic import BaseModel, ValidationError

__all__ = ["MAX_LAYERS", "MAX_WIDTH", "check_net_arch", "format_validation_error"]

#: the layers and widths a network may have, in a study config or in a user's SB3 zip
MAX_LAYERS, MAX_WIDTH = 8, 4096


def format_validation_error(
    exc: ValidationError,
    source: str,
    *,
    heading: str | None = None,
    model: type[BaseModel] | None = None,
    names: dict[str, str] | None = None,
) -> str:
    """One line per error: the field's path, what is wrong, the value given; for a key that
    is not allowed, the nearest allowed one (``seedz: ... did you mean 'seeds'?``).

    :param heading: the first line (default: ``{source} is not a valid study config:``)
    :param model: the model validated, for the allowed keys (none given: no suggestion)
    :param names: how to show a path's first field (``{"rates": "--rates"}`` for a command's
        arguments)
    """
    lines = [heading or f"{source} is not a valid study config:"]
    for error in exc.errors():
        loc = list(error["loc"])
        if loc and names and str(loc[0]) in names:
            loc[0] = names[str(loc[0])]
        path = ".".join(str(part) for part in loc) or "(top level)"
        message = error["msg"].removeprefix("Value error, ")
        if error["type"] == "extra_forbidden" and error["loc"] and model is not None:
            allowed = _allowed_keys(model, list(error["loc"][:-1]))
            nearest = difflib.get_close_matches(str(error["loc"][-1]), allowed, n=1, cutoff=0.6)
            if nearest:
                message += f"; did you mean {nearest[0]!r}?"
            elif allowed:
                message += f"; allowed here: {', '.join(allowed)}"
        given = error.get("input")
        shown = "" if isinstance(given, dict | list) else f" (given: {given!r})"
        lines.append(f"  {path}: {message}{shown}")
    return "\n".join(lines)


def _allowed_keys(model: type[BaseModel], loc: list[Any]) -> list[str]:
    """The field names allowed at ``loc`` (a path of field names, list indexes and mapping
    keys) inside ``model``; empty if the path leads to no model."""
    current: Any = model
    for part in loc:
        current = _inner(current, part)
        if current is None:
            return []
    current = _model_in(current)
    return list(current.model_fields) if current is not None else []


def _inner(annotation: Any, part: Any) -> Any:
    """The type one step down ``annotation``: a model's field, a list's item, a dict's value."""
    model = _model_in(annotation)
    if model is not None:
        if not isinstance(part, str) or part not in model.model_fields:
            return None
        return model.model_fields[part].annotation
    for arg in _alternatives(annotation):
        origin = get_origin(arg)
        if origin in (list, tuple, set, frozenset) and get_args(arg):
            return get_args(arg)[0]
        if origin is dict and len(get_args(arg)) == 2:
            return get_args(arg)[1]
    return None


def _alternatives(annotation: Any) -> tuple[Any, ...]:
    """The members of a union (``X | None``), or the annotation alone."""
    if get_origin(annotation) in (Union, types.UnionType):
        return tuple(a for a in get_args(annotation) if a is not type(None))
    return (annotation,)


def _model_in(annotation: Any) -> type[BaseModel] | None:
    for arg in _alternatives(annotation):
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            return arg
    return None


def _refuse_booleans(model: type[BaseModel], data: Any, loc: list[str]) -> None:
    """Raise where ``data`` gives ``true``/``false`` for a numeric field of ``model`` (pydantic
    would read them as 1 and 0), in nested models, lists and mappings too."""
    if not isinstance(data, dict):
        return
    for name, field in model.model_fields.items():
        if name not in data:
            continue
        _refuse_in(field.annotation, data[name], [*loc, name])


def _refuse_in(annotation: Any, value: Any, loc: list[str]) -> None:
    options = _alternatives(annotation)
    numeric = any(a in (int, float) for a in options)
    if isinstance(value, bool) and numeric and bool not in options:
        raise ValueError(f"{'.'.join(loc)}: a number is meant, got {str(value).lower()}")
    for option in options:
        nested = _model_in(option)
        if nested is not None and isinstance(value, dict):
            _refuse_booleans(nested, value, loc)
        args = get_args(option)
        origin = get_origin(option)
        if origin is list and args and isinstance(value, list):
            for i, item in enumerate(value):
                _refuse_in(args[0], item, [*loc, str(i)])
        if origin is dict and len(args) == 2 and isinstance(value, dict):
            for key, item in value.items():
                _refuse_in(args[1], item, [*loc, str(key)])


def check_net_arch(
    where: str, arch: Any, heads: tuple[str, ...] = ("pi", "vf"), least: int = 1
) -> None:
    """Raise ``ValueError`` unless ``arch`` is a ``net_arch``: a list of widths, or a mapping
    of ``heads`` to such lists, of ``least`` to :data:`MAX_LAYERS` layers of 1 to
    :data:`MAX_WIDTH` units (SB3 takes no layer, a linear head, which a zip may hold)."""
    if arch is None:
        return
    parts = arch.items() if isinstance(arch, dict) else [("", arch)]
    for key, widths in parts:
        name = f"{where}.{key}" if key else where
        if isinstance(arch, dict) and key not in heads:
            keys = f"{', '.join(heads[:-1])} and {heads[-1]}"
            raise ValueError(f"{name}: net_arch keys are {keys}")
        if not isinstance(widths, list) or not least <= len(widths) <= MAX_LAYERS:
            raise ValueError(f"{name}: a list of {least} to {MAX_LAYERS} layer widths")
        for w in widths:
            if isinstance(w, bool) or not isinstance(w, int) or not 0 < w <= MAX_WIDTH:
                raise ValueError(
                    f"{name}: layer widths are integers in 1..{MAX_WIDTH}, got {str(w)[:40]!r}"
                )
