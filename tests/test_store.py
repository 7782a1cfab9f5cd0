"""The artifact store: manifest-last commits, atomic files, damage detection."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pandas as pd
import pytest

from posekit.errors import PosekitError
from posekit.pipeline.lock import LeaseLost
from posekit.pipeline.store import ArtifactStore

LEASE = 1.5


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
    for field in ("stage", "key", "params", "created", "duration_s", "host"):
        assert field in data
    assert manifest.params == {"rows": 3}
    assert not list(tmp_path.glob("**/*.tmp-*"))


def test_a_writer_stages_in_the_store_and_a_killed_ones_files_go_with_the_next_compute(
    tmp_path, monkeypatch
):
    """Files are staged under the store's .staging, never in the system temp dir, and removed
    when the writer closes; what a killed writer left is removed by the next computation of
    its key (under its lease), and another key's is left alone."""
    import tempfile

    system_temp = tmp_path / "system-temp"
    system_temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(system_temp))
    store = ArtifactStore(tmp_path / "store")
    with store.writer("demo", "k1") as w:
        staged = list((tmp_path / "store" / ".staging").iterdir())
        assert len(staged) == 1 and staged[0].name.startswith("demo-k1-")
        w.file("blob.bin").write_bytes(b"abc")
        w.commit(params={}, cell="c")
    assert list((tmp_path / "store" / ".staging").iterdir()) == []
    import socket

    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        text=True,
        capture_output=True,
        check=True,
    ).stdout.strip()
    host = socket.gethostname()
    left = store.staging_dir() / f"demo-k2-{host}-{dead}-abcd"  # a writer that is gone
    live = store.staging_dir() / f"demo-k2-{host}-{os.getpid()}-abcd"  # one that is alive
    other = store.staging_dir() / f"demo-k3-{host}-{dead}-abcd"  # another key's
    for folder in (left, live, other):
        folder.mkdir()
        (folder / "partial.bin").write_bytes(b"x")

    def compute(out):
        out.file("blob.bin").write_bytes(b"abc")
        return {"params": {}, "cell": "c"}

    store.compute_once("demo", "k2", compute)
    assert not left.exists() and live.exists() and other.exists()
    assert list(system_temp.iterdir()) == []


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


def writes(content: bytes, calls: list | None = None, pause: float = 0.0):
    """A compute function that writes ``who`` = ``content`` (counting calls, after a pause)."""

    def compute(out):
        if calls is not None:
            calls.append(content)
        time.sleep(pause)
        out.file("who").write_bytes(content)
        return {"cell": content.decode()}

    return compute


def test_compute_once_computes_a_missing_artifact_then_reuses_it(tmp_path):
    store = ArtifactStore(tmp_path)
    calls: list[bytes] = []
    first, computed = store.compute_once("demo", "k", writes(b"A", calls), name="demo k")
    assert computed and first.data["cell"] == "A" and store.verify("demo", "k") == []
    again, computed = store.compute_once("demo", "k", writes(b"B", calls))
    assert not computed and again.data["id"] == first.data["id"] and calls == [b"A"]
    assert not list(tmp_path.glob(".locks/*/*.json"))  # the lease is released


