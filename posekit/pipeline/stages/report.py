"""The report stage: tables, figures, Markdown and HTML of the whole study."""

from __future__ import annotations

from typing import Any

from posekit.pipeline.params import (
    ReportParams,
)
from posekit.pipeline.stages.base import Inputs, Output, RunContext, Stage
from posekit.pipeline.store import ArtifactStore, ArtifactWriter


def run_report(
    params: ReportParams,
    inputs: Inputs,
    store: ArtifactStore,
    out: ArtifactWriter,
    run: RunContext,
) -> dict[str, Any]:
    """Tables, figures, Markdown and HTML of the whole study."""
    from posekit import report

    built = report.build_report(params, inputs, store, flow_run_url=run.options.flow_run_url)
    return report.save(built, out.folder)


MARKDOWN = Output("report", "report.md", "the report as Markdown")
HTML = Output("report", "report.html", "the report as one self-contained HTML page")

#: the stage, for the registry (:data:`posekit.pipeline.stages.STAGES`)
STAGE = Stage(
    "report",
    run_report,
    ReportParams,
    (),
    ("numpy", "pandas", "scipy", "matplotlib"),
    (MARKDOWN, HTML),
    more_outputs="its tables (Parquet and CSV), figures (PNG) and clips (MP4) by name",
)
