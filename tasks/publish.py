"""The study in the Prefect UI: its artifacts belong to the flow run, created by the flow itself.

Three artifacts carry the study's results, created on every run that reaches the report
(a fully cached run too): ``{study}-report`` (the report's Markdown as the UI can show it),
``{study}-cells`` (the per-cell metrics) and ``{study}-sweep`` (the dropout sweep). A fourth,
``{study}-progress``, is one progress bar for the whole run, updated in place from the
store's progress records (:func:`study_progress`). All four hang off the flow run, not a
task run, so the flow run's Artifacts tab lists them alone, the report first; a training
node's own progress is in its task run's logs and in ``posekit status``.

The report's Markdown links its figures and videos relative to ``report.md``, which means
nothing in the UI (the browser resolved them against the artifact's page: broken images). So
the report artifact embeds each figure as a ``data:`` PNG, which both of Prefect's UIs show,
re-encoded with a palette (:data:`FIGURE_COLOURS`); it names every video by its place in the
store, starts with where the HTML report is (self-contained, videos included), and splits a
table wider than the UI shows into parts that repeat its leading label columns
(:func:`split_wide_tables`).
"""

from __future__ import annotations

import base64
import io
import logging
import math
import re
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pandas as pd
from prefect.artifacts import (
    create_markdown_artifact,
    create_progress_artifact,
    create_table_artifact,
    update_progress_artifact,
)

from posekit.pipeline.plan import Node
from posekit.pipeline.progress import PROGRESS_INTERVAL
from posekit.pipeline.status import study_status
from posekit.pipeline.store import ArtifactStore, VerifiedStore
from posekit.tasks.stages import ArtifactRef

__all__ = ["publish_results", "report_for_the_ui", "split_wide_tables", "study_progress"]

log = logging.getLogger(__name__)

#: Colours of an embedded figure's palette. Matplotlib's line and bar plots come out the
#: same to the eye at 64; 128 leaves room for a colour map.
FIGURE_COLOURS = 128

#: What the embedded figures of one artifact may take (base64); figures past it are left to
#: the HTML report, so a study with many figures does not put megabytes in Prefect's database.
EMBED_BUDGET = 2_000_000

#: The widest table row, in characters of cell text (three more per column for its
#: padding), that Prefect's v1 UI shows whole in a Markdown artifact in a 1400 px window (it
#: neither wraps cells nor shows a scroll bar; the v2 UI wraps them); a wider table is split
#: into parts of at most this width
UI_TABLE_CHARS = 100

#: At most this many leading columns are repeated in each part of a split table
MAX_LABEL_COLUMNS = 4

#: Seconds between updates of the study's progress bar (each update reads the whole study's
#: state from the store, which takes a while for a large study: docs/performance.md)
STUDY_INTERVAL = max(30.0, PROGRESS_INTERVAL)

#: A Markdown table's cell separator (a ``|`` not escaped)
_CELL = re.compile(r"(?<!\\)\|")

#: A Markdown image or link whose target has no spaces: ``![alt](target)``, ``[text](target)``
_LINK = re.compile(r"(?P<bang>!?)\[(?P<text>(?:[^\]\\]|\\.)*)\]\((?P<target>[^)\s]+)\)")


def _records(table: pd.DataFrame) -> list[dict]:
    """Table rows as JSON-ready records (NaN, which JSON lacks, as null)."""
    rows = table.to_dict(orient="records")
    return [{k: _json_number(v) for k, v in r.items()} for r in rows]


def _json_number(value: Any) -> Any:
    return None if isinstance(value, float) and math.isnan(value) else value


def artifact_key(study: str) -> str:
    """A Prefect artifact key from a study name (lowercase letters, digits and dashes only)."""
    return re.sub(r"[^a-z0-9-]+", "-", study.lower()).strip("-") or "study"


def compact_png(data: bytes, colours: int = FIGURE_COLOURS) -> bytes:
    """A figure as a palette PNG of at most ``colours`` colours, on white (the UI is dark)."""
    from PIL import Image

    with Image.open(io.BytesIO(data)) as image:
        rgba = image.convert("RGBA")
    flat = Image.new("RGB", rgba.size, "white")
    flat.paste(rgba, mask=rgba.getchannel("A"))
    out = io.BytesIO()
    flat.quantize(colors=colours).save(out, format="PNG", optimize=True)
    return out.getvalue() if out.tell() < len(data) else data


