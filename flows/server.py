"""A local Prefect server that ``posekit run`` starts once and reuses.

Prefect's temporary (ephemeral) server starts in each process that needs one, takes 17 to
20 s to start here, and was seen to drop most task-run records when the process exits right
after the flow. So ``posekit run`` with no ``PREFECT_API_URL`` starts ``prefect server start``
on a free loopback port (SQLite in ``PREFECT_HOME``), records it in
``$PREFECT_HOME/posekit-server.json`` and reuses it on later runs; worker processes inherit
its URL. ``posekit ui`` prints its address; ``posekit ui --stop`` stops it.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

__all__ = ["ensure_server", "server_status", "stop_server", "wait_for_task_runs"]


#: The server's task-run recorder writes the task-run states it receives as events. By
#: default it writes them one at a time (batch size 1), so a study of 206 nodes (some 600
#: state events) took 7 to 9 s after its flow returned before the UI showed every task run.
#: Batches of up to 200, flushed at least every second, record the same events within about a
#: second (docs/performance.md). The flush interval must be a whole number of seconds: Prefect
#: 3.9 truncates it to an int, and 0 makes the recorder's flush loop spin on a core. Only
#: servers that posekit starts get these, and an environment variable of the same name wins.
RECORDER_SETTINGS = {
    "PREFECT_SERVER_SERVICES_TASK_RUN_RECORDER_BATCH_SIZE": "200",
    "PREFECT_SERVER_SERVICES_TASK_RUN_RECORDER_FLUSH_INTERVAL": "1",
}


def _home() -> Path:
    return Path(os.environ.get("PREFECT_HOME", Path.home() / ".prefect")).expanduser()


def _state_file() -> Path:
    return _home() / "posekit-server.json"


def _healthy(url: str, timeout: float = 2.0) -> bool:
    try:
        with urllib.request.urlopen(f"{url}/health", timeout=timeout) as response:
            return response.status == 200
    except OSError:
        return False


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def server_status() -> dict | None:
    """The recorded server, if it is alive and answers."""
    try:
        state = json.loads(_state_file().read_text())
    except (OSError, ValueError):
        return None
    return state if _healthy(state.get("api_url", "")) else None


def ensure_server(timeout: float = 120.0, echo=print) -> str:
    """The API URL of a running local server, starting one if none answers."""
    state = server_status()
    if state is not None:
        return state["api_url"]
    home = _home()
    home.mkdir(parents=True, exist_ok=True)
    port = _free_port()
    api_url = f"http://127.0.0.1:{port}/api"
    env = {**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}
    env.pop("PREFECT_API_URL", None)
    for name, value in RECORDER_SETTINGS.items():
        env.setdefault(name, value)  # a setting of the user's own wins
    log = open(home / "posekit-server.log", "ab")  # noqa: SIM115 - handed to the child
    proc = subprocess.Popen(
        [sys.executable, "-m", "prefect", "server", "start", "--host", "127.0.0.1",
         "--port", str(port)],
        stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True,
    )  # fmt: skip
    echo(f"starting a local Prefect server on {api_url} (first start takes ~20 s)...")
    deadline = time.monotonic() + timeout
    while not _healthy(api_url):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(
                f"the Prefect server did not start within {timeout:.0f} s; see "
                f"{home / 'posekit-server.log'}"
            )
        time.sleep(0.5)
    _state_file().write_text(json.dumps({"api_url": api_url, "pid": proc.pid}))
    return api_url


def stop_server() -> bool:
    """Stop the recorded server; whether one was running."""
    try:
        state = json.loads(_state_file().read_text())
    except (OSError, ValueError):
        return False
    try:
        os.killpg(state["pid"], signal.SIGTERM)
    except (ProcessLookupError, PermissionError):
        pass
    _state_file().unlink(missing_ok=True)
    return True


def wait_for_task_runs(flow_run_id, expected: int, timeout: float = 60.0) -> list:
    """Block until the API holds ``expected`` task runs of the flow run, all in final states.

    Task-run states reach the server as events; returning before they are persisted leaves
    an incomplete graph in the UI.
    """
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId

    deadline = time.monotonic() + timeout
    flow_filter = FlowRunFilter(id=FlowRunFilterId(any_=[flow_run_id]))
    with get_client(sync_client=True) as client:
        while True:
            runs: list = []
            while True:  # the API serves at most 200 rows a page
                page = client.read_task_runs(flow_run_filter=flow_filter, limit=200,
                                             offset=len(runs))  # fmt: skip
                runs += page
                if len(page) < 200:
                    break
            done = [r for r in runs if r.state is not None and r.state.is_final()]
            if len(done) >= expected or time.monotonic() > deadline:
                return runs
            time.sleep(0.2)
