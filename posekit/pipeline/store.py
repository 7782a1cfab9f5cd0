"""The artifact store: one object owns every read and write under a root URL.

Layout: ``{root}/{stage}/{key}/`` holds an artifact's files and its ``manifest.json``. The
manifest is written last and is the commit marker: an artifact without one does not exist.
Every file is written under a temporary name and renamed into place, so a crash never leaves
a file that reads as complete; the manifest records each file's sha256, and :meth:`verify`
checks them.

The root is any fsspec URL: a local folder (the default, ``./artifacts``), ``s3://bucket/path``
(endpoint and credentials from the standard environment variables), ``memory://`` in tests.
Local and remote stores differ only in that URL.

:meth:`ArtifactStore.compute_once` is the one way the study computes an artifact: it holds
the key's lease (:mod:`posekit.pipeline.lock`) from the last check that the artifact is missing
until its manifest is written, so concurrent runs compute each artifact once, and a run that lost
its lease meanwhile writes nothing.

Beside the artifacts, the store keeps small JSON records under dot-folders, which
:meth:`ArtifactStore.keys` never lists (:mod:`posekit.pipeline.records`): ``.locks/``
(leases, :mod:`posekit.pipeline.lock`), ``.failures/`` (why a node failed, cleared when it
commits), ``.progress/`` (how far a training node is: :meth:`ArtifactStore.write_progress`,
kept and marked done when it commits) and ``.runs/`` (what the latest run of a study set
out to compute). ``posekit status`` (:mod:`posekit.pipeline.status`) reads them, with no
Prefect server, from any machine that reaches the store.

Example:
    >>> import tempfile, pandas as pd
    >>> store = ArtifactStore(tempfile.mkdtemp())
    >>> with store.writer("demo", "abc123") as w:
    ...     w.write_table("numbers", pd.DataFrame({"x": [1, 2]}))
    ...     _ = w.commit(params={"n": 2})
    >>> store.exists("demo", "abc123")
    True
    >>> store.read_table("demo", "abc123", "numbers")["x"].tolist()
    [1, 2]
    >>> def compute(w):
    ...     w.file("blob.bin").write_bytes(b"1")
    ...     return {"cell": "demo"}
    >>> manifest, computed = store.compute_once("demo", "def456", compute)
    >>> computed, store.compute_once("demo", "def456", compute)[1]
    (True, False)
"""

from __future__ import annotations

import enum
import hashlib
import io
import json
import logging
import os
import shutil
import stat
import tempfile
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import fsspec
import pandas as pd

from posekit.errors import PosekitError
from posekit.pipeline.lock import LeaseLost
from posekit.pipeline.manifest import MANIFEST, Manifest
from posekit.pipeline.orphans import owner_tag, remove_orphans
from posekit.pipeline.records import StoreRecords
from posekit.pipeline.writer import ArtifactWriter

__all__ = [
    "ArtifactStore",
    "ArtifactWriter",
    "VerifiedStore",
    "Manifest",
    "MANIFEST",
    "StoreRecords",
    "DamagedArtifact",
    "LeaseLost",
    "CURRENT",
    "PlannedId",
    "absolute_url",
    "shown_name",
]

log = logging.getLogger(__name__)

#: the largest manifest a store reads (a report's, which lists every input, takes tens of kB)
MAX_MANIFEST_BYTES = 16 * 2**20
#: the largest artifact file the verified view reads (the paper study's largest is under 20 MB)
MAX_FILE_BYTES = 4 * 2**30


def absolute_url(url: str | os.PathLike[str]) -> str:
    """A store address that means the same from any working folder: a local path made
    absolute (``./artifacts`` -> ``/home/me/study/artifacts``), any other URL as given."""
    text = str(url)
    if "://" in text and not text.startswith("file://"):
        return text
    return str(Path(text.removeprefix("file://")).expanduser().resolve())


class _Current(enum.Enum):
    CURRENT = "current"


#: ``planned_id`` of :meth:`ArtifactStore.compute_once` for a caller that did not plan: the
#: manifest the store holds when the call starts is the one to replace
CURRENT = _Current.CURRENT

#: a manifest id, ``None`` for no manifest, or :data:`CURRENT`
PlannedId = str | None | _Current

#: what a compute function returns: the fields its manifest records (cell, params, summary...)
ManifestFields = dict[str, Any]


