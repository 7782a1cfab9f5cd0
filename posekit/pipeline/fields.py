"""What the study config and the report config share: the base of their models (frozen, no
keys beyond the declared ones) and the check of an env name."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from posekit.keypoints import known_envs


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _is_none(value: object) -> bool:
    return value is None


def _known_env(env: str) -> str:
    if env not in known_envs():
        raise ValueError(f"unknown env {env!r}; known envs are {', '.join(known_envs())}")
    return env
