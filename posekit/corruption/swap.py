"""Left-right swaps: the estimator labels the left limbs as the right ones, for bursts of frames.

During a swap burst every left/right keypoint pair of the env
(:attr:`posekit.envs.EnvProfile.pairs`) exchanges its position and its confidence, if any:
what the reward sees for ``foot`` is the true ``foot_left`` and the other way round. One burst
swaps every pair at once (a pose estimator that confuses the sides does so for the whole
body).

Bursts: at every step that is not in a burst, a burst begins with probability ``p``, that step
included; its length is geometric with mean ``length`` steps (it goes on after each step with
probability ``1 - 1/length``); a step right after a burst may begin the next one. So the
swapped state is a two-state Markov chain,

- P(unswapped -> swapped) = ``p``
- P(swapped -> unswapped) = ``(1 - p) / length``

with stationary swapped fraction ``pi = p length / (p length + 1 - p)``; the first step is
drawn from it. Unswapped runs have mean ``1 / p`` steps; swapped runs, where back-to-back
bursts merge, mean ``length / (1 - p)``. ``p = 0`` never swaps, ``p = 1`` swaps every step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from posekit.corruption.base import (
    Corruption,
    CorruptionEpisode,
    DrawBuffer,
    Observed,
    check_length,
    check_probability,
    rng_state,
    set_rng_state,
)
from posekit.envs import env_profile
from posekit.errors import PosekitError
from posekit.keypoints import KeypointSpec

__all__ = ["Swap", "swap_pairs"]


def swap_pairs(spec: KeypointSpec) -> tuple[tuple[int, int], ...]:
    """The keypoint indices of ``spec``'s left/right pairs; raises if it has none.

    Example:
        >>> from posekit.keypoints import keypoint_spec
        >>> swap_pairs(keypoint_spec("Walker2d-v5"))
        ((1, 4), (2, 5), (3, 6))
    """
    pairs = env_profile(spec.env_id).pairs
    if not pairs:
        raise PosekitError(
            f"swap needs left/right keypoint pairs, and {spec.env_id} has none (its keypoint "
            f"bodies are {', '.join(spec.names)}; its posekit.envs profile declares none)"
        )
    return tuple((spec.index(right), spec.index(left)) for right, left in pairs)


@dataclass(frozen=True)
class Swap(Corruption):
    """Left-right swap bursts that begin with probability ``p`` and last ``length`` steps.

    :param p: probability that a burst begins at a step not in one, in [0, 1]
    :param length: mean burst length in steps (geometric), a finite number >= 1

    Example:
        >>> Swap(0.05, 5).text()
        'swap p=0.05 length=5.0'
        >>> round(Swap(0.05, 5).rate, 4)
        0.2083
    """

    family: ClassVar[str] = "swap"
    examples: ClassVar[tuple[str, ...]] = ("swap p=0.1 length=2.0",)

    p: float
    length: float

    def __post_init__(self) -> None:
        check_probability("swap p", self.p)
        check_length("swap length", self.length)

    @property
    def rate(self) -> float:
        """Stationary fraction of steps swapped, ``p length / (p length + 1 - p)``."""
        return self.p * self.length / (self.p * self.length + 1.0 - self.p)

    @property
    def stay(self) -> float:
        """P(swapped -> swapped) per step: the burst goes on, or a new one begins."""
        return 1.0 - (1.0 - self.p) / self.length

    def check(self, spec: KeypointSpec) -> None:
        swap_pairs(spec)

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        order = np.arange(spec.num_keypoints)
        for right, left in swap_pairs(spec):
            order[right], order[left] = left, right
        return _SwapEpisode(self, rng, order)


class _SwapEpisode(CorruptionEpisode):
    """The swapped flags are computed a block of steps ahead (:class:`DrawBuffer`), continuing
    the chain from the last flag computed, so any chunking gives the same flags."""

    def __init__(self, model: Swap, rng: np.random.Generator, order: np.ndarray) -> None:
        self.model, self.rng, self.order = model, rng, order
        #: whether the last step computed (the end of the block drawn ahead) was swapped
        self.last: bool | None = None
        self._swapped = DrawBuffer(self._draw)

    def _draw(self, m: int) -> np.ndarray:
        draws = self.rng.random(m)
        p, stay = self.model.p, self.model.stay
        swapped = np.empty(m, dtype=bool)
        last = self.last
        for t in range(m):
            threshold = self.model.rate if last is None else stay if last else p
            last = bool(draws[t] < threshold)
            swapped[t] = last
        self.last = last
        return swapped

    def __call__(self, observed: Observed) -> Observed:
        swapped = self._swapped.take(observed.keypoints.shape[0])
        if not swapped.any():
            return observed
        keypoints, confidence = observed
        keypoints = np.where(swapped[:, None, None], keypoints[:, self.order], keypoints)
        if confidence is not None:
            confidence = np.where(swapped[:, None], confidence[:, self.order], confidence)
        return Observed(keypoints, confidence)

    def get_state(self) -> dict[str, Any]:
        return {
            "rng": rng_state(self.rng),
            "last": self.last,
            "swapped": self._swapped.get_state(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        set_rng_state(self.rng, state["rng"])  # the draw buffer draws from this same generator
        self.last = None if state["last"] is None else bool(state["last"])
        self._swapped.set_state(state["swapped"])
