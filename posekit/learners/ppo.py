"""PPO experts: the method's recipe (SB3 PPO, optionally under VecNormalize, with selection)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium as gym

from posekit.learners.base import Learner

if TYPE_CHECKING:
    from posekit.pipeline.params import RunOptions
    from posekit.training import TrainResult

__all__ = ["PPOLearner"]


class PPOLearner(Learner):
    """SB3 PPO on the env's own reward (:func:`posekit.training.train_ppo`)."""

    algo: ClassVar[str] = "ppo"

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
        from posekit import training

        return training.train_ppo(
            make_env,
            budget,
            seed,
            hyperparameters,
            tensorboard_log=options.tensorboard,
            tb_log_name=common["label"],
            **common,
        )