def report_for_the_ui(
    markdown: str, files: set[str], read: Callable[[str], bytes], where: Callable[[str], str]
) -> str:
    """``report.md`` as the UI can show it.

    :param files: the names of the report artifact's files (what the Markdown links to)
    :param read: a file's bytes, by name
    :param where: a file's place in the store (an absolute path, or a URL for a remote store)
    """
    spent = 0

    def resolve(match: re.Match) -> str:
        nonlocal spent
        target = match["target"]
        if target not in files:
            return match[0]  # an absolute link, or one to nothing of the report's
        if match["bang"] and target.endswith(".png"):
            data = base64.b64encode(compact_png(read(target))).decode("ascii")
            if spent + len(data) <= EMBED_BUDGET:
                spent += len(data)
                return f"![{match['text']}](data:image/png;base64,{data})"
            return f"*{match['text']}: in the HTML report (`{where(target)}`)*"
        return f"{match['text']} (`{where(target)}`)"  # a video: the HTML report plays it

    body = split_wide_tables(_LINK.sub(resolve, markdown))
    html = where("report.html")
    header = (
        f"> The full report, videos included, is one HTML file: [`{html}`]({_href(html)})"
        if "report.html" in files
        else f"> The report's files are in `{where('report.md').rsplit('/', 1)[0]}`"
    )
    return f"{header}\n\n{body}"


def _href(location: str) -> str:
    """A link target for a store location: a local path as a ``file:`` URL."""
    return location if "://" in location else Path(location).as_uri()


def split_wide_tables(markdown: str, width: int = UI_TABLE_CHARS) -> str:
    r"""``markdown`` with every table wider than ``width`` split into parts of at most that
    width, each a table of its own headed ``*columns i-j of n*``.

    Each part repeats the table's label columns: the shortest run of leading columns (at most
    :data:`MAX_LABEL_COLUMNS`) whose values tell every row apart, or the first column if none
    does. Where the label columns with one more column would still be too wide, the rows are
    grouped by their first label columns, as few as make it fit, and each group is a
    sub-table of its own under a bold line naming those columns' values. Cells keep their
    text; the padding is dropped.

    Example:
        >>> table = "| a | b | c |\n|:--|:--|:--|\n| x | 1 | 2 |\n| y | 3 | 4 |"
        >>> print(split_wide_tables(table, width=10))
        *columns 1-2 of 3*
        <BLANKLINE>
        | a | b |
        |:--|:--|
        | x | 1 |
        | y | 3 |
        <BLANKLINE>
        *columns 1, 3 of 3*
        <BLANKLINE>
        | a | c |
        |:--|:--|
        | x | 2 |
        | y | 4 |
    """
    lines, out, i = markdown.split("\n"), [], 0
    while i < len(lines):
        j = i
        while j < len(lines) and lines[j].startswith("|"):
            j += 1
        if j - i >= 2 and set(lines[i + 1].replace("|", "").strip()) <= set(":- "):
            out.extend(_split_table(lines[i:j], width))
            i = j
        else:
            out.append(lines[i])
            i += 1
    return "\n".join(out)


def _cells(line: str) -> list[str]:
    return [c.strip() for c in _CELL.split(line.strip())[1:-1]]


def _split_table(lines: list[str], width: int) -> list[str]:
    header, rows = _cells(lines[0]), [_cells(line) for line in lines[2:]]
    if any(len(r) != len(header) for r in rows):
        return lines  # not a table this function can read: left as it is
    widths = [max(len(c) for c in column) + 3 for column in zip(header, *rows)]
    if sum(widths) <= width:
        return lines
    labels = next(
        (
            k
            for k in range(1, min(MAX_LABEL_COLUMNS, len(header) - 1) + 1)
            if len({tuple(r[:k]) for r in rows}) == len(rows)
        ),
        1,
    )
    # label columns so wide that one more column does not fit: lead a sub-table per value
    heads, widest = 0, max(widths[labels:])
    while heads < labels - 1 and sum(widths[heads:labels]) + widest > width:
        heads += 1
    parts: list[list[int]] = []
    room = width - sum(widths[heads:labels])
    for c in range(labels, len(header)):
        if parts and sum(widths[k] for k in parts[-1]) + widths[c] <= room:
            parts[-1].append(c)
        else:
            parts.append([c])
    groups: dict[tuple[str, ...], list[list[str]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[:heads]), []).append(r)
    out: list[str] = []
    for value, members in groups.items():
        if heads:
            out += ["**" + ", ".join(f"{h}: {v}" for h, v in zip(header, value)) + "**", ""]
        for part in parts:
            shown = list(range(heads, labels)) + part
            out += [f"*columns {_ranges([k + 1 for k in shown])} of {len(header)}*", ""]
            out.append("| " + " | ".join(header[k] for k in shown) + " |")
            out.append("|" + "|".join(":--" for _ in shown) + "|")
            out += ["| " + " | ".join(r[k] for k in shown) + " |" for r in members]
            out.append("")
    return out[:-1]


def _ranges(numbers: list[int]) -> str:
    """``[1, 2, 3, 5]`` as ``1-3, 5``."""
    runs: list[list[int]] = []
    for n in numbers:
        if runs and n == runs[-1][-1] + 1:
            runs[-1].append(n)
        else:
            runs.append([n])
    return ", ".join(f"{r[0]}-{r[-1]}" if len(r) > 1 else f"{r[0]}" for r in runs)


