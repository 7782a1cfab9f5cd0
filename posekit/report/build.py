"""Build the report: read the study, then its header and each of its sections in order.

:func:`build_report` loops over the section registry (:data:`posekit.report.sections.SECTIONS`):
each section the study has adds its tables, figures and videos to the :class:`BuiltReport`
by stable name and appends its blocks, and the trajectory figures that follow a section come
after it. Tables, figures and videos are numbered as they are added, so the numbers run in
order of appearance without gaps. :func:`save` writes a built report to a folder.
"""

from __future__ import annotations

from pathlib import Path

from posekit.pipeline.params import CONFIG_FILE, ReportParams
from posekit.pipeline.store import ArtifactStore
from posekit.report.blocks import BuiltReport
from posekit.report.colours import condition_colours
from posekit.report.config import ReportConfig
from posekit.report.data import load_study
from posekit.report.html import to_html
from posekit.report.markdown import to_markdown
from posekit.report.plotting import close
from posekit.report.sections import SECTIONS, derive_sections
from posekit.report.sections.header import add_header
from posekit.report.sections.trajectories import add_trajectory

__all__ = ["build_report", "close_figures", "save"]


def build_report(
    params: ReportParams,
    inputs: dict[str, str],
    store: ArtifactStore,
    config: ReportConfig | None = None,
    flow_run_url: str | None = None,
    notice: str | None = None,
) -> BuiltReport:
    """Every table, figure and the Markdown of the report node ``params`` / ``inputs``.

    :param params: the report node's parameters (:class:`posekit.pipeline.params.ReportParams`)
    :param inputs: the report node's input keys by role
    :param store: the store the inputs are read from (through its API only)
    :param config: which sections to build (default: the one ``params`` carries, else
        :class:`~posekit.report.config.ReportConfig`'s defaults)
    :param flow_run_url: the Prefect flow run computing the report, for its header (None:
        "not run under Prefect"); it changes the Markdown, never a table
    :param notice: a notice before the study's own (a rebuilt report's provenance:
        :mod:`posekit.report.rebuild`); it changes the Markdown, never a table
    """
    data = load_study(params, inputs, store)
    sections = derive_sections(params, config)
    colours = condition_colours(data.conditions)
    built = BuiltReport()
    if params.config_yaml:
        built.texts[CONFIG_FILE] = params.config_yaml
    add_header(data, built, sections, flow_run_url, notice)
    for section in SECTIONS:
        if section.present(data, sections):
            section.build(data, built, sections, colours)
        for t in sections.following(section.name):
            add_trajectory(data, built, t, colours)
    built.markdown = to_markdown(built)
    return built


def save(built: BuiltReport, folder: Path) -> dict[str, list[str]]:
    """Write ``built`` to ``folder``: every table as Parquet and CSV, every figure as PNG, the
    clips, the study config (``study.yaml``), ``report.md`` and the self-contained
    ``report.html``; then release its figures.

    :return: the names of the tables, figures and videos written
    """
    for name, table in built.tables.items():
        table.to_parquet(folder / f"{name}.parquet", index=False)
        table.to_csv(folder / f"{name}.csv", index=False)
    for name, figure in built.figures.items():
        figure.savefig(
            folder / f"{name}.png", dpi=120, bbox_inches="tight", metadata={"Software": None}
        )
    for name, clip in built.videos.items():  # flat files beside report.md, which links them
        (folder / name).write_bytes(clip)
    for name, text in built.texts.items():
        (folder / name).write_text(text)
    (folder / "report.md").write_text(built.markdown)
    (folder / "report.html").write_text(to_html(built, folder))
    close_figures(built)
    return {
        "tables": sorted(built.tables),
        "figures": sorted(built.figures),
        "videos": sorted(built.videos),
    }


def close_figures(built: BuiltReport) -> None:
    """Release the figures of ``built`` once they are saved."""
    if built.figures:
        close(built.figures.values())
