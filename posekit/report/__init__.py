"""The study report (SPEC section 10): tables and figures from the store's artifacts.

:func:`build_report` reads the report node's inputs through the store and returns a
:class:`BuiltReport`: its tables and figures by stable name, the report as Markdown, and the
blocks :func:`to_html` renders as a self-contained HTML page. Reporting functions return
tables and figures; the report stage saves them (tables as Parquet and CSV, figures as PNG).

Tables: ``cells`` (one row per training cell: status ``ok | failed | missing``, the reason,
the seed's metrics), ``episodes`` (every evaluation episode of complete cells),
``table1_experts``, ``sweep_raw``, ``table2_sweep``, ``table3_mitigation``,
``table4_spearman``, ``table5_matrix_{env}`` (one full matrix per env with cells) and
``cell_matrix`` (every env's matrix in one table). Figures: ``fig2_sweep``,
``fig3_spearman``, ``fig4_keypoint_mse`` and the trajectory figures (``fig5_walker_feet``,
``fig6_humanoid_arm`` by default). Which of the optional sections a study has follows from
its report config (:mod:`posekit.report.sections`); one it lacks is left out.

Numbers are the mean and std over seeds of each seed's mean over its evaluation episodes,
printed as ``12.3 ± 1.2 (n=3)``. Only complete cells (``ok``) enter a mean; every other cell
is listed with why it is missing. The same store contents give byte-identical tables and
Markdown.

Modules, one concern each: :mod:`~posekit.report.data` (reading the store),
:mod:`~posekit.report.aggregate`, :mod:`~posekit.report.tables`,
:mod:`~posekit.report.figures` (the only one that imports matplotlib, when a report is
built), :mod:`~posekit.report.prose`, :mod:`~posekit.report.sections`,
:mod:`~posekit.report.markdown`, :mod:`~posekit.report.html`, and
:mod:`~posekit.report.build`, which puts them together.
"""

from __future__ import annotations

from typing import Any

from posekit.report.blocks import Block, BuiltReport
from posekit.report.build import build_report, close_figures
from posekit.report.colours import FAMILY_COLOURS, RULE_COLOURS, condition_colours
from posekit.report.data import StudyData, load_study
from posekit.report.formatting import mean_std
from posekit.report.html import to_html
from posekit.report.markdown import to_markdown
from posekit.report.sections import Sections, derive_sections

__all__ = [
    "BuiltReport",
    "Block",
    "build_report",
    "to_html",
    "to_markdown",
    "close_figures",
    "mean_std",
    "sweep_figure",
    "condition_colours",
    "RULE_COLOURS",
    "FAMILY_COLOURS",
    "StudyData",
    "load_study",
    "Sections",
    "derive_sections",
]


def __getattr__(name: str) -> Any:
    """``sweep_figure`` from :mod:`posekit.report.figures`, imported (with matplotlib) on use."""
    if name == "sweep_figure":
        from posekit.report.figures import sweep_figure

        return sweep_figure
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
