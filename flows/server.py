"""A local Prefect server that ``posekit run`` starts once and reuses.

Prefect's temporary (ephemeral) server starts in each process that needs one, so every run
waits for its slow start, and it can lose task-run records when the process exits right
after the flow (docs/performance.md). So ``posekit run`` with no ``PREFECT_API_URL`` starts
``prefect server start`` on a free loopback port (SQLite in ``PREFECT_HOME``), records it in
``$PREFECT_HOME/posekit-server.json`` and reuses it on later runs; worker processes inherit
its URL. ``posekit ui`` prints its address; ``posekit ui --stop`` stops it. The server's UI
is told its own API URL (:func:`server_settings`): by default Prefect's UI talks to port 4200.

A process id alone does not name a process for long: once the server has exited, the system
may give its number to any other process. So the state file also records when the server's
process started, and only a live process that started then, and whose command line is a
``prefect server start`` on the recorded port, is taken for the server (reused or signalled).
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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from posekit.errors import PosekitError

if TYPE_CHECKING:
    from posekit.pipeline.plan import Node

__all__ = [
    "ensure_server",
    "expected_task_runs",
    "process_identity",
    "server_environment",
    "server_settings",
    "server_status",
    "start_server",
    "stop_server",
    "ui_settings_api_url",
    "wait_for_task_runs",
]


#: The server's task-run recorder writes the task-run states it receives as events. By
#: default it writes them one at a time (batch size 1), so the UI shows a study's last task
#: runs long after its flow has returned. Batches of up to 200, flushed at least every second,
#: record the same events within about a second (docs/performance.md). The flush interval
#: must be a whole number of seconds: Prefect 3.9 truncates it to an int, and 0 makes the
#: recorder's flush loop spin on a core. Only servers that posekit starts get these, and an
#: environment variable of the same name wins.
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


def ui_settings_api_url(base_url: str, timeout: float = 2.0) -> str | None:
    """The API URL that the UI served at ``base_url`` sends the browser to (its
    ``/ui-settings``); ``None`` where no UI answers there."""
    try:
        with urllib.request.urlopen(f"{base_url}/ui-settings", timeout=timeout) as response:
            return json.loads(response.read()).get("api_url")
    except (OSError, ValueError):
        return None


def server_settings(port: int) -> dict[str, str]:
    """The settings that make a server on ``port`` serve a UI that talks to itself.

    The UI is a page in the browser that asks ``/ui-settings`` where the API is. Prefect
    answers with ``PREFECT_SERVER_UI_API_URL``, which defaults to ``PREFECT_API_URL`` or else to
    ``PREFECT_SERVER_API_HOST``:``PREFECT_SERVER_API_PORT`` (4200) - not to the ``--port`` the
    server was started with. So without these a server on a free port sends the browser to
    port 4200: "Can't connect to Server API", or another server's runs where one listens
    there (docs/architecture.md). These win over the user's own settings (environment or
    profile), which name some other server.
    """
    api_url = f"http://127.0.0.1:{port}/api"
    return {
        "PREFECT_SERVER_API_HOST": "127.0.0.1",
        "PREFECT_SERVER_API_PORT": str(port),
        "PREFECT_SERVER_UI_API_URL": api_url,
        "PREFECT_UI_API_URL": api_url,  # the 2.x name, which Prefect 3 still reads
        "PREFECT_UI_URL": api_url.removesuffix("/api"),  # links the server itself writes
    }


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass(frozen=True)
class ProcessIdentity:
    """What tells a live process from a later one given the same id."""

    started: str  # clock ticks after boot (Linux), or ps's start time elsewhere
    cmdline: tuple[str, ...]


def process_identity(pid: int) -> ProcessIdentity | None:
    """The identity of live process ``pid``; ``None`` if there is none (or only a zombie)."""
    if Path("/proc/self/stat").exists():
        return _identity_from_proc(pid)
    return _identity_from_ps(pid)


def _identity_from_proc(pid: int) -> ProcessIdentity | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()  # after the command name, which may hold spaces
    state, started = fields[0], fields[19]  # stat(5): field 3 is the state, 22 the start time
    if state in ("Z", "X"):  # exited, not yet reaped by its parent
        return None
    return ProcessIdentity(started, tuple(a.decode() for a in cmdline.split(b"\0") if a))


def _identity_from_ps(pid: int) -> ProcessIdentity | None:
    """The identity from POSIX ``ps``, where there is no /proc (macOS)."""
    out = subprocess.run(
        ["ps", "-o", "stat=", "-o", "lstart=", "-o", "command=", "-p", str(pid)],
        capture_output=True,
        text=True,
    )
    parts = out.stdout.split()
    if out.returncode != 0 or len(parts) < 7 or parts[0].startswith("Z"):
        return None
    return ProcessIdentity(" ".join(parts[1:6]), tuple(parts[6:]))


def is_prefect_server(identity: ProcessIdentity, port: int) -> bool:
    """Whether a command line is ``prefect server start`` listening on ``port``."""
    args = list(identity.cmdline)
    starts = any(args[i : i + 3] == ["prefect", "server", "start"] for i in range(len(args)))
    on_port = any(args[i : i + 2] == ["--port", str(port)] for i in range(len(args)))
    return starts and on_port


def _read_state() -> dict | None:
    try:
        return json.loads(_state_file().read_text())
    except (OSError, ValueError):
        return None


def _recorded_server_alive(state: dict) -> bool:
    """Whether the recorded process still runs and is the server that was recorded."""
    pid, started, port = state.get("pid"), state.get("started"), state.get("port")
    if not isinstance(pid, int) or started is None or not isinstance(port, int):
        return False  # a record that cannot be verified names no server
    identity = process_identity(pid)
    return (
        identity is not None and identity.started == started and is_prefect_server(identity, port)
    )


def server_status() -> dict | None:
    """The recorded server, if it is that same process, alive, and answers."""
    state = _read_state()
    if state is None or not _recorded_server_alive(state):
        return None
    return state if _healthy(state.get("api_url", "")) else None


def ensure_server(
    timeout: float = 120.0, echo: Callable[[str], object] = print, for_ui: bool = False
) -> str:
    """The API URL of a running local server, starting one if none answers.

    :param for_ui: restart a recorded server whose UI talks to another API (one that an
        older posekit started without :func:`server_settings`); a run leaves it be, as
        another run may be recording to it
    """
    state = server_status()
    if state is not None:
        if not for_ui:
            return state["api_url"]
        ui_api_url = ui_settings_api_url(state["api_url"].removesuffix("/api"))
        if ui_api_url in (None, state["api_url"]):  # None: no UI served (disabled)
            return state["api_url"]
        echo(f"restarting the local Prefect server: its UI talks to {ui_api_url}")
        stop_server(echo=echo)  # its runs stay in the database the new one opens
    return start_server(timeout=timeout, echo=echo)


def server_environment(port: int) -> dict[str, str]:
    """The environment of a server started on ``port``: this process's, less its
    ``PREFECT_API_URL`` (some other server's), with :data:`RECORDER_SETTINGS` (where the user
    set none) and :func:`server_settings`."""
    env = {**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}
    env.pop("PREFECT_API_URL", None)
    for name, value in RECORDER_SETTINGS.items():
        env.setdefault(name, value)  # a setting of the user's own wins
    return env | server_settings(port)


def start_server(timeout: float = 120.0, echo: Callable[[str], object] = print) -> str:
    """Start a server on a free port, record it and return its API URL once it answers."""
    home = _home()
    home.mkdir(parents=True, exist_ok=True)
    port = _free_port()
    api_url = f"http://127.0.0.1:{port}/api"
    env = server_environment(port)
    command = [sys.executable, "-m", "prefect", "server", "start"]
    command += ["--host", "127.0.0.1", "--port", str(port)]
    with open(home / "posekit-server.log", "ab") as log:  # the child keeps its own copy
        proc = subprocess.Popen(
            command, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True
        )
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
    identity = process_identity(proc.pid)
    started = None if identity is None else identity.started
    record = {"api_url": api_url, "port": port, "pid": proc.pid, "started": started}
    _state_file().write_text(json.dumps(record))
    return api_url


def stop_server(timeout: float = 30.0, echo: Callable[[str], object] = print) -> bool:
    """Stop the recorded server and wait until it has exited; whether one was running.

    A recorded process that is gone, or is not that server any more (its id reused), is
    not signalled: the stale record is removed. A server that has not exited ``timeout``
    seconds after SIGTERM is killed.
    """
    state = _read_state()
    if state is None:
        return False
    if not _recorded_server_alive(state):
        echo(f"the recorded server (pid {state.get('pid')}) is not running: not signalled")
        _state_file().unlink(missing_ok=True)
        return False
    pid, started = state["pid"], state["started"]
    _signal_server(pid, signal.SIGTERM)
    if not _wait_until_gone(pid, started, timeout):
        echo(f"the server (pid {pid}) did not exit {timeout:g} s after SIGTERM: killing it")
        _signal_server(pid, signal.SIGKILL)
        if not _wait_until_gone(pid, started, 10.0):
            raise PosekitError(f"the Prefect server (pid {pid}) survived SIGKILL")
    _state_file().unlink(missing_ok=True)
    return True


def _signal_server(pid: int, signum: int) -> None:
    """Signal the server and, as it leads its own session, what it started."""
    try:
        if os.getpgid(pid) == pid:
            os.killpg(pid, signum)
        else:
            os.kill(pid, signum)
    except ProcessLookupError:  # exited in between
        pass
    except PermissionError as exc:
        raise PosekitError(f"the Prefect server (pid {pid}) cannot be signalled: {exc}") from exc


def _wait_until_gone(pid: int, started: str, timeout: float) -> bool:
    """Wait up to ``timeout`` seconds for process ``pid`` started at ``started`` to exit;
    whether it did. Only its start time is compared: an exiting process has already given
    up its command line."""
    deadline = time.monotonic() + timeout
    while (identity := process_identity(pid)) is not None and identity.started == started:
        if time.monotonic() > deadline:
            return False
        time.sleep(0.1)
    return True


def expected_task_runs(nodes: Sequence[Node], runs: Sequence[Any]) -> int:
    """How many task runs a flow run of the plan ``nodes`` records, given the final ``runs``
    read so far: one per node, less the nodes that never start
    because a node upstream of them failed (the report starts whatever failed). A runner
    that does record such a node (as a failed run) has it counted again.
    """
    failed = {
        r.name
        for r in runs
        if r.state is not None and r.state.is_final() and not r.state.is_completed()
    }
    recorded = {r.name for r in runs}
    skipped: set[int] = set()
    for node in nodes:  # plan order: a node's inputs come before it
        if node.stage == "report":
            continue
        if any(up.name in failed or id(up) in skipped for up in node.inputs.values()):
            skipped.add(id(node))
    unrecorded = [n for n in nodes if id(n) in skipped and n.name not in recorded]
    return len(nodes) - len(unrecorded)


def wait_for_task_runs(
    flow_run_id, expected: int | Callable[[list], int], timeout: float = 60.0
) -> list:
    """Block until the API holds ``expected`` task runs of the flow run, all in final states.

    Task-run states reach the server as events; returning before they are persisted leaves
    an incomplete graph in the UI.

    :param expected: a count, or a function of the final runs read so far that gives it
        (:func:`expected_task_runs`: a failed node's descendants never start, so a fixed
        count would wait out the timeout)
    """
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId

    deadline = time.monotonic() + timeout
    flow_filter = FlowRunFilter(id=FlowRunFilterId(any_=[flow_run_id]))
    with get_client(sync_client=True) as client:
        while True:
            runs: list = []
            while True:  # the API serves at most 200 rows a page
                page = client.read_task_runs(
                    flow_run_filter=flow_filter, limit=200, offset=len(runs)
                )
                runs += page
                if len(page) < 200:
                    break
            done = [r for r in runs if r.state is not None and r.state.is_final()]
            want = expected(done) if callable(expected) else expected
            if len(done) >= want or time.monotonic() > deadline:
                return runs
            time.sleep(0.2)


def crash_orphaned_run(record: dict[str, Any] | None) -> str | None:
    """Mark the flow run of a study's previous run Crashed, with its task runs that never
    finished, if its flow process on this host is gone (killed: nothing told Prefect) while
    Prefect still has it running; returns what was done, for the terminal (``None``: nothing
    to do).

    :param record: the store's record of the study's latest run
        (:meth:`posekit.pipeline.store.ArtifactStore.run_record`)
    """
    if not record or record.get("host") != socket.gethostname():
        return None  # another host's process cannot be looked at from here
    pid, run_id = record.get("pid"), record.get("flow_run_id")
    if not isinstance(pid, int) or not run_id or process_identity(pid) is not None:
        return None
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId
    from prefect.states import Crashed

    message = f"its flow process (pid {pid} on {record['host']}) is gone"
    with get_client(sync_client=True) as client:
        try:
            run = client.read_flow_run(run_id)
        except Exception:  # noqa: BLE001 - a run of another server, or deleted
            return None
        if run.state is None or run.state.is_final():
            return None
        client.set_flow_run_state(run.id, Crashed(message=message), force=True)
        open_tasks = [
            t
            for t in client.read_task_runs(
                flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[run.id]))
            )
            if t.state is None or not t.state.is_final()
        ]
        for t in open_tasks:
            client.set_task_run_state(t.id, Crashed(message=message), force=True)
    return (
        f"marked flow run {run.name} Crashed, with {len(open_tasks)} unfinished task run(s): "
        f"{message}"
    )
