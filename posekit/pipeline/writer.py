"""Writing one artifact: its files staged locally, then committed with a manifest last."""

from __future__ import annotations

import hashlib
import json
import socket
import time
import uuid
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

import fsspec
import pandas as pd

from posekit.pipeline.manifest import MANIFEST, Manifest

__all__ = ["ArtifactWriter"]


class _Destination(Protocol):
    """What a writer needs of its store (:class:`posekit.pipeline.store.ArtifactStore`)."""

    fs: fsspec.AbstractFileSystem

    def path(self, stage: str, key: str, name: str = "") -> str: ...

    def _put_file(self, local: Path, remote: str) -> None: ...

    def clear_failure(self, stage: str, key: str) -> None: ...

    def _progress_done(self, stage: str, key: str) -> None: ...


class ArtifactWriter:
    """Collects one artifact's files, then commits them with a manifest written last."""

    def __init__(
        self,
        store: _Destination,
        stage: str,
        key: str,
        folder: Path,
        guard: Callable[[], None] | None = None,
    ) -> None:
        self.store, self.stage, self.key, self.folder = store, stage, key, folder
        self.committed = False
        self._guard = guard if guard is not None else _no_guard
        self._t0 = time.perf_counter()

    def file(self, name: str) -> Path:
        """A local path to write the artifact file ``name`` to."""
        return self.folder / name

    def write_table(self, name: str, table: pd.DataFrame) -> None:
        table.to_parquet(self.file(f"{name}.parquet"), index=False)

    def commit(self, **fields: Any) -> Manifest:
        """Upload every file (temporary name, then rename), then write the manifest.

        The writer's guard runs before anything is written and again before the manifest.
        """
        files = {}
        for local in sorted(self.folder.iterdir()):
            content = local.read_bytes()
            files[local.name] = {
                "sha256": hashlib.sha256(content).hexdigest(),
                "bytes": len(content),
            }
        self._guard()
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
            "created": datetime.now(UTC).isoformat(timespec="seconds"),
            "duration_s": round(time.perf_counter() - self._t0, 3),
            "host": socket.gethostname(),
            "files": files,
        }
        self._guard()  # uploads can be slow: the manifest is what makes the files the artifact
        manifest_local = self.folder.parent / f"{self.folder.name}-{MANIFEST}"
        manifest_local.write_text(json.dumps(data, indent=2, sort_keys=True, default=str))
        self.store._put_file(manifest_local, self.store.path(self.stage, self.key, MANIFEST))
        manifest_local.unlink()
        self.store.clear_failure(self.stage, self.key)
        self.store._progress_done(self.stage, self.key)
        self.committed = True
        return Manifest(self.stage, self.key, data)


def _no_guard() -> None:
    """A writer's guard when nothing can stop its commit."""
