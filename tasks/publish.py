"""Result artifacts in the Prefect UI, created on every run (cached tasks create none).

The report's Markdown links its figures and videos relative to ``report.md``, which means
nothing in the UI (the browser resolved them against the artifact's page: broken images). So
the ``{study}-report`` artifact embeds each figure as a ``data:`` PNG, which both of Prefect's
UIs show, re-encoded with a palette (:data:`FIGURE_COLOURS`) to about a third of matplotlib's
bytes; it names every video by its place in the store, and starts with where the HTML report
is (self-contained, videos included).
"""

from __future__ import annotations

import base64
import io
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd
from prefect import task
from prefect.artifacts import create_markdown_artifact, create_table_artifact
from prefect.cache_policies import NO_CACHE

from posekit.store import ArtifactStore
from posekit.tasks.stages import ArtifactRef

__all__ = ["publish_results", "report_for_the_ui"]

#: Colours of an embedded figure's palette. Matplotlib's line and bar plots come out the
#: same to the eye at 64; 128 leaves room for a colour map. The smoke report's seven figures
#: take 162 KB so (512 KB as saved), 217 KB once base64-encoded.
FIGURE_COLOURS = 128

#: What the embedded figures of one artifact may take (base64); figures past it are left to
#: the HTML report, so a study with many figures does not put megabytes in Prefect's database.
EMBED_BUDGET = 2_000_000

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

    body = _LINK.sub(resolve, markdown)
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


@task(name="publish", cache_policy=NO_CACHE, persist_result=False)
def publish_results(report: ArtifactRef, store_url: str, study: str) -> str:
    """Post the per-cell metrics, the sweep table and the report as Prefect artifacts."""
    store = ArtifactStore(store_url)
    manifest = store.manifest("report", report.key)
    assert manifest is not None, f"report {report.key} has no manifest"  # it just committed
    names = manifest.files
    slug = artifact_key(study)
    if "cells.parquet" in names:
        cells = _records(store.read_table("report", report.key, "cells"))
        description = f"Per-cell metrics of study {study}"
        create_table_artifact(cells, key=f"{slug}-cells", description=description)
    sweep = _records(store.read_table("report", report.key, "table_sweep"))
    create_table_artifact(sweep, key=f"{slug}-sweep", description=f"Dropout sweep of study {study}")
    markdown = report_for_the_ui(
        store.read_bytes("report", report.key, "report.md").decode(),
        set(names),
        lambda name: store.read_bytes("report", report.key, name),
        lambda name: store.url_of("report", report.key, name),
    )
    create_markdown_artifact(markdown, key=f"{slug}-report", description=f"Report of {study}")
    return store.path("report", report.key, "report.md")
