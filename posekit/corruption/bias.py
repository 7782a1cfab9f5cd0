"""Bias: a constant offset on a group of keypoints (a camera or labelling bias)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from posekit.corruption.base import Corruption, CorruptionEpisode, Observed, _check_finite
from posekit.errors import PosekitError
from posekit.keypoints import KeypointSpec

__all__ = ["Bias", "GROUPS"]

#: Groups a bias can target; which of them an env has is in its keypoint spec.
GROUPS = ("feet", "arms")


@dataclass(frozen=True)
class Bias(Corruption):
    """Every coordinate of every keypoint in ``group`` is shifted by ``b`` (metres).

    :param b: the offset added to both x and z
    :param group: ``feet`` (all three envs) or ``arms`` (Humanoid only)

    Example:
        >>> Bias(0.05, "feet").text()
        'bias-feet b=0.05'
    """

    family: ClassVar[str] = "bias"
    examples: ClassVar[tuple[str, ...]] = ("bias-feet b=0.05", "bias-arms b=-0.1")
    variants: ClassVar[dict[str, tuple[str, ...]]] = {"group": GROUPS}

    b: float
    group: str = "feet"

    def __post_init__(self) -> None:
        _check_finite("bias b", self.b)
        if self.group not in GROUPS:
            raise PosekitError(
                f"unknown keypoint group {self.group!r}; groups are {', '.join(GROUPS)}"
            )

    def check(self, spec: KeypointSpec) -> None:
        spec.group_indices(self.group)

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        offset = np.zeros((spec.num_keypoints, 2))
        offset[list(spec.group_indices(self.group))] = self.b
        return _BiasEpisode(offset)


class _BiasEpisode(CorruptionEpisode):
    def __init__(self, offset: np.ndarray) -> None:
        self.offset = offset

    def __call__(self, observed: Observed) -> Observed:
        return Observed(observed.keypoints + self.offset, observed.confidence)

    def get_state(self) -> dict[str, Any]:
        return {"offset": self.offset.copy()}

    def set_state(self, state: dict[str, Any]) -> None:
        self.offset = np.array(state["offset"], dtype=float)
