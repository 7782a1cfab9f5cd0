"""Fixtures for the orchestration tests: a real local Prefect server and a tiny study."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

TINY = {
    "name": "tiny",
    "envs": ["Hopper-v5"],
    "experts": {"Hopper-v5": {"budget": 512, "ppo": {"n_steps": 256, "n_epochs": 1}}},
    "reference": {"length": 30, "seed": 0},
    "reward": {"alpha": 5.0},
    "seeds": [0],
    "ppo": {"n_steps": 128, "batch_size": 64, "n_epochs": 1},
    "groups": [{"name": "main", "budget": 256,
                "conditions": ["clean", "dropout-zero p=0.3"]}],
    "evaluation": {"seeds": [10000]},
    "sweep": {"rules": ["zero", "hold"], "rates": [0.3], "seeds": [0]},
    "training": {"log_every": 128},
}  # fmt: skip


def write_config(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="session")
def prefect_env(tmp_path_factory):
    """A real `prefect server start` on loopback (SQLite), as `posekit run` uses it."""
    home = tmp_path_factory.mktemp("prefect-home")
    old = dict(os.environ)
    os.environ["PREFECT_HOME"] = str(home)
    os.environ["PREFECT_SERVER_ANALYTICS_ENABLED"] = "false"
    os.environ.pop("PREFECT_API_URL", None)
    from flows.server import ensure_server, stop_server

    api_url = ensure_server(echo=lambda *_: None)
    env = {**os.environ, "PREFECT_API_URL": api_url}
    yield env
    stop_server()
    os.environ.clear()
    os.environ.update(old)


def posekit(env: dict, *args: str, cwd: Path | None = None, pythonpath: Path | None = None):
    """Run the real CLI in a subprocess; returns the CompletedProcess."""
    run_env = dict(env)
    if pythonpath is not None:  # `python -m` puts the working folder first on sys.path
        run_env["PYTHONPATH"] = str(pythonpath)
        cwd = pythonpath
    return subprocess.run(
        [sys.executable, "-m", "flows.cli", *args],
        capture_output=True, text=True, env=run_env, cwd=cwd, timeout=600,
    )  # fmt: skip


def plan_json(env: dict, config: Path, store: Path, **kw) -> list[dict]:
    out = posekit(env, "plan", str(config), "--store", str(store), "--json", **kw)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def to_run(plan: list[dict]) -> set[tuple[str, str]]:
    return {(d["stage"], d["cell"]) for d in plan if d["status"] == "run"}


def manifest_ids(store: Path) -> dict[tuple[str, str], tuple[str, str]]:
    """(stage, cell+key) -> manifest id, for every committed artifact."""
    out = {}
    for manifest in store.glob("*/*/manifest.json"):
        data = json.loads(manifest.read_text())
        out[(data["stage"], data["key"])] = (data["cell"], data["id"])
    return out


def ran_between(before: dict, after: dict) -> set[tuple[str, str]]:
    """(stage, cell) of artifacts that are new or were rewritten."""
    return {(stage, cell) for (stage, key), (cell, mid) in after.items()
            if before.get((stage, key), (None, None))[1] != mid}  # fmt: skip


@pytest.fixture(scope="session")
def smoke_run(prefect_env, tmp_path_factory):
    """`posekit run --profile smoke --workers 2` into a fresh store, once per session."""
    store = tmp_path_factory.mktemp("smoke") / "store"
    out = posekit(prefect_env, "run", "--profile", "smoke", "--store", str(store),
                  "--workers", "2")  # fmt: skip
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return store, out
