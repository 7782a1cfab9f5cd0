"""The study's artifacts on a real Prefect server: the report is the one both UIs list first."""

from __future__ import annotations

from uuid import UUID

import pytest

pytestmark = pytest.mark.slow

#: the top 1/128 of the UUIDs
TOP = 127 << 121


def test_the_report_is_listed_first_even_after_an_artifact_drew_a_top_id(prefect_env):
    """Both UIs list a flow run's artifacts by id, highest first, and ids are random. With
    another artifact's id in the top 1/128 of UUIDs (drawn again until it is), drawing the
    report's id again alone would succeed about once in 128 attempts (the report would end
    first about 2 times in 5); the report ends with the highest id, and the other artifacts
    keep their content."""
    from prefect import flow
    from prefect.artifacts import create_markdown_artifact, create_table_artifact
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import ArtifactFilter, ArtifactFilterFlowRunId
    from prefect.runtime import flow_run
    from prefect.settings import PREFECT_API_URL, temporary_settings

    from posekit.tasks.publish import _first_on_the_flow_run

    def cells() -> UUID:
        made = create_table_artifact([{"a": 1}], key="t-cells")
        assert isinstance(made, UUID)  # called in a sync flow
        return made

    @flow
    def publish() -> UUID:
        with get_client(sync_client=True) as client:
            high = cells()
            for _ in range(5000):
                if high.int >= TOP:
                    break
                client.delete_artifact(high)
                high = cells()
            assert high.int >= TOP
        create_table_artifact([{"b": 2}], key="t-sweep")
        _first_on_the_flow_run(lambda: create_markdown_artifact("# report", key="t-report"))
        assert flow_run.id
        return UUID(flow_run.id)

    with temporary_settings({PREFECT_API_URL: prefect_env["PREFECT_API_URL"]}):
        run_id = publish()
        with get_client(sync_client=True) as client:
            artifacts = client.read_artifacts(
                artifact_filter=ArtifactFilter(flow_run_id=ArtifactFilterFlowRunId(any_=[run_id]))
            )
    shown = sorted((a for a in artifacts if a.type != "result"), key=lambda a: a.id, reverse=True)
    assert [a.key for a in shown][0] == "t-report"
    assert sorted(a.key or "" for a in shown) == ["t-cells", "t-report", "t-sweep"]
    data = {a.key: a.data for a in shown}
    assert data["t-cells"] == '[{"a": 1}]' and data["t-sweep"] == '[{"b": 2}]'
