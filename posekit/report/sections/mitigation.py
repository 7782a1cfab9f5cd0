"""The mitigation section: Table 3, one env's clean evaluation under a few conditions of one
group (``report.mitigation``), in the conditions' order, with the episodes that fell.

Table: ``table_mitigation``. A report has the section when the study has a cell of the
table's group, env and conditions (:attr:`Sections.mitigation`).
"""

from __future__ import annotations

import pandas as pd

from posekit.report.aggregate import aggregate
from posekit.report.blocks import BuiltReport, heading, paragraph
from posekit.report.config import Statistics
from posekit.report.data import StudyData
from posekit.report.formatting import display, setting, words
from posekit.report.outcomes import FALLS, OUTCOMES_TEXT, falls_text, with_falls
from posekit.report.sections.base import Colours, Section
from posekit.report.sections.derive import Mitigation, Sections

__all__ = [
    "table_mitigation",
    "mitigation_heading",
    "mitigation_caption",
    "mitigation_text",
    "MITIGATION_METRICS",
    "SECTION",
]

#: the columns of Table 3
MITIGATION_METRICS = ("pose_return", "env_return", "keypoint_mse", "length", "distance")


def table_mitigation(
    data: StudyData, mitigation: Mitigation, stats: Statistics | None = None
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One env's clean evaluation under the mitigation conditions of one group, in the
    conditions' order."""
    cells = data.cells
    rows = [c.text() for c in mitigation.conditions]
    chosen = cells[
        (cells["group"] == mitigation.group)
        & (cells["env"] == mitigation.env)
        & cells["condition"].isin(rows)
    ]
    order = {c: i for i, c in enumerate(rows)}
    table = aggregate(chosen, ["condition"], MITIGATION_METRICS, stats)
    table = with_falls(table, chosen, ["condition"])
    table = table.sort_values("condition", key=lambda c: c.map(order), kind="stable")
    table = table.reset_index(drop=True)
    shown = display(table, ["condition"], MITIGATION_METRICS)
    return table, shown.assign(**{FALLS: falls_text(table)})


def mitigation_heading(m: Mitigation) -> str:
    return f"{m.env} mitigation{setting(list(m.conditions))} ({m.group} group)"


def mitigation_caption(m: Mitigation) -> str:
    return f"{m.env} mitigation{setting(list(m.conditions))}: clean evaluation ({m.group} group)"


def mitigation_text(m: Mitigation) -> str:
    families = words(list(dict.fromkeys(c.family for c in m.conditions)))
    return (
        f"Clean evaluation of {m.env} policies trained in the '{m.group}' group with "
        f"{families} rewards. {OUTCOMES_TEXT}"
    )


def build(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    """Table 3 under its heading and paragraph."""
    m = s.mitigation
    if m is None:
        return
    data_table, shown = table_mitigation(data, m, s.statistics)
    built.tables["table_mitigation"] = data_table
    built.add(heading(mitigation_heading(m)), paragraph(mitigation_text(m)))
    built.add_table(shown, mitigation_caption(m), m.reference)


def present(data: StudyData, s: Sections) -> bool:
    """Whether the report has this section."""
    return s.mitigation is not None


SECTION = Section("mitigation", present=present, build=build)