def publish_results(report: ArtifactRef, store_url: str, study: str) -> str:
    """Post the per-cell metrics, the sweep table and the report as Prefect artifacts of the
    current flow run (called from the flow itself, not from a task); returns the report's
    ``report.md``. Every file is read through the verifying view: one whose sha256 does not
    match is refused, never shown."""
    store = VerifiedStore(ArtifactStore(store_url), strict=True)
    manifest = store.manifest("report", report.key)
    if manifest is None:
        raise RuntimeError(f"report {report.key} has no manifest")  # it just committed
    names = manifest.files
    slug = artifact_key(study)
    if "cells.parquet" in names:
        cells = _records(store.read_table("report", report.key, "cells"))
        description = f"Per-cell metrics of study {study}"
        create_table_artifact(cells, key=f"{slug}-cells", description=description)
    if "table_sweep.parquet" in names:
        sweep = _records(store.read_table("report", report.key, "table_sweep"))
        description = f"Dropout sweep of study {study}"
        create_table_artifact(sweep, key=f"{slug}-sweep", description=description)
    markdown = report_for_the_ui(
        store.read_bytes("report", report.key, "report.md").decode(),
        set(names),
        lambda name: store.read_bytes("report", report.key, name),
        lambda name: store.url_of("report", report.key, name),
    )
    _first_on_the_flow_run(
        lambda: create_markdown_artifact(
            markdown, key=f"{slug}-report", description=f"Report of {study}"
        )
    )
    return store.path("report", report.key, "report.md")


#: attempts at giving the report the first place on the flow run's Artifacts tab
FIRST_TRIES = 64
#: half of the UUIDs: a report whose id is above it stays, and the others above it move
_HALF = 1 << 127


def _first_on_the_flow_run(create: Callable[[], Any]) -> None:
    """Create an artifact of the current flow run that both of Prefect's UIs list first.

    Both list a flow run's artifacts by id, highest first, and Prefect gives an artifact a
    random (version 4) UUID, so an artifact created last is first only by chance. Here it is
    created; while another artifact of the flow run has a higher id, artifacts are made
    again with fresh ids: the new one (deleted and created again) while its id is in the
    lower half of the UUIDs, else each other artifact above it (a copy created, the old one
    deleted; the flow's other artifacts are final by then). Each attempt moves an artifact
    above the new one below it with a chance of at least a half, whatever ids were drawn
    before; after :data:`FIRST_TRIES` attempts the artifacts stay where they landed.
    """
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.actions import ArtifactCreate
    from prefect.client.schemas.filters import (
        ArtifactFilter,
        ArtifactFilterFlowRunId,
        ArtifactFilterType,
    )
    from prefect.runtime import flow_run

    made = create()
    if not flow_run.id:
        return
    shown = ArtifactFilter(
        flow_run_id=ArtifactFilterFlowRunId(any_=[flow_run.id]),
        type=ArtifactFilterType(not_any_=["result"]),
    )
    with get_client(sync_client=True) as client:
        for _ in range(FIRST_TRIES):
            above = [a for a in client.read_artifacts(artifact_filter=shown) if a.id > made]
            if not above:
                return
            if made.int < _HALF:
                client.delete_artifact(made)
                made = create()
                continue
            for other in above:
                fields = other.model_dump(include=set(ArtifactCreate.model_fields))
                client.create_artifact(ArtifactCreate(**fields))
                client.delete_artifact(other.id)


def progress_text(nodes: Sequence[Node], store: ArtifactStore) -> tuple[float, str]:
    """The study's progress as a percent and one line: the share of its training steps done,
    the nodes committed, and the estimate ``posekit status`` gives."""
    status = study_status(nodes, store)
    committed = sum(n.state in ("done", "cached") for n in status.nodes)
    steps = status.training_budget
    line = (
        f"{committed} of {len(status.nodes)} nodes committed; "
        f"{status.training_done:,} of {steps:,} training steps; "
        f"ETA {str(status.estimate).split(':')[0]}"
    )
    share = status.share_steps if steps else status.share_nodes
    return round(100.0 * share, 1), line


@contextmanager
def study_progress(
    nodes: Sequence[Node], store: ArtifactStore, study: str, interval: float = STUDY_INTERVAL
) -> Iterator[None]:
    """One ``{study}-progress`` artifact of the current flow run, updated in place every
    ``interval`` seconds from the store's progress records while the block runs, and once
    more as it ends. A UI that cannot be written to is logged once; the study goes on."""
    state: dict[str, Any] = {"id": None, "warned": False}

    def update() -> None:
        try:
            percent, line = progress_text(nodes, store)
            if state["id"] is None:
                key = f"{artifact_key(study)}-progress"
                state["id"] = create_progress_artifact(percent, key=key, description=line)
            else:
                update_progress_artifact(state["id"], percent, description=line)
        except Exception as exc:  # noqa: BLE001 - a progress bar must never stop a study
            if not state["warned"]:
                log.warning("cannot update the study's progress artifact: %s", exc)
            state["warned"] = True

    update()  # created here, in the flow run's own context
    stop = threading.Event()

    def poll() -> None:
        while not stop.wait(interval):
            update()

    thread = threading.Thread(target=poll, name="posekit-study-progress", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
        update()
