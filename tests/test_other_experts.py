"""Other experts of an env (groups[].expert_seed): their nodes, their cells and the report."""

from __future__ import annotations

from typing import Any

import pytest

from posekit.pipeline.config import StudyConfig
from posekit.pipeline.params import ExpertParams
from posekit.pipeline.plan import build_plan
from tests.studies import compute_study, tiny_study

STUDY: dict[str, Any] = tiny_study(
    name="experts",
    groups=[
        {"name": "main", "budget": 64, "conditions": ["clean", "dropout-zero p=0.3"]},
        {
            "name": "expert1",
            "budget": 64,
            "expert_seed": 1,
            "conditions": ["clean"],
            "seeds": [0, 1],
        },
    ],
)


def test_another_expert_adds_its_own_nodes_and_moves_no_other():
    groups: list = STUDY["groups"]
    base = StudyConfig.from_dict({**STUDY, "groups": groups[:1]})
    more = StudyConfig.from_dict(STUDY)
    before = {(n.stage, n.cell): n.key for n in build_plan(base) if n.stage != "report"}
    after = {(n.stage, n.cell): n.key for n in build_plan(more) if n.stage != "report"}
    assert {k: v for k, v in after.items() if k in before} == before
    added = sorted(set(after) - set(before))
    tag = "Hopper-v5 | expert seed 1"
    assert added == sorted(
        [("expert", tag), ("reference", tag), ("evaluate", f"{tag} | expert")]
        + [
            (stage, f"Hopper-v5 | clean | seed {s} | expert1")
            for stage in ("train", "evaluate", "align")
            for s in (0, 1)
        ]
    )
    nodes = {(n.stage, n.cell): n for n in build_plan(more)}
    other, first = nodes["expert", tag], nodes["expert", "Hopper-v5"]
    assert isinstance(other.params, ExpertParams) and isinstance(first.params, ExpertParams)
    assert other.params.seed == 1 and first.params.seed == 0
    # its cells train on its reference
    train = nodes["train", "Hopper-v5 | clean | seed 0 | expert1"]
    assert train.inputs["reference"] is nodes["reference", tag]


@pytest.mark.slow
def test_the_report_lists_every_expert_and_each_cell_s(tmp_path):
    study = compute_study(StudyConfig.from_dict(STUDY), tmp_path / "store")
    t1 = study.store.read_table("report", study.report.key, "table_experts")
    assert list(t1["env"]) == ["Hopper-v5", "Hopper-v5"]
    assert list(t1["expert_seed"]) == [0, 1] and list(t1["other"]) == [False, True]
    cells = study.store.read_table("report", study.report.key, "cells")
    assert list(cells.loc[cells["group"] == "expert1", "expert_seed"]) == [1, 1]
    assert cells.loc[cells["group"] == "main", "expert_seed"].isna().all()
    md = study.store.read_bytes("report", study.report.key, "report.md").decode()
    assert "training seed" in md
