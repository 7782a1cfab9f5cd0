"""SAC experts: SB3's soft actor-critic on the env's own reward (:mod:`posekit.offpolicy`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from posekit.learners.base import Learner

if TYPE_CHECKING:
    from posekit.training import Algorithm

__all__ = ["SACLearner"]


class SACLearner(Learner):
    """SB3 SAC on the env's own reward (:data:`posekit.offpolicy.SAC_ALGORITHM`), with the
    PPO path's selection and exact resume (the replay buffer included)."""

    algo: ClassVar[str] = "sac"

    @classmethod
    def algorithm(cls) -> Algorithm:
        from posekit import offpolicy

        return offpolicy.SAC_ALGORITHM
