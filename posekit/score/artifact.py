"""A study's reference artifact as the reference of a score (``--reference-artifact KEY``):
its ``keypoints.parquet``, read through the store's verified view."""

from __future__ import annotations

import io
from typing import TYPE_CHECKING

from posekit.errors import PosekitError
from posekit.pipeline.plan import is_key_text
from posekit.pipeline.stages.reference import KEYPOINTS
from posekit.score.problems import plural
from posekit.score.tracks import MAX_ROWS, MAX_TRACK_BYTES, Track, first_line, track_from_table

if TYPE_CHECKING:
    from posekit.pipeline.store import ArtifactStore

#: the store stage whose artifacts ``--reference-artifact`` reads, and their keypoint file,
#: as the reference stage declares its output
REFERENCE_STAGE = KEYPOINTS.stage
REFERENCE_FILE = KEYPOINTS.file


def _reference_key(store: ArtifactStore, key: str) -> str:
    """The committed reference key that is ``key`` or that ``key`` uniquely starts."""
    where = store.url
    if not is_key_text(key):
        raise PosekitError(
            f"reference key {key!r} is not a key: a key (or its prefix) is hexadecimal digits, "
            "0-9 and a-f (`posekit ls` lists a store's keys)"
        )
    try:
        keys = store.keys(REFERENCE_STAGE)
    except OSError as exc:
        raise PosekitError(f"store {where!r} cannot be listed: {exc}") from None
    if key in keys:
        return key
    hits = [k for k in keys if k.startswith(key)]
    if len(hits) == 1:
        return hits[0]
    if not hits:
        raise PosekitError(
            f"no reference artifact with key {key!r} in {where} "
            f"({plural(len(keys), 'reference artifact')} there; `posekit ls` lists them)"
        )
    shown = ", ".join(hits[:5]) + (f" and {len(hits) - 5} more" if len(hits) > 5 else "")
    raise PosekitError(f"reference key prefix {key!r} is ambiguous in {where}: it starts {shown}")


def read_reference_artifact(store: ArtifactStore, key: str) -> Track:
    """The keypoints of a study's reference artifact (``reference/KEY/keypoints.parquet``:
    columns ``frame, keypoint, x, z``), as a :class:`Track` named ``reference/KEY``.

    The file's size is checked against its manifest and :data:`MAX_TRACK_BYTES` before
    anything is read; then it is read through the store's verified view, which uses an
    artifact only if every file its manifest lists matches the sha256 recorded
    (:class:`~posekit.pipeline.store.VerifiedStore`), and parsed as Parquet (nothing is
    unpickled).

    :param key: the artifact's key, or a prefix that starts exactly one reference key
    :raise PosekitError: one line: no such key, an ambiguous prefix, a damaged artifact (an
        unreadable manifest, the file missing, leading out of the artifact's folder through a
        symlink, or of another size or sha256 than recorded), or
        a file that does not parse as a keypoint table
    """
    key = _reference_key(store, key)
    source = f"{REFERENCE_STAGE}/{key}"
    damaged = f"{source} in {store.url} is damaged"
    problem = store.manifest_problem(REFERENCE_STAGE, key)
    if problem is not None:
        raise PosekitError(f"{damaged}: {problem}")
    manifest = store.manifest(REFERENCE_STAGE, key)
    if manifest is None:  # removed since it was listed
        raise PosekitError(f"no reference artifact with key {key!r} in {store.url}")
    record = manifest.files.get(REFERENCE_FILE)
    if record is None:
        raise PosekitError(f"{damaged}: its manifest records no {REFERENCE_FILE}")
    if not store.file_inside(REFERENCE_STAGE, key, REFERENCE_FILE):
        raise PosekitError(
            f"{damaged}: its {REFERENCE_FILE} leads out of the artifact's folder "
            "(`posekit verify` checks every artifact)"
        )
    path = store.path(REFERENCE_STAGE, key, REFERENCE_FILE)
    try:
        size = store.fs.size(path)
    except FileNotFoundError:
        raise PosekitError(f"{damaged}: {REFERENCE_FILE} is missing") from None
    except OSError as exc:
        raise PosekitError(f"{source}: {REFERENCE_FILE} cannot be read: {exc}") from None
    if size != record.get("bytes"):
        raise PosekitError(
            f"{damaged}: {REFERENCE_FILE} is {size} bytes, its manifest records "
            f"{record.get('bytes')} (`posekit verify` checks every artifact)"
        )
    if size > MAX_TRACK_BYTES:
        raise PosekitError(
            f"{source}: {size:,} bytes; a track file is at most {MAX_TRACK_BYTES:,} bytes"
        )
    from posekit.pipeline.store import DamagedArtifact, VerifiedStore

    view = VerifiedStore(store)
    try:
        bad = view.damaged_files(REFERENCE_STAGE, key)
        blob = b"" if bad else view.read_bytes(REFERENCE_STAGE, key, REFERENCE_FILE)
    except DamagedArtifact:  # changed since it was checked
        bad = [REFERENCE_FILE]
    if bad:
        verb = "does" if len(bad) == 1 else "do"
        raise PosekitError(
            f"{damaged}: {', '.join(bad)} {verb} not match the sha256 its manifest records "
            "(`posekit verify` checks every artifact)"
        )
    try:
        import pyarrow.parquet as pq

        parquet = pq.ParquetFile(io.BytesIO(blob))
        if parquet.metadata.num_rows > MAX_ROWS:
            raise PosekitError(
                f"{source}: {parquet.metadata.num_rows:,} rows; a track holds at most {MAX_ROWS:,}"
            )
        table = parquet.read().to_pandas()
    except PosekitError:
        raise
    except (OSError, ValueError) as exc:  # pyarrow's errors are both
        raise PosekitError(
            f"{source}: {REFERENCE_FILE} cannot be read as parquet: {first_line(exc)}"
        ) from None
    return track_from_table(table, source)
