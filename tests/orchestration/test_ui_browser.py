"""The Prefect UI of the server `posekit run` starts, as a person sees it: the address that
`posekit ui` prints, opened in headless Chromium (Debian's package; .ci/run installs it).

Prefect's UI is a single-page app that asks the server's ``/ui-settings`` where the API is.
The server `posekit run` starts listens on a free port; before flows/server.py set the UI's
API URL, ``/ui-settings`` sent the browser to port 4200 ("Can't connect to Server API", or
another server's runs). The browser test reuses the session's smoke run: no study of its own.

Chromium is driven through the DevTools protocol (``--remote-debugging-port`` and the
``websockets`` client that Prefect already depends on): the test waits for what it looks for
to appear in the rendered page, as the app fills it in, instead of for a fixed time.
"""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from http.server import BaseHTTPRequestHandler, HTTPServer
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from posekit.flows import server
from posekit.flows.server import _free_port, process_identity
from tests.orchestration.conftest import flow_run_id, task_runs_of

pytestmark = pytest.mark.slow

#: How the machine notes say Chromium runs here: its own headless mode, as root, with no
#: calls out (this machine's closed network refuses them) and a fresh profile.
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1400,1800",
    "--remote-debugging-port=0",
]

#: Opens a tab (Prefect's v1 UI listens for clicks, the v2 UI's tabs for mouse-downs).
CLICK_TAB = """(name => {
  const tab = [...document.querySelectorAll('[role=tab], .p-tab')]
    .find(e => e.textContent.trim() === name);
  if (!tab) return false;
  for (const type of ['pointerdown', 'mousedown', 'pointerup', 'mouseup', 'click']) {
    const Event = type.startsWith('pointer') ? PointerEvent : MouseEvent;
    tab.dispatchEvent(new Event(type, {bubbles: true, cancelable: true, button: 0, view: window}));
  }
  return true;
})"""

#: Tables of the page whose right edge is past the right edge of the page's content
#: (cut off where the UI hides the overflow), with their widths
CUT_TABLES = """[...document.querySelectorAll('table')]
  .map(t => [t.getBoundingClientRect().right, t.parentElement.getBoundingClientRect().right])
  .filter(([table, box]) => table > Math.min(box, document.documentElement.clientWidth) + 1)"""

#: The figures of the page that have loaded, by their alt text (a broken image has no width).
SHOWN_FIGURES = """[...document.images]
  .filter(i => i.alt.startsWith('Figure ') && i.complete && i.naturalWidth > 0)
  .map(i => i.alt)"""


#: The artifacts of a smoke run, all of its flow run
ARTIFACT_KEYS = ("smoke-report", "smoke-cells", "smoke-sweep", "smoke-progress")


