"""The study flow: expert -> reference -> per-cell PPO -> clean evaluation -> alignment
(and the dropout sweep) -> report, as one DAG of cached Prefect tasks.

The flow reads like the plan it runs: resolve the config, plan every node against the store,
submit each node with its upstream futures (so the UI draws the DAG), then publish the study's
artifacts from the flow itself, so they belong to the flow run (:mod:`posekit.tasks.publish`;
a progress bar of the whole study is updated in place meanwhile).

Run-only options go into each node's :class:`~posekit.pipeline.params.RunOptions` as it is
submitted, never into its key: the TensorBoard folder (``tensorboard``: training nodes log one run
each, named after their cell) and this flow run's UI address (``flow_run_url``: the report's header
links it). Before anything runs, the flow records in the store which nodes it sets out to compute
(:meth:`ArtifactStore.record_run`), so ``posekit status`` can tell them from the cached ones. A run
with nothing to compute writes nothing to the store, so a fully cached study also runs on a store it
can only read.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
from typing import Any

from prefect import flow, get_run_logger
from prefect.futures import PrefectFuture
from prefect.utilities.engine import collect_task_run_inputs_sync

# Absolute imports: Prefect loads a deployment's entrypoint (flows/study.py:study) as a file,
# not as posekit.flows.study, so relative imports would not resolve there.
from posekit.flows.resources import resolve_config, task_runner
from posekit.pipeline.decide import Decision, decide
from posekit.pipeline.plan import build_plan
from posekit.pipeline.store import ArtifactStore, DamagedArtifact, absolute_url
from posekit.tasks.publish import publish_results, study_progress
from posekit.tasks.stages import STAGE_TASKS


def submit(runner, task, parameters: dict, edges: dict | None = None):
    """``task.submit`` that also records the upstream edges.

    Process-pool runners resolve futures to values before the task run is created, so the
    edges Prefect would infer from future arguments are lost; passing them explicitly as
    ``dependencies`` keeps the run graph equal to the DAG.

    :param edges: the upstream futures to draw edges from (``parameters["upstream"]`` by
        default)
    """
    upstream = parameters["upstream"] if edges is None else edges
    dependencies = {"upstream": collect_task_run_inputs_sync(upstream)}
    return runner.submit(task, parameters, wait_for=None, dependencies=dependencies)


def settled(upstream: dict) -> dict:
    """Wait for every upstream run and keep the completed ones' results (``None`` for the
    rest): the report runs whatever failed, and lists failed cells as missing with why."""
    done = {}
    for role, value in upstream.items():
        if isinstance(value, PrefectFuture):
            try:  # a run whose own upstream failed raises UpstreamTaskError here
                value = value.result()
            except Exception:  # noqa: BLE001 - the report says why from the store's records
                value = None
        done[role] = value
    return done


def manifest_id(store: ArtifactStore, decision: Decision) -> str | None:
    """The id of the manifest a node to run has now (a damaged or rerun one), if any."""
    if decision.reasons == ("new",):  # nothing of its key to read
        return None
    try:
        manifest = store.manifest(decision.node.stage, decision.node.key)
    except DamagedArtifact:
        return None
    return None if manifest is None else manifest.data.get("id")


@flow(name="posekit-study", log_prints=True)
def study(
    profile: str | None = "smoke",
    config_path: str | None = None,
    store_url: str = "./artifacts",
    workers: int | None = None,
    runner: str = "process",
    address: str | None = None,
    tensorboard: str | None = None,
) -> str:
    """Run a posekit study; returns the path of its Markdown report.

    :param profile: a packaged profile (smoke, quick, paper, beyond, detector), used when
        config_path is empty
    :param config_path: a study YAML file
    :param store_url: the artifact store (a folder or an fsspec URL such as s3://bucket/study)
    :param workers: worker processes; one per core by default
    :param runner: process (local worker processes), thread, dask or ray
    :param address: the Dask or Ray cluster to run on; a local cluster if empty
    :param tensorboard: a folder for SB3's TensorBoard logs, one run per training node named
        after its cell (none if empty)
    """
    logger = get_run_logger()
    cfg = resolve_config(profile, config_path)
    store_url = absolute_url(store_url)  # workers may run in another folder
    store = ArtifactStore(store_url)
    decisions = decide(build_plan(cfg), store, verify=True)
    for d in decisions:
        if any(r.startswith("damaged") for r in d.reasons):
            logger.warning(
                "%s %s is damaged, recomputing: %s", d.node.stage, d.node.key, "; ".join(d.reasons)
            )
    to_run = sum(d.status == "run" for d in decisions)
    if to_run:
        store.check_writable()  # a fully cached run only reads, and records nothing
    logger.info(
        "study %s: %d nodes, %d to run, %d cached",
        cfg.name,
        len(decisions),
        to_run,
        len(decisions) - to_run,
    )
    # what each node to run has now, read before anything runs: an artifact that differs
    # when its turn comes was committed meanwhile by a concurrent run of the same study
    planned = {id(d.node): manifest_id(store, d) for d in decisions if d.status == "run"}
    url = flow_run_url()
    if to_run:
        store.record_run(
            decisions[-1].node.key,
            {
                "study": cfg.name,
                "started": time.time(),
                "host": socket.gethostname(),
                "pid": os.getpid(),
                "flow_run_url": url,
                "flow_run_id": this_flow_run_id(),
                "to_run": [d.node.key for d in decisions if d.status == "run"],
            },
        )
    options = {"tensorboard": tensorboard or None, "flow_run_url": url}
    nodes = [d.node for d in decisions]
    with study_progress(nodes, store, cfg.name), task_runner(workers, runner, address) as pool:
        logger.info("task runner: %s", type(pool).__name__)
        report = _run(pool, decisions, planned, store_url, cfg, options)
        if isinstance(report, PrefectFuture):  # wait before the pool shuts down
            report = report.result()
    path = publish_results(report, store_url, cfg.name)  # the flow run's own artifacts
    logger.info("report: %s", path)
    return path


def flow_run_url() -> str | None:
    """This flow run's address in the Prefect UI (``None`` outside a flow run): the one
    Prefect's own "View at" log line gives (``url_for``; ``runtime.flow_run.ui_url`` builds
    Prefect Cloud's form of it)."""
    from prefect.runtime import flow_run
    from prefect.utilities.urls import url_for

    try:
        run_id = flow_run.id
        return (url_for("flow-run", obj_id=run_id) or flow_run.ui_url) if run_id else None
    except Exception:  # noqa: BLE001 - a missing link must not stop the study
        return None


def this_flow_run_id() -> str | None:
    """This flow run's id (``None`` outside a flow run)."""
    from prefect.runtime import flow_run

    try:
        return str(flow_run.id) if flow_run.id else None
    except Exception:  # noqa: BLE001 - a missing id must not stop the study
        return None


def with_options(spec, options: dict):
    """``spec`` with the run-only ``options`` set in its :class:`RunOptions` (not its key)."""
    return dataclasses.replace(spec, options=spec.options.model_copy(update=options))


def _run(pool, decisions, planned, store_url, cfg, options=None):
    """Submit every node to ``pool`` (cached ones answered here); the report's result.

    :param options: run-only options for every node (``tensorboard``, ``flow_run_url``)
    """
    results: dict[int, Any] = {}  # id(node) -> its future
    for d in decisions:
        node, force = d.node, d.status == "run"
        spec = with_options(node.spec(), options or {})
        task = STAGE_TASKS[node.stage].with_options(
            task_run_name=node.name, refresh_cache=force, retries=cfg.training.retries
        )
        upstream = edges = {role: results[id(up)] for role, up in node.inputs.items()}
        if node.stage == "report":  # runs whatever failed: it shows failed cells with why
            upstream = settled(edges)
        if force:  # computed on a worker
            params = dict(
                spec=spec,
                store_url=store_url,
                upstream=upstream,
                force=True,
                planned_id=planned[id(node)],
            )
            results[id(node)] = submit(pool, task, params, edges)
        else:  # a cache hit: answered in this process, no worker start-up
            results[id(node)] = task(spec, store_url, upstream, False)
    return results[id(decisions[-1].node)]
