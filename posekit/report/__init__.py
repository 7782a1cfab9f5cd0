"""The study report: tables and figures from the store's artifacts.

:func:`build_report` reads the report node's inputs through the store and returns a
:class:`BuiltReport`: its tables and figures by stable name, the report as Markdown, and the
blocks :func:`to_html` renders as a self-contained HTML page. Reporting functions return
tables and figures; the report stage saves them (tables as Parquet and CSV, figures as PNG).

The report opens with the study config's notice (if any) and a provenance header: study,
config hash, posekit, code and library versions, date (the newest input artifact's
creation), compute time summed over the input nodes, the Prefect flow run and the command
that regenerates it. Tables and figures are numbered in order of appearance, each caption
naming the reference study's table or figure it corresponds to (or saying it is new).

Tables (file stems name what a table shows, whatever number a report gives it):
``cells`` (one row per training cell: status ``ok | failed | missing``, the reason, the
seed's metrics), ``episodes`` (every evaluation episode of complete cells),
``table_experts`` (with the kept model's ``selected_timesteps``), ``expert_curves`` and
``expert_selection`` (the experts' training and selection evaluations, where stored),
``sweep_raw``, ``table_sweep``, ``table_mitigation``, ``differences`` (condition a minus b
per env, group and metric, paired by seed), ``table_spearman``, ``learning_curves`` (per
condition and step: mean, lowest and highest seed), ``table_matrix_{env}`` (one full matrix
per env with cells) and ``cell_matrix`` (every env's matrix in one table). Figures:
``fig_experts``, ``fig_sweep`` (a panel per env), ``fig_spearman``, ``fig_keypoint_mse``,
``fig_learning_{env}`` and the trajectory figures (``fig_walker_feet``,
``fig_humanoid_arm`` by default). Which of the optional sections a study has follows from
its report config and its plan (:func:`~posekit.report.sections.derive_sections`) and, for
the camera rates and the real pose estimator, from its artifacts; one it lacks is left out.

Videos (a study with ``videos.enabled``): a "Videos" section after the full
matrices, grouped by env and numbered ``Video 1``..., one clip per group, env and condition
(the render stage's ``clip.mp4``: the expert's reference on the left, the policy on the
right), each captioned with its env, condition, group, seed and whether and when the policy
fell (from the render manifest's summary and the evaluation's states). The report artifact
holds each clip as a flat file ``video_{env}_{group}_{condition}.mp4`` (:func:`video_file`;
:attr:`BuiltReport.videos`), which the Markdown links relatively, so a folder ``posekit report
--out`` copies keeps working; the HTML embeds them as data URIs. The ``videos`` table lists
them (file, render key, frames, size, fps, steps, fell); a planned clip the store lacks is
listed with why. A study without clips has neither section nor table.

Numbers are the mean over seeds of each seed's mean over its evaluation episodes, the sample
std (``ddof=1``) and a bootstrap confidence interval of the mean (:mod:`posekit.report.stats`,
``scipy.stats.bootstrap``), printed as ``12.3 ± 1.2 [11.0, 13.5] (n=3)``; data tables hold
them as ``{metric}_mean``, ``_std``, ``_ci_low``, ``_ci_high``. Only complete cells (``ok``)
enter a mean; every other cell is listed with why it is missing. The same store contents
give byte-identical tables and Markdown (the Prefect flow-run link aside).

Modules, one concern each: :mod:`~posekit.report.data` (reading the store),
:mod:`~posekit.report.clips` (which clips the report shows, and what each shows),
:mod:`~posekit.report.stats`, :mod:`~posekit.report.aggregate`,
:mod:`~posekit.report.outcomes`, :mod:`~posekit.report.formatting` and
:mod:`~posekit.report.colours` (shared by the sections), :mod:`~posekit.report.plotting`
(what every figure shares; matplotlib is imported when a figure is drawn, in every module),
:mod:`~posekit.report.sections` (one module per section, holding its tables, figures and
sentences, and the registry that lists them in report order), :mod:`~posekit.report.blocks`,
:mod:`~posekit.report.markdown`, :mod:`~posekit.report.html`, and
:mod:`~posekit.report.build`, which reads the study and builds each section it has.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from posekit.report.blocks import Block, BuiltReport
    from posekit.report.build import build_report, close_figures, save
    from posekit.report.clips import Video, video_file
    from posekit.report.colours import FAMILY_COLOURS, RULE_COLOURS, condition_colours
    from posekit.report.data import StudyData, load_study
    from posekit.report.formatting import mean_std
    from posekit.report.html import to_html
    from posekit.report.markdown import to_markdown
    from posekit.report.sections import SECTIONS, Section, Sections, derive_sections
    from posekit.report.sections.sweep import sweep_figure, sweep_panels

#: where each public name lives; imported on first use, so that reading the report's config
#: (:mod:`posekit.report.config`, part of the study config) imports none of the rest
_EXPORTS = {
    "Block": "blocks",
    "BuiltReport": "blocks",
    "build_report": "build",
    "close_figures": "build",
    "save": "build",
    "FAMILY_COLOURS": "colours",
    "RULE_COLOURS": "colours",
    "condition_colours": "colours",
    "StudyData": "data",
    "Video": "clips",
    "load_study": "data",
    "video_file": "clips",
    "mean_std": "formatting",
    "to_html": "html",
    "to_markdown": "markdown",
    "SECTIONS": "sections",
    "Section": "sections",
    "Sections": "sections",
    "derive_sections": "sections",
    "sweep_figure": "sections.sweep",
    "sweep_panels": "sections.sweep",
}

__all__ = [
    "BuiltReport",
    "Block",
    "build_report",
    "to_html",
    "to_markdown",
    "close_figures",
    "save",
    "mean_std",
    "sweep_figure",
    "sweep_panels",
    "condition_colours",
    "RULE_COLOURS",
    "FAMILY_COLOURS",
    "StudyData",
    "Video",
    "video_file",
    "load_study",
    "SECTIONS",
    "Section",
    "Sections",
    "derive_sections",
]


def __getattr__(name: str) -> Any:
    """The public names of :data:`_EXPORTS`, imported from their module on first use."""
    if name in _EXPORTS:
        from importlib import import_module

        return getattr(import_module(f"posekit.report.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
