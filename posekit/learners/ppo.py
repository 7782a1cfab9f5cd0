"""PPO experts: the method's recipe (SB3 PPO, optionally under VecNormalize, with selection)."""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from posekit.learners.base import Learner

if TYPE_CHECKING:
    from posekit.training import Algorithm

__all__ = ["PPOLearner"]


class PPOLearner(Learner):
    """SB3 PPO on the env's own reward (:data:`posekit.training.PPO_ALGORITHM`)."""

    algo: ClassVar[str] = "ppo"

    @classmethod
    def algorithm(cls) -> Algorithm:
        from posekit import training

        return training.PPO_ALGORITHM
