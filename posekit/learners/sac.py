"""SAC experts: SB3's soft actor-critic on the env's own reward (:mod:`posekit.offpolicy`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium as gym

from posekit.learners.base import Learner

if TYPE_CHECKING:
    from posekit.pipeline.params import RunOptions
    from posekit.training import TrainResult

__all__ = ["SACLearner"]


class SACLearner(Learner):
    """SB3 SAC on the env's own reward (:func:`posekit.offpolicy.train_sac`), with the PPO
    path's selection and exact resume (the replay buffer included)."""

    algo: ClassVar[str] = "sac"

    @classmethod
    def fit(
        cls,
        make_env: Callable[[], gym.Env],
        budget: int,
        seed: int,
        hyperparameters: dict[str, Any],
        options: RunOptions,
        **common: Any,
    ) -> TrainResult:
        from posekit import offpolicy

        return offpolicy.train_sac(make_env, budget, seed, hyperparameters, **common)
