"""One Prefect task per study stage, each a thin shell around :func:`posekit.stages.execute`.

Each task checks the store first and returns a small :class:`ArtifactRef`. Prefect's cache
is keyed by the same content key as the store (``{stage}-{key}``), so the UI shows reused
work as Cached; the flow passes ``refresh_cache=True`` for nodes the plan says must run.
"""

from __future__ import annotations

import logging
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from prefect import get_run_logger, task
from prefect.context import TaskRunContext

from posekit.stages import NodeSpec, execute
from posekit.store import ArtifactStore, DamagedArtifact

__all__ = ["ArtifactRef", "STAGE_TASKS", "content_cache_key"]


@dataclass(frozen=True)
class ArtifactRef:
    """A committed artifact: where it is and what its stage summarised."""

    stage: str
    key: str
    cell: str
    computed: bool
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

    Computing holds the artifact's lease (:meth:`ArtifactStore.lease`), so of two runs that
    want the same artifact at the same time one computes it and the other waits, then reuses
    it: after the wait, an artifact whose manifest is not the one seen when this run planned
    (``planned_id``) was committed by the other run.

    ``upstream`` carries the input artifacts so Prefect draws the DAG's edges; their keys
    are already in ``spec.inputs``.
    """
    store = ArtifactStore(store_url)
    manifest = None if force else store.manifest(spec.stage, spec.key)
    if manifest is not None:
        return ArtifactRef(spec.stage, spec.key, spec.cell, False, manifest.summary)
    with _posekit_logs_to(get_run_logger()) as logger:

        def waiting(holder: dict) -> None:
            logger.info("waiting for %s: another run (%s pid %s) is computing it", spec.name,
                        holder.get("host"), holder.get("pid"))  # fmt: skip

        with store.lease(spec.stage, spec.key, on_wait=waiting):
            store.fs.invalidate_cache()  # listings cached before the wait may be stale
            try:
                manifest = store.manifest(spec.stage, spec.key)
            except DamagedArtifact:  # planned as damaged: recompute it
                manifest = None
            if manifest is not None and manifest.data.get("id") != planned_id:
                logger.info("reusing %s: computed by another run meanwhile", spec.name)
                return ArtifactRef(spec.stage, spec.key, spec.cell, False, manifest.summary)
            logger.info("computing %s (%s)", spec.name, spec.key)
            try:
                summary = execute(spec, store)
            except Exception as exc:
                message = f"{type(exc).__name__}: {exc}"
                store.record_failure(spec.stage, spec.key, spec.name, message)
                raise
    return ArtifactRef(spec.stage, spec.key, spec.cell, True, summary)


class _Forward(logging.Handler):
    def __init__(self, target: logging.LoggerAdapter) -> None:
        super().__init__(logging.INFO)
        self.target = target

    def emit(self, record: logging.LogRecord) -> None:
        self.target.log(record.levelno, record.getMessage())


@contextmanager
def _posekit_logs_to(run_logger: logging.LoggerAdapter):
    """Route posekit's own log lines (training progress) to the task run's logger, so they
    reach the terminal and the Prefect UI from worker processes too."""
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


def _stage_task(stage: str):
    return task(
        run_node,
        name=stage,
        cache_key_fn=content_cache_key,
        persist_result=True,
        task_run_name=stage,
    )


STAGE_TASKS = {
    stage: _stage_task(stage)
    for stage in ("expert", "reference", "train", "evaluate", "align", "sweep", "report")
}
