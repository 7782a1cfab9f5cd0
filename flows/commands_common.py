"""What the ``posekit`` commands share: the default store and profile, the study a command
works on, and the store it reads."""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from posekit.errors import PosekitError
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.loading import load_config, load_profile, profile_names
from posekit.pipeline.orphans import owner_tag, remove_orphans
from posekit.pipeline.store import ArtifactStore, absolute_url

#: the store a command works on without --store
DEFAULT_STORE = os.environ.get("POSEKIT_STORE") or "./artifacts"  # set but empty: unset
#: the profile a study command works on when given neither CONFIG nor --profile
DEFAULT_PROFILE = "smoke"
#: how the folders :func:`written_into` writes into are named in ``--out``
STAGING_PREFIX = ".posekit-"


def resolve_study(args) -> StudyConfig:
    """The study a command works on: its CONFIG file or --profile, else the default profile
    (which it says on stderr)."""
    if args.config and args.profile:
        raise PosekitError("give a CONFIG file or --profile, not both")
    if args.config:
        path = Path(args.config)
        if path.is_dir():
            raise PosekitError(f"config {args.config!r} is a folder, not a study YAML file")
        if not path.exists() and args.config in profile_names():
            raise PosekitError(
                f"there is no config file {args.config!r}; for the packaged profile, "
                f"write --profile {args.config}"
            )
        return load_config(args.config)
    if not args.profile:
        print(
            f"posekit {args.command}: no CONFIG or --profile given: using the "
            f"{DEFAULT_PROFILE!r} profile",
            file=sys.stderr,
        )
    return load_profile(args.profile or DEFAULT_PROFILE)


def open_store(url: str, option: str = "--store") -> ArtifactStore:
    """The store at ``url``; a local path that is there must be a folder (every command). A
    URL fsspec cannot open, or a remote store it cannot reach (no credentials, no such
    bucket), is a :class:`PosekitError` that says why."""
    try:
        store = ArtifactStore(absolute_url(url))
        there = store.fs.exists(store.root)
        folder = there and store.fs.isdir(store.root)
    except PosekitError:
        raise
    except ImportError as exc:  # fsspec names the package a protocol needs
        raise PosekitError(f"{option} {url!r}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - the store's first touch; any failure is the URL's
        problem = f"{type(exc).__name__}: {exc}"
        raise PosekitError(f"{option} {url!r}: cannot open it ({problem})") from None
    if there and not folder:
        raise PosekitError(f"{option} {url!r} is a file, not a store folder")
    return store


def existing_store(url: str, option: str = "--store") -> ArtifactStore:
    """The store at ``url``, which must be there (a command that reads one); ``option`` is
    the flag that named it, for the error."""
    store = open_store(url, option)
    if not store.fs.exists(store.root):
        raise PosekitError(f"there is no store at {url!r} (nothing has run there)")
    return store


def find_artifact(store: ArtifactStore, key: str, stages: list[str] | None = None):
    """The (stage, key) of the one artifact whose key starts with ``key``, among ``stages``
    (default: every stage)."""
    hits = [(s, k) for s in stages or store.stages() for k in store.keys(s) if k.startswith(key)]
    kind = "artifact" if stages is None else f"{' or '.join(stages)} node"
    if not hits:
        raise PosekitError(f"no {kind} with key {key!r} in {store.url}")
    if len(hits) > 1:
        shown = "\n".join(f"  {stage}/{k}" for stage, k in hits[:20])
        more = f"\n  ... and {len(hits) - 20} more" if len(hits) > 20 else ""
        raise PosekitError(f"key prefix {key!r} is ambiguous; it starts:\n{shown}{more}")
    return hits[0]


@contextmanager
def written_into(out: Path) -> Iterator[Path]:
    """A fresh folder inside ``out`` to write a command's files into. When the block ends
    without an error, each file in it is renamed onto its name in ``out``: a file already
    there, or a symlink, is replaced, never written through. A name that is a folder in
    ``out`` is refused before any file is renamed; after an error in the block nothing of
    it stays in ``out``, and what a killed command left there is removed by the next one
    (:func:`~posekit.pipeline.orphans.remove_orphans`)."""
    remove_orphans(out, STAGING_PREFIX)
    stage = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{owner_tag()}-", dir=out))
    try:
        yield stage
        made = sorted(stage.iterdir())
        folders = [
            p.name for p in made if (out / p.name).is_dir() and not (out / p.name).is_symlink()
        ]
        if folders:
            what = "is a folder" if len(folders) == 1 else "are folders"
            raise PosekitError(
                f"--out {out}: {', '.join(folders)} {what} there; nothing was written "
                "(move it, or give another --out)"
            )
        for path in made:
            try:
                os.replace(path, out / path.name)
            except OSError as failed:
                raise PosekitError(
                    f"--out {out}: cannot put {path.name} there ({failed.strerror})"
                ) from failed
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def writable_folder(out: Path) -> list[Path]:
    """Make ``out`` (and its parents) or fail with a PosekitError if files cannot go there.
    Returns the folders it made, outermost first."""
    try:
        made = [folder for folder in [*reversed(out.parents), out] if not folder.exists()]
        out.mkdir(parents=True, exist_ok=True)
    except OSError as failed:
        raise PosekitError(f"--out {out}: cannot write there ({failed.strerror})") from failed
    if not os.access(out, os.W_OK | os.X_OK):
        raise PosekitError(f"--out {out}: cannot write there (permission denied)")
    return made