class Page:
    """One tab of a headless Chromium, driven over the DevTools protocol."""

    def __init__(self, binary: str, shots: Path, timeout: float = 30.0):
        from websockets.sync.client import connect

        self.shots, self.timeout = shots, timeout
        self.profile = Path(tempfile.mkdtemp(prefix="posekit-chromium-"))
        self.proc = subprocess.Popen(
            [binary, *CHROMIUM_FLAGS, f"--user-data-dir={self.profile}", "about:blank"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        assert self.proc.stderr is not None
        self.stderr = self.proc.stderr
        port_file = self.profile / "DevToolsActivePort"  # Chromium writes its port there
        deadline = time.monotonic() + 30
        while len(port_file.read_text().split() if port_file.exists() else []) < 2:
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.close()
                pytest.fail(f"Chromium did not start: {self.stderr.read()[-2000:]!r}")
            time.sleep(0.05)
        port = port_file.read_text().split()[0]
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            target = next(t for t in json.load(r) if t["type"] == "page")
        self.ws = connect(target["webSocketDebuggerUrl"], max_size=None, open_timeout=10)
        self.calls = 0
        self.requests: list[str] = []  # every URL the page asked for
        self.call("Network.enable")

    def call(self, method: str, **params) -> dict:
        self.calls += 1
        self.ws.send(json.dumps({"id": self.calls, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.recv(timeout=self.timeout))
            if message.get("method") == "Network.requestWillBeSent":
                self.requests.append(message["params"]["request"]["url"])
            if message.get("id") == self.calls:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message["result"]

    def js(self, expression: str):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return result["result"].get("value")

    def goto(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def text(self) -> str:
        return self.js("document.body ? document.body.innerText : ''") or ""

    def wait_for(self, what: str, check, shot: str):
        """Poll ``check()`` until it returns something true; return that. On timeout,
        fail with the page's text and keep a screenshot as ``{shot}.png``."""
        deadline = time.monotonic() + self.timeout
        while not (found := check()):
            if time.monotonic() > deadline:
                image = self.call("Page.captureScreenshot", format="png")["data"]
                (self.shots / f"{shot}.png").write_bytes(base64.b64decode(image))
                pytest.fail(
                    f"{what}: not on {self.js('location.href')} after {self.timeout:g} s "
                    f"(screenshot {self.shots / shot}.png); the page says:\n{self.text()[:1500]}"
                )
            time.sleep(0.2)
        return found

    def wait_for_text(self, shot: str, *needles: str) -> None:
        self.wait_for(f"text {needles}", lambda: all(n in self.text() for n in needles), shot)

    def close(self) -> None:
        if getattr(self, "ws", None) is not None:
            self.ws.close()
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.stderr.close()
        shutil.rmtree(self.profile, ignore_errors=True)


@pytest.fixture
def page(tmp_path):
    binary = shutil.which("chromium") or shutil.which("chromium-browser")
    if binary is None:
        pytest.fail("Chromium is not installed (.ci/run installs Debian's chromium)")
    tab = Page(binary, tmp_path)
    yield tab
    tab.close()


def _get(url: str, body: dict | None = None):
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(url, data=data, headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=10) as response:
        return json.load(response)


def test_the_ui_posekit_ui_prints_asks_that_same_server_for_its_api(smoke_run, smoke_ui):
    """No browser: the UI's settings name the API of the server it is served by."""
    _, _, api_url = smoke_run
    assert smoke_ui == api_url.removesuffix("/api")
    assert _get(f"{smoke_ui}/ui-settings")["api_url"] == api_url


def test_the_printed_address_shows_the_smoke_run_and_its_report_in_chromium(
    smoke_run, smoke_ui, page
):
    """In Chromium, from the address `posekit ui` printed: the Runs page lists the smoke
    run; its page, in both of Prefect's UIs, shows its name, its task-run count and a task run
    named after a cell; its {study}-report artifact shows every figure of the report, with
    no table cut off; the flow run's Artifacts tab holds the study's four artifacts, the
    report first, and no task run's; and the page asked no other server for anything."""
    store, out, api_url = smoke_run
    run_id = flow_run_id(out)
    name = _get(f"{api_url}/flow_runs/{run_id}")["name"]
    runs = task_runs_of(api_url, run_id)
    cells = [r for r in runs if " | " in r.name]  # "train Hopper-v5 | clean | seed 0 | main"
    newest_cell = max(cells, key=lambda r: r.expected_start_time).name  # on the first page
    artifact = _get(
        f"{api_url}/artifacts/filter",
        {"artifacts": {"key": {"any_": ["smoke-report"]}, "flow_run_id": {"any_": [str(run_id)]}}},
    )
    assert len(artifact) == 1
    owned = _get(
        f"{api_url}/artifacts/filter", {"artifacts": {"flow_run_id": {"any_": [str(run_id)]}}}
    )
    listed = [a for a in owned if a["type"] != "result"]
    assert sorted(a["key"] for a in listed) == sorted(ARTIFACT_KEYS)
    assert all(a["task_run_id"] is None for a in listed)  # the flow run's own
    report = Path(out.stdout.split("report: ")[-1].strip())
    figures = sorted(re.findall(r"!\[(Figure \d+)\]\(", report.read_text()))
    assert figures, "the smoke report has no figures to look for"
    settings = _get(f"{smoke_ui}/ui-settings")
    uis = {"v1": smoke_ui, "v2": smoke_ui + settings["v2_base_url"].rstrip("/")}

    # the printed address opens Prefect's default UI; its Runs page lists the run
    page.goto(smoke_ui)
    runs_link = "[...document.querySelectorAll('a')].find(a => a.textContent.trim() === 'Runs')"
    page.wait_for("the Runs link", lambda: page.js(f"!!{runs_link}"), "home")
    page.js(f"{runs_link}.click()")
    page.wait_for_text("runs", name, f"{len(runs)} Task runs")

    for ui, base in uis.items():  # v1: the address Prefect logs for the run; v2: the default
        page.goto(f"{base}/runs/flow-run/{run_id}")
        page.wait_for_text(f"{ui}-run", name, f"{len(runs)} Task runs")
        page.wait_for("the Task Runs tab", lambda: page.js(f"{CLICK_TAB}('Task Runs')"), ui)
        page.wait_for_text(f"{ui}-task-runs", newest_cell)

        page.goto(f"{base}/artifacts/artifact/{artifact[0]['id']}")
        shown = page.wait_for(
            f"the report's {len(figures)} figures",
            lambda: len(found := page.js(SHOWN_FIGURES)) == len(figures) and found,
            f"{ui}-figures",
        )
        assert sorted(shown) == figures
        page.wait_for_text(f"{ui}-artifact", "smoke-report", str(report.with_name("report.html")))
        assert page.js("document.querySelectorAll('table').length") > 0
        assert page.js(CUT_TABLES) == [], f"{ui}: tables cut off at the right"

        # the flow run's Artifacts tab: the study's four artifacts, and none of a task run
        page.goto(f"{base}/runs/flow-run/{run_id}")
        page.wait_for("the Artifacts tab", lambda: page.js(f"{CLICK_TAB}('Artifacts')"), ui)
        page.wait_for_text(f"{ui}-artifacts", *ARTIFACT_KEYS)
        text = page.text()
        assert "progress-" not in text  # no progress card of a task run
        # both UIs list them by id, highest first (v2 asks for ID_DESC, v1 for the server's
        # default order, which is the same)
        by_id = [a["key"] for a in sorted(listed, key=lambda a: a["id"], reverse=True)]
        order = sorted(ARTIFACT_KEYS, key=text.index)
        assert order[0] == "smoke-report", f"{ui}: the cards read {order}; by id {by_id}"

    # Prefect's v2 UI also asks its analytics vendor for a configuration, on the internet,
    # whatever PREFECT_SERVER_ANALYTICS_ENABLED says; no other Prefect server is asked
    ours = urlsplit(smoke_ui).netloc
    elsewhere = [
        u
        for u in page.requests
        if urlsplit(u).netloc != ours and (_loopback(u) or urlsplit(u).path.startswith("/api/"))
    ]
    assert not elsewhere, f"the UI asked other servers: {elsewhere[:5]}"
    assert any(urlsplit(u).path.startswith("/api/") for u in page.requests)


def _loopback(url: str) -> bool:
    import ipaddress

    host = urlsplit(url).hostname or ""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


# -- a server that an older posekit started, whose UI talks to port 4200 --------------------

FAKE_SERVER = """
import signal, sys, time
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
print("up", flush=True)
while True:
    time.sleep(0.05)
"""


@pytest.fixture
def old_server(tmp_path, monkeypatch):
    """A recorded server that answers like one started without the UI's API URL: a process
    whose command line reads `prefect server start --port N`, and /api/health and
    /ui-settings served on N. Yields (process, api_url)."""

    class Old(BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            body = b'{"api_url": "http://127.0.0.1:4200/api"}'
            self.send_response(200 if self.path in ("/api/health", "/ui-settings") else 404)
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *args) -> None:
            pass

    monkeypatch.setenv("PREFECT_HOME", str(tmp_path))
    http = HTTPServer(("127.0.0.1", 0), Old)
    threading.Thread(target=http.serve_forever, daemon=True).start()
    port = http.server_address[1]
    args = ["prefect", "server", "start", "--host", "127.0.0.1", "--port", str(port)]
    proc = subprocess.Popen(
        ["python3", "-c", FAKE_SERVER, *args],
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "up"
    api_url = f"http://127.0.0.1:{port}/api"
    identity = process_identity(proc.pid)
    assert identity is not None
    state = {"api_url": api_url, "port": port, "pid": proc.pid, "started": identity.started}
    (tmp_path / "posekit-server.json").write_text(json.dumps(state))
    yield proc, api_url
    proc.kill()
    proc.wait()
    proc.stdout.close()
    http.shutdown()
    http.server_close()


def test_posekit_ui_restarts_a_server_whose_ui_talks_to_another_api(old_server, monkeypatch):
    proc, api_url = old_server
    started: list[int] = []

    def start_server(**_) -> str:
        started.append(1)
        return "new-url"

    monkeypatch.setattr(server, "start_server", start_server)
    assert server.ensure_server(echo=lambda *_: None) == api_url  # a run reuses it as it is
    said: list[str] = []
    assert server.ensure_server(echo=said.append, for_ui=True) == "new-url"
    assert (
        said[0] == "restarting the local Prefect server: its UI talks to http://127.0.0.1:4200/api"
    )
    assert proc.wait(timeout=10) == 0 and started == [1]


def test_a_started_server_tells_its_ui_its_own_api_whatever_the_user_set(tmp_path, monkeypatch):
    """Prefect resolves the UI's API URL in the server's environment: posekit's settings win
    over another server's named in the user's environment (either name) or profile."""
    other = "http://127.0.0.1:4200/api"
    (tmp_path / "profiles.toml").write_text(
        f'active = "team"\n[profiles.team]\nPREFECT_API_URL = "{other}"\n'
        f'PREFECT_SERVER_UI_API_URL = "{other}"\n'
    )
    monkeypatch.setenv("PREFECT_HOME", str(tmp_path))
    for name in ("PREFECT_API_URL", "PREFECT_UI_API_URL", "PREFECT_SERVER_UI_API_URL"):
        monkeypatch.setenv(name, other)
    port = _free_port()
    resolved = subprocess.run(
        [
            sys.executable,
            "-c",
            "from prefect.settings import get_current_settings as s; "
            "print(s().server.ui.api_url, s().server.api.port)",
        ],
        env=server.server_environment(port),
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert resolved == [f"http://127.0.0.1:{port}/api", str(port)]


# -- the report artifact's Markdown, without a server ----------------------------------------


def _png(width: int = 300, height: int = 200) -> bytes:
    import io

    from PIL import Image, ImageDraw

    image = Image.new("RGBA", (width, height), "white")
    ImageDraw.Draw(image).line([(0, 0), (width, height)], fill="red", width=3)
    out = io.BytesIO()
    image.save(out, format="PNG")
    return out.getvalue()


def test_the_report_artifact_embeds_figures_and_says_where_the_rest_is(monkeypatch):
    from posekit.tasks import publish

    markdown = "![Figure 1](fig1.png)\n\n[clip](video_a.mp4)\n\n![Figure 2](http://x/y.png)\n"
    files = {"fig1.png", "video_a.mp4", "report.html", "report.md"}
    figure = _png()

    def where(name: str) -> str:
        return f"/store/report/k/{name}"

    out = publish.report_for_the_ui(markdown, files, lambda _: figure, where)
    header, body = out.split("\n\n", 1)
    assert "[`/store/report/k/report.html`](file:///store/report/k/report.html)" in header
    data = re.search(r"!\[Figure 1\]\(data:image/png;base64,([A-Za-z0-9+/=]+)\)", body)
    assert data and base64.b64decode(data.group(1)).startswith(b"\x89PNG")
    assert "clip (`/store/report/k/video_a.mp4`)" in body  # the HTML report plays it
    assert "![Figure 2](http://x/y.png)" in body  # not the report's own file: as it was

    monkeypatch.setattr(publish, "EMBED_BUDGET", 100)  # too small for the figure
    out = publish.report_for_the_ui(markdown, files, lambda _: figure, where)
    assert "*Figure 1: in the HTML report (`/store/report/k/fig1.png`)*" in out


def test_a_wide_table_is_split_into_parts_that_repeat_its_label_columns():
    """A table wider than the UI shows becomes parts no wider than the limit, each repeating
    the leading columns that tell its rows apart; every cell keeps its text, in order; a
    narrow table and the text around the tables stay as they were."""
    from posekit.tasks.publish import UI_TABLE_CHARS, split_wide_tables

    numbers = "0.0123 ± 0.0045 [0.0100, 0.0150] (n=10)"
    header = ["env", "group", "metric", *(f"condition {i}" for i in range(6))]
    rows = [
        [env, group, "keypoint MSE", *(numbers.replace("45", f"{i}{j}") for j in range(6))]
        for i, (env, group) in enumerate(
            [("Walker2d-v5", "main"), ("Walker2d-v5", "followup"), ("Hopper-v5", "main")]
        )
    ]
    table = ["| " + " | ".join(header) + " |", "|" + "|".join(":---" for _ in header) + "|"]
    table += ["| " + " | ".join(r) + " |" for r in rows]
    narrow = "| a | b |\n|:--|:--|\n| x | y \\| z |"
    markdown = "*Table 1: wide*\n\n" + "\n".join(table) + "\n\ntext\n\n" + narrow + "\n"

    out = split_wide_tables(markdown, width=140)
    assert out.startswith("*Table 1: wide*\n\n*columns 1-5 of 9*\n\n")
    assert out.endswith("\n\ntext\n\n" + narrow + "\n")  # narrow: untouched
    parts = re.findall(r"\*columns ([\d, -]+) of 9\*\n\n((?:\|.*\n?)+)", out)
    assert [columns for columns, _ in parts] == ["1-5", "1-2, 6-7", "1-2, 8-9"]
    seen: list[str] = []
    for _, part in parts:
        lines = part.strip().split("\n")
        cells = [[c.strip() for c in line.strip("|").split(" | ")] for line in lines]
        assert all(len(" | ".join(c)) + 4 <= 140 for c in cells[2:])
        assert cells[0][:2] == ["env", "group"]  # env alone repeats; env and group tell apart
        assert [c[:2] for c in cells[2:]] == [r[:2] for r in rows]
        seen += cells[0][2:]
    assert seen == header[2:]
    assert split_wide_tables(markdown) != out  # the default is narrower
    assert all(len(line) <= UI_TABLE_CHARS for line in split_wide_tables(markdown).splitlines())


def test_a_table_whose_labels_leave_no_room_is_grouped_by_its_first_labels():
    """Label columns that with one value column are wider than the limit: the rows are
    grouped by as few leading labels as make each part fit, each group under a bold line."""
    from posekit.tasks.publish import split_wide_tables

    header = ["env", "pair", "metric", "difference", "IQM"]
    rows = [
        [env, pair, metric, f"{i}.25 ± 0.125 [0.0625, 0.4375] (n=10 paired)", f"{i}.5"]
        for i, (env, pair, metric) in enumerate(
            (e, p, m)
            for e in ("Walker2d-v5", "Hopper-v5")
            for p in ("dropout-masked p=0.3 − dropout-zero p=0.3",)
            for m in ("keypoint MSE", "env return")
        )
    ]
    table = "\n".join(
        ["| " + " | ".join(header) + " |", "|:--|:--|:--|:--|:--|"]
        + ["| " + " | ".join(r) + " |" for r in rows]
    )
    out = split_wide_tables(table, width=80)
    assert all(len(line) <= 81 for line in out.splitlines())
    assert (
        out.split("\n\n")[0]
        == "**env: Walker2d-v5, pair: dropout-masked p=0.3 − dropout-zero p=0.3**"
    )
    assert out.count("**env: ") == 2  # one group per env and pair
    assert "| metric | difference | IQM |\n|:--|:--|:--|\n| keypoint MSE | 0.25 ± 0.125" in out
    assert out.count("*columns 3-5 of 5*") == 2
