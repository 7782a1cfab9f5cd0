"""A report section's registry entry: its name, whether a study's report has it, and how it
adds its blocks.

Each module of :mod:`posekit.report.sections` ends with one ``SECTION = Section(...)``; the
package lists them in report order (:data:`posekit.report.sections.SECTIONS`).

Example:
    >>> from posekit.report.blocks import heading
    >>> def build(data, built, s, colours):
    ...     built.add(heading("Notes"))
    >>> notes = Section("notes", present=lambda data, s: bool(s.notice), build=build)
    >>> notes.name
    'notes'
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from posekit.report.blocks import BuiltReport
from posekit.report.data import StudyData
from posekit.report.sections.derive import Sections

__all__ = ["Section", "Colours", "always"]

#: a colour per condition (:func:`posekit.report.colours.condition_colours`)
Colours = dict[str, str]


@dataclass(frozen=True)
class Section:
    """One section of the report.

    :param name: what a trajectory figure's ``after`` names it by
        (:data:`posekit.report.config.REPORT_SECTIONS`)
    :param present: whether the study's report has the section: from what the report config
        asks of the study's plan (:class:`Sections`) or, for a section that shows what an
        artifact holds, from the data read (the sweep's camera rates, the detect tables)
    :param build: adds the section's tables (``built.tables[name]``), its blocks, and its
        numbered tables and figures (``built.add_table``, ``built.add_figure``), in order
    """

    name: str
    present: Callable[[StudyData, Sections], bool]
    build: Callable[[StudyData, BuiltReport, Sections, Colours], None]


def always(data: StudyData, s: Sections) -> bool:
    """Every report has the section."""
    return True
