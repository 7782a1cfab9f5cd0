"""One Prefect task per study stage, each a thin shell around
:func:`posekit.pipeline.execute.execute`.

The tasks are derived from the stage registry (:data:`posekit.pipeline.stages.STAGES`): a stage
added there gets its task here. Each returns a small :class:`ArtifactRef`. Prefect's cache is keyed
by the same content key as the store (``{stage}-{key}``), so the UI shows reused work as Cached; the
flow passes ``refresh_cache=True`` for nodes the plan says must run.

A training node (expert and cell) keeps a progress record in the store while it trains, at most
once every :data:`posekit.pipeline.progress.PROGRESS_INTERVAL` seconds (and at its first and
last rollout): :class:`posekit.pipeline.progress.ProgressRecorder`, read by ``posekit status``
without a server and by the flow's one study progress bar in the UI
(:mod:`posekit.tasks.publish`). Its training log lines reach the task run's logs.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from prefect import get_run_logger, task
from prefect.context import TaskRunContext
from prefect.tasks import Task

from posekit.pipeline.execute import NodeSpec, execute
from posekit.pipeline.progress import PROGRESS_INTERVAL, ProgressRecorder
from posekit.pipeline.stages import STAGES, ProgressHook
from posekit.pipeline.store import ArtifactStore

__all__ = ["ArtifactRef", "STAGE_TASKS", "content_cache_key", "progress_hook", "run_node"]


@dataclass(frozen=True)
class ArtifactRef:
    """A committed artifact: where it is and what its stage summarised."""

    stage: str
    key: str
    cell: str
    summary: dict[str, Any] = field(default_factory=dict)


def content_cache_key(context: TaskRunContext, parameters: dict[str, Any]) -> str:
    """Prefect's cache key: the node's content key, nothing of the run."""
    spec: NodeSpec = parameters["spec"]
    return f"posekit-{spec.stage}-{spec.key}"


def run_node(
    spec: NodeSpec,
    store_url: str,
    upstream: dict[str, ArtifactRef | None],
    force: bool = False,
    planned_id: str | None = None,
) -> ArtifactRef:
    """Reuse the node's artifact if the store has it (and ``force`` is off), else compute it.

    :func:`posekit.pipeline.execute.execute` computes it through :meth:`ArtifactStore.compute_once`,
    so of two runs that want the same artifact at the same time one computes it and the
    other waits, then reuses it: after the wait, an artifact whose manifest is not the one
    seen when this run planned (``planned_id``) was committed by the other run.

    ``upstream`` carries the input artifacts so Prefect draws the DAG's edges; their keys
    are already in ``spec.inputs``.
    """
    store = ArtifactStore(store_url)
    with _posekit_logs_to(get_run_logger()) as logger:

        def waiting(holder: dict[str, Any]) -> None:
            host, pid = holder.get("host"), holder.get("pid")
            logger.info(
                "waiting for %s: another run (%s pid %s) is computing it", spec.name, host, pid
            )

        hook = progress_hook(spec, store)
        summary = execute(spec, store, hook, force=force, planned_id=planned_id, on_wait=waiting)
    return ArtifactRef(spec.stage, spec.key, spec.cell, summary)


def progress_hook(
    spec: NodeSpec,
    store: ArtifactStore,
    interval: float = PROGRESS_INTERVAL,
) -> ProgressHook:
    """The ``on_progress`` hook of one node: its progress record in the store, throttled by
    :class:`ProgressRecorder` to one every ``interval`` seconds."""
    recorder = ProgressRecorder(
        store,
        spec.stage,
        spec.key,
        spec.name,
        checkpoints=store.checkpoint_dir(spec.stage, spec.key),
        interval=interval,
    )

    def on_progress(steps: int, budget: int, steps_per_s: float) -> None:
        recorder(steps, budget, steps_per_s)

    return on_progress


class _Forward(logging.Handler):
    def __init__(self, target: logging.Logger | logging.LoggerAdapter) -> None:
        super().__init__(logging.INFO)
        self.target = target

    def emit(self, record: logging.LogRecord) -> None:
        self.target.log(record.levelno, record.getMessage())


@contextmanager
def _posekit_logs_to(
    run_logger: logging.Logger | logging.LoggerAdapter,
) -> Iterator[logging.Logger]:
    """Route posekit's own log lines (training progress, the store's computing and reusing)
    to the task run's logger, so they reach the terminal and the Prefect UI from worker
    processes too."""
    logger = logging.getLogger("posekit")
    handler, old = _Forward(run_logger), (logger.level, logger.propagate)
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    logger.propagate = False
    try:
        yield logger
    finally:
        logger.removeHandler(handler)
        logger.level, logger.propagate = old


def _stage_task(stage: str) -> Task:
    """The Prefect task of one stage: :func:`run_node`, cached by the node's content key."""
    return task(
        name=stage,
        cache_key_fn=content_cache_key,
        persist_result=True,
        task_run_name=stage,
    )(run_node)


#: one Prefect task per entry of the stage registry
STAGE_TASKS: dict[str, Task] = {stage: _stage_task(stage) for stage in STAGES}
