"""The report's sections: one module each, listed once here in report order.

Each module holds its section's tables, figures and sentences and ends with its registry
entry, ``SECTION = Section(name, present, build)`` (:class:`Section`): whether a study's
report has it, and how it adds its blocks. :data:`SECTIONS` lists them in the order the
report shows them, after its header (:mod:`~posekit.report.sections.header`):

experts (Table 1), sweep (Table 2), camera rates, the real pose estimator, mitigation
(Table 3), differences between conditions, comparisons across groups, training conditions
(Table 4), learning curves, full matrices, videos, what the report config asks for that the
study lacks, and the missing or failed cells. A trajectory figure
(:mod:`~posekit.report.sections.trajectories`) follows the section its ``after`` names.

What the study has follows from its report config and its plan (:func:`derive_sections`,
:mod:`~posekit.report.sections.derive`); the registry's names a figure can follow are those
of :data:`posekit.report.config.REPORT_SECTIONS`, in the same order.
"""

from __future__ import annotations

from posekit.report.sections import (
    camera,
    comparisons,
    conditions,
    detector,
    differences,
    experts,
    learning,
    left_out,
    matrices,
    missing,
    mitigation,
    sweep,
    videos,
)
from posekit.report.sections.base import Colours, Section, always
from posekit.report.sections.derive import (
    Mitigation,
    Pair,
    Sections,
    Trajectory,
    derive_sections,
    report_config,
)

__all__ = [
    "SECTIONS",
    "Section",
    "Colours",
    "always",
    "Sections",
    "Mitigation",
    "Trajectory",
    "Pair",
    "derive_sections",
    "report_config",
]

#: every section of the report, in report order
SECTIONS: tuple[Section, ...] = (
    experts.SECTION,
    sweep.SECTION,
    camera.SECTION,
    detector.SECTION,
    mitigation.SECTION,
    differences.SECTION,
    comparisons.SECTION,
    conditions.SECTION,
    learning.SECTION,
    matrices.SECTION,
    videos.SECTION,
    left_out.SECTION,
    missing.SECTION,
)
