"""Compare two stores' copies of the same artifacts: a non-determinism becomes a finding.

Two artifacts with the same key were made from the same inputs, code and library versions,
so their content should be the same. :func:`compare_stores` checks that for every key both
stores hold: the recorded inputs, code version and library versions must match (else the
pair is not comparable, and says why), and then every file must hold the same content.

Content, not bytes, where a file carries what is not a result: an SB3 zip is compared by its
policy and optimiser tensors (the zip records write times), a Parquet table by its values
without the wall-clock columns of a learning curve (``time/fps``, ``time/time_elapsed``,
which measure the machine), and a report's Markdown and HTML are skipped (their header says
when and how long). Everything else is compared by sha256.

Only artifacts that are whole in both stores are compared, through
:class:`~posekit.pipeline.store.VerifiedStore` (every file a plain name inside its folder and
matching its recorded sha256; `posekit verify` lists the damaged ones on its own), and an SB3
zip's tensors are read with torch's ``weights_only`` loader: a zip that names anything else,
or a file that does not parse, makes its pair "not comparable", never runs.

Example:
    >>> import tempfile
    >>> from posekit.pipeline.store import ArtifactStore
    >>> a, b = ArtifactStore(tempfile.mkdtemp()), ArtifactStore(tempfile.mkdtemp())
    >>> compare_stores(a, b)
    []
"""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass

import pandas as pd

from posekit.pipeline.store import ArtifactStore, Manifest, VerifiedStore

__all__ = ["Finding", "compare_stores", "VOLATILE_FILES", "VOLATILE_COLUMNS"]

#: files whose text says when and how a run went, not what it computed
VOLATILE_FILES = frozenset({"report.md", "report.html"})
#: learning-curve columns that measure the machine (SB3's logger), not the training
VOLATILE_COLUMNS = ("time/fps", "time/time_elapsed", "steps_per_s")
#: what must match for two artifacts of one key to be comparable
_PROVENANCE = ("inputs", "code_version", "code_scheme", "libraries", "params")


@dataclass(frozen=True)
class Finding:
    """One artifact whose two copies differ (``files``) or cannot be compared (``why``)."""

    stage: str
    key: str
    cell: str
    files: tuple[str, ...] = ()
    why: str = ""

    def __str__(self) -> str:
        what = self.why
        if self.files:
            what = f"content differs in {', '.join(self.files)}" + (f" ({what})" if what else "")
        return f"{self.stage}/{self.key} ({self.cell}): {what}"


#: an SB3 zip's members holding tensors (compared by value; the rest records when it was saved)
_ZIP_TENSORS = ("policy.pth", "policy.optimizer.pth", "pytorch_variables.pth")


class Unreadable(Exception):
    """A file of an artifact that does not parse as its kind (a table, an SB3 zip)."""


def _zip_tensors(data: bytes) -> dict[str, object]:
    """The tensors of an SB3 zip's members, read without running anything they name."""
    import pickle

    import torch

    out: dict[str, object] = {}
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            for name in _ZIP_TENSORS:
                if name in z.namelist():
                    blob = io.BytesIO(z.read(name))
                    out[name] = torch.load(blob, map_location="cpu", weights_only=True)
    except (zipfile.BadZipFile, pickle.UnpicklingError, RuntimeError, EOFError) as exc:
        raise Unreadable(f"not an SB3 zip of tensors ({type(exc).__name__})") from exc
    return out


def _table(data: bytes) -> pd.DataFrame:
    import pyarrow

    try:
        return pd.read_parquet(io.BytesIO(data))
    except (pyarrow.ArrowException, OSError, ValueError) as exc:
        raise Unreadable(f"not a Parquet table ({type(exc).__name__})") from exc


def _same_tensors(a: object, b: object) -> bool:
    import torch

    if isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor):
        return a.dtype == b.dtype and a.shape == b.shape and bool(torch.equal(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_tensors(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same_tensors(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def _same_content(name: str, a: bytes, b: bytes) -> bool:
    if a == b or name in VOLATILE_FILES:
        return True
    if name.endswith(".parquet"):
        x, y = _table(a), _table(b)
        drop = [c for c in VOLATILE_COLUMNS if c in x.columns]
        return x.drop(columns=drop).equals(y.drop(columns=[c for c in drop if c in y.columns]))
    if name.endswith(".zip"):
        return _same_tensors(_zip_tensors(a), _zip_tensors(b))
    return False


def _compare(
    stage: str,
    key: str,
    mine: Manifest,
    theirs: Manifest,
    store: ArtifactStore,
    other: ArtifactStore,
) -> Finding | None:
    cell = mine.data.get("cell", "")
    for field in _PROVENANCE:
        if mine.data.get(field) != theirs.data.get(field):
            return Finding(stage, key, cell, why=f"not comparable: {field} differs")
    if mine.files.keys() != theirs.files.keys():
        names = sorted(mine.files.keys() ^ theirs.files.keys())
        return Finding(stage, key, cell, files=tuple(names))
    differing = []
    for name, record in sorted(mine.files.items()):
        if record.get("sha256") == theirs.files[name].get("sha256"):
            continue
        try:
            same = _same_content(
                name, store.read_bytes(stage, key, name), other.read_bytes(stage, key, name)
            )
        except Unreadable as exc:
            return Finding(stage, key, cell, why=f"not comparable: {name} is {exc}")
        if not same:
            differing.append(name)
    if not differing:
        return None
    resumed = [
        f"{side} resumed from {m.summary.get('resumed_checkpoint')}"
        for side, m in (("this copy", mine), ("the other", theirs))
        if m.summary.get("resumed")
    ]
    why = "; ".join(resumed)
    return Finding(stage, key, cell, files=tuple(differing), why=why)


def compare_stores(store: ArtifactStore, other: ArtifactStore) -> list[Finding]:
    """Every artifact both stores hold, whole, whose copies differ in content, or cannot be
    compared."""
    findings = []
    mine_view, theirs_view = VerifiedStore(store), VerifiedStore(other)
    for stage in store.stages():
        theirs_keys = set(other.keys(stage))
        for key in store.keys(stage):
            if key not in theirs_keys:
                continue
            # a damaged copy (its manifest, a file outside it or not matching its sha256) is
            # absent from its view: `posekit verify` lists this store's on its own
            mine, theirs = mine_view.manifest(stage, key), theirs_view.manifest(stage, key)
            if mine is None:
                continue
            if theirs is None:
                bad = ", ".join(theirs_view.damaged_files(stage, key))
                cell = mine.data.get("cell", "")
                why = f"not comparable: the other store's copy is damaged ({bad})"
                findings.append(Finding(stage, key, cell, why=why))
                continue
            found = _compare(stage, key, mine, theirs, mine_view, theirs_view)
            if found is not None:
                findings.append(found)
    return findings


def common_keys(store: ArtifactStore, other: ArtifactStore) -> int:
    """How many artifacts both stores hold (what :func:`compare_stores` compared)."""
    return sum(len(set(store.keys(s)) & set(other.keys(s))) for s in store.stages())
