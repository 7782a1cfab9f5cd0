"""docs/results/paper/keep.py: committed, verified artifacts of the costly stages are copied."""

from __future__ import annotations

import pandas as pd
import pytest

from posekit.pipeline.store import ArtifactStore
from tests.scripts import load_script


@pytest.fixture(scope="module")
def keep():
    return load_script("docs/results/paper/keep.py")


def _commit(store: ArtifactStore, stage: str, key: str, value: int) -> None:
    with store.writer(stage, key) as w:
        w.write_table("numbers", pd.DataFrame({"x": [value]}))
        w.file("model.zip").write_bytes(bytes([value]) * 100)
        w.commit(params={"value": value})


def test_only_committed_intact_artifacts_of_the_named_stages_are_copied(keep, tmp_path):
    source, dest = tmp_path / "run", tmp_path / "kept"
    store = ArtifactStore(source)
    _commit(store, "train", "a1", 1)
    _commit(store, "train", "b2", 2)
    _commit(store, "expert", "e1", 3)
    _commit(store, "evaluate", "v1", 4)  # not a costly stage
    (source / "train" / "c3").mkdir()  # an artifact whose manifest was never written
    (source / "train" / "c3" / "model.zip").write_bytes(b"partial")
    (source / "train" / "b2" / "model.zip").write_bytes(b"tampered")

    done = keep.keep(source, dest)

    assert sorted(done["copied"]) == ["expert/e1", "train/a1"]
    assert done["damaged"] == ["train/b2"]
    kept = ArtifactStore(dest)
    assert kept.keys("train") == ["a1"] and kept.keys("expert") == ["e1"]
    assert kept.keys("evaluate") == [] and not (dest / "train" / "c3").exists()
    assert kept.verify("train", "a1") == []
    assert kept.read_table("train", "a1", "numbers")["x"].tolist() == [1]
    assert sorted(p.name for p in (dest / "train").iterdir()) == ["a1"]  # no staging left

    again = keep.keep(source, dest)
    assert again["copied"] == [] and sorted(again["present"]) == ["expert/e1", "train/a1"]


def test_copying_back_replaces_an_uncommitted_folder_and_the_cli_exits_1_on_damage(
    keep, tmp_path, capsys
):
    source, dest = tmp_path / "run", tmp_path / "kept"
    _commit(ArtifactStore(source), "train", "a1", 1)
    assert keep.main([str(source), str(dest)]) == 0
    restored = tmp_path / "new-run"
    (restored / "train" / "a1").mkdir(parents=True)  # an interrupted run's leftover
    (restored / "train" / "a1" / "model.zip").write_bytes(b"partial")
    assert keep.main([str(dest), str(restored)]) == 0
    assert ArtifactStore(restored).verify("train", "a1") == []

    (dest / "train" / "a1" / "numbers.parquet").write_bytes(b"x")
    assert keep.main([str(dest), str(tmp_path / "other")]) == 1
    assert "damaged, not copied: train/a1" in capsys.readouterr().err
    assert keep.main([str(source), str(dest), "--stages", "../outside"]) == 2
    assert keep.main([str(tmp_path / "missing"), str(dest)]) == 2
    (tmp_path / "file").write_text("")
    assert keep.main([str(tmp_path / "file"), str(dest)]) == 2
    assert "is not a folder" in capsys.readouterr().err


def test_a_damaged_copy_is_replaced_and_a_failed_one_leaves_nothing_behind(
    keep, tmp_path, monkeypatch
):
    source, dest = tmp_path / "run", tmp_path / "kept"
    store = ArtifactStore(source)
    for value, key in enumerate(["a1", "b2", "c3"], start=1):
        _commit(store, "train", key, value)
    keep.keep(source, dest)
    (dest / "train" / "a1" / "model.zip").write_bytes(b"tampered")  # damaged in the copy
    ArtifactStore(dest).remove("train", "b2")
    ArtifactStore(dest).remove("train", "c3")
    real = keep.shutil.copyfile

    def full_disk(src, dst):
        if "b2" in str(src):
            raise OSError(28, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(keep.shutil, "copyfile", full_disk)
    done = keep.keep(source, dest)

    assert done == {
        "copied": ["train/a1", "train/c3"],
        "present": [],
        "damaged": [],
        "failed": ["train/b2"],
    }
    kept = ArtifactStore(dest)
    assert kept.keys("train") == ["a1", "c3"] and kept.verify("train", "a1") == []
    assert sorted(p.name for p in (dest / "train").iterdir()) == ["a1", "c3"]  # no staging left
    assert keep.main([str(source), str(dest)]) == 1  # b2 still fails


def test_a_destination_that_is_a_file_or_no_stage_is_refused(keep, tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "file").write_text("")
    assert keep.main([str(tmp_path / "run"), str(tmp_path / "file")]) == 2
    assert keep.main([str(tmp_path / "run"), str(tmp_path / "kept"), "--stages", ","]) == 2


def test_a_destination_stage_linked_out_of_the_store_gets_nothing(keep, tmp_path, capsys):
    """A stage folder of the destination that is a symlink to another folder is not written
    through: the artifact is listed as failed and the other folder stays empty."""
    source, dest, victim = tmp_path / "run", tmp_path / "kept", tmp_path / "victim"
    _commit(ArtifactStore(source), "reference", "r1", 1)
    victim.mkdir()
    dest.mkdir()
    (dest / "reference").symlink_to(victim)

    assert keep.keep(source, dest, ("reference",))["failed"] == ["reference/r1"]
    assert list(victim.iterdir()) == []
    assert keep.main([str(source), str(dest), "--stages", "reference"]) == 1
    assert "could not be copied: reference/r1" in capsys.readouterr().err