class DamagedArtifact(PosekitError):
    """An artifact whose files do not match the sha256 recorded in its manifest."""


class ArtifactStore(StoreRecords):
    """Reads and writes artifacts under ``url``; its records (:class:`StoreRecords`) beside them.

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
        """A local path to an artifact file that matches its manifest's sha256 (for a remote
        store, a checked copy in the user's cache dir: :meth:`VerifiedStore.local_path`)."""
        return VerifiedStore(self).local_path(stage, key, name)

    def checkpoint_dir(self, stage: str, key: str) -> Path:
        """A local folder for a stage's training checkpoints (kept until the artifact commits).

        Under the root for a local store; for a remote one in the user's cache dir, one folder
        per store URL (:func:`user_cache`), so a remote-store cell resumes only on the machine
        and for the user that started it.
        """
        if self._local:
            return Path(self.root) / ".checkpoints" / stage / key
        return user_cache(self.url) / "checkpoints" / stage / key

    # -- reading ---------------------------------------------------------------
    def exists(self, stage: str, key: str) -> bool:
        """Whether the artifact is committed (its manifest exists)."""
        path = self.path(stage, key, MANIFEST)
        return os.path.exists(path) if self._local else self.fs.exists(path)

    def manifest(self, stage: str, key: str) -> Manifest | None:
        path = self.path(stage, key, MANIFEST)
        try:
            data = json.loads(self._read(path, MAX_MANIFEST_BYTES))
        except FileNotFoundError:
            return None
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            message = f"manifest of {stage}/{key} at {path} is not JSON: {exc}"
            raise DamagedArtifact(message) from exc
        except RecursionError:
            message = f"manifest of {stage}/{key} at {path} nests deeper than JSON can be read"
            raise DamagedArtifact(message) from None
        return Manifest(stage, key, data)

    def read_bytes(self, stage: str, key: str, name: str, limit: int | None = None) -> bytes:
        """File ``name`` of ``stage/key``; with ``limit``, refused (:class:`DamagedArtifact`)
        if it holds more bytes."""
        return self._read(self.path(stage, key, name), limit)

    def _read(self, path: str, limit: int | None = None) -> bytes:
        """The bytes of the regular file at ``path``.

        :raise DamagedArtifact: it is not a regular file (a FIFO, a device, a folder), or
            holds more than ``limit`` bytes
        """
        with self._open_regular(path) as f:
            if limit is None:
                return f.read()
            chunks, size = [], 0
            while size <= limit:  # in chunks: nothing is allocated far past the limit
                chunk = f.read(min(2**20, limit + 1 - size))
                if not chunk:
                    break
                chunks.append(chunk)
                size += len(chunk)
        if size > limit:
            raise DamagedArtifact(f"{path} holds more than {limit:,} bytes")
        return b"".join(chunks)

    @contextmanager
    def _open_regular(self, path: str) -> Iterator[Any]:
        """``path`` opened for reading; for a local store only if it is a regular file
        (opened without blocking, so a FIFO is refused rather than waited on)."""
        if not self._local:
            with self.fs.open(path, "rb") as f:
                yield f
            return
        # fsspec's local paths cost more to resolve than to read a manifest
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        with os.fdopen(fd, "rb") as f:
            if not stat.S_ISREG(os.fstat(fd).st_mode):
                raise DamagedArtifact(f"{path} is not a regular file")
            yield f

    def file_matches(self, stage: str, key: str, name: str, record: dict[str, Any]) -> bool:
        """Whether file ``name`` of ``stage/key`` is a regular file of the size and sha256
        that its manifest ``record`` gives, read in chunks and only up to
        :data:`MAX_FILE_BYTES`."""
        path = self.path(stage, key, name)
        try:
            with self._open_regular(path) as f:
                size = os.fstat(f.fileno()).st_size if self._local else self.fs.size(path)
                recorded = record.get("bytes", size)
                if size != recorded or size > MAX_FILE_BYTES:
                    return False
                return hashlib.file_digest(f, "sha256").hexdigest() == record.get("sha256")
        except (OSError, ValueError, DamagedArtifact):
            return False

    def read_table(self, stage: str, key: str, name: str) -> pd.DataFrame:
        return pd.read_parquet(io.BytesIO(self.read_bytes(stage, key, f"{name}.parquet")))

    def forget_listings(self, stage: str, key: str) -> None:
        """Drop what this process has cached of ``stage/key``'s listing (a remote store's
        filesystem caches listings; another process may have written since)."""
        if not self._local:
            self.fs.invalidate_cache(self.path(stage, key))

    def file_inside(self, stage: str, key: str, name: str) -> bool:
        """Whether file ``name`` of ``stage/key`` is a plain, printable name whose file (for a
        local store, with every symlink resolved) is inside the artifact's folder."""
        plain = name.isprintable() and not any(c in name for c in "/\\")
        if not name or not plain or name in (".", ".."):
            return False
        if not self._local:
            return True
        root = Path(self.root).resolve()
        try:
            folder = Path(self.path(stage, key)).resolve()
            target = Path(self.path(stage, key, name)).resolve()
        except (OSError, ValueError):
            return False
        return folder == root / stage / key and target.parent == folder

    def manifest_problem(self, stage: str, key: str) -> str | None:
        """What is wrong with a present artifact's manifest (not JSON, not an object, its
        ``files`` not a mapping of records), or ``None`` if it reads as one."""
        try:
            manifest = self.manifest(stage, key)
        except DamagedArtifact as exc:
            return str(exc)
        except OSError as exc:
            return f"manifest of {stage}/{key} cannot be read: {exc}"
        if manifest is None:
            return None
        data = manifest.data
        if not isinstance(data, dict):
            return f"manifest of {stage}/{key} is {type(data).__name__}, not an object"
        files = data.get("files", {})
        if not isinstance(files, dict) or not all(isinstance(r, dict) for r in files.values()):
            return f"manifest of {stage}/{key} has no mapping of file records"
        return None

    def verify(self, stage: str, key: str) -> list[str]:
        """Names of files that are missing, lead out of the artifact's folder (a symlink, a
        name with a path) or whose sha256 differs from the manifest (``manifest.json`` itself
        when it is unreadable or malformed)."""
        if self.manifest_problem(stage, key) is not None or self.manifest(stage, key) is None:
            return [MANIFEST]
        return VerifiedStore(self).damaged_files(stage, key)  # never reads out of the store

    def stages(self) -> list[str]:
        if not self.fs.exists(self.root):
            return []
        names = [p.rstrip("/").rsplit("/", 1)[-1] for p in self.fs.ls(self.root, detail=False)]
        return sorted(
            n for n in names if not n.startswith(".") and self.fs.isdir(f"{self.root}/{n}")
        )

    def url_of(self, stage: str, key: str, name: str = "") -> str:
        """The full address of an artifact's folder (or of one of its files): a local path,
        or a URL with its protocol (``s3://bucket/study/expert/KEY``) for a remote store."""
        path = self.path(stage, key, name)
        return path if self._local else self.fs.unstrip_protocol(path)

    def keys(self, stage: str) -> list[str]:
        """Committed keys of ``stage``."""
        base = f"{self.root}/{stage}"
        if self._local:
            names = os.listdir(base) if os.path.isdir(base) else []
        elif not self.fs.exists(base):
            return []
        else:
            names = [p.rstrip("/").rsplit("/", 1)[-1] for p in self.fs.ls(base, detail=False)]
        return sorted(k for k in names if not k.startswith(".") and self.exists(stage, k))

    def remove(self, stage: str, key: str) -> None:
        """Delete an artifact: its manifest first, so it stops existing before its files go;
        then its failure and progress records.

        In a local store nothing outside the store is touched: a folder or file that is a
        symlink is unlinked, never followed, and one that resolves outside the store is
        refused (:class:`PosekitError`).
        """
        if self._local:
            self._remove_local(stage, key)
            return
        manifest = self.path(stage, key, MANIFEST)
        if self.fs.exists(manifest):
            self.fs.rm(manifest)
        if self.fs.exists(self.path(stage, key)):
            self.fs.rm(self.path(stage, key), recursive=True)
        for record in (self._progress_path(stage, key), self._failure_path(stage, key)):
            if self.fs.exists(record):
                self.fs.rm(record)

    def _remove_local(self, stage: str, key: str) -> None:
        root = Path(self.root)
        folder = Path(self.path(stage, key))
        records = [Path(self._progress_path(stage, key)), Path(self._failure_path(stage, key))]
        for path in [folder, *records]:
            parent = path.parent.resolve()
            if parent != root and root not in parent.parents:
                raise PosekitError(f"{path} is outside the store {root}: not removed")
        if folder.is_symlink():  # the link goes, its target stays
            folder.unlink()
        elif folder.is_dir():
            manifest = folder / MANIFEST
            if manifest.is_symlink() or manifest.exists():
                manifest.unlink()
            shutil.rmtree(folder)  # unlinks symlinks inside it, never follows them
        for record in records:
            if record.is_symlink() or record.exists():
                record.unlink()

    # -- computing once --------------------------------------------------------
    def compute_once(
        self,
        stage: str,
        key: str,
        compute: Callable[[ArtifactWriter], ManifestFields],
        *,
        name: str | None = None,
        planned_id: PlannedId = CURRENT,
        force: bool = False,
        on_wait: Callable[[dict[str, Any]], None] | None = None,
        lease: float | None = None,
    ) -> tuple[Manifest, bool]:
        """Artifact ``stage/key``, computed by at most one run at a time; and whether this
        call computed it (``False``: it was there, or another run committed it meanwhile).

        1. Without ``force``, a committed manifest is the answer, read without a lease.
        2. Otherwise take the key's lease, waiting while another run holds it (``on_wait``
           hears of each new holder), and read the manifest again past the listings cached
           before the wait: one that is there now without ``force``, or whose id is not
           ``planned_id`` with it, was committed by another run, and is the answer.
        3. ``compute(writer)`` writes the files into the writer and returns the manifest's
           fields; the commit then writes them, but only while the lease is still this
           run's (checked before the first byte and again before the manifest): a run whose
           lease was lost raises :class:`LeaseLost` and leaves the artifact of the run that
           took the lease over as it is.
        4. A compute that raises is recorded as the node's failure (:meth:`record_failure`,
           read by the report) and raised again.

        :param name: the node's name in log lines and its failure record (``stage key``)
        :param planned_id: the manifest id the caller saw when it decided to compute
            (``None``: there was none); :data:`CURRENT`, the default, reads it now
        :param force: compute even though a manifest is there (a damaged or rerun artifact)
        :param lease: seconds of the lease (:meth:`lease`)
        :raises LeaseLost: if the lease was lost before the commit; nothing was written
            unless it was lost during the commit's own uploads, in which case the other
            run's files may be replaced and :meth:`verify` reports its artifact as damaged
        """
        label = name or f"{stage} {key}"
        current = self._readable_manifest(stage, key)
        if current is not None and not force:
            return current, False
        if planned_id is CURRENT:
            planned_id = None if current is None else current.data.get("id")
        with self.lease(stage, key, lease=lease, on_wait=on_wait) as lock:
            self.fs.invalidate_cache()  # listings cached before the wait may be stale
            found = self._readable_manifest(stage, key)
            if found is not None and (not force or found.data.get("id") != planned_id):
                log.info("reusing %s: computed by another run meanwhile", label)
                return found, False
            log.info("computing %s (%s)", label, key)
            self._drop_staged(stage, key)
            try:
                with self.writer(stage, key, guard=lock.ensure_held) as out:
                    manifest = out.commit(**compute(out))
            except LeaseLost:  # the run that took the lease over owns the node's record
                log.error("%s: lease lost before the commit; nothing committed", label)
                raise
            except Exception as exc:
                self.record_failure(stage, key, label, f"{type(exc).__name__}: {exc}")
                raise
        return manifest, True

    def _readable_manifest(self, stage: str, key: str) -> Manifest | None:
        """The manifest, or ``None`` if there is none or it is damaged, unreadable or
        malformed (to be recomputed)."""
        if self.manifest_problem(stage, key) is not None:
            return None
        return self.manifest(stage, key)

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
    def writer(
        self, stage: str, key: str, guard: Callable[[], None] | None = None
    ) -> Iterator[ArtifactWriter]:
        """Stage files in a folder of the store's own (:meth:`staging_dir`), removed when the
        writer closes; :meth:`ArtifactWriter.commit` publishes.

        A process killed while it writes leaves its folder there, not in the system temp dir;
        the next run that computes the node removes it (:meth:`compute_once`).

        :param guard: called before the commit writes anything and again before it writes the
            manifest; raising there stops the commit (:meth:`compute_once` checks its lease)
        """
        base = self.staging_dir()
        base.mkdir(parents=True, exist_ok=True, mode=0o700)
        tmp = Path(tempfile.mkdtemp(prefix=f"{stage}-{key}-{owner_tag()}-", dir=base))
        try:
            writer = ArtifactWriter(self, stage, key, tmp, guard)
            yield writer
            if not writer.committed:
                raise PosekitError(f"artifact {stage}/{key} was written but never committed")
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def staging_dir(self) -> Path:
        """Where writers stage files: ``{store}/.staging`` for a local store; for a remote one
        a folder of the user's cache dir (``$XDG_CACHE_HOME`` or ``~/.cache``) named after
        the store's URL."""
        if self._local:
            return Path(self.root) / ".staging"
        return user_cache(self.url) / "staging"

    def _drop_staged(self, stage: str, key: str) -> None:
        """Remove what writers of ``stage/key`` on this host whose process is gone left
        (called under the key's lease; a live writer that lost the lease keeps its files)."""
        remove_orphans(self.staging_dir(), f"{stage}-{key}-")

    def _put_file(self, local: Path, remote: str) -> None:
        tmp = f"{remote}.tmp-{uuid.uuid4().hex}"
        if self._local:
            Path(remote).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(local, tmp)
            os.replace(tmp, remote)
        else:
            self.fs.put_file(str(local), tmp)
            self.fs.mv(tmp, remote)


