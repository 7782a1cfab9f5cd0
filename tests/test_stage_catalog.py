"""Each stage declares the outputs its artifact holds; a node that writes others is not
committed, and the report reads stored files through the declarations."""

from __future__ import annotations

import dataclasses

import pytest

from posekit.errors import PosekitError
from posekit.pipeline.execute import execute
from posekit.pipeline.stages import DETECT_TABLES, STAGES, Output, Stage
from posekit.pipeline.stages.sweep import run_sweep
from posekit.pipeline.store import ArtifactStore


def test_every_stage_declares_outputs_of_its_own_and_finds_them_by_name_or_file():
    for name, stage in STAGES.items():
        assert stage.name == name and stage.outputs, name
        for out in stage.outputs:
            assert out.stage == name
            assert stage.output(out.name) is out and stage.output(out.file) is out
    assert STAGES["evaluate"].output("episodes").file == "episodes.parquet"
    assert STAGES["expert"].output("model.zip").file == "model.zip"
    assert [o.name for o in STAGES["detect"].outputs if o.raw] == ["frames", "landmarks"]
    assert list(DETECT_TABLES) == [o.name for o in STAGES["detect"].outputs]
    with pytest.raises(PosekitError, match="declares no output 'episode'; it has episodes"):
        STAGES["evaluate"].output("episode")


def test_a_stage_cannot_declare_another_stages_output():
    with pytest.raises(ValueError, match="outputs of another stage: \\['sweep'\\]"):
        Stage("align", run_sweep, STAGES["sweep"].params, outputs=STAGES["sweep"].outputs)


def test_written_files_are_checked_against_the_declaration():
    expert = STAGES["expert"]
    expert.check_outputs("e", ["model.zip"])  # a file expert without statistics
    expert.check_outputs("e", ["model.zip", "learning_curve.parquet", "selection.parquet"])
    with pytest.raises(PosekitError, match=r"missing \['model.zip'\], undeclared \[\]"):
        expert.check_outputs("e", ["learning_curve.parquet"])
    with pytest.raises(PosekitError, match=r"missing \[\], undeclared \['notes.txt'\]"):
        expert.check_outputs("e", ["model.zip", "notes.txt"])
    report = STAGES["report"]
    report.check_outputs("r", ["report.md", "report.html", "cells.parquet", "fig_sweep.png"])
    with pytest.raises(PosekitError, match=r"missing \['report.html'\]"):
        report.check_outputs("r", ["report.md"])


def test_a_table_output_reads_as_a_table_and_a_file_output_does_not(tmp_path):
    store = ArtifactStore(tmp_path)
    clip = STAGES["render"].output("clip.mp4")
    with pytest.raises(PosekitError, match="is a file, not a table"):
        clip.read(store, "k")
    assert Output("x", "t", "a table").held_by({"t.parquet": {}})
    assert not Output("x", "t", "a table").held_by({"t.csv": {}})


def test_every_committed_artifact_holds_exactly_what_its_stage_declares(smoke_study):
    for node in smoke_study.nodes:
        manifest = smoke_study.store.manifest(node.stage, node.key)
        assert manifest is not None, node.name
        STAGES[node.stage].check_outputs(node.name, manifest.files)


def test_a_node_writing_an_undeclared_file_is_not_committed(smoke_study, smoke_copy, monkeypatch):
    from posekit.pipeline import stages

    sweep = next(n for n in smoke_study.nodes if n.stage == "sweep")
    before = smoke_copy.manifest("sweep", sweep.key)
    narrowed = dataclasses.replace(STAGES["sweep"], outputs=())
    monkeypatch.setitem(stages.STAGES, "sweep", narrowed)
    with pytest.raises(PosekitError, match=r"undeclared \['sweep.parquet'\]"):
        execute(sweep.spec(), smoke_copy)
    after = smoke_copy.manifest("sweep", sweep.key)
    assert after is not None and before is not None and after.data == before.data
