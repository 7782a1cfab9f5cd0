"""Faults through the real CLI: a killed run, a failing cell, a damaged artifact.

Each test starts from a store that holds some of the tiny study's finished nodes, computed
once in this process (``tiny``), so that the CLI runs what the fault is about: the cells
around a kill or a failure, and what a damaged artifact makes rerun."""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from posekit.pipeline.config import StudyConfig
from tests.orchestration.conftest import (
    STUDY_STAGES,
    TINY,
    manifest_ids,
    plan_json,
    posekit,
    ran_between,
    to_run,
    write_config,
)
from tests.studies import Study, compute_study, copy_store

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Study:
    """The tiny study (``TINY``), every node computed in this process, without Prefect."""
    return compute_study(StudyConfig.from_dict(TINY), tmp_path_factory.mktemp("tiny") / "store")


def start_from(tiny: Study, store: Path, stages: tuple[str, ...] | None = None) -> set[str]:
    """``store``, a copy of the tiny study's store (of its ``stages``' nodes only, if given);
    returns the keys copied."""
    nodes = [n for n in tiny.nodes if stages is None or n.stage in stages]
    copy_store(
        tiny.store, store, only=None if stages is None else [(n.stage, n.key) for n in nodes]
    )
    return {n.key for n in nodes}


def assert_cached(plan: list[dict], keys: set[str]) -> None:
    """Every node of ``plan`` whose key is among ``keys`` (copied in) is cached."""
    copied = [d for d in plan if d["key"] in keys]
    assert copied and all(d["status"] == "cached" for d in copied), [
        (d["name"], d["status"], d["reasons"]) for d in copied
    ]


def newest_checkpoint(folder: Path) -> int:
    """Steps of the newest complete training checkpoint in ``folder`` (0 if none)."""
    from posekit.checkpoint import latest

    found = latest(folder) if folder.is_dir() else None
    return 0 if found is None else found[0]


def run_until_checkpoint(env: dict, config: Path, store: Path, checkpoints: Path, steps: int):
    """`posekit run` in a session of its own, returned once ``checkpoints`` holds a
    checkpoint at ``steps`` or more (or after 300 s)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "posekit.flows.cli", "run", str(config), "--store", str(store)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 300
    while newest_checkpoint(checkpoints) < steps and time.monotonic() < deadline:
        time.sleep(0.1)
    return proc


def test_a_run_killed_mid_cell_resumes_it_and_reuses_everything_finished(
    prefect_env, tiny, tmp_path
):
    cfg = copy.deepcopy(TINY)
    cfg["groups"] = [
        {"name": "main", "budget": 256, "conditions": ["clean"]},
        {"name": "long", "budget": 8192, "conditions": ["dropout-zero p=0.3"]},
    ]
    cfg["training"] = {"checkpoint_every": 1024, "log_every": 1024}
    config = write_config(tmp_path / "kill.yaml", cfg)
    store = tmp_path / "store"
    copied = start_from(tiny, store, ("expert", "reference"))
    plan = plan_json(prefect_env, config, store)
    assert_cached(plan, copied)
    long_train = next(d for d in plan if d["stage"] == "train" and "long" in d["cell"])
    checkpoints = store / ".checkpoints" / "train" / long_train["key"]
    proc = run_until_checkpoint(prefect_env, config, store, checkpoints, 2048)
    os.killpg(proc.pid, signal.SIGKILL)  # the CLI and its worker processes
    proc.wait()
    finished = manifest_ids(store)
    assert ("train", long_train["key"]) not in finished
    assert finished, "some stages had finished before the kill"

    plan = plan_json(prefect_env, config, store)
    assert to_run(plan) >= {("train", long_train["cell"])}
    assert not any((d["stage"], d["key"]) in finished for d in plan if d["status"] == "run")
    out = posekit(prefect_env, "run", str(config), "--store", str(store))
    assert out.returncode == 0, out.stderr[-2000:]
    after = manifest_ids(store)
    assert {k: v for k, v in after.items() if k in finished} == finished  # reused untouched
    manifest = json.loads((store / "train" / long_train["key"] / "manifest.json").read_text())
    assert manifest["summary"]["resumed_from"] >= 2048
    assert manifest["summary"]["num_timesteps"] >= 8192


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "--ppid", str(pid), "-o", "pid="], capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


def test_a_killed_flow_takes_its_workers_and_the_next_run_marks_it_crashed(
    prefect_env, tiny, tmp_path
):
    """SIGKILL of the flow process alone: its pool workers exit within seconds instead of
    finishing orphaned work, and the next `posekit run` marks the killed flow run and its
    unfinished task runs Crashed in Prefect (nothing else could tell it), then resumes."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId
    from prefect.settings import PREFECT_API_URL, temporary_settings

    from posekit.flows.server import process_identity

    cfg = copy.deepcopy(TINY)
    cfg["groups"] = [{"name": "long", "budget": 8192, "conditions": ["clean"]}]
    cfg["training"] = {"checkpoint_every": 1024, "log_every": 1024}
    config = write_config(tmp_path / "orphan.yaml", cfg)
    store = tmp_path / "store"
    copied = start_from(tiny, store, ("expert", "reference"))
    plan = plan_json(prefect_env, config, store)
    assert_cached(plan, copied)
    train = next(d for d in plan if d["stage"] == "train")
    checkpoints = store / ".checkpoints" / "train" / train["key"]
    proc = run_until_checkpoint(prefect_env, config, store, checkpoints, 1024)
    workers = [
        p
        for p in _children(proc.pid)
        if "spawn_main" in " ".join(getattr(process_identity(p), "cmdline", ()))
    ]
    assert workers, "no worker process was training"
    os.kill(proc.pid, signal.SIGKILL)  # the flow process only
    proc.wait()
    deadline = time.monotonic() + 20
    while any(process_identity(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not any(process_identity(p) for p in workers), "the workers outlived their flow"

    record = json.loads(next((store / ".runs").glob("*.json")).read_text())
    out = posekit(prefect_env, "run", str(config), "--store", str(store))
    assert out.returncode == 0, out.stderr[-2000:]
    assert "marked flow run " in out.stdout and "Crashed" in out.stdout
    assert f"its flow process (pid {proc.pid} on " in out.stdout
    with temporary_settings({PREFECT_API_URL: prefect_env["PREFECT_API_URL"]}):
        with get_client(sync_client=True) as client:
            killed = client.read_flow_run(record["flow_run_id"])
            tasks = client.read_task_runs(
                flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[killed.id]))
            )
    assert killed.state is not None and killed.state.type.value == "CRASHED"
    assert tasks and all(t.state is not None and t.state.is_final() for t in tasks)
    manifest = json.loads((store / "train" / train["key"] / "manifest.json").read_text())
    assert manifest["summary"]["resumed_from"] >= 1024


