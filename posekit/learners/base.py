"""The learner registry: what an expert's ``algo`` names."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import gymnasium as gym

from posekit.errors import PosekitError

if TYPE_CHECKING:
    from posekit.callbacks import ProgressHook
    from posekit.pipeline.params import ExpertParams, RunOptions
    from posekit.training import Algorithm, TrainResult

__all__ = ["LEARNERS", "Learner", "learner"]

#: every learner by its ``algo``; a subclass of :class:`Learner` that sets ``algo`` registers
#: itself here on definition
LEARNERS: dict[str, type[Learner]] = {}


class Learner:
    """Trains a default-reward expert.

    A subclass sets ``algo`` (an expert's ``algo`` names it, and the expert's settings are
    its parameters' field of that name) and returns its SB3 algorithm from :meth:`algorithm`.
    """

    #: the expert config's ``algo`` that selects this learner (empty: not a learner)
    algo: ClassVar[str] = ""

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        if "algo" not in cls.__dict__:
            return
        if cls.algo in LEARNERS:
            raise TypeError(f"learner {cls.algo!r} is defined twice")
        LEARNERS[cls.algo] = cls

    @classmethod
    def train(
        cls,
        params: ExpertParams,
        checkpoints: Path,
        options: RunOptions,
        on_progress: ProgressHook | None,
    ) -> TrainResult:
        """Train the expert of ``params`` (resuming from ``checkpoints``) with
        :meth:`algorithm`: the selected policy, its statistics and its training record."""
        from posekit import training

        settings = getattr(params, cls.algo)
        assert params.budget is not None and params.seed is not None and settings is not None
        env_id = params.env
        label = f"expert {env_id}"
        result = training.train(
            cls.algorithm(),
            lambda: gym.make(env_id),
            params.budget,
            params.seed,
            settings.sb3_kwargs(),
            normalize=params.normalize,
            norm_reward=params.norm_reward,
            checkpoint_dir=checkpoints,
            checkpoint_every=options.checkpoint_every,
            log_every=options.log_every,
            label=label,
            on_progress=on_progress,
            tensorboard_log=options.tensorboard,
            tb_log_name=label,
            selection=training.selection_of(params.selection),
        )
        return result

    @classmethod
    def algorithm(cls) -> Algorithm:
        """The SB3 algorithm it trains (:class:`posekit.training.Algorithm`)."""
        raise NotImplementedError


def learner(algo: str) -> type[Learner]:
    """The registered learner of ``algo``."""
    found = LEARNERS.get(algo)
    if found is None:
        known = ", ".join(sorted(LEARNERS))
        raise PosekitError(f"unknown expert algo {algo!r}; known algos are {known}")
    return found
