"""The study's stages, one module each, declared once in :data:`STAGES`: the plan, the
Prefect tasks (``tasks/``), the report's catalog of stored files and the docs derive from it.

Each stage module holds its run function, the outputs its artifact holds
(:class:`~posekit.pipeline.stages.base.Output`) and its entry, ``STAGE``
(:class:`~posekit.pipeline.stages.base.Stage`). Heavy libraries (torch, stable-baselines3,
scipy, matplotlib) are imported inside the run functions, so planning a study and answering
cached nodes never import them.

Example:
    >>> list(STAGES)
    ['expert', 'reference', 'train', 'evaluate', 'align', 'sweep', 'render', 'detect', 'report']
    >>> STAGES["evaluate"].output("episodes").file
    'episodes.parquet'
"""

from __future__ import annotations

from posekit.pipeline.stages import (
    align,
    detect,
    evaluate,
    expert,
    reference,
    render,
    report,
    sweep,
    train,
)
from posekit.pipeline.stages.base import (
    ESTIMATOR,
    Output,
    ProgressHook,
    RunContext,
    Stage,
    condition_families,
    learner_classes,
    library_versions,
)
from posekit.pipeline.stages.detect import DETECT_TABLES
from posekit.pipeline.stages.evaluate import load_rollout
from posekit.pipeline.stages.expert import load_policy
from posekit.pipeline.stages.reference import load_reference

__all__ = [
    "Stage",
    "Output",
    "STAGES",
    "RunContext",
    "ProgressHook",
    "condition_families",
    "learner_classes",
    "library_versions",
    "load_reference",
    "load_policy",
    "load_rollout",
    "DETECT_TABLES",
    "ESTIMATOR",
]

#: every stage, in the order a study's nodes flow
STAGES: dict[str, Stage] = {
    module.STAGE.name: module.STAGE
    for module in (expert, reference, train, evaluate, align, sweep, render, detect, report)
}
