"""posekit.pipeline.verify: two stores' copies of one key are compared by content."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import pandas as pd
import pytest

from posekit.pipeline.store import ArtifactStore
from posekit.pipeline.verify import VOLATILE_COLUMNS, compare_stores

PROVENANCE = {
    "cell": "c",
    "inputs": {"x": "k"},
    "code_version": "v",
    "code_scheme": 2,
    "libraries": {"numpy": "2"},
    "params": {"seed": 0},
}


def commit(store: ArtifactStore, tables: dict[str, pd.DataFrame], texts=None, **fields) -> None:
    with store.writer("train", "key0") as out:
        for name, table in tables.items():
            out.write_table(name, table)
        for name, text in (texts or {}).items():
            out.file(name).write_text(text)
        out.commit(**(PROVENANCE | fields))


@pytest.fixture
def stores(tmp_path):
    return ArtifactStore(tmp_path / "a"), ArtifactStore(tmp_path / "b")


def test_equal_content_is_no_finding(stores):
    a, b = stores
    curve = pd.DataFrame({"timesteps": [64, 128], "train/loss": [0.5, 0.4]})
    commit(a, {"learning_curve": curve.assign(**{"time/fps": [900, 910]})}, {"report.md": "x"})
    commit(b, {"learning_curve": curve.assign(**{"time/fps": [300, 350]})}, {"report.md": "y"})
    assert compare_stores(a, b) == []


def test_a_different_value_is_a_finding_that_names_the_file(stores):
    a, b = stores
    commit(a, {"learning_curve": pd.DataFrame({"train/loss": [0.5]})})
    resumed = {"resumed": True, "resumed_checkpoint": "checkpoint_000000000128.pt"}
    commit(b, {"learning_curve": pd.DataFrame({"train/loss": [0.6]})}, summary=resumed)
    (finding,) = compare_stores(a, b)
    assert finding.files == ("learning_curve.parquet",)
    assert "the other resumed from checkpoint_000000000128.pt" in str(finding)


def test_different_provenance_is_not_comparable(stores):
    a, b = stores
    table = {"t": pd.DataFrame({"x": [1]})}
    commit(a, table)
    commit(b, table, code_version="other")
    (finding,) = compare_stores(a, b)
    assert finding.why == "not comparable: code_version differs" and not finding.files


def test_sb3_zips_compare_by_their_tensors(stores, tmp_path):
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    model = PPO("MlpPolicy", gym.make("Hopper-v5"), n_steps=64, batch_size=32, seed=0)
    a, b = stores
    for store in (a, b):  # two saves of one model: the zips' bytes may differ, not the tensors
        with store.writer("train", "key0") as out:
            model.save(out.file("model.zip"))
            out.commit(**PROVENANCE)
    assert compare_stores(a, b) == []
    b.remove("train", "key0")
    with b.writer("train", "key0") as out:
        with torch.no_grad():
            next(model.policy.parameters()).add_(1e-6)
        model.save(out.file("model.zip"))
        out.commit(**PROVENANCE)
    (finding,) = compare_stores(a, b)
    assert finding.files == ("model.zip",)


def test_the_volatile_columns_are_the_training_wall_clock_ones():
    from posekit.callbacks import WALL_CLOCK_COLUMNS

    assert set(WALL_CLOCK_COLUMNS) <= set(VOLATILE_COLUMNS)


def _zip_with(member: str, payload: bytes) -> bytes:
    import io
    import zipfile

    blob = io.BytesIO()
    with zipfile.ZipFile(blob, "w") as z:
        z.writestr(member, payload)
    return blob.getvalue()


def test_a_zip_that_pickles_code_is_not_comparable_and_never_runs(stores, tmp_path, monkeypatch):
    """A store's SB3 zip whose ``policy.pth`` pickles a call is refused by torch's
    ``weights_only`` loader, even where the environment asks torch to unpickle everything."""
    import io
    import pickle

    import torch

    ran = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(ran), "w"))

    monkeypatch.setenv("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    pickled = io.BytesIO()
    torch.save({"w": Payload()}, pickled, pickle_module=pickle)
    a, b = stores
    for store, payload in ((a, pickled.getvalue()), (b, b"other")):
        with store.writer("train", "key0") as out:
            out.file("model.zip").write_bytes(_zip_with("policy.pth", payload))
            out.commit(**PROVENANCE)
    (finding,) = compare_stores(a, b)
    assert finding.why.startswith("not comparable: model.zip is not an SB3 zip of tensors")
    assert not ran.exists()


def test_a_garbage_table_is_not_comparable(stores):
    a, b = stores
    for store, text in ((a, "not parquet"), (b, "nor this")):
        commit(store, {}, {"t.parquet": text})
    (finding,) = compare_stores(a, b)
    assert finding.why == "not comparable: t.parquet is not a Parquet table (ArrowInvalid)"


def test_a_file_that_leads_out_of_a_store_is_never_read(stores, tmp_path):
    """A manifest naming a file outside its artifact is damaged: its pair is not compared,
    so the two stores' copies cannot both point at one outside file and agree."""
    import json

    a, b = stores
    outside = tmp_path / "outside.parquet"
    pd.DataFrame({"x": [1]}).to_parquet(outside)
    record = {"sha256": __import__("hashlib").sha256(outside.read_bytes()).hexdigest()}
    for store in (a, b):
        commit(store, {"t": pd.DataFrame({"x": [1]})})
    path = Path(b.root) / "train" / "key0" / "manifest.json"
    data = json.loads(path.read_text())
    data["files"] = {"../../../outside.parquet": record}
    path.write_text(json.dumps(data))
    # this store's damage is listed by `posekit verify` itself; the other's is a finding
    (finding,) = compare_stores(a, b)
    assert finding.why == (
        "not comparable: the other store's copy is damaged (../../../outside.parquet)"
    )
    assert compare_stores(b, a) == []
