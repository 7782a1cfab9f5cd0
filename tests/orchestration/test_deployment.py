"""The smoke study deployed from deployments/prefect.yaml onto a process work pool, run by a
real worker, against a real Prefect server backed by PostgreSQL (the session's server, see
conftest.py), all on loopback."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.orchestration.conftest import STUDY_STAGES, manifest_ids, ran_between
from tests.studies import copy_store

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
POOL = "posekit-process"


@pytest.fixture(scope="module")
def server(prefect_env):
    """The session's Prefect server (on PostgreSQL), seen from the repository root."""
    return {**prefect_env, "PWD": str(ROOT)}


def prefect(env, *args, check=True, timeout=300):
    out = subprocess.run(
        [sys.executable, "-m", "prefect", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=timeout,
    )
    if check:
        assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out


def wait_for(client, flow_run_id, timeout=600):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        run = client.read_flow_run(flow_run_id)
        if run.state is not None and run.state.is_final():
            return run
        time.sleep(2)
    pytest.fail(f"flow run {flow_run_id} did not finish in {timeout} s")


def test_every_entrypoint_loads_as_a_worker_loads_it():
    """A worker loads ``flows/study.py:study`` as a file from the working folder (not as
    ``posekit.flows.study``): its imports must resolve there, to the posekit flow."""
    import yaml

    config = yaml.safe_load((ROOT / "deployments" / "prefect.yaml").read_text())
    entrypoints = sorted({d["entrypoint"] for d in config["deployments"]})
    assert entrypoints == ["flows/study.py:study"]
    code = (
        "import sys\n"
        "from prefect.flows import load_flow_from_entrypoint\n"
        "flow = load_flow_from_entrypoint(sys.argv[1], use_placeholder_flow=False)\n"
        "print(flow.name, flow.fn.__module__)\n"
    )
    command = [sys.executable, "-c", code, entrypoints[0]]
    out = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split()[0] == "posekit-study"


def test_deploy_the_smoke_study_and_run_it_twice_on_a_worker(server, smoke_study, tmp_path):
    """The first run reuses the smoke study's experts, references and trained cells (a copy of
    the session's store: the costly PPO nodes) and computes the rest on the worker's process
    pool; the second run finds every node cached."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import ArtifactFilter, ArtifactFilterFlowRunId
    from prefect.client.schemas.schedules import CronSchedule
    from prefect.settings import PREFECT_API_URL, temporary_settings

    store = tmp_path / "store"
    reused = [n for n in smoke_study.nodes if n.stage in ("expert", "reference", "train")]
    copy_store(smoke_study.store, store, only=[(n.stage, n.key) for n in reused])
    prefilled = manifest_ids(store)
    computed = {(n.stage, n.cell) for n in smoke_study.nodes} - {(n.stage, n.cell) for n in reused}
    prefect(server, "work-pool", "create", POOL, "--type", "process")
    prefect(server, "--no-prompt", "deploy", "--prefect-file", "deployments/prefect.yaml", "--all")
    log = open(tmp_path / "worker.log", "w")  # noqa: SIM115 - closed below
    worker = subprocess.Popen(
        [sys.executable, "-m", "prefect", "worker", "start", "--pool", POOL],
        stdout=log,
        stderr=subprocess.STDOUT,
        env=server,
        cwd=ROOT,
    )
    # Prefect read its settings when it was imported: set the API URL in them, or this client
    # (and wait_for_task_runs) would start a temporary server of their own
    api = temporary_settings({PREFECT_API_URL: server["PREFECT_API_URL"]})
    try:
        with api, get_client(sync_client=True) as client:
            deployments = {d.name: d for d in client.read_deployments()}
            assert {"quick-weekly", "paper", "smoke"} <= set(deployments)
            weekly = deployments["quick-weekly"]
            assert weekly.parameters["profile"] == "quick"
            schedule = weekly.schedules[0].schedule if weekly.schedules else None
            assert isinstance(schedule, CronSchedule) and schedule.cron == "0 3 * * 1"
            assert deployments["paper"].parameters["profile"] == "paper"
            assert all(d.work_pool_name == POOL for d in deployments.values())

            runs = []
            for _ in range(2):
                out = prefect(
                    server,
                    "deployment",
                    "run",
                    "posekit-study/smoke",
                    "--param",
                    f"store_url={store}",
                    "--param",
                    "workers=2",
                )
                flow_run_id = next(
                    line.split()[-1] for line in out.stdout.splitlines() if "UUID" in line
                )
                before = manifest_ids(store)
                run = wait_for(client, flow_run_id)
                worker_log = (tmp_path / "worker.log").read_text()[-3000:]
                assert run.state.is_completed(), (run.state, worker_log)
                runs.append((run, before, manifest_ids(store)))

            (first, _, after_first), (second, before_second, after_second) = runs
            assert ran_between(prefilled, after_first) == computed  # the worker computed these
            stages = {stage for stage, _ in after_first}
            assert stages == STUDY_STAGES
            assert after_second == before_second == after_first  # nothing recomputed

            from posekit.flows.server import wait_for_task_runs

            # task-run states reach the server as events, after the flow run's own state
            stage_runs = wait_for_task_runs(second.id, expected=len(after_first))
            assert len(stage_runs) == len(after_first)
            assert all(r.state.name == "Cached" for r in stage_runs), sorted(
                {r.state.name for r in stage_runs}
            )

            artifacts = client.read_artifacts(
                artifact_filter=ArtifactFilter(
                    flow_run_id=ArtifactFilterFlowRunId(any_=[second.id])
                )
            )
            by_key = {a.key: a.data for a in artifacts}
            assert {"smoke-cells", "smoke-sweep", "smoke-report"} <= set(by_key)
            report, cells_json = by_key["smoke-report"], by_key["smoke-cells"]
            assert isinstance(report, str)
            header, _, body = report.partition("\n\n")  # where the HTML report is, first
            assert header.startswith("> The full report, videos included, is one HTML file: [")
            assert "# posekit study: smoke" in body.splitlines()  # below the smoke notice
            assert isinstance(cells_json, str)
            cells = json.loads(cells_json)
            assert len(cells) == 12 and {c["status"] for c in cells} == {"ok"}
    finally:
        worker.terminate()
        try:
            worker.wait(timeout=30)
        except subprocess.TimeoutExpired:  # a loaded machine: stop it for good
            worker.kill()
            worker.wait()
        log.close()
