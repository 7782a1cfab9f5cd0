"""PPO experts: the method's recipe (SB3 PPO, optionally under VecNormalize, with selection)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium as gym

from posekit.learners.base import Learner

if TYPE_CHECKING:
    from posekit.params import ExpertParams, RunOptions
    from posekit.store import ArtifactWriter
    from posekit.training import ProgressHook

__all__ = ["PPOLearner"]


class PPOLearner(Learner):
    """SB3 PPO on the env's own reward (:func:`posekit.training.train_ppo`)."""

    algo: ClassVar[str] = "ppo"

    @classmethod
    def train(
        cls,
        params: ExpertParams,
        checkpoints: Path,
        out: ArtifactWriter,
        options: RunOptions,
        on_progress: ProgressHook | None,
    ) -> dict[str, Any]:
        from posekit import training

        assert params.budget is not None and params.seed is not None and params.ppo is not None
        env_id = params.env
        result = training.train_ppo(
            lambda: gym.make(env_id),
            params.budget,
            params.seed,
            params.ppo.sb3_kwargs(),
            normalize=params.normalize,
            norm_reward=params.norm_reward,
            checkpoint_dir=checkpoints,
            checkpoint_every=options.checkpoint_every,
            log_every=options.log_every,
            label=f"expert {env_id}",
            on_progress=on_progress,
            tensorboard_log=options.tensorboard,
            tb_log_name=f"expert {env_id}",
            selection=training.selection_of(params.selection),
        )
        return training.write_expert(result, params.budget, out)
