"""The store commands: ``posekit show``, ``ls``, ``verify`` and ``gc``."""

from __future__ import annotations

import json

from posekit.errors import PosekitError
from posekit.flows.commands_common import existing_store, find_artifact
from posekit.pipeline.loading import load_config, load_profile
from posekit.pipeline.store import shown_name


def cmd_show(args) -> int:
    """Print an artifact's folder, its files and its manifest (an expert's model.zip is the
    file to give `posekit sweep --expert`)."""
    store = existing_store(args.store)
    stage, key = find_artifact(store, args.key)
    problem = store.manifest_problem(stage, key)
    if problem is not None:
        raise PosekitError(f"{stage}/{key} is damaged: {problem}")
    manifest = store.manifest(stage, key)
    assert manifest is not None
    if args.json:
        print(json.dumps(manifest.data, indent=2, sort_keys=True))
        return 0
    data = manifest.data
    print(f"{stage}/{key}  {data.get('cell', '')}")
    print(f"folder: {store.url_of(stage, key)}")
    files = sorted(manifest.files.items())
    width = max((len(name) for name, _ in files), default=0)
    for name, record in files:
        print(f"  {name:<{width}}  {_size(record.get('bytes'))}  sha256 {_sha(record)}")
    print(f"  {'manifest.json':<{width}}  (below; `--json` prints it alone)")
    print(json.dumps(data, indent=2, sort_keys=True))
    return 0


def _size(recorded) -> str:
    """A file record's size, right-aligned; what the manifest says when it is not a count."""
    if isinstance(recorded, int) and not isinstance(recorded, bool) and recorded >= 0:
        return f"{recorded:>12,} bytes"
    return f"size {str(recorded)[:20]!r} (not a count: `posekit verify` checks the file)"


def _sha(record: dict) -> str:
    return str(record.get("sha256", ""))[:16]


def cmd_ls(args) -> int:
    """List artifacts by stage."""
    store = existing_store(args.store)
    for stage in store.stages():
        keys = store.keys(stage)
        print(f"{stage} ({len(keys)})")
        for key in keys:
            problem = store.manifest_problem(stage, key)
            if problem is not None:
                print(f"  {key}  DAMAGED: {problem}")
                continue
            manifest = store.manifest(stage, key)
            print(f"  {key}  {manifest.data.get('cell', '') if manifest else ''}")
    return 0


def cmd_verify(args) -> int:
    """Check every artifact's files against the sha256 in its manifest; with --against, also
    compare each artifact with another store's copy of the same key (same recorded inputs,
    code and library versions, so the same content is expected). Exits 1 on any finding."""
    store = existing_store(args.store)
    other = None
    if args.against:
        other = existing_store(args.against, "--against")
        if (other.fs.protocol, other.root) == (store.fs.protocol, store.root):
            raise PosekitError(f"--against {args.against!r} is the store being verified")
    damaged = checked = 0
    for stage in store.stages():
        for key in store.keys(stage):
            checked += 1
            bad = store.verify(stage, key)
            if bad:
                damaged += 1
                shown = ", ".join(shown_name(name) for name in bad)
                print(f"DAMAGED {stage}/{key}: {shown} at {store.url_of(stage, key)}")
    print(f"checked {checked} artifact(s) in {store.url}: {damaged} damaged")
    if other is None:
        return 1 if damaged else 0
    from posekit.pipeline.verify import common_keys, compare_stores

    findings = compare_stores(store, other)
    for finding in findings:
        print(f"DIFFERS {finding}")
    print(
        f"compared {common_keys(store, other)} artifact(s) that both {store.url} and "
        f"{other.url} hold: {len(findings)} finding(s)"
    )
    return 1 if damaged or findings else 0


def cmd_gc(args) -> int:
    """Remove artifacts that no given config reaches (--dry-run lists them)."""
    from posekit.pipeline.plan import build_plan

    if not args.configs and not args.profile:
        raise PosekitError("gc needs the configs to keep: CONFIG files and/or --profile NAMEs")
    configs = [load_config(c) for c in args.configs] + [load_profile(p) for p in args.profile]
    keep = {(n.stage, n.key) for cfg in configs for n in build_plan(cfg)}
    store = existing_store(args.store)
    removed = 0
    for stage in store.stages():
        for key in store.keys(stage):
            if (stage, key) not in keep:
                removed += 1
                print(f"{'would remove' if args.dry_run else 'removing'} {stage}/{key}")
                if not args.dry_run:
                    store.remove(stage, key)
    print(f"{removed} artifact(s) {'unreachable' if args.dry_run else 'removed'}")
    return 0
