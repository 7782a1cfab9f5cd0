"""The local server's record: only the process that was started is reused or signalled, and
stopping it returns once it has exited. Fake servers stand in for `prefect server start`."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import threading
import time
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path

import pytest

from posekit.flows import server
from posekit.flows.cli import main
from posekit.flows.server import _free_port, process_identity

#: a process whose command line reads as `prefect server start --port N`; on SIGTERM it
#: exits after argv[1] seconds, or never if that is negative
FAKE_SERVER = textwrap.dedent("""
    import signal, sys, time
    delay = float(sys.argv[1])

    def term(*_):
        if delay >= 0:
            time.sleep(delay)
            sys.exit(0)

    signal.signal(signal.SIGTERM, term)
    print("up", flush=True)
    while True:
        time.sleep(0.05)
""")


@pytest.fixture
def home(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("PREFECT_HOME", str(tmp_path))
    return tmp_path


@pytest.fixture
def spawn():
    """Start processes that are killed after the test, whatever it did to them."""
    procs: list[subprocess.Popen[str]] = []

    def start(command: list[str]) -> subprocess.Popen[str]:
        proc = subprocess.Popen(command, stdout=subprocess.PIPE, text=True, start_new_session=True)
        procs.append(proc)
        if command[:2] == [sys.executable, "-c"]:
            assert proc.stdout is not None and proc.stdout.readline().strip() == "up"
        return proc

    yield start
    for proc in procs:
        proc.kill()
        proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()


def fake_server(spawn, port: int, delay: float = 0.0) -> subprocess.Popen:
    args = [str(delay), "prefect", "server", "start", "--host", "127.0.0.1", "--port", str(port)]
    return spawn([sys.executable, "-c", FAKE_SERVER, *args])


def record(home: Path, pid: int, port: int, started: str | None = None) -> None:
    """Write the state file as ensure_server does (``started`` defaults to the real one)."""
    if started is None:
        identity = process_identity(pid)
        assert identity is not None, f"no process {pid}"
        started = identity.started
    url = f"http://127.0.0.1:{port}/api"
    state = {"api_url": url, "port": port, "pid": pid, "started": started}
    (home / "posekit-server.json").write_text(json.dumps(state))


def test_a_recorded_pid_that_is_now_another_program_is_not_signalled(home, spawn, capsys):
    other = spawn(["sleep", "30"])  # the server exited; its pid went to this process
    record(home, other.pid, _free_port())
    assert main(["ui", "--stop"]) == 0
    out = capsys.readouterr().out
    assert f"pid {other.pid}) is not running: not signalled" in out
    assert "no posekit-managed server is running" in out
    assert other.poll() is None  # alive, never signalled
    assert not (home / "posekit-server.json").exists()  # the stale record is gone


def test_a_server_started_at_another_time_is_not_the_recorded_one(home, spawn):
    port = _free_port()
    proc = fake_server(spawn, port)
    record(home, proc.pid, port, started="12345")  # the same pid, started at another time
    assert server.stop_server(echo=lambda *_: None) is False
    assert proc.poll() is None
    record(home, proc.pid, port + 1)  # the right process, but a server on another port
    assert server.stop_server(echo=lambda *_: None) is False
    assert proc.poll() is None


def test_stop_returns_once_the_server_has_exited(home, spawn):
    port = _free_port()
    proc = fake_server(spawn, port, delay=1.0)  # takes a second to shut down
    record(home, proc.pid, port)
    t0 = time.monotonic()
    assert server.stop_server() is True
    assert time.monotonic() - t0 >= 1.0
    assert process_identity(proc.pid) is None  # exited (a zombie until this test reaps it)
    assert proc.wait(timeout=1) == 0
    assert not (home / "posekit-server.json").exists()


def test_a_server_that_ignores_sigterm_is_killed_after_the_timeout(home, spawn):
    port = _free_port()
    proc = fake_server(spawn, port, delay=-1)
    record(home, proc.pid, port)
    said: list[str] = []
    assert server.stop_server(timeout=1.0, echo=said.append) is True
    assert proc.wait(timeout=5) == -9
    assert "did not exit 1 s after SIGTERM: killing it" in said[0]


def test_an_answering_url_is_not_reused_when_the_recorded_process_is_gone(home, spawn):
    class Health(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            self.send_response(200)
            self.end_headers()

        def log_message(self, *args) -> None:
            pass

    http = HTTPServer(("127.0.0.1", 0), Health)
    threading.Thread(target=http.serve_forever, daemon=True).start()
    try:
        port = http.server_address[1]
        proc = fake_server(spawn, port)
        record(home, proc.pid, port)
        assert server.server_status() is not None  # the recorded server, answering
        proc.kill()
        proc.wait()
        assert server.server_status() is None  # something answers there, but not it
    finally:
        http.shutdown()
        http.server_close()


def test_ps_and_proc_give_the_same_identity_answers(spawn):
    proc = spawn(["sleep", "30"])
    by_ps = server._identity_from_ps(proc.pid)
    assert by_ps is not None and by_ps.cmdline == ("sleep", "30")
    by_proc = server._identity_from_proc(proc.pid)
    assert by_proc is not None and by_proc.cmdline == ("sleep", "30")
    proc.kill()
    proc.wait()
    assert server._identity_from_ps(proc.pid) is None
    assert server._identity_from_proc(proc.pid) is None
