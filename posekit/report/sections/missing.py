"""The "Missing or failed cells" section, the report's last: every cell that is not complete
and every missing expert-side artifact, each with why (from the store's failure records), or
a sentence that all are complete. Every report has the section.
"""

from __future__ import annotations

import pandas as pd

from posekit.report.blocks import BuiltReport, heading, paragraph
from posekit.report.data import StudyData
from posekit.report.sections.base import Colours, Section, always
from posekit.report.sections.derive import Sections

__all__ = ["all_complete", "SECTION"]

MISSING = "Missing or failed cells"
MISSING_ARTIFACTS = "missing expert-side artifacts and why"
MISSING_CELLS = "cells that are missing or failed, and why"


def all_complete(cells: int) -> str:
    return f"None: all {cells} cells and every expert-side artifact are complete."


def build(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    """The missing expert-side artifacts and the incomplete cells, with why."""
    built.add(heading(MISSING))
    bad = data.cells[data.cells["status"] != "ok"]
    if bad.empty and not data.problems:
        built.add(paragraph(all_complete(len(data.cells))))
        return
    if data.problems:
        shown = pd.DataFrame(data.problems, columns=["what", "reason"])
        built.add_table(shown, MISSING_ARTIFACTS, None)
    if len(bad):
        shown = bad[["label", "status", "reason"]].rename(columns={"label": "cell"})
        built.add_table(shown, MISSING_CELLS, None)


SECTION = Section("missing", present=always, build=build)
