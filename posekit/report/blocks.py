"""The built report: its tables and figures by name, and its content as a list of blocks.

A block is a notice, a heading, a paragraph, a list, a table, a figure or a video;
:mod:`posekit.report.markdown` and :mod:`posekit.report.html` render the same blocks. Tables,
figures and videos are numbered in the order they are added (:meth:`BuiltReport.number`), so
a section a study lacks leaves no gap; each caption names the reference study's table or
figure it corresponds to (:func:`source`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import pandas as pd

__all__ = [
    "Block",
    "BuiltReport",
    "heading",
    "paragraph",
    "items",
    "notice",
    "source",
    "NEW",
]

#: what a caption says of a table or figure the reference study does not have
NEW = "(new: not in the reference study)"


@dataclass
class Block:
    """One piece of the report.

    :param kind: ``notice``, ``heading``, ``text``, ``list``, ``table``, ``figure`` or
        ``video``
    :param text: the heading or paragraph; a table's, figure's or video's caption (label
        first)
    :param label: a table's, figure's or video's number: ``Table 3``, ``Figure 2``, ``Video 1``
    :param items: a list block's entries
    :param file: a video block's file name in the report (``video_....mp4``)
    :param link: a video block's link text in the Markdown (label first)
    """

    kind: str
    text: str = ""
    level: int = 2
    table: pd.DataFrame | None = None  # a table block's display table (strings)
    figure: str = ""  # a figure block's figure name
    label: str = ""
    items: list[str] = field(default_factory=list)
    file: str = ""
    link: str = ""


@dataclass
class BuiltReport:
    """Every table, figure and video of a report by stable name, its blocks and its Markdown.

    :param videos: the MP4 clips by file name (``video_....mp4``), as the render stage wrote
        them; the report stage writes each beside ``report.md``, which links it
    """

    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)  # matplotlib Figures
    videos: dict[str, bytes] = field(default_factory=dict)
    #: text files saved as they are, by file name (the study config, ``study.yaml``)
    texts: dict[str, str] = field(default_factory=dict)
    markdown: str = ""
    blocks: list[Block] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    def add(self, *blocks: Block) -> None:
        self.blocks.extend(blocks)

    def number(self, kind: str) -> str:
        """The next label of ``kind`` (``Table``, ``Figure``, ``Video``): ``Table 1``..."""
        self.counts[kind] = self.counts.get(kind, 0) + 1
        return f"{kind} {self.counts[kind]}"

    def add_table(self, shown: pd.DataFrame, caption: str, reference: str | None) -> str:
        """Add a numbered table; returns its label.

        :param shown: the display table (every cell a string)
        :param reference: the reference study's table it corresponds to (None: new)
        """
        label = self.number("Table")
        text = f"{label}: {caption} {source(reference)}"
        self.add(Block("table", text, table=shown, label=label))
        return label

    def add_figure(self, name: str, figure: Any, caption: str, reference: str | None) -> str:
        """Add figure ``name`` (its file stem) with a numbered caption; returns its label."""
        label = self.number("Figure")
        self.figures[name] = figure
        text = f"{label}: {caption} {source(reference)}"
        self.add(Block("figure", text, figure=name, label=label))
        return label

    def add_video(
        self, file: str, data: bytes, title: str, caption: str, reference: str | None
    ) -> str:
        """Add the MP4 ``data`` as report file ``file`` with a numbered caption; returns its
        label.

        :param title: what the Markdown's link says after the label
        """
        label = self.number("Video")
        self.videos[file] = data
        text = f"{label}: {caption} {source(reference)}"
        self.add(Block("video", text, file=file, label=label, link=f"{label}: {title}"))
        return label


def source(reference: str | None) -> str:
    """``(reference study: Table 3)``, or :data:`NEW`."""
    return f"(reference study: {reference})" if reference else NEW


def heading(text: str, level: int = 2) -> Block:
    return Block("heading", text, level)


def paragraph(text: str) -> Block:
    return Block("text", text)


def items(entries: list[str]) -> Block:
    return Block("list", items=list(entries))


def notice(text: str) -> Block:
    return Block("notice", text)
