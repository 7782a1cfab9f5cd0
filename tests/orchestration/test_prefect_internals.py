"""The Prefect internals posekit relies on, checked on the installed Prefect.

posekit pins Prefect to the minor version it is tested with (pyproject.toml); these checks
say which internal is gone when a different Prefect is installed anyway, instead of a study
failing somewhere inside a run.
"""

from __future__ import annotations

import inspect
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
from prefect.task_runners import ProcessPoolTaskRunner, TaskRunner, ThreadPoolTaskRunner

ROOT = Path(__file__).resolve().parents[2]


def _tested() -> str:
    """The Prefect versions posekit is tested with: its requirement in pyproject.toml (read
    from the file, not from installed metadata, which a stale egg-info can shadow)."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return next(r for r in project["dependencies"] if r.startswith("prefect"))


def _relies_on(what: str, where: str) -> str:
    return (
        f"posekit relies on Prefect's {what} ({where}); it is tested with {_tested()}, "
        f"but Prefect {metadata.version('prefect')} is installed"
    )


def test_the_prefect_internals_posekit_uses_are_there():
    runner = ProcessPoolTaskRunner(max_workers=1)
    with runner:
        executor = getattr(runner, "_resolver_executor", None)
        where = "flows/resources.py: DagProcessPoolTaskRunner replaces it"
        assert executor is not None and hasattr(executor, "shutdown"), _relies_on(
            "ProcessPoolTaskRunner._resolver_executor, set by __enter__", where
        )

    try:
        from prefect.utilities.engine import collect_task_run_inputs_sync
    except ImportError:
        what = "prefect.utilities.engine.collect_task_run_inputs_sync"
        pytest.fail(_relies_on(what, "flows/study.py: submit() records the DAG's edges"))
    assert callable(collect_task_run_inputs_sync)

    runners: list[type[TaskRunner]] = [
        TaskRunner,  # type: ignore[type-abstract]  # only its signature is read
        ProcessPoolTaskRunner,
        ThreadPoolTaskRunner,
    ]
    try:
        from prefect_dask import DaskTaskRunner

        runners.append(DaskTaskRunner)
    except ImportError:  # the dask extra is optional
        pass
    for cls in runners:
        parameters = inspect.signature(cls.submit).parameters
        assert "dependencies" in parameters, _relies_on(
            f"{cls.__name__}.submit(dependencies=...)",
            "flows/study.py: submit() passes the upstream edges",
        )
