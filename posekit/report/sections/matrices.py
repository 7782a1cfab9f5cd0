"""The full-matrices section: every (group, condition) of each env with cells, sorted by
keypoint MSE, with every metric and the episodes that fell.

Tables: ``table_matrix_{env}`` (one per env with cells) and ``cell_matrix`` (every env's
matrix in one table; every report has it, even one without cells).
"""

from __future__ import annotations

import pandas as pd

from posekit.report.aggregate import KEY, MATRIX_METRICS, aggregate
from posekit.report.blocks import BuiltReport, heading, paragraph
from posekit.report.config import Statistics
from posekit.report.data import StudyData
from posekit.report.formatting import display
from posekit.report.outcomes import FALLS, OUTCOMES_TEXT, falls_text, with_falls
from posekit.report.sections.base import Colours, Section, always
from posekit.report.sections.derive import Sections

__all__ = ["matrix", "matrix_caption", "MATRICES_TEXT", "MATRIX_REFERENCE", "SECTION"]

MATRICES = "Full matrices"
MATRICES_TEXT = (
    "Every (group, condition) of each env, sorted by keypoint MSE (lower first). " + OUTCOMES_TEXT
)
#: the reference study's per-env matrices
MATRIX_REFERENCE = "Tables 5 and 6, the per-env matrices"


def matrix(data: StudyData, env: str, stats: Statistics | None = None) -> pd.DataFrame:
    """Every (group, condition) of ``env``, sorted by keypoint MSE (cells all missing last)."""
    cells = data.cells[data.cells["env"] == env]
    table = with_falls(aggregate(cells, KEY, stats=stats), cells, KEY)
    table = table.sort_values("keypoint_mse_mean", kind="stable", na_position="last")
    return table.reset_index(drop=True)


def matrix_caption(env: str) -> str:
    return f"full matrix of {env}: every (group, condition), sorted by keypoint MSE"


def build(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    """A full matrix per env with cells, and every env's in ``cell_matrix``."""
    parts = []
    if s.matrix_envs:
        built.add(heading(MATRICES), paragraph(MATRICES_TEXT))
    for env in s.matrix_envs:
        data_table = matrix(data, env, s.statistics)
        built.tables[f"table_matrix_{env}"] = data_table
        parts.append(data_table)
        shown = display(data_table, ["condition", "group"], MATRIX_METRICS)
        shown = shown.assign(**{FALLS: falls_text(data_table)})
        built.add_table(shown, matrix_caption(env), MATRIX_REFERENCE)
    built.tables["cell_matrix"] = (
        pd.concat(parts, ignore_index=True)
        if parts
        else with_falls(aggregate(data.cells, KEY, stats=s.statistics), data.cells, KEY)
    )


SECTION = Section("matrices", present=always, build=build)
