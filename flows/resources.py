"""Environment-specific resources, chosen in one place: config resolution and task runner."""

from __future__ import annotations

import os

from prefect.task_runners import ProcessPoolTaskRunner, ThreadPoolTaskRunner

from posekit.config import StudyConfig, load_config, load_profile


def resolve_config(profile: str | None, config_path: str | None) -> StudyConfig:
    if config_path:
        return load_config(config_path)
    return load_profile(profile or "smoke")


def _one_torch_thread() -> None:
    """Worker initialiser: one torch thread per process (two per process on 2 cores was
    measured to slow SB3 PPO more than tenfold)."""
    import torch

    torch.set_num_threads(1)


def default_workers() -> int:
    return os.cpu_count() or 1


def task_runner(workers: int | None, kind: str = "process"):
    """The task runner: local worker processes by default (one per core)."""
    n = workers or default_workers()
    if kind == "thread":
        return ThreadPoolTaskRunner(max_workers=n)
    if kind == "process":
        return ProcessPoolTaskRunner(max_workers=n, initializer=_one_torch_thread)
    raise ValueError(f"unknown task runner {kind!r}; use process or thread")
