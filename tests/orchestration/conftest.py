"""Fixtures for the orchestration tests: a real local Prefect server and a tiny study."""

from __future__ import annotations

import glob
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any
from uuid import UUID

import pytest
import yaml

from posekit.flows.server import _free_port, process_identity
from tests.studies import LARGER_TINY_SIZES, tiny_study

TINY: dict[str, Any] = tiny_study(
    **LARGER_TINY_SIZES,
    reward={"alpha": 5.0},
    groups=[{"name": "main", "budget": 256, "conditions": ["clean", "dropout-zero p=0.3"]}],
    sweep={"rules": ["zero", "hold"], "rates": [0.3], "seeds": [0]},
    training={"log_every": 128},
)


#: the stages of a study without videos (TINY and the smoke profile): all but render
STUDY_STAGES = {"expert", "reference", "evaluate", "sweep", "train", "align", "report"}


def write_config(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _pg_bin(name: str) -> str:
    found = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    path = found[-1] if found else shutil.which(name)
    if not path:
        pytest.fail(f"PostgreSQL's {name} is not installed (.ci/run installs postgresql)")
    return path


def _as_postgres(cmd: list[str]) -> list[str]:
    """PostgreSQL refuses to run as root: run its tools as the postgres user when we are."""
    return ["runuser", "-u", "postgres", "--", *cmd] if os.geteuid() == 0 else cmd


@pytest.fixture(scope="session")
def postgres_url():
    """A throwaway PostgreSQL cluster on a free loopback port; yields its SQLAlchemy URL."""
    # not under pytest's temp root: it is private to root, and the server runs as postgres
    data = Path(tempfile.mkdtemp(prefix="posekit-pg-"))
    if os.geteuid() == 0:
        shutil.chown(data, "postgres", "postgres")
    port = _free_port()
    subprocess.run(
        _as_postgres([_pg_bin("initdb"), "-D", str(data), "-A", "trust", "-U", "postgres"]),
        check=True,
        capture_output=True,
    )
    options = f"-p {port} -c listen_addresses=127.0.0.1 -k {data}"
    subprocess.run(
        _as_postgres(
            [
                _pg_bin("pg_ctl"),
                "-D",
                str(data),
                "-l",
                str(data / "log"),
                "-w",
                "-o",
                options,
                "start",
            ]
        ),
        check=True,
        capture_output=True,
    )
    try:
        subprocess.run(
            [_pg_bin("createdb"), "-h", "127.0.0.1", "-p", str(port), "-U", "postgres", "prefect"],
            check=True,
            capture_output=True,
        )
        yield f"postgresql+asyncpg://postgres@127.0.0.1:{port}/prefect"
    finally:
        subprocess.run(
            _as_postgres([_pg_bin("pg_ctl"), "-D", str(data), "-m", "fast", "stop"]),
            capture_output=True,
        )
        shutil.rmtree(data, ignore_errors=True)


@pytest.fixture(scope="session")
def prefect_env(postgres_url, tmp_path_factory):
    """A real `prefect server start` on loopback, on PostgreSQL: Prefect's recommendation once
    several runs write to one server (the tests run two flows at once; SQLite answered 503
    under that load). `smoke_run` covers the SQLite default that `posekit run` starts."""
    home = tmp_path_factory.mktemp("prefect-home")
    old = dict(os.environ)
    os.environ.update(
        {
            "PREFECT_HOME": str(home),
            "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
            "PREFECT_API_DATABASE_CONNECTION_URL": postgres_url,
        }
    )
    os.environ.pop("PREFECT_API_URL", None)
    from posekit.flows.server import ensure_server, stop_server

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
        [sys.executable, "-m", "posekit.flows.cli", *args],
        capture_output=True,
        text=True,
        env=run_env,
        cwd=cwd,
        timeout=600,
    )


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
    return {
        (stage, cell)
        for (stage, key), (cell, mid) in after.items()
        if before.get((stage, key), (None, None))[1] != mid
    }


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory):
    """`posekit run --profile smoke --workers 2` with no Prefect server configured, as a new
    user runs it: it starts its own local server (SQLite) in a fresh PREFECT_HOME.

    Yields the store, the CLI's output and that server's API URL; stops the server after.
    """
    folder = tmp_path_factory.mktemp("smoke")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREFECT_API", "PREFECT_HOME"))}
    env |= {
        "PREFECT_HOME": str(folder / "prefect-home"),
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
    }
    store = folder / "store"
    out = posekit(env, "run", "--profile", "smoke", "--store", str(store), "--workers", "2")
    state = json.loads((folder / "prefect-home" / "posekit-server.json").read_text())
    try:
        assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
        yield store, out, state["api_url"]
    finally:
        stopped = posekit(env, "ui", "--stop")
    assert stopped.stdout.strip() == "stopped", stopped.stdout + stopped.stderr
    assert process_identity(state["pid"]) is None, "`posekit ui --stop` returned before it exited"


@pytest.fixture(scope="session")
def smoke_ui(smoke_run) -> str:
    """The UI address that `posekit ui` prints for the smoke run's server (as its user would
    run it after `posekit run`: the same PREFECT_HOME, no PREFECT_API_URL)."""
    store, _, api_url = smoke_run
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREFECT_API", "PREFECT_HOME"))}
    env |= {
        "PREFECT_HOME": str(store.parent / "prefect-home"),
        "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
    }
    out = posekit(env, "ui")
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"api: {api_url}" in out.stdout.splitlines(), out.stdout  # no other server
    found = re.search(r"^Prefect UI: (\S+)", out.stdout, re.M)
    assert found, out.stdout
    return found.group(1)


def flow_run_id(out) -> UUID:
    """The id of the flow run a `posekit run` printed (Prefect logs its UI address)."""
    found = re.search(r"/runs/flow-run/([0-9a-f-]{36})", out.stdout + out.stderr)
    assert found, "no flow-run address in the output"
    return UUID(found.group(1))


def task_runs_of(api_url: str, run_id: UUID) -> list:
    """Every task run of flow run ``run_id`` on the server at ``api_url``."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId
    from prefect.settings import PREFECT_API_URL, temporary_settings

    with temporary_settings({PREFECT_API_URL: api_url}):
        with get_client(sync_client=True) as client:
            return client.read_task_runs(
                flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[run_id])), limit=200
            )
