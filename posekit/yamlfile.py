"""Reading a YAML (or JSON) file a user hands in: data only, no aliases, no key given twice,
at most a stated size.

``yaml.safe_load`` constructs only plain data, but it still expands aliases (nested ``*name``
references grow exponentially: a "billion laughs" file) and keeps the last of two equal keys
without a word, so a config that sets ``seeds`` twice silently runs the second list.

Example:
    >>> import tempfile, pathlib
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "twice.yaml"
    >>> _ = path.write_text("seeds: [0]\\nseeds: [1]\\n")
    >>> read_yaml(path, max_bytes=1000)
    Traceback (most recent call last):
    ...
    posekit.yamlfile.YamlRefused: ...: key 'seeds' is given twice (line 2, column 1)
"""

from __future__ import annotations

import stat
from pathlib import Path
from typing import Any

import yaml

__all__ = ["YamlRefused", "read_yaml", "parse_yaml", "shown_key"]


def shown_key(key: object) -> str:
    """A mapping key as a message names it: its ``repr``, cut to 60 characters."""
    text = repr(key)
    return text if len(text) <= 60 else f"{text[:57]}..."


class YamlRefused(ValueError):
    """A file that is not YAML data as posekit reads it; the message names the file."""


#: the tag of a merge key (``<<: {...}``)
MERGE_TAG = "tag:yaml.org,2002:merge"


class _DataLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses aliases and mapping keys given twice."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.events.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, "aliases (*name) are not allowed", event.start_mark
            )
        return super().compose_node(parent, index)

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: set[Any] = set()
            for key_node, _ in node.value:
                if key_node.tag == MERGE_TAG:  # ``<<``: the base class merges its mapping
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    twice = key in seen
                except TypeError:  # an unhashable key: the base class says so
                    continue
                if twice:
                    mark = key_node.start_mark
                    raise YamlRefused(
                        f"key {shown_key(key)} is given twice (line {mark.line + 1}, "
                        f"column {mark.column + 1})"
                    )
                seen.add(key)
        return super().construct_mapping(node, deep=deep)


def parse_yaml(text: str, name: str, what: str = "a YAML file") -> Any:
    """The data in ``text`` (``name`` labels errors); see :func:`read_yaml`."""
    loader = None
    try:
        loader = _DataLoader(text)  # checks the characters as it is made
        return loader.get_single_data()
    except YamlRefused as exc:
        raise YamlRefused(f"{name}: {exc}") from None
    except yaml.MarkedYAMLError as exc:
        raise YamlRefused(f"{name}: not valid YAML: {_one_line(exc)}") from None
    except yaml.reader.ReaderError as exc:
        char = chr(exc.character) if isinstance(exc.character, int) else exc.character
        raise YamlRefused(
            f"{name}: not valid YAML: the character {char!r} (at position {exc.position}) "
            "is not allowed"
        ) from None
    except yaml.YAMLError as exc:
        raise YamlRefused(f"{name}: not valid YAML: {exc}") from None
    except RecursionError:
        raise YamlRefused(f"{name}: nested too deeply to be {what}") from None
    finally:
        if loader is not None:
            loader.dispose()


def _one_line(exc: yaml.MarkedYAMLError) -> str:
    """``while parsing ... (line L, column C), expected ... (line L, column C)``: PyYAML's
    message without the source snippets it draws under each mark."""
    parts = []
    for said, mark in ((exc.context, exc.context_mark), (exc.problem, exc.problem_mark)):
        if said:
            where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
            parts.append(f"{said}{where}")
    return ", ".join(parts) or "a syntax error"


def read_yaml(path: str | Path, *, max_bytes: int, what: str = "a YAML file") -> Any:
    """The data in the YAML or JSON file ``path``: plain values only (nothing is constructed
    or run), no aliases, no mapping key given twice, at most ``max_bytes``.

    :param what: what the file should be, for errors ("a study config")
    :raises YamlRefused: with one line naming the file and, for a syntax error or a
        repeated key, its line and column
    """
    file = Path(path)
    try:
        info = file.stat()
        if not stat.S_ISREG(info.st_mode):
            raise YamlRefused(f"{file}: not a regular file")
        size = info.st_size
        if size > max_bytes:
            raise YamlRefused(f"{file}: {size:,} bytes; {what} is at most {max_bytes:,}")
        with open(file, "rb") as stream:
            raw = stream.read(max_bytes + 1)
    except OSError as exc:
        raise YamlRefused(f"{file}: not readable: {exc.strerror or exc}") from None
    if len(raw) > max_bytes:  # grew since stat, or not a regular file
        raise YamlRefused(f"{file}: more than {max_bytes:,} bytes; {what} is at most that")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise YamlRefused(f"{file}: not a text file (UTF-8): {exc}") from None
    return parse_yaml(text, str(file), what)
