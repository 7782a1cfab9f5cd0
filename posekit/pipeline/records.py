"""The small JSON records a store keeps beside its artifacts, under dot-folders its listings
never show: ``.locks/`` (leases, :mod:`posekit.pipeline.lock`), ``.failures/`` (why a node
failed, cleared when it commits), ``.progress/`` (how far a training node is, kept and
marked done when it commits) and ``.runs/`` (what the latest run of a study set out to
compute). :class:`StoreRecords` is the part of :class:`posekit.pipeline.store.ArtifactStore`
that reads and writes them."""

from __future__ import annotations

import json
import logging
import os
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import fsspec

from posekit.pipeline.lock import DEFAULT_LEASE, LeaseLock

__all__ = ["StoreRecords"]

log = logging.getLogger(__name__)


class StoreRecords:
    """Reads and writes a store's records under its ``root`` on its filesystem ``fs``."""

    fs: fsspec.AbstractFileSystem
    root: str
    _local: bool

    def exists(self, stage: str, key: str) -> bool:
        """Whether artifact ``stage/key`` is committed (the store's own answer)."""
        raise NotImplementedError

    # -- small JSON records ----------------------------------------------------
    def _write_record(self, path: str, record: dict[str, Any]) -> None:
        """Write a JSON record so that a reader sees the old or the new one, never a part:
        a temporary file renamed into place locally, one PUT (atomic) on an object store."""
        data = json.dumps(record, sort_keys=True, default=str).encode()
        folder = path.rsplit("/", 1)[0]
        if self._local:
            Path(folder).mkdir(parents=True, exist_ok=True)
            tmp = f"{path}.tmp-{uuid.uuid4().hex}"
            with open(tmp, "wb") as f:
                f.write(data)
            os.replace(tmp, path)
        else:
            self.fs.pipe_file(path, data)

    def _read_record(self, path: str) -> dict[str, Any] | None:
        """The JSON record at ``path``; ``None`` if there is none or it does not parse."""
        try:
            record = json.loads(self.fs.cat_file(path))
        except (FileNotFoundError, ValueError, UnicodeDecodeError):
            return None
        return record if isinstance(record, dict) else None

    def _records(self, folder: str) -> dict[str, dict[str, Any]]:
        """Every record in ``folder`` by its name without ``.json``."""
        try:
            paths = sorted(self.fs.ls(folder, detail=False))
        except FileNotFoundError:
            return {}
        found = {}
        for path in paths:
            name = path.rstrip("/").rsplit("/", 1)[-1]
            if not name.endswith(".json") or name.startswith("."):
                continue
            record = self._read_record(path)
            if record is not None:
                found[name.removesuffix(".json")] = record
        return found

    # -- progress --------------------------------------------------------------
    def _progress_path(self, stage: str, key: str) -> str:
        return f"{self.root}/.progress/{stage}/{key}.json"

    def write_progress(self, stage: str, key: str, record: dict[str, Any]) -> None:
        """Record how far the training node ``stage/key`` is (atomically replaced).

        The record is what :class:`posekit.pipeline.progress.ProgressRecorder` writes: ``steps``,
        ``budget``, ``steps_per_s``, ``updated`` (Unix time), ``host``, ``pid``, ``name``,
        and the latest local ``checkpoint``'s steps. When the artifact commits, the record is
        kept with ``done: true`` (its rate still measures the machine, for an ETA); removing
        the artifact removes it.
        """
        self._write_record(self._progress_path(stage, key), record)

    def progress(self, stage: str, key: str) -> dict[str, Any] | None:
        """The progress record of ``stage/key``, if a training run wrote one."""
        return self._read_record(self._progress_path(stage, key))

    def progress_records(self, stage: str) -> dict[str, dict[str, Any]]:
        """Every progress record of ``stage``, by key (done ones included)."""
        return self._records(f"{self.root}/.progress/{stage}")

    def _progress_done(self, stage: str, key: str) -> None:
        """Mark the progress record of a committed artifact done (if it has one). Called
        after the manifest is written: a failure here is logged, the artifact stays committed."""
        try:
            record = self.progress(stage, key)
            if record is None or record.get("done"):
                return
            budget = record.get("budget")
            record |= {"done": True, "updated": time.time()}
            if budget is not None:
                record["steps"] = budget
            self.write_progress(stage, key, record)
        except Exception as exc:  # noqa: BLE001 - a progress record never undoes a commit
            log.warning("cannot mark the progress of %s/%s done: %s", stage, key, exc)

    # -- leases and runs -------------------------------------------------------
    def lease_holder(self, stage: str, key: str) -> dict[str, Any] | None:
        """The lease record on ``stage/key`` (holder's host, pid, ``expires``), if there is
        one; live or expired (a killed holder leaves an expired one until it is broken)."""
        return self._read_record(f"{self.root}/.locks/{stage}/{key}.json")

    def has_lock(self, stage: str, key: str) -> bool:
        """Whether a lock file is on ``stage/key`` (with a lease record or not)."""
        return bool(self.fs.exists(f"{self.root}/.locks/{stage}/{key}.json"))

    def record_run(self, study_key: str, record: dict[str, Any]) -> None:
        """Record what a run of a study sets out to do (``to_run``: the keys it computes),
        under the key of the study's report, so ``posekit status`` can tell the nodes this
        run computed from those it found cached. A later run of the same study replaces it."""
        self._write_record(f"{self.root}/.runs/{study_key}.json", record)

    def run_record(self, study_key: str) -> dict[str, Any] | None:
        """The latest run's record of the study whose report has key ``study_key``."""
        return self._read_record(f"{self.root}/.runs/{study_key}.json")

    def run_records(self) -> dict[str, dict[str, Any]]:
        """Every run record in the store, by the key of its study's report."""
        return self._records(f"{self.root}/.runs")

    # -- failures --------------------------------------------------------------
    def _failure_path(self, stage: str, key: str) -> str:
        return f"{self.root}/.failures/{stage}/{key}.json"

    def record_failure(self, stage: str, key: str, name: str, error: str) -> None:
        """Note why a node failed (read by the report); cleared when the artifact commits."""
        path = self._failure_path(stage, key)
        self.fs.makedirs(f"{self.root}/.failures/{stage}", exist_ok=True)
        with self.fs.open(path, "w") as f:
            f.write(json.dumps({"stage": stage, "key": key, "name": name, "error": error}))

    def failure(self, stage: str, key: str) -> dict[str, str] | None:
        """The recorded failure of a node that has no artifact, if any."""
        path = self._failure_path(stage, key)
        try:
            with self.fs.open(path, "r") as f:
                return json.loads(f.read())
        except (FileNotFoundError, ValueError):
            return None

    def failures(self, stage: str) -> dict[str, dict[str, str]]:
        """Recorded failures of ``stage`` by key, for nodes that still have no artifact."""
        folder = f"{self.root}/.failures/{stage}"
        try:
            paths = sorted(self.fs.ls(folder, detail=False))
        except FileNotFoundError:
            return {}
        found: dict[str, dict[str, str]] = {}
        for path in paths:
            key = path.rstrip("/").rsplit("/", 1)[-1].removesuffix(".json")
            record = self.failure(stage, key)
            if record is not None and not self.exists(stage, key):
                found[key] = record
        return found

    def lease(
        self,
        stage: str,
        key: str,
        lease: float | None = None,
        on_wait: Callable[[dict[str, Any]], None] | None = None,
    ) -> LeaseLock:
        """The lock that makes one run at a time compute artifact ``stage/key``
        (:mod:`posekit.pipeline.lock`); ``lease`` seconds default to ``$POSEKIT_LEASE_SECONDS`` or
        60."""
        if lease is None:
            lease = float(os.environ.get("POSEKIT_LEASE_SECONDS", DEFAULT_LEASE))
        path = f"{self.root}/.locks/{stage}/{key}.json"
        return LeaseLock(self.fs, path, lease=lease, on_wait=on_wait)

    def clear_failure(self, stage: str, key: str) -> None:
        path = f"{self.root}/.failures/{stage}/{key}.json"
        if self.fs.exists(path):
            self.fs.rm(path)


def failure_reason(store: StoreRecords, stage: str, key: str) -> str | None:
    """The failure ``store`` recorded for a node, as one line (``{stage} failed: {error}``),
    if any: from its :meth:`~StoreRecords.failure`, so a view that overrides that (a
    verified store, which reports damage as a failure) is heard."""
    record = store.failure(stage, key)
    return None if record is None else f"{record['stage']} failed: {record['error']}"
