"""Jitter: independent Gaussian noise on every coordinate at every step."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from posekit.corruption.base import (
    Corruption,
    CorruptionEpisode,
    DrawBuffer,
    Observed,
    check_non_negative,
    rng_state,
    set_rng_state,
)
from posekit.keypoints import KeypointSpec

__all__ = ["Jitter"]


@dataclass(frozen=True)
class Jitter(Corruption):
    """``p~ = p + N(0, sigma^2)`` independently per coordinate and step.

    :param sigma: standard deviation of the noise, in metres; ``sigma = 0`` is clean

    Example:
        >>> Jitter(0.05).text()
        'jitter sigma=0.05'
        >>> Jitter(-1.0)
        Traceback (most recent call last):
        ...
        posekit.errors.PosekitError: jitter sigma must be >= 0, got -1.0
    """

    family: ClassVar[str] = "jitter"
    examples: ClassVar[tuple[str, ...]] = ("jitter sigma=0.05",)

    sigma: float

    def __post_init__(self) -> None:
        check_non_negative("jitter sigma", self.sigma)

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        return _JitterEpisode(self.sigma, rng, np.shape(initial))


class _JitterEpisode(CorruptionEpisode):
    def __init__(self, sigma: float, rng: np.random.Generator, shape: tuple[int, ...]) -> None:
        self.sigma, self.rng = sigma, rng
        self._noise = DrawBuffer(lambda n: rng.normal(0.0, 1.0, size=(n, *shape)) * sigma)

    def __call__(self, observed: Observed) -> Observed:
        noise = self._noise.take(observed.keypoints.shape[0])
        return Observed(observed.keypoints + noise, observed.confidence)

    def get_state(self) -> dict[str, Any]:
        return {"rng": rng_state(self.rng), "noise": self._noise.get_state()}

    def set_state(self, state: dict[str, Any]) -> None:
        set_rng_state(self.rng, state["rng"])  # the draw buffer draws from this same generator
        self._noise.set_state(state["noise"])
