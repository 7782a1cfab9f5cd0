"""The built report: its tables and figures by name, and its content as a list of blocks.

A block is a heading, a paragraph, a table or a figure; :mod:`posekit.report.markdown` and
:mod:`posekit.report.html` render the same blocks.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import pandas as pd

__all__ = ["Block", "BuiltReport", "heading", "paragraph", "table", "figure"]


@dataclass
class Block:
    """One piece of the report: a heading, a paragraph, a table or a figure."""

    kind: str  # "heading" | "text" | "table" | "figure"
    text: str = ""  # heading or paragraph text; a figure's caption
    level: int = 2
    table: pd.DataFrame | None = None  # a table block's display table (strings)
    figure: str = ""  # a figure block's figure name


@dataclass
class BuiltReport:
    """Every table and figure of a report by stable name, its blocks and its Markdown."""

    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)  # matplotlib Figures
    markdown: str = ""
    blocks: list[Block] = field(default_factory=list)

    def add(self, *blocks: Block) -> None:
        self.blocks.extend(blocks)


def heading(text: str, level: int = 2) -> Block:
    return Block("heading", text, level)


def paragraph(text: str) -> Block:
    return Block("text", text)


def table(shown: pd.DataFrame) -> Block:
    """:param shown: the display table (every cell a string)"""
    return Block("table", table=shown)


def figure(name: str, caption: str) -> Block:
    """:param name: the figure's name in :attr:`BuiltReport.figures`"""
    return Block("figure", caption, figure=name)