def test_concurrent_compute_once_computes_once_and_all_get_that_artifact(tmp_path):
    store, results = ArtifactStore(tmp_path), []
    calls: list[bytes] = []

    def run(i: int) -> None:
        compute = writes(str(i).encode(), calls, pause=0.2)
        results.append(store.compute_once("demo", "k", compute, lease=LEASE))

    threads = [threading.Thread(target=run, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1
    assert sorted(computed for _, computed in results) == [False, False, False, True]
    assert len({manifest.data["id"] for manifest, _ in results}) == 1


def test_force_replaces_the_planned_manifest_but_reuses_one_committed_meanwhile(tmp_path):
    store = ArtifactStore(tmp_path)
    old, _ = store.compute_once("demo", "k", writes(b"old"))
    planned = old.data["id"]
    new, computed = store.compute_once("demo", "k", writes(b"new"), force=True, planned_id=planned)
    assert computed and store.read_bytes("demo", "k", "who") == b"new"
    # planned before `new` was committed: another run's artifact, reused
    reused, computed = store.compute_once("demo", "k", writes(b"x"), force=True, planned_id=planned)
    assert not computed and reused.data["id"] == new.data["id"]
    # no plan: the manifest there when the call starts is the one to replace
    _, computed = store.compute_once("demo", "k", writes(b"now"), force=True)
    assert computed and store.read_bytes("demo", "k", "who") == b"now"


def test_a_failing_compute_is_recorded_and_commits_nothing(tmp_path):
    store = ArtifactStore(tmp_path)

    def diverges(out):
        out.file("who").write_bytes(b"half")
        raise ValueError("NaN in the policy")

    with pytest.raises(ValueError, match="NaN"):
        store.compute_once("train", "k", diverges, name="train cell 1")
    assert not store.exists("train", "k")
    assert store.failure("train", "k") == {
        "stage": "train",
        "key": "k",
        "name": "train cell 1",
        "error": "ValueError: NaN in the policy",
    }
    store.compute_once("train", "k", writes(b"ok"))
    assert store.failure("train", "k") is None  # cleared by the commit


PAUSED_HOLDER = textwrap.dedent("""
    import pathlib, sys, time
    from posekit.pipeline.lock import LeaseLost
    from posekit.pipeline.store import ArtifactStore

    store, go = ArtifactStore(sys.argv[1]), pathlib.Path(sys.argv[2])

    def compute(out):
        out.file("who").write_bytes(b"A")
        print("computing", flush=True)
        while not go.exists():
            time.sleep(0.05)
        return {"cell": "A"}

    try:
        store.compute_once("demo", "k", compute, lease=float(sys.argv[3]))
    except LeaseLost as exc:
        print(f"refused: {exc}", flush=True)
        sys.exit(3)
    print("committed", flush=True)
""")


def test_a_run_whose_lease_was_lost_does_not_commit_over_the_run_that_took_it_over(tmp_path):
    """Run A computes while holding the lease, then is paused (SIGSTOP: a suspended machine,
    no renewals) past its lease; run B breaks the lease, computes and commits. A, resumed,
    finishes computing: it must refuse to commit, and B's artifact stays as B wrote it."""
    store, go = ArtifactStore(tmp_path / "store"), tmp_path / "go"
    holder = [sys.executable, "-c", PAUSED_HOLDER, store.url, str(go), str(LEASE)]
    a = subprocess.Popen(holder, stdout=subprocess.PIPE, text=True)
    assert a.stdout is not None
    try:
        assert a.stdout.readline().strip() == "computing"
        os.kill(a.pid, signal.SIGSTOP)
        t0 = time.monotonic()
        b, computed = store.compute_once("demo", "k", writes(b"B"), lease=LEASE)
        assert computed and time.monotonic() - t0 <= LEASE + 1.0  # waited out A's lease
    finally:
        os.kill(a.pid, signal.SIGCONT)
    go.touch()
    out, _ = a.communicate(timeout=30)
    assert a.returncode == 3, out
    assert out.startswith("refused: the lease on ") and "was lost" in out
    assert (manifest := store.manifest("demo", "k")) and manifest.data["id"] == b.data["id"]
    assert store.read_bytes("demo", "k", "who") == b"B" and store.verify("demo", "k") == []
    assert store.failure("demo", "k") is None  # A's refusal is no failure of the node
    assert not list((tmp_path / "store").glob("**/*.tmp*"))


def test_a_lease_lost_during_the_commit_stops_it_before_the_manifest(tmp_path, monkeypatch):
    """The commit checks the lease again before its manifest: a lease lost while the files
    uploaded writes no manifest, so nothing vouches for those files."""
    store = ArtifactStore(tmp_path)
    put = store._put_file
    uploads: list[str] = []

    def slow_put(local, remote):  # the lease is taken over while the first file uploads
        if not uploads:
            lock = json.loads((tmp_path / ".locks" / "demo" / "k.json").read_text())
            lock["owner"] = "someone else"
            (tmp_path / ".locks" / "demo" / "k.json").write_text(json.dumps(lock))
        uploads.append(remote)
        put(local, remote)

    monkeypatch.setattr(store, "_put_file", slow_put)
    with pytest.raises(LeaseLost, match="was lost"):
        store.compute_once("demo", "k", writes(b"A"), lease=LEASE)
    assert not store.exists("demo", "k") and [u.rsplit("/", 1)[-1] for u in uploads] == ["who"]


def test_the_store_and_config_validation_import_no_torch_or_sb3(tmp_path):
    """Checkpoint repair and result code belong with training: planning, validating a config
    and committing an artifact must not import torch or stable-baselines3."""
    code = textwrap.dedent(f"""
        import sys, yaml
        import posekit.pipeline.loading, posekit.pipeline.store
        cfg = posekit.pipeline.loading.load_profile("smoke")
        posekit.pipeline.config.StudyConfig.from_dict(yaml.safe_load(cfg.to_yaml()))
        store = posekit.pipeline.store.ArtifactStore({str(tmp_path)!r})
        def compute(out):
            out.file("x").write_bytes(b"1")
            return {{"cell": "c"}}
        store.compute_once("demo", "k", compute)
        heavy = sorted({{"torch", "stable_baselines3"}} & set(sys.modules))
        print(heavy)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout


def test_a_remote_stores_files_are_cached_per_store_under_the_users_cache_and_checked(
    tmp_path, monkeypatch
):
    """A stage's local copy of a remote store's file lives in the user's cache dir, one
    folder per store URL, mode 0700 (never the system temp dir); a copy planted there that
    does not match the manifest is downloaded again; a store file that does not match is
    refused."""
    import stat
    import uuid

    from posekit.pipeline.store import DamagedArtifact, VerifiedStore, user_cache

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    url = f"memory://posekit-test-{uuid.uuid4().hex}"
    store = ArtifactStore(url)
    commit(store, key="k1")
    view = VerifiedStore(store, strict=True)
    path = view.local_path("demo", "k1", "blob.bin")
    folder = user_cache(store.url)
    assert path == folder / "files" / "demo" / "k1" / "blob.bin"
    assert path.read_bytes() == b"abc"
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    assert user_cache("memory://another") != folder

    path.write_bytes(b"planted")  # what another user of the machine could have put there
    assert VerifiedStore(store, strict=True).local_path("demo", "k1", "blob.bin").read_bytes() == (
        b"abc"
    )
    with store.fs.open(store.path("demo", "k1", "blob.bin"), "wb") as f:
        f.write(b"abd")  # the store's own copy, edited
    with pytest.raises(DamagedArtifact, match="blob.bin does not match the sha256"):
        VerifiedStore(store, strict=True).local_path("demo", "k1", "blob.bin")


def test_a_remote_stores_checkpoints_and_local_copies_never_go_to_the_system_temp_dir(
    tmp_path, monkeypatch
):
    """A remote store's checkpoint folder is in the user's cache dir, one folder per store
    URL; the plain store's local path is the checked copy too, and refuses a file that does
    not match its manifest."""
    import uuid

    from posekit.pipeline.store import DamagedArtifact, user_cache

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    store = ArtifactStore(f"memory://posekit-test-{uuid.uuid4().hex}")
    commit(store, key="k1")
    checkpoints = store.checkpoint_dir("train", "k1")
    assert checkpoints == user_cache(store.url) / "checkpoints" / "train" / "k1"
    copy = store.local_path("demo", "k1", "blob.bin")
    assert copy.is_relative_to(user_cache(store.url))
    with store.fs.open(store.path("demo", "k1", "blob.bin"), "wb") as f:
        f.write(b"abd")
    with pytest.raises(DamagedArtifact):
        store.local_path("demo", "k1", "blob.bin")

    local = ArtifactStore(tmp_path / "local")
    commit(local, key="k2")
    (tmp_path / "local" / "demo" / "k2" / "blob.bin").write_bytes(b"abd")
    with pytest.raises(DamagedArtifact):
        local.local_path("demo", "k2", "blob.bin")
