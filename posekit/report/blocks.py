"""The built report: its tables and figures by name, and its content as a list of blocks.

A block is a notice, a heading, a paragraph, a list, a table or a figure;
:mod:`posekit.report.markdown` and :mod:`posekit.report.html` render the same blocks. Tables
and figures are numbered in the order they are added (:meth:`BuiltReport.number`), so a
section a study lacks leaves no gap; each caption names the reference study's table or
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

    :param kind: ``notice``, ``heading``, ``text``, ``list``, ``table`` or ``figure``
    :param text: the heading or paragraph; a table's or figure's caption (label first)
    :param label: a table's or figure's number, ``Table 3`` or ``Figure 2``
    :param items: a list block's entries
    """

    kind: str
    text: str = ""
    level: int = 2
    table: pd.DataFrame | None = None  # a table block's display table (strings)
    figure: str = ""  # a figure block's figure name
    label: str = ""
    items: list[str] = field(default_factory=list)


@dataclass
class BuiltReport:
    """Every table and figure of a report by stable name, its blocks and its Markdown."""

    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)  # matplotlib Figures
    markdown: str = ""
    blocks: list[Block] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    def add(self, *blocks: Block) -> None:
        self.blocks.extend(blocks)

    def number(self, kind: str) -> str:
        """The next label of ``kind`` (``Table`` or ``Figure``): ``Table 1``, ``Table 2``..."""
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
