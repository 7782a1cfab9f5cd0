"""Reading a study config: a YAML file, safely (data only, no aliases, no key given twice,
bounded size, :mod:`posekit.yamlfile`), or a profile shipped with posekit.

Example:
    >>> cfg = load_profile("smoke")
    >>> cfg.name, len(cfg.cells()) > 0
    ('smoke', True)
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from posekit.errors import ConfigError
from posekit.pipeline.config import StudyConfig
from posekit.yamlfile import YamlRefused, parse_yaml, read_yaml

#: the largest study config file read, in bytes
MAX_CONFIG_BYTES = 1_000_000

__all__ = ["load_config", "load_profile", "profile_names", "MAX_CONFIG_BYTES"]


def load_config(path: str | Path) -> StudyConfig:
    """Read and validate a study YAML (safe loading: data only, nothing evaluated; no
    aliases; no key given twice; at most :data:`MAX_CONFIG_BYTES`).

    A YAML syntax error names the file, its line and column.
    """
    file = Path(path)
    if not file.exists():
        raise ConfigError(f"config file {str(file)!r} does not exist")
    try:
        data = read_yaml(file, max_bytes=MAX_CONFIG_BYTES, what="a study config")
    except YamlRefused as exc:
        raise ConfigError(str(exc)) from None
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
    return StudyConfig.from_dict(parse_yaml(text, f"profile {name}"), f"profile {name}")
