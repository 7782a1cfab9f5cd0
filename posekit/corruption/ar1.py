"""AR(1) jitter: Gaussian noise correlated in time, as a pose estimator's tracking error is.

Per keypoint and coordinate, independently, the error added at step ``t`` is

- ``e_0 = sigma z_0`` (the first step of an episode starts from the stationary distribution),
- ``e_t = rho e_{t-1} + sqrt(1 - rho^2) sigma z_t`` for ``t >= 1``,

with ``z_t ~ N(0, 1)`` independent. So every ``e_t`` is ``N(0, sigma^2)``, the lag-``k``
autocorrelation is ``rho^k``, and ``rho = 0`` is plain :class:`~posekit.corruption.Jitter`
(the same numbers, even, from the same generator).

The family is named ``ar1`` (``ar1 sigma=0.05 rho=0.8``): a family's name is one word, with at
most one field written into it after a ``-`` (``dropout-zero``), so ``jitter-ar1`` would read
as a variant ``ar1`` of ``jitter``, which has none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from posekit.corruption.base import (
    Corruption,
    CorruptionEpisode,
    DrawBuffer,
    Observed,
    check_non_negative,
    check_probability,
    rng_state,
    set_rng_state,
)
from posekit.keypoints import KeypointSpec

__all__ = ["AR1Jitter"]


@dataclass(frozen=True)
class AR1Jitter(Corruption):
    """Jitter with stationary standard deviation ``sigma`` and lag-1 autocorrelation ``rho``.

    :param sigma: stationary standard deviation of the error, in metres; ``sigma = 0`` is clean
    :param rho: lag-1 autocorrelation of the error, in [0, 1); ``rho = 0`` is plain jitter

    Example:
        >>> AR1Jitter(0.05, 0.8).text()
        'ar1 sigma=0.05 rho=0.8'
        >>> AR1Jitter(0.05, 1.0)
        Traceback (most recent call last):
        ...
        posekit.errors.PosekitError: ar1 rho must be in [0, 1), got 1.0
    """

    family: ClassVar[str] = "ar1"
    examples: ClassVar[tuple[str, ...]] = ("ar1 sigma=0.05 rho=0.9",)

    sigma: float
    rho: float

    def __post_init__(self) -> None:
        check_non_negative("ar1 sigma", self.sigma)
        check_probability("ar1 rho", self.rho, below_one=True)

    @property
    def innovation(self) -> float:
        """Standard deviation of the fresh noise of each step after the first."""
        return math.sqrt(1.0 - self.rho**2) * self.sigma

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        return _AR1Episode(self, rng, np.shape(initial))


class _AR1Episode(CorruptionEpisode):
    """The errors are computed a block of steps ahead (:class:`DrawBuffer`), continuing the
    recursion from the last error computed, so any chunking gives the same numbers."""

    def __init__(self, model: AR1Jitter, rng: np.random.Generator, shape: tuple[int, ...]) -> None:
        self.model, self.rng, self.shape = model, rng, shape
        #: the last error computed (the end of the block drawn ahead), None before the first
        self.last: np.ndarray | None = None
        self._errors = DrawBuffer(self._draw)

    def _draw(self, m: int) -> np.ndarray:
        z = self.rng.normal(0.0, 1.0, size=(m, *self.shape))  # jitter's draws, in its order
        rho, sigma = self.model.rho, self.model.sigma
        fresh = z * self.model.innovation
        errors = np.empty_like(z)
        last = self.last
        for t in range(m):
            last = z[t] * sigma if last is None else rho * last + fresh[t]
            errors[t] = last
        self.last = last
        return errors

    def __call__(self, observed: Observed) -> Observed:
        errors = self._errors.take(observed.keypoints.shape[0])
        return Observed(observed.keypoints + errors, observed.confidence)

    def get_state(self) -> dict[str, Any]:
        return {
            "rng": rng_state(self.rng),
            "last": None if self.last is None else self.last.copy(),
            "errors": self._errors.get_state(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        set_rng_state(self.rng, state["rng"])  # the draw buffer draws from this same generator
        last = state["last"]
        self.last = None if last is None else np.array(last, dtype=float)
        self._errors.set_state(state["errors"])
