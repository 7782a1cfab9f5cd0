"""The report as Markdown: one line group per block, figures as links to their PNG files and
videos as links to their MP4 files (relative: the files are beside ``report.md`` in the report
artifact and in a folder ``posekit report --out`` copies it to).

A notice is the first line, in bold; a table's caption is written above it, a figure's and a
video's below.
"""

from __future__ import annotations

from posekit.report.blocks import BuiltReport

__all__ = ["to_markdown"]


def to_markdown(built: BuiltReport) -> str:
    """The blocks of ``built`` as Markdown; a figure links ``{name}.png`` beside it, a video
    its ``video_....mp4``."""
    lines: list[str] = []
    for b in built.blocks:
        if b.kind == "notice":
            lines += [f"**{b.text}**", ""]
        elif b.kind == "heading":
            lines += ["#" * b.level + " " + b.text, ""]
        elif b.kind == "text":
            lines += [b.text, ""]
        elif b.kind == "list":
            lines += [*(f"- {item}" for item in b.items), ""]
        elif b.kind == "table" and b.table is not None:
            cells = b.table.astype(str).replace({r"\|": r"\\|"}, regex=True)  # labels hold |
            if b.text:
                lines += [f"*{b.text}*", ""]
            lines += [cells.to_markdown(index=False, disable_numparse=True), ""]
        elif b.kind == "figure":
            lines += [f"![{b.label}]({b.figure}.png)", "", f"*{b.text}*", ""]
        elif b.kind == "video":
            lines += [f"[{_link_text(b.link or b.label)}]({b.file})", "", f"*{b.text}*", ""]
    return "\n".join(lines)


def _link_text(text: str) -> str:
    """``text`` safe inside a Markdown link's brackets."""
    return text.replace("\\", "\\\\").replace("[", "\\[").replace("]", "\\]")