def test_a_failing_cell_does_not_stop_the_study_and_the_report_shows_it(
    prefect_env, tiny, tmp_path
):
    cfg = copy.deepcopy(TINY)
    cfg["groups"].append(
        {
            "name": "diverge",
            "budget": 512,
            "conditions": ["clean"],
            "ppo": {"n_steps": 128, "n_epochs": 4, "learning_rate": 1e6, "max_grad_norm": 1e9},
        }
    )
    config = write_config(tmp_path / "fail.yaml", cfg)
    store = tmp_path / "store"
    copied = start_from(tiny, store, ("expert", "reference"))
    assert_cached(plan_json(prefect_env, config, store), copied)
    out = posekit(prefect_env, "run", str(config), "--store", str(store))
    assert out.returncode == 1, out.stdout[-2000:] + out.stderr[-2000:]
    assert "train Hopper-v5 | clean | seed 0 | diverge" in out.stderr
    ran = {stage for stage, key in manifest_ids(store) if key not in copied}
    assert ran == STUDY_STAGES - {"expert", "reference"}  # every other stage ran beside it
    report = next(store.glob("report/*/report.md")).read_text()
    assert "train failed: PosekitError: PPO diverged at step" in report
    assert "ValueError" in report  # the original error is kept
    cells = pd.read_parquet(next(store.glob("report/*/cells.parquet"))).set_index("label")
    assert cells.loc["Hopper-v5 | clean | seed 0 | diverge", "status"] == "failed"
    assert (cells.drop("Hopper-v5 | clean | seed 0 | diverge")["status"] == "ok").all()


def test_verify_lists_a_damaged_artifact_and_the_next_run_recomputes_it(
    prefect_env, tiny, tmp_path
):
    config = write_config(tmp_path / "tiny.yaml", TINY)
    store = tmp_path / "store"
    copied = start_from(tiny, store)
    assert_cached(plan_json(prefect_env, config, store), copied)
    assert posekit(prefect_env, "verify", "--store", str(store)).returncode == 0
    target = next(store.glob("reference/*/frames.parquet"))
    target.write_bytes(target.read_bytes()[:-10])
    out = posekit(prefect_env, "verify", "--store", str(store))
    assert out.returncode == 1
    key = target.parent.name
    assert f"DAMAGED reference/{key}: frames.parquet at {target.parent}" in out.stdout
    before = manifest_ids(store)
    out = posekit(prefect_env, "run", str(config), "--store", str(store))
    assert out.returncode == 0
    assert f"reference {key} is damaged" in out.stdout + out.stderr
    ran = ran_between(before, manifest_ids(store))
    assert ("reference", "Hopper-v5") in ran
    assert posekit(prefect_env, "verify", "--store", str(store)).returncode == 0
