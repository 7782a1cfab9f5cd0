"""The artifact store: one object owns every read and write under a root URL.

Layout: ``{root}/{stage}/{key}/`` holds an artifact's files and its ``manifest.json``. The
manifest is written last and is the commit marker: an artifact without one does not exist.
Every file is written under a temporary name and renamed into place, so a crash never leaves
a file that reads as complete; the manifest records each file's sha256, and :meth:`verify`
checks them.

The root is any fsspec URL: a local folder (the default, ``./artifacts``), ``s3://bucket/path``
(endpoint and credentials from the standard environment variables), ``memory://`` in tests.
Local and remote stores differ only in that URL.

Example:
    >>> import tempfile, pandas as pd
    >>> store = ArtifactStore(tempfile.mkdtemp())
    >>> with store.writer("demo", "abc123") as w:
    ...     w.write_table("numbers", pd.DataFrame({"x": [1, 2]}))
    ...     w.commit(params={"n": 2})
    >>> store.exists("demo", "abc123")
    True
    >>> store.read_table("demo", "abc123", "numbers")["x"].tolist()
    [1, 2]
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import os
import re
import shutil
import socket
import tempfile
import time
import uuid
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import fsspec
import pandas as pd

from posekit.errors import PosekitError
from posekit.lock import DEFAULT_LEASE, LeaseLock

__all__ = ["ArtifactStore", "ArtifactWriter", "Manifest", "DamagedArtifact", "library_versions"]

MANIFEST = "manifest.json"
log = logging.getLogger(__name__)


def library_versions() -> dict[str, str]:
    """Versions of the libraries that change results."""
    import gymnasium
    import mujoco
    import numpy
    import stable_baselines3
    import torch

    return {
        "mujoco": mujoco.__version__,
        "gymnasium": gymnasium.__version__,
        "stable-baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "numpy": numpy.__version__,
    }


class DamagedArtifact(PosekitError):
    """An artifact whose files do not match the sha256 recorded in its manifest."""


@dataclass(frozen=True)
class Manifest:
    """How an artifact was made. Parsed from JSON, never evaluated."""

    stage: str
    key: str
    data: dict[str, Any]

    @property
    def files(self) -> dict[str, dict[str, Any]]:
        return self.data.get("files", {})

    @property
    def params(self) -> dict[str, Any]:
        return self.data.get("params", {})

    @property
    def inputs(self) -> dict[str, str]:
        return self.data.get("inputs", {})

    @property
    def summary(self) -> dict[str, Any]:
        return self.data.get("summary", {})


class ArtifactStore:
    """Reads and writes artifacts under ``url``.

    :param url: a local path or any fsspec URL; ``storage_options`` go to the filesystem
    """

    def __init__(self, url: str | os.PathLike[str] = "./artifacts", **storage_options: Any):
        self.url = str(url)
        self.fs, self.root = fsspec.core.url_to_fs(self.url, **storage_options)
        self.root = self.root.rstrip("/")
        self._local = "file" in _protocols(self.fs)
        if self._local:
            self.root = str(Path(self.root).resolve())

    def __repr__(self) -> str:
        return f"ArtifactStore({self.url!r})"

    # -- paths -----------------------------------------------------------------
    def path(self, stage: str, key: str, name: str = "") -> str:
        parts = [self.root, stage, key] + ([name] if name else [])
        return "/".join(parts)

    def local_path(self, stage: str, key: str, name: str) -> Path:
        """A local path to an artifact file (downloaded to a cache for remote stores)."""
        if self._local:
            return Path(self.path(stage, key, name))
        cache = Path(tempfile.gettempdir()) / "posekit-cache" / stage / key
        target = cache / name
        if not target.exists():
            cache.mkdir(parents=True, exist_ok=True)
            tmp = cache / f".{name}.{uuid.uuid4().hex}"
            self.fs.get(self.path(stage, key, name), str(tmp))
            os.replace(tmp, target)
        return target

    def checkpoint_dir(self, stage: str, key: str) -> Path:
        """A local folder for a stage's training checkpoints (kept until the artifact commits).

        Under the root for a local store; in the local temp folder for a remote one, so a
        remote-store cell resumes only on the machine that started it.
        """
        if self._local:
            return Path(self.root) / ".checkpoints" / stage / key
        return Path(tempfile.gettempdir()) / "posekit-checkpoints" / stage / key

    # -- reading ---------------------------------------------------------------
    def exists(self, stage: str, key: str) -> bool:
        """Whether the artifact is committed (its manifest exists)."""
        return self.fs.exists(self.path(stage, key, MANIFEST))

    def manifest(self, stage: str, key: str) -> Manifest | None:
        path = self.path(stage, key, MANIFEST)
        try:
            with self.fs.open(path, "rb") as f:
                data = json.loads(f.read())
        except FileNotFoundError:
            return None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            message = f"manifest of {stage}/{key} at {path} is not JSON: {exc}"
            raise DamagedArtifact(message) from exc
        return Manifest(stage, key, data)

    def read_bytes(self, stage: str, key: str, name: str) -> bytes:
        with self.fs.open(self.path(stage, key, name), "rb") as f:
            return f.read()

    def read_table(self, stage: str, key: str, name: str) -> pd.DataFrame:
        return pd.read_parquet(io.BytesIO(self.read_bytes(stage, key, f"{name}.parquet")))

    def verify(self, stage: str, key: str) -> list[str]:
        """Names of files that are missing or whose sha256 differs from the manifest."""
        manifest = self.manifest(stage, key)
        if manifest is None:
            return [MANIFEST]
        damaged = []
        for name, record in manifest.files.items():
            try:
                digest = hashlib.sha256(self.read_bytes(stage, key, name)).hexdigest()
            except FileNotFoundError:
                damaged.append(name)
                continue
            if digest != record.get("sha256"):
                damaged.append(name)
        return damaged

    def stages(self) -> list[str]:
        if not self.fs.exists(self.root):
            return []
        names = [p.rstrip("/").rsplit("/", 1)[-1] for p in self.fs.ls(self.root, detail=False)]
        return sorted(
            n for n in names if not n.startswith(".") and self.fs.isdir(f"{self.root}/{n}")
        )

    def keys(self, stage: str) -> list[str]:
        """Committed keys of ``stage``."""
        base = f"{self.root}/{stage}"
        if not self.fs.exists(base):
            return []
        names = [p.rstrip("/").rsplit("/", 1)[-1] for p in self.fs.ls(base, detail=False)]
        return sorted(k for k in names if not k.startswith(".") and self.exists(stage, k))

    def remove(self, stage: str, key: str) -> None:
        """Delete an artifact: its manifest first, so it stops existing before its files go."""
        manifest = self.path(stage, key, MANIFEST)
        if self.fs.exists(manifest):
            self.fs.rm(manifest)
        if self.fs.exists(self.path(stage, key)):
            self.fs.rm(self.path(stage, key), recursive=True)

    # -- failures --------------------------------------------------------------
    def record_failure(self, stage: str, key: str, name: str, error: str) -> None:
        """Note why a node failed (read by the report); cleared when the artifact commits."""
        path = f"{self.root}/.failures/{stage}/{key}.json"
        self.fs.makedirs(f"{self.root}/.failures/{stage}", exist_ok=True)
        with self.fs.open(path, "w") as f:
            f.write(json.dumps({"stage": stage, "key": key, "name": name, "error": error}))

    def failure(self, stage: str, key: str) -> dict[str, str] | None:
        """The recorded failure of a node that has no artifact, if any."""
        path = f"{self.root}/.failures/{stage}/{key}.json"
        try:
            with self.fs.open(path, "r") as f:
                return json.loads(f.read())
        except (FileNotFoundError, ValueError):
            return None

    def lease(self, stage: str, key: str, lease: float | None = None, on_wait=None) -> LeaseLock:
        """The lock that makes one run at a time compute artifact ``stage/key``
        (:mod:`posekit.lock`); ``lease`` seconds default to ``$POSEKIT_LEASE_SECONDS`` or 60."""
        seconds = lease if lease is not None else float(
            os.environ.get("POSEKIT_LEASE_SECONDS", DEFAULT_LEASE))  # fmt: skip
        path = f"{self.root}/.locks/{stage}/{key}.json"
        return LeaseLock(self.fs, path, lease=seconds, on_wait=on_wait)

    def clear_failure(self, stage: str, key: str) -> None:
        path = f"{self.root}/.failures/{stage}/{key}.json"
        if self.fs.exists(path):
            self.fs.rm(path)

    # -- writing ---------------------------------------------------------------
    def check_writable(self) -> None:
        """Raise a clear error now if the store cannot be written."""
        probe = f"{self.root}/.write-probe-{uuid.uuid4().hex}"
        try:
            self.fs.makedirs(self.root, exist_ok=True)
            with self.fs.open(probe, "wb") as f:
                f.write(b"ok")
            self.fs.rm(probe)
        except Exception as exc:  # noqa: BLE001 - any failure means "not writable"
            raise PosekitError(f"store {self.url!r} cannot be written: {exc}") from exc

    @contextmanager
    def writer(self, stage: str, key: str) -> Iterator[ArtifactWriter]:
        """Stage files in a local temporary folder; :meth:`ArtifactWriter.commit` publishes."""
        with tempfile.TemporaryDirectory(prefix=f"posekit-{stage}-") as tmp:
            writer = ArtifactWriter(self, stage, key, Path(tmp))
            yield writer
            if not writer.committed:
                raise PosekitError(f"artifact {stage}/{key} was written but never committed")

    def _put_file(self, local: Path, remote: str) -> None:
        tmp = f"{remote}.tmp-{uuid.uuid4().hex}"
        if self._local:
            Path(remote).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(local, tmp)
            os.replace(tmp, remote)
        else:
            self.fs.put_file(str(local), tmp)
            self.fs.mv(tmp, remote)


class ArtifactWriter:
    """Collects one artifact's files, then commits them with a manifest written last."""

    def __init__(self, store: ArtifactStore, stage: str, key: str, folder: Path) -> None:
        self.store, self.stage, self.key, self.folder = store, stage, key, folder
        self.committed = False
        self._t0 = time.perf_counter()

    def file(self, name: str) -> Path:
        """A local path to write the artifact file ``name`` to."""
        return self.folder / name

    def write_table(self, name: str, table: pd.DataFrame) -> None:
        table.to_parquet(self.file(f"{name}.parquet"), index=False)

    def commit(self, **fields: Any) -> Manifest:
        """Upload every file (temporary name, then rename), then write the manifest."""
        files = {}
        for local in sorted(self.folder.iterdir()):
            data = local.read_bytes()
            files[local.name] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
        # a stale manifest from a failed earlier write must not vouch for new files
        old = self.store.path(self.stage, self.key, MANIFEST)
        if self.store.fs.exists(old):
            self.store.fs.rm(old)
        for local in sorted(self.folder.iterdir()):
            self.store._put_file(local, self.store.path(self.stage, self.key, local.name))
        data = {
            "stage": self.stage,
            "key": self.key,
            "id": uuid.uuid4().hex,
            **fields,
            "versions": library_versions(),
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
            "duration_s": round(time.perf_counter() - self._t0, 3),
            "host": socket.gethostname(),
            "files": files,
        }
        manifest_local = self.folder.parent / f"{self.folder.name}-{MANIFEST}"
        manifest_local.write_text(json.dumps(data, indent=2, sort_keys=True, default=str))
        self.store._put_file(manifest_local, self.store.path(self.stage, self.key, MANIFEST))
        manifest_local.unlink()
        self.store.clear_failure(self.stage, self.key)
        self.committed = True
        return Manifest(self.stage, self.key, data)


