"""Environment-specific resources, chosen in one place: config resolution and task runner."""

from __future__ import annotations

import importlib
import os
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

from prefect.task_runners import ProcessPoolTaskRunner, ThreadPoolTaskRunner

from posekit.errors import PosekitError
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.loading import load_config, load_profile


def resolve_config(profile: str | None, config_path: str | None) -> StudyConfig:
    if config_path:
        return load_config(config_path)
    return load_profile(profile or "smoke")


def _init_worker() -> None:
    """Worker initialiser: one torch thread per process (more threads per process slow SB3
    PPO on a small machine: docs/performance.md), an exit with the flow process
    (:func:`exit_with_parent`), and a quick exit.

    A worker that has run PPO holds millions of Python objects (torch, SB3, Prefect's
    pydantic models), so the interpreter's last garbage collections at exit are slow, and the
    flow waits for them while the pool shuts down (docs/performance.md). The exit handler
    registered here runs before the interpreter's shutdown and freezes the heap, so those
    collections skip it; every other exit handler still runs (the worker's results and log
    lines have gone back to the flow process by then), and the operating system frees the
    memory.
    """
    import atexit
    import gc

    import torch

    torch.set_num_threads(1)
    exit_with_parent()
    atexit.register(gc.freeze)


#: seconds between a worker's looks at whether the flow process that started it is alive
PARENT_POLL = 0.5


def exit_with_parent(poll: float = PARENT_POLL) -> threading.Thread:
    """Exit this process soon after the process that started it is gone.

    A worker of a killed flow (``SIGKILL`` leaves it no way to stop its pool) would otherwise
    finish the node it holds and then sit idle, its results going nowhere; its lease on the
    node expires and the next run resumes the node from its newest checkpoint. A daemon
    thread compares the parent's pid with the spawning process's every ``poll`` seconds (so a
    worker whose parent died while it started up exits too) and, once the process has been
    adopted by another, says so on stderr and exits at once
    (``os._exit``: nothing of the orphaned work is worth a clean shutdown).
    """
    import multiprocessing

    started_by = multiprocessing.parent_process()  # as spawned: the flow process, alive or not
    parent = started_by.pid if started_by is not None and started_by.pid else os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll)
        sys.stderr.write(
            f"posekit worker {os.getpid()}: the flow process {parent} is gone; exiting\n"
        )
        sys.stderr.flush()
        os._exit(70)

    thread = threading.Thread(target=watch, name="posekit-exit-with-parent", daemon=True)
    thread.start()
    return thread


#: threads that wait for a submission's upstream futures (created only when needed)
RESOLVER_THREADS = 4096


class DagProcessPoolTaskRunner(ProcessPoolTaskRunner):
    """Prefect's process-pool runner, able to take a whole DAG submitted up front.

    Prefect 3.9's ``ProcessPoolTaskRunner`` waits for each submission's upstream futures on a
    thread pool as large as the process pool. The study flow submits every node at once, so
    the first nodes that wait for their inputs hold every one of those threads and nodes that
    are ready queue behind them, leaving workers idle (docs/architecture.md). Here the waiting
    threads are not bounded; the process pool still is, so at most ``max_workers`` tasks run
    at a time.
    """

    def __enter__(self):
        super().__enter__()
        assert self._resolver_executor is not None  # Prefect's __enter__ made it
        self._resolver_executor.shutdown(wait=False)
        self._resolver_executor = ThreadPoolExecutor(
            max_workers=RESOLVER_THREADS, thread_name_prefix="posekit-upstream"
        )
        return self


def default_workers() -> int:
    return os.cpu_count() or 1


RUNNERS = ("process", "thread", "dask", "ray")


def _optional_runner(module: str, name: str, extra: str):
    """A task runner class from an optional Prefect integration, or a clear error."""
    try:
        return getattr(importlib.import_module(module), name)
    except ImportError:
        raise PosekitError(
            f"the {extra} runner needs {module.replace('_', '-')}: "
            f"pip install -c constraints.txt -e '.[{extra}]'"
        ) from None


def task_runner(workers: int | None, kind: str = "process", address: str | None = None):
    """The task runner that computes a study's nodes.

    :param workers: worker processes (threads for ``thread``); one per core by default
    :param kind: ``process`` (local worker processes, the default), ``thread``, ``dask``
        (``prefect-dask``'s ``DaskTaskRunner``: the cluster at ``address``, or a local cluster
        of ``workers`` single-threaded worker processes) or ``ray`` (``prefect-ray``'s
        ``RayTaskRunner``: the cluster at ``address``, or a local one of ``workers`` CPUs)
    :param address: a Dask scheduler (``tcp://10.0.0.5:8786``) or Ray cluster
        (``ray://10.0.0.5:10001``) address
    """
    n = workers or default_workers()
    if address and kind not in ("dask", "ray"):
        raise PosekitError(f"a cluster address is for the dask and ray runners, not {kind!r}")
    if kind == "thread":
        return ThreadPoolTaskRunner(max_workers=n)
    if kind == "process":
        return DagProcessPoolTaskRunner(max_workers=n, initializer=_init_worker)
    if kind == "dask":
        DaskTaskRunner = _optional_runner("prefect_dask", "DaskTaskRunner", "dask")
        if address:
            return DaskTaskRunner(address=address)
        return DaskTaskRunner(
            cluster_kwargs={
                "n_workers": n,
                "threads_per_worker": 1,
                "processes": True,
                "dashboard_address": None,
            }
        )
    if kind == "ray":
        RayTaskRunner = _optional_runner("prefect_ray", "RayTaskRunner", "ray")
        if address:
            return RayTaskRunner(address=address)
        return RayTaskRunner(init_kwargs={"num_cpus": n, "include_dashboard": False})
    raise PosekitError(f"unknown task runner {kind!r}; use one of {', '.join(RUNNERS)}")
