"""The learner registry: what an expert's ``algo`` names."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from posekit.errors import PosekitError

if TYPE_CHECKING:
    from posekit.params import ExpertParams, RunOptions
    from posekit.store import ArtifactWriter
    from posekit.training import ProgressHook

__all__ = ["LEARNERS", "Learner", "learner"]

#: every learner by its ``algo``; a subclass of :class:`Learner` that sets ``algo`` registers
#: itself here on definition
LEARNERS: dict[str, type[Learner]] = {}


class Learner:
    """Trains a default-reward expert and writes its artifact.

    A subclass sets ``algo`` (an expert's ``algo`` names it) and implements :meth:`train`.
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
        out: ArtifactWriter,
        options: RunOptions,
        on_progress: ProgressHook | None,
    ) -> dict[str, Any]:
        """Train the expert of ``params`` (resuming from ``checkpoints``), write
        ``model.zip`` (and ``vecnormalize.pkl``, the learning curve and the selection
        tables) to ``out``, and return the node's summary."""
        raise NotImplementedError


def learner(algo: str) -> type[Learner]:
    """The registered learner of ``algo``."""
    found = LEARNERS.get(algo)
    if found is None:
        known = ", ".join(sorted(LEARNERS))
        raise PosekitError(f"unknown expert algo {algo!r}; known algos are {known}")
    return found