_CHECKPOINT = re.compile(r"^ppo_(\d+)_steps\.zip$")


def drop_partial_checkpoints(folder: Path) -> list[Path]:
    """Remove checkpoints that a killed run left half-written; returns what it removed.

    SB3's ``CheckpointCallback`` writes ``ppo_{steps}_steps.zip`` (and, under VecNormalize,
    ``ppo_vecnormalize_{steps}_steps.pkl`` after it) in place, so a process killed while
    saving leaves a file that is not a complete SB3 zip, or a zip without its statistics.
    Resuming must never read those: a zip is kept only if it opens, holds SB3's ``data`` and
    ``policy.pth`` entries and passes its CRC checks, and, where the folder holds VecNormalize
    statistics at all, if its own statistics file is there and not empty.
    """
    if not folder.is_dir():
        return []
    removed = []
    normalized = any(folder.glob("ppo_vecnormalize_*_steps.pkl"))
    for path in sorted(folder.iterdir()):
        match = _CHECKPOINT.match(path.name)
        if match is None:
            continue
        stats = folder / f"ppo_vecnormalize_{match.group(1)}_steps.pkl"
        try:
            with zipfile.ZipFile(path) as z:
                complete = {"data", "policy.pth"} <= set(z.namelist()) and z.testzip() is None
        except (zipfile.BadZipFile, OSError, EOFError):
            complete = False
        if complete and normalized:
            complete = stats.is_file() and stats.stat().st_size > 0
        if not complete:
            log.warning("removing a partial checkpoint left by a killed run: %s", path)
            path.unlink()
            stats.unlink(missing_ok=True)
            removed.append(path)
    return removed


def _protocols(fs: fsspec.AbstractFileSystem) -> set[str]:
    proto = fs.protocol
    return {proto} if isinstance(proto, str) else set(proto)
