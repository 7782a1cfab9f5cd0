"""SAC experts: SB3's soft actor-critic on the env's own reward (:mod:`posekit.offpolicy`)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium as gym

from posekit.learners.base import Learner

if TYPE_CHECKING:
    from posekit.params import ExpertParams, RunOptions
    from posekit.store import ArtifactWriter
    from posekit.training import ProgressHook

__all__ = ["SACLearner"]


class SACLearner(Learner):
    """SB3 SAC on the env's own reward (:func:`posekit.offpolicy.train_sac`), with the PPO
    path's selection and exact resume (the replay buffer included)."""

    algo: ClassVar[str] = "sac"

    @classmethod
    def train(
        cls,
        params: ExpertParams,
        checkpoints: Path,
        out: ArtifactWriter,
        options: RunOptions,
        on_progress: ProgressHook | None,
    ) -> dict[str, Any]:
        from posekit import offpolicy, training

        assert params.budget is not None and params.seed is not None and params.sac is not None
        env_id = params.env
        result = offpolicy.train_sac(
            lambda: gym.make(env_id),
            params.budget,
            params.seed,
            params.sac.sb3_kwargs(),
            normalize=params.normalize,
            norm_reward=params.norm_reward,
            checkpoint_dir=checkpoints,
            checkpoint_every=options.checkpoint_every,
            log_every=options.log_every,
            label=f"expert {env_id}",
            on_progress=on_progress,
            selection=training.selection_of(params.selection),
        )
        return training.write_expert(result, params.budget, out)
