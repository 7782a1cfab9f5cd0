"""Confidence weighting: a pose estimator that reports how sure it is (beyond the reference study).

Model (our choice, docs/method.md): at every step each keypoint draws a confidence
``c ~ U(0, 1)``; its position error grows as confidence falls,
``p~ = p + N(0, (sigma * (1 - c))^2)``; and the reward weights it by its confidence,
``w_k -> w_k * c``, in the weighted-mean form (masking is the binary case ``c in {0, 1}``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from posekit.corruption.base import (
    Corruption,
    CorruptionEpisode,
    Observed,
    check_non_negative,
    merge_confidence,
    rng_state,
    set_rng_state,
)
from posekit.keypoints import KeypointSpec

__all__ = ["ConfidenceWeighting"]


@dataclass(frozen=True)
class ConfidenceWeighting(Corruption):
    """Confidence-dependent noise, with the reward weighting each keypoint by its confidence.

    :param sigma: noise standard deviation at confidence 0 (metres)

    Example:
        >>> ConfidenceWeighting(0.1).text()
        'confidence sigma=0.1'
    """

    family: ClassVar[str] = "confidence"
    examples: ClassVar[tuple[str, ...]] = ("confidence sigma=0.1",)

    sigma: float

    def __post_init__(self) -> None:
        check_non_negative("confidence sigma", self.sigma)

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        conf_rng, noise_rng = rng.spawn(2)
        return _ConfidenceEpisode(self.sigma, conf_rng, noise_rng)


class _ConfidenceEpisode(CorruptionEpisode):
    def __init__(
        self, sigma: float, conf_rng: np.random.Generator, noise_rng: np.random.Generator
    ) -> None:
        self.sigma, self.conf_rng, self.noise_rng = sigma, conf_rng, noise_rng

    def __call__(self, observed: Observed) -> Observed:
        p = observed.keypoints
        c = self.conf_rng.random(p.shape[:2])
        noise = self.noise_rng.normal(0.0, 1.0, size=p.shape) * (self.sigma * (1.0 - c))[..., None]
        return Observed(p + noise, merge_confidence(observed.confidence, c))

    def get_state(self) -> dict[str, Any]:
        return {"conf_rng": rng_state(self.conf_rng), "noise_rng": rng_state(self.noise_rng)}

    def set_state(self, state: dict[str, Any]) -> None:
        set_rng_state(self.conf_rng, state["conf_rng"])
        set_rng_state(self.noise_rng, state["noise_rng"])
