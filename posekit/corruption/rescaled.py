"""Rescaled dropout: masked dropout whose error is put back on the clean error's scale.

Under ``dropout-masked`` the error is a weighted mean over the visible keypoints, while the
clean error is a weighted sum over all of them, so the masked reward is at least the clean
one for every pose. ``dropout-rescaled`` multiplies the masked mean by the sum of all the
keypoint weights, ``E = (sum_k w_k) * sum_k c_k w_k d_k / sum_k c_k w_k``: the weighted mean
of the visible keypoints' squared distances standing in for every keypoint's, which
estimates the clean sum under random dropout (it equals it when every keypoint is visible).
The visibility draws are those of ``dropout-masked`` with the same ``p`` and generator, so
the two rules see the same keypoints go missing and differ only in the error's scale.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from posekit.corruption.base import Corruption, CorruptionEpisode, check_probability
from posekit.corruption.dropout import Dropout
from posekit.keypoints import KeypointSpec

__all__ = ["RescaledDropout"]


@dataclass(frozen=True)
class RescaledDropout(Corruption):
    """Each keypoint is missing with probability ``p``, independently per step; the error is
    the weighted mean over the visible keypoints times the sum of the weights.

    :param p: probability that a keypoint is missing at a step

    Example:
        >>> RescaledDropout(0.3).text()
        'dropout-rescaled p=0.3'
    """

    family: ClassVar[str] = "dropout-rescaled"
    examples: ClassVar[tuple[str, ...]] = ("dropout-rescaled p=0.3",)
    rescales: ClassVar[bool] = True

    p: float

    def __post_init__(self) -> None:
        check_probability("dropout-rescaled p", self.p)

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        return Dropout(self.p, "masked").start(spec, rng, initial)
