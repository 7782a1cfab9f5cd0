"""The file ``posekit score --config`` reads (a keypoint mapping, keypoint names, a body set)."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, ValidationError

from posekit.errors import PosekitError
from posekit.validation import format_validation_error
from posekit.yamlfile import YamlRefused, read_yaml

#: the largest score config file read, in bytes
MAX_SCORE_CONFIG_BYTES = 1_000_000


class ScoreConfig(BaseModel):
    """What ``posekit score --config FILE`` reads (YAML or JSON); every key optional.

    :param map: track keypoint name -> reference keypoint name (null or "" drops it)
    :param names: the track's keypoint names, for COCO JSON without them
    :param reference_names: the reference's keypoint names, for COCO JSON without them
    :param body_set: an env id (``Humanoid-v5``) whose body names the reference's must be
    """

    model_config = ConfigDict(extra="forbid")

    map: dict[str, str | None] = {}
    names: list[str] | None = None
    reference_names: list[str] | None = None
    body_set: str | None = None


def load_score_config(path: str | Path) -> ScoreConfig:
    """Read a :class:`ScoreConfig` file (data only: no aliases, no key given twice, at most
    :data:`MAX_SCORE_CONFIG_BYTES`); errors name the file and the key."""
    path = Path(path)
    if not path.exists():
        raise PosekitError(f"--config {str(path)!r}: no such file")
    try:
        data = read_yaml(path, max_bytes=MAX_SCORE_CONFIG_BYTES, what="a score config")
    except YamlRefused as exc:
        raise PosekitError(f"--config {exc}") from None
    try:
        return ScoreConfig.model_validate({} if data is None else data)
    except ValidationError as exc:
        raise PosekitError(
            format_validation_error(
                exc, str(path), heading=f"{path} is not a valid score config:", model=ScoreConfig
            )
        ) from None
