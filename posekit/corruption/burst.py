"""Burst dropout: occlusions that last several frames (beyond the reference study).

Each keypoint follows its own two-state Markov chain, visible <-> missing. With a stationary
missing fraction ``p`` and a mean burst length ``length`` (in steps):

- P(missing -> visible) = 1 / length
- P(visible -> missing) = p / (length * (1 - p))

so the chain spends a fraction ``p`` of steps missing, in bursts of mean length ``length``.
The first step's state is drawn from the stationary distribution. A missing keypoint is then
treated by the same ``zero``, ``hold`` or ``masked`` rule as independent dropout.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from posekit.corruption.base import (
    Corruption,
    CorruptionEpisode,
    Observed,
    check_length,
    check_probability,
    rng_state,
    set_rng_state,
)
from posekit.corruption.dropout import RULES, apply_missing, check_rule
from posekit.errors import PosekitError
from posekit.keypoints import KeypointSpec

__all__ = ["BurstDropout"]


@dataclass(frozen=True)
class BurstDropout(Corruption):
    """Markov occlusions per keypoint with missing fraction ``p`` and mean burst ``length``.

    :param p: stationary fraction of steps a keypoint is missing, in [0, 1)
    :param length: mean number of consecutive missing steps, >= 1
    :param rule: ``zero``, ``hold`` or ``masked``

    Example:
        >>> BurstDropout(0.3, 5.0, "masked").text()
        'burst-masked p=0.3 length=5.0'
    """

    family: ClassVar[str] = "burst"
    examples: ClassVar[tuple[str, ...]] = (
        "burst-zero p=0.3 length=5.0",
        "burst-hold p=0.3 length=5.0",
        "burst-masked p=0.2 length=3.0",
    )
    variants: ClassVar[dict[str, tuple[str, ...]]] = {"rule": RULES}

    p: float
    length: float
    rule: str = "zero"

    def __post_init__(self) -> None:
        check_probability("burst p", self.p, below_one=True)
        check_rule(self.rule)
        check_length("burst length", self.length)
        if self.onset > 1.0:
            raise PosekitError(
                f"burst p={self.p!r} with length={self.length!r} needs a visible->missing "
                f"probability of {self.onset:.3g} > 1; use length >= p / (1 - p) = "
                f"{self.p / (1 - self.p):.3g}"
            )

    @property
    def onset(self) -> float:
        """P(visible -> missing) per step."""
        return self.p / (self.length * (1.0 - self.p))

    @property
    def recovery(self) -> float:
        """P(missing -> visible) per step."""
        return 1.0 / self.length

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        missing = rng.random(spec.num_keypoints) < self.p
        return _BurstEpisode(self, rng, np.array(initial, dtype=float), missing)


class _BurstEpisode(CorruptionEpisode):
    def __init__(
        self, model: BurstDropout, rng: np.random.Generator, memory: np.ndarray, missing: np.ndarray
    ) -> None:
        self.model, self.rng, self.memory, self.state = model, rng, memory, missing

    def __call__(self, observed: Observed) -> Observed:
        n, k = observed.keypoints.shape[:2]
        draws = self.rng.random((n, k))
        missing = np.empty((n, k), dtype=bool)
        state = self.state
        for t in range(n):
            missing[t] = state
            state = np.where(state, draws[t] >= self.model.recovery, draws[t] < self.model.onset)
        self.state = state
        out, self.memory = apply_missing(observed, missing, self.model.rule, self.memory)
        return out

    def get_state(self) -> dict[str, Any]:
        return {
            "rng": rng_state(self.rng),
            "memory": self.memory.copy(),
            "missing": np.array(self.state, dtype=bool),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        set_rng_state(self.rng, state["rng"])
        self.memory = np.array(state["memory"], dtype=float)
        self.state = np.array(state["missing"], dtype=bool)
