"""Dropout: keypoints missing independently per step, and what the reward does about it.

The three rules for a missing keypoint are shared with burst dropout:

- ``zero``: it becomes (0, 0), the root position;
- ``hold``: it keeps the last value the reward saw for it in this episode (the memory starts
  from the keypoints of the reset state);
- ``masked``: it is left out of the error, which becomes a weighted mean over the visible
  keypoints.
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
    check_probability,
    merge_confidence,
    rng_state,
    set_rng_state,
)
from posekit.errors import PosekitError
from posekit.keypoints import KeypointSpec

__all__ = ["Dropout", "RULES", "apply_missing"]

RULES = ("zero", "hold", "masked")


def check_rule(rule: str) -> None:
    if rule not in RULES:
        raise PosekitError(f"unknown dropout rule {rule!r}; rules are {', '.join(RULES)}")


def apply_missing(
    observed: Observed, missing: np.ndarray, rule: str, memory: np.ndarray
) -> tuple[Observed, np.ndarray]:
    """Apply ``rule`` to the keypoints flagged in ``missing`` ``(N, K)``.

    :param memory: the last value the reward saw per keypoint, ``(K, 2)`` (used by ``hold``)
    :return: what the reward sees, and the updated memory
    """
    p, confidence = observed
    if rule == "zero":
        p = np.where(missing[..., None], 0.0, p)
    elif rule == "hold":
        n, k = missing.shape
        values = np.concatenate([memory[None], p], axis=0)
        source = np.where(missing, 0, np.arange(1, n + 1)[:, None])
        source = np.maximum.accumulate(source, axis=0)
        p = values[source, np.arange(k)]
    else:
        confidence = merge_confidence(confidence, ~missing)
    return Observed(p, confidence), p[-1].copy()


@dataclass(frozen=True)
class Dropout(Corruption):
    """Each keypoint is missing with probability ``p``, independently per step.

    :param p: probability that a keypoint is missing at a step
    :param rule: ``zero``, ``hold`` or ``masked`` (see the module docstring)

    Example:
        >>> Dropout(0.3, "zero").text()
        'dropout-zero p=0.3'
        >>> Dropout(1.5, "zero")
        Traceback (most recent call last):
        ...
        posekit.errors.PosekitError: dropout p must be in [0, 1], got 1.5
    """

    family: ClassVar[str] = "dropout"
    examples: ClassVar[tuple[str, ...]] = (
        "dropout-zero p=0.3",
        "dropout-hold p=0.3",
        "dropout-masked p=1.0",
    )
    variants: ClassVar[dict[str, tuple[str, ...]]] = {"rule": RULES}

    p: float
    rule: str = "zero"

    def __post_init__(self) -> None:
        check_probability("dropout p", self.p)
        check_rule(self.rule)

    def start(
        self, spec: KeypointSpec, rng: np.random.Generator, initial: np.ndarray
    ) -> CorruptionEpisode:
        return _DropoutEpisode(self, rng, np.array(initial, dtype=float))


class _DropoutEpisode(CorruptionEpisode):
    def __init__(self, model: Dropout, rng: np.random.Generator, memory: np.ndarray) -> None:
        self.model, self.rng, self.memory = model, rng, memory
        k, p = memory.shape[0], model.p
        self._masked = model.rule == "masked"
        if self._masked:
            # the visibility as the confidence it becomes (``not draw < p`` is ``draw >= p``)
            self._draws = DrawBuffer(lambda n: (rng.random((n, k)) >= p).astype(float))
        else:
            self._draws = DrawBuffer(lambda n: rng.random((n, k)) < p)

    def __call__(self, observed: Observed) -> Observed:
        flags = self._draws.take(observed.keypoints.shape[0])
        if self._masked:  # memory is read only by hold
            confidence = observed.confidence
            return Observed(observed.keypoints, flags if confidence is None else confidence * flags)
        out, self.memory = apply_missing(observed, flags, self.model.rule, self.memory)
        return out

    def get_state(self) -> dict[str, Any]:
        return {
            "rng": rng_state(self.rng),
            "memory": self.memory.copy(),
            "draws": self._draws.get_state(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        set_rng_state(self.rng, state["rng"])  # the draw buffer draws from this same generator
        self.memory = np.array(state["memory"], dtype=float)
        self._draws.set_state(state["draws"])
