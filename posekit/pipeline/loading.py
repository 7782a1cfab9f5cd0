"""Reading a study config: a YAML file, safely (data only, no aliases, bounded size), or a
profile shipped with posekit.

Example:
    >>> cfg = load_profile("smoke")
    >>> cfg.name, len(cfg.cells()) > 0
    ('smoke', True)
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from posekit.errors import ConfigError
from posekit.pipeline.config import StudyConfig

#: the largest study config file read, in bytes
MAX_CONFIG_BYTES = 1_000_000

__all__ = ["load_config", "load_profile", "profile_names", "MAX_CONFIG_BYTES"]


class _NoAliasLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses aliases (``*name``): a config is data written out, and
    nested aliases expand exponentially (a "billion laughs" file)."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.events.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, "aliases (*name) are not allowed in a study config", event.start_mark
            )
        return super().compose_node(parent, index)


def load_config(path: str | Path) -> StudyConfig:
    """Read and validate a study YAML (safe loading: data only, nothing evaluated; no
    aliases; at most :data:`MAX_CONFIG_BYTES`).

    A YAML syntax error names the file, its line and column.
    """
    file = Path(path)
    if not file.is_file():
        raise ConfigError(f"config file {str(file)!r} does not exist")
    size = file.stat().st_size
    if size > MAX_CONFIG_BYTES:
        raise ConfigError(f"{file}: {size:,} bytes; a study config is at most {MAX_CONFIG_BYTES:,}")
    try:
        with open(file, encoding="utf-8") as stream:  # a stream: errors name its file
            data = yaml.load(stream, Loader=_NoAliasLoader)  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as exc:
        raise ConfigError(f"{file}: not valid YAML: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{file}: not a text file (UTF-8): {exc}") from None
    except RecursionError:
        raise ConfigError(f"{file}: nested too deeply to be a study config") from None
    try:
        return StudyConfig.from_dict(data, str(file))
    except RecursionError:
        raise ConfigError(f"{file}: nested too deeply to be a study config") from None


def profile_names() -> list[str]:
    folder = resources.files("posekit") / "profiles"
    names = (p.name for p in folder.iterdir())
    return sorted(n.removesuffix(".yaml") for n in names if n.endswith(".yaml"))


def load_profile(name: str) -> StudyConfig:
    """A profile shipped with the package (:func:`profile_names`: ``smoke``, ``quick``, ``paper``,
    ``beyond``, ``detector``)."""
    if name not in profile_names():
        raise ConfigError(f"unknown profile {name!r}; profiles are {', '.join(profile_names())}")
    text = (resources.files("posekit") / "profiles" / f"{name}.yaml").read_text()
    return StudyConfig.from_dict(yaml.safe_load(text), f"profile {name}")
