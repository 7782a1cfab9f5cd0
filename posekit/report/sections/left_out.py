"""The "Left out of this report" section: what the report config asks for that the study has
no cells for, each with why (:attr:`Sections.left_out`). A report has the section when
something is left out."""

from __future__ import annotations

from posekit.report.blocks import BuiltReport, heading, items, paragraph
from posekit.report.data import StudyData
from posekit.report.sections.base import Colours, Section
from posekit.report.sections.derive import Sections

__all__ = ["SECTION"]

LEFT_OUT = "Left out of this report"
LEFT_OUT_TEXT = (
    "The report config asks for these, but the study has no cells for them, so the report "
    "leaves them out:"
)


def build(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    """What the report config asks for that the study lacks, each with why."""
    built.add(heading(LEFT_OUT), paragraph(LEFT_OUT_TEXT), items(list(s.left_out)))


def present(data: StudyData, s: Sections) -> bool:
    """Whether the report has this section."""
    return bool(s.left_out)


SECTION = Section("left_out", present=present, build=build)
