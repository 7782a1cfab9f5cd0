"""Result artifacts in the Prefect UI, created on every run (cached tasks create none)."""

from __future__ import annotations

import math
import re
from typing import Any

import pandas as pd
from prefect import task
from prefect.artifacts import create_markdown_artifact, create_table_artifact

from posekit.store import ArtifactStore
from posekit.tasks.stages import ArtifactRef

__all__ = ["publish_results"]


def _records(table: pd.DataFrame) -> list[dict]:
    """Table rows as JSON-ready records (NaN, which JSON lacks, as null)."""
    rows = table.to_dict(orient="records")
    return [{k: _json_number(v) for k, v in r.items()} for r in rows]


def _json_number(value: Any) -> Any:
    return None if isinstance(value, float) and math.isnan(value) else value


def artifact_key(study: str) -> str:
    """A Prefect artifact key from a study name (lowercase letters, digits and dashes only)."""
    return re.sub(r"[^a-z0-9-]+", "-", study.lower()).strip("-") or "study"


@task(name="publish", cache_policy=None, persist_result=False)
def publish_results(report: ArtifactRef, store_url: str, study: str) -> str:
    """Post the per-cell metrics, the sweep table and the report as Prefect artifacts."""
    store = ArtifactStore(store_url)
    names = store.manifest("report", report.key).files
    slug = artifact_key(study)
    if "cells.parquet" in names:
        cells = _records(store.read_table("report", report.key, "cells"))
        description = f"Per-cell metrics of study {study}"
        create_table_artifact(cells, key=f"{slug}-cells", description=description)
    sweep = _records(store.read_table("report", report.key, "table2_sweep"))
    create_table_artifact(sweep, key=f"{slug}-sweep", description=f"Dropout sweep of study {study}")
    markdown = store.read_bytes("report", report.key, "report.md").decode()
    create_markdown_artifact(markdown, key=f"{slug}-report", description=f"Report of {study}")
    return store.path("report", report.key, "report.md")
