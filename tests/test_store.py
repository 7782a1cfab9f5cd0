"""The artifact store: manifest-last commits, atomic files, damage detection."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from posekit.errors import PosekitError
from posekit.store import ArtifactStore, drop_partial_checkpoints


def commit(store, stage="demo", key="k1", rows=3):
    with store.writer(stage, key) as w:
        w.write_table("t", pd.DataFrame({"x": range(rows)}))
        w.file("blob.bin").write_bytes(b"abc")
        return w.commit(params={"rows": rows}, cell="c")


def test_commit_writes_files_then_a_manifest_with_their_sha256(tmp_path):
    store = ArtifactStore(tmp_path)
    manifest = commit(store)
    assert store.exists("demo", "k1")
    assert store.read_table("demo", "k1", "t")["x"].tolist() == [0, 1, 2]
    data = json.loads((tmp_path / "demo" / "k1" / "manifest.json").read_text())
    assert set(data["files"]) == {"t.parquet", "blob.bin"}
    assert data["files"]["blob.bin"]["sha256"] == (
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    )
    for field in ("stage", "key", "params", "versions", "created", "duration_s", "host"):
        assert field in data
    assert set(data["versions"]) == {"mujoco", "gymnasium", "stable-baselines3", "torch",
                                     "numpy"}
    assert manifest.params == {"rows": 3}
    assert not list(tmp_path.glob("**/*.tmp-*"))


def test_an_artifact_without_a_manifest_does_not_exist(tmp_path):
    store = ArtifactStore(tmp_path)
    with pytest.raises(RuntimeError):
        with store.writer("demo", "k2") as w:
            w.write_table("t", pd.DataFrame({"x": [1]}))
            raise RuntimeError("crash before commit")
    assert not store.exists("demo", "k2")
    assert store.keys("demo") == []


def test_uncommitted_writer_is_an_error(tmp_path):
    store = ArtifactStore(tmp_path)
    with pytest.raises(PosekitError, match="never committed"):
        with store.writer("demo", "k3") as w:
            w.file("a").write_bytes(b"1")
    assert not store.exists("demo", "k3")


def test_verify_finds_a_truncated_or_edited_file(tmp_path):
    store = ArtifactStore(tmp_path)
    commit(store)
    assert store.verify("demo", "k1") == []
    (tmp_path / "demo" / "k1" / "blob.bin").write_bytes(b"abd")
    assert store.verify("demo", "k1") == ["blob.bin"]
    (tmp_path / "demo" / "k1" / "t.parquet").unlink()
    assert store.verify("demo", "k1") == ["blob.bin", "t.parquet"]


def test_remove_and_listing(tmp_path):
    store = ArtifactStore(tmp_path)
    commit(store, key="a")
    commit(store, key="b")
    assert store.stages() == ["demo"] and store.keys("demo") == ["a", "b"]
    store.remove("demo", "a")
    assert store.keys("demo") == ["b"]


def test_a_memory_url_store_works_like_a_folder():
    store = ArtifactStore("memory://posekit-test-store")
    commit(store)
    assert store.exists("demo", "k1") and store.verify("demo", "k1") == []
    assert store.local_path("demo", "k1", "blob.bin").read_bytes() == b"abc"


def test_an_unwritable_store_fails_clearly(tmp_path):
    target = tmp_path / "file-not-folder"
    target.write_text("x")
    with pytest.raises(PosekitError, match="cannot be written"):
        ArtifactStore(target / "store").check_writable()


def test_partial_checkpoints_left_by_a_killed_run_are_dropped(tmp_path):
    import gymnasium as gym
    from stable_baselines3 import PPO

    store = ArtifactStore(tmp_path / "store")
    folder = store.checkpoint_dir("train", "k")
    folder.mkdir(parents=True)
    PPO("MlpPolicy", gym.make("Hopper-v5"), n_steps=64, batch_size=32, device="cpu").save(
        folder / "ppo_64_steps.zip")
    good = (folder / "ppo_64_steps.zip").read_bytes()
    (folder / "ppo_128_steps.zip").write_bytes(good[: len(good) // 2])  # killed mid-save
    (folder / "ppo_192_steps.zip").write_bytes(b"")
    assert drop_partial_checkpoints(folder) == [folder / "ppo_128_steps.zip",
                                                folder / "ppo_192_steps.zip"]
    assert sorted(p.name for p in folder.iterdir()) == ["ppo_64_steps.zip"]

    # under VecNormalize a zip whose statistics were never written is incomplete too
    (folder / "ppo_vecnormalize_64_steps.pkl").write_bytes(b"stats")
    (folder / "ppo_256_steps.zip").write_bytes(good)
    drop_partial_checkpoints(folder)
    assert sorted(p.name for p in folder.iterdir()) == ["ppo_64_steps.zip",
                                                        "ppo_vecnormalize_64_steps.pkl"]
