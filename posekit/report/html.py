"""The report as one self-contained HTML page: figures embedded as base64 PNG data URIs and
videos as base64 MP4 data URIs (``<video controls muted loop playsinline>``)."""

from __future__ import annotations

import base64
import html
import io
from pathlib import Path

from posekit.report.blocks import BuiltReport

__all__ = ["to_html", "PNG"]

#: how figures are rendered to PNG (the report stage saves them the same way)
PNG = {"dpi": 120, "bbox_inches": "tight", "metadata": {"Software": None}}
_CSS = (
    "body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}"
    "table{border-collapse:collapse;margin:1em 0;font-size:0.9em}"
    "td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}"
    "th{background:#f2f2f2}figure{margin:1em 0}img,video{max-width:100%}"
    "figcaption,.caption{font-style:italic;font-size:0.9em}"
    ".notice{border:2px solid #d62728;padding:0.5em 1em;font-weight:bold}"
)


def _png(built: BuiltReport, name: str, folder: Path | None) -> bytes:
    """The saved PNG of figure ``name`` if ``folder`` has it, else the figure rendered now."""
    if folder is not None and (Path(folder) / f"{name}.png").is_file():
        return (Path(folder) / f"{name}.png").read_bytes()
    buffer = io.BytesIO()
    built.figures[name].savefig(buffer, format="png", **PNG)
    return buffer.getvalue()


def to_html(built: BuiltReport, folder: Path | None = None) -> str:
    """The report as one HTML page that needs no other file.

    :param folder: where the figures were saved as ``{name}.png`` (embedded as saved);
        figures not found there are rendered. Videos are embedded from ``built.videos``.
    """
    title = next((b.text for b in built.blocks if b.kind == "heading"), "posekit report")
    parts = [
        "<!doctype html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
    ]
    for b in built.blocks:
        if b.kind == "notice":
            parts.append(f'<p class="notice">{html.escape(b.text)}</p>')
        elif b.kind == "list":
            entries = "".join(f"<li>{html.escape(item)}</li>" for item in b.items)
            parts.append(f"<ul>{entries}</ul>")
        elif b.kind == "heading":
            parts.append(f"<h{b.level}>{html.escape(b.text)}</h{b.level}>")
        elif b.kind == "text":
            parts.append(f"<p>{html.escape(b.text)}</p>")
        elif b.kind == "table" and b.table is not None:
            if b.text:
                parts.append(f'<p class="caption">{html.escape(b.text)}</p>')
            parts.append(b.table.to_html(index=False, border=0, escape=True, na_rep=""))
        elif b.kind == "figure" and b.figure in built.figures:
            data = base64.b64encode(_png(built, b.figure, folder)).decode("ascii")
            parts.append(
                f'<figure><img alt="{html.escape(b.figure)}" '
                f'src="data:image/png;base64,{data}"><figcaption>'
                f"{html.escape(b.text)}</figcaption></figure>"
            )
        elif b.kind == "video" and b.file in built.videos:
            data = base64.b64encode(built.videos[b.file]).decode("ascii")
            parts.append(
                "<figure><video controls muted loop playsinline "
                f'src="data:video/mp4;base64,{data}" title="{html.escape(b.file)}"></video>'
                "<figcaption>"
                f"{html.escape(b.text)}</figcaption></figure>"
            )
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
