"""Copy the committed artifacts of a store's costly stages into another local store.

The paper study runs for days in a store outside the repository; a machine handed over
without it loses every node. This copies the nodes that cost hours (experts, references,
training cells) into a store folder that is committed with the results, and back into a new
run's store, so the run resumes with them cached. Every artifact is checked against its
manifest's sha256 before it is copied and again once it is in place; a damaged one is
reported and left out, and a damaged copy already in the destination is replaced. Only
committed artifacts are copied (an artifact exists once its manifest does), never
checkpoints, leases or progress records. No run may be using the destination meanwhile: a
copy replaces a folder that holds no manifest yet, which a running node's would be.

    python docs/results/paper/keep.py ~/posekit-runs/paper5/store docs/results/paper/store
    python docs/results/paper/keep.py docs/results/paper/store ~/posekit-runs/paper5/store

Exits 1 if any artifact was damaged or could not be copied, 2 on a source or destination
that is not a folder or on an unknown stage.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import uuid
from pathlib import Path

from posekit.errors import PosekitError
from posekit.pipeline.manifest import MANIFEST
from posekit.pipeline.stages import STAGES
from posekit.pipeline.store import ArtifactStore

COSTLY = ("expert", "reference", "train")


def keep(source: Path, dest: Path, stages: tuple[str, ...] = COSTLY) -> dict[str, list[str]]:
    """Copy ``source``'s committed artifacts of ``stages`` that ``dest`` lacks or holds
    damaged; returns the keys copied, already present, damaged in ``source`` and failed
    (``stage/key``: a copy that raised an ``OSError`` or did not verify)."""
    src, out = ArtifactStore(source), ArtifactStore(dest)
    done: dict[str, list[str]] = {"copied": [], "present": [], "damaged": [], "failed": []}
    for stage in stages:
        present = set(out.keys(stage))
        for key in src.keys(stage):
            name = f"{stage}/{key}"
            if key in present and not out.verify(stage, key):
                done["present"].append(name)
                continue
            if src.verify(stage, key):
                done["damaged"].append(name)
                continue
            try:
                if key in present:  # a damaged copy: replaced
                    out.remove(stage, key)
                _copy(source / stage / key, dest, stage, key, src.manifest(stage, key).files)
            except (OSError, ValueError, PosekitError):
                done["failed"].append(name)
                continue
            if out.verify(stage, key):
                try:
                    out.remove(stage, key)
                except (OSError, PosekitError):
                    pass  # listed as failed: nothing of it is trusted
                done["failed"].append(name)
                continue
            done["copied"].append(name)
    return done


def _copy(folder: Path, dest: Path, stage: str, key: str, files: dict) -> None:
    """The artifact's files, then its manifest, into a temporary folder renamed into place
    in ``dest/stage``, which must be a folder of ``dest`` (not a symlink leading out)."""
    parent = dest / stage
    parent.mkdir(parents=True, exist_ok=True)
    if parent.is_symlink() or parent.resolve() != dest.resolve() / stage:
        raise ValueError(f"{parent} leads out of {dest}")
    if (parent / key).is_symlink():
        raise ValueError(f"{parent / key} is a symlink")
    staged = parent / f".{key}.{uuid.uuid4().hex}"
    staged.mkdir()
    try:
        for name in [*files, MANIFEST]:
            if Path(name).name != name or name in ("", ".", ".."):  # verified; checked again
                raise ValueError(f"{folder}: file name {name!r} is not a plain name")
            shutil.copyfile(folder / name, staged / name)
        target = parent / key
        if target.exists():  # an uncommitted folder (no manifest) left by an interrupted run
            shutil.rmtree(target)
        staged.rename(target)
    except BaseException:
        shutil.rmtree(staged, ignore_errors=True)
        raise


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source", type=Path, help="the store folder to copy from")
    parser.add_argument("dest", type=Path, help="the store folder to copy into (made if missing)")
    parser.add_argument(
        "--stages", default=",".join(COSTLY), help="comma-separated stages (default: %(default)s)"
    )
    args = parser.parse_args(argv)
    for folder in (args.source, args.dest):
        if not folder.is_dir() and (folder is args.source or folder.exists()):
            print(f"error: {folder} is not a folder", file=sys.stderr)
            return 2
    stages = tuple(s for s in args.stages.split(",") if s)
    unknown = [s for s in stages if s not in STAGES]
    if not stages:
        print("error: --stages names no stage", file=sys.stderr)
        return 2
    if unknown:
        print(
            f"error: no stage {', '.join(unknown)} (stages: {', '.join(STAGES)})", file=sys.stderr
        )
        return 2
    done = keep(args.source, args.dest, stages)
    print(
        f"{len(done['copied'])} copied, {len(done['present'])} already there, "
        f"{len(done['damaged'])} damaged, {len(done['failed'])} failed"
    )
    for name in done["damaged"]:
        print(f"  damaged, not copied: {name}", file=sys.stderr)
    for name in done["failed"]:
        print(f"  could not be copied: {name}", file=sys.stderr)
    return 1 if done["damaged"] or done["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