class VerifiedStore(ArtifactStore):
    """A view of a store through which an artifact is used only if it can be trusted: its
    manifest reads as one, every file it lists is a plain name inside the artifact's folder
    (for a local store, resolved: no symlink or ``..`` leads out of the store), and every
    file matches the sha256 the manifest records, checked once when the artifact is first
    asked for and again for each file read. The stages read their inputs through it
    (:func:`posekit.pipeline.execute.execute`), and so does the report.

    A damaged artifact does not exist through the view: :meth:`exists` and :meth:`manifest`
    say it is absent (with ``strict``, the stages' view, they raise
    :class:`DamagedArtifact` saying why instead), its failure record says which files did not
    match (so whatever needs it says why), reading one of its files raises
    :class:`DamagedArtifact`, and :meth:`damaged` lists them. Everything else is the store's
    own.
    """

    def __init__(self, store: ArtifactStore, strict: bool = False) -> None:
        self._store, self._strict = store, strict  # a view of store: no super().__init__
        self._checked: dict[tuple[str, str], list[str]] = {}

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name in ("_store", "_checked", "_strict"):
            raise AttributeError(name)
        return getattr(self._store, name)

    def _refuse(self, stage: str, key: str) -> bool:
        """Whether ``stage/key`` is damaged; raises if the view is strict."""
        bad = self._bad(stage, key)
        if bad and self._strict:
            raise DamagedArtifact(f"{stage} {key}: {damage_text(key, bad)}")
        return bool(bad)

    def _bad(self, stage: str, key: str) -> list[str]:
        """The files of ``stage/key`` that are missing, outside it or do not match (none if
        it is not committed: it is simply absent then)."""
        if (stage, key) not in self._checked:
            self._store.forget_listings(stage, key)  # what this process listed may be stale
            problem = self._store.manifest_problem(stage, key)
            if problem is not None:  # not JSON, not an object, no file records
                self._checked[stage, key] = [f"{MANIFEST} ({problem})"]
                return self._checked[stage, key]
            manifest = self._store.manifest(stage, key)
            bad = []
            for name, record in ({} if manifest is None else manifest.files).items():
                inside = self._store.file_inside(stage, key, name)
                if not (inside and self._store.file_matches(stage, key, name, record)):
                    bad.append(name)
            self._checked[stage, key] = bad
        return self._checked[stage, key]

    def damaged_files(self, stage: str, key: str) -> list[str]:
        """The files of ``stage/key`` that are missing, lead out of the artifact's folder or
        do not match their sha256 (``manifest.json (...)`` if the manifest itself is
        broken); none for an artifact that is whole, or absent."""
        return list(self._bad(stage, key))

    def exists(self, stage: str, key: str) -> bool:
        return self._store.exists(stage, key) and not self._refuse(stage, key)

    def manifest(self, stage: str, key: str) -> Manifest | None:
        return None if self._refuse(stage, key) else self._store.manifest(stage, key)

    def failure(self, stage: str, key: str) -> dict[str, str] | None:
        bad = self._bad(stage, key)
        if bad:
            return {"stage": stage, "error": damage_text(key, bad)}
        return self._store.failure(stage, key)

    def read_table(self, stage: str, key: str, name: str) -> pd.DataFrame:
        return pd.read_parquet(io.BytesIO(self.read_bytes(stage, key, f"{name}.parquet")))

    def read_bytes(self, stage: str, key: str, name: str, limit: int | None = None) -> bytes:
        record = self._record(stage, key, name)
        bound = MAX_FILE_BYTES if limit is None else min(limit, MAX_FILE_BYTES)
        blob = self._store.read_bytes(stage, key, name, bound)
        if _sha256(blob) != record.get("sha256"):
            self._checked[stage, key] = [name]
            raise DamagedArtifact(f"{stage} {key}: {damage_text(key, [name])}")
        return blob

    def local_path(self, stage: str, key: str, name: str) -> Path:
        """The file's local path, once the file there matches the manifest's sha256: in the
        store for a local one; for a remote one a copy in the user's cache dir, one folder
        per store URL (:func:`user_cache`), downloaded again whenever the copy there does
        not match."""
        record = self._record(stage, key, name)
        if self._store._local:
            path = Path(self._store.path(stage, key, name))
            matches = self._store.file_matches(stage, key, name, record)
        else:
            path = user_cache(self._store.url) / "files" / stage / key / name
            if not _copy_matches(path, record):
                path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
                tmp = path.with_name(f".{name}.{uuid.uuid4().hex}")
                self._store.fs.get(self._store.path(stage, key, name), str(tmp))
                os.replace(tmp, path)
            matches = _copy_matches(path, record)
        if not matches:
            self._checked[stage, key] = [name]
            raise DamagedArtifact(f"{stage} {key}: {damage_text(key, [name])}")
        return path

    def _record(self, stage: str, key: str, name: str) -> dict[str, Any]:
        manifest = self.manifest(stage, key)
        if manifest is None:
            raise DamagedArtifact(f"{stage} {key} is not a trusted artifact of the store")
        record = manifest.files.get(name)
        if record is None:
            raise DamagedArtifact(f"{stage} {key} has no file {name!r} in its manifest")
        return record

    def __repr__(self) -> str:
        return f"VerifiedStore({self._store!r})"

    def damaged(self) -> list[dict[str, str]]:
        """The artifacts found damaged so far, each with why."""
        return [
            {"what": f"{stage} {key[:12]}", "reason": damage_text(key, bad)}
            for (stage, key), bad in sorted(self._checked.items())
            if bad
        ]


def user_cache(url: str) -> Path:
    """This user's local folder for the remote store at ``url`` (mode 0700):
    ``$XDG_CACHE_HOME/posekit/stores/`` (or ``~/.cache/...``) and 16 hex digits of the URL's
    sha256."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "posekit"
    folder = base / "stores" / hashlib.sha256(url.encode()).hexdigest()[:16]
    for level in (base, base / "stores", folder):
        level.mkdir(exist_ok=True, mode=0o700, parents=level is base)
    return folder


def _sha256(blob: bytes) -> str:
    return hashlib.sha256(blob).hexdigest()


def _copy_matches(path: Path, record: dict[str, Any]) -> bool:
    """Whether the local copy at ``path`` is a regular file with ``record``'s sha256."""
    if not path.is_file() or path.stat().st_size > MAX_FILE_BYTES:
        return False
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest() == record.get("sha256")


def shown_name(name: str) -> str:
    """A manifest's file name as a message shows it: as it is if printable and short, else
    quoted and cut (a name may hold line breaks that would fake lines of their own)."""
    return name if name.isprintable() and len(name) <= 80 else repr(name[:80])


def damage_text(key: str, names: list[str]) -> str:
    """Why artifact ``key`` is not used: its manifest's problem, or the files that do not
    match."""
    if len(names) == 1 and names[0].startswith(f"{MANIFEST} ("):
        return f"damaged artifact {key[:12]}: {names[0][len(MANIFEST) + 2 : -1]}; not used"
    verb = "does" if len(names) == 1 else "do"
    shown = ", ".join(shown_name(n) for n in names)
    return (
        f"damaged artifact {key[:12]}: {shown} {verb} not match the sha256 its manifest "
        "records; not used"
    )


def _protocols(fs: fsspec.AbstractFileSystem) -> set[str]:
    proto = fs.protocol
    return {proto} if isinstance(proto, str) else set(proto)
