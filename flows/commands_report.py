"""``posekit report``: a study's report copied from the store, or rebuilt (``--rebuild``) with
this posekit's report code from the artifacts an existing report node read."""

from __future__ import annotations

import shlex
import traceback
from pathlib import Path

from posekit.errors import PosekitError
from posekit.flows.commands_common import (
    existing_store,
    find_artifact,
    resolve_study,
    writable_folder,
    written_into,
)
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.store import ArtifactStore, VerifiedStore
from posekit.score.problems import plural

#: ``--rebuild`` without a key: the study's newest report that matches its config
NEWEST = "newest"


def cmd_report(args) -> int:
    """Copy a study's report (Markdown, HTML, figures, tables as CSV and Parquet, its
    study.yaml) to a folder. With --rebuild, build it instead with this posekit's report
    code from the artifacts an existing report node of the study read (a store written by
    an older posekit, whose keys this one does not reuse); nothing is recomputed or written
    to the store."""
    from posekit.pipeline.plan import build_plan

    cfg = resolve_study(args)
    node = build_plan(cfg)[-1]
    out = Path(args.out)
    if args.rebuild is not None:
        store = existing_store(args.store)
        return _rebuild_report(cfg, node, store, out, args)
    store = existing_store(args.store)
    problem = store.manifest_problem(node.stage, node.key)
    if problem is not None:
        raise PosekitError(f"report {node.key} in {args.store}: {problem}; nothing copied")
    manifest = store.manifest(node.stage, node.key)
    if manifest is None:
        raise PosekitError(
            f"study {cfg.name} has no report in {args.store} for its current config and code "
            f"(key {node.key}); run `{_run_command(args)}` first, or `--rebuild` from an "
            "older report"
        )
    # every file checked (a plain name inside the artifact, its sha256) before any is written
    damaged = VerifiedStore(store).damaged_files(node.stage, node.key)
    if damaged:
        raise PosekitError(
            f"report {node.key} in {args.store}: {', '.join(damaged)} "
            f"{'does' if len(damaged) == 1 else 'do'} not match the sha256 the manifest records "
            "or lead out of the store; nothing copied (`posekit verify` lists the damage; "
            "`posekit run` rebuilds the report)"
        )
    chosen = _chosen(list(manifest.files), args.only)
    blobs = {name: store.read_bytes(node.stage, node.key, name) for name in sorted(chosen)}
    writable_folder(out)
    with written_into(out) as stage:
        for name, blob in blobs.items():
            (stage / name).write_bytes(blob)
    print(f"report of {cfg.name} ({node.key}): {plural(len(blobs), 'file')} copied to {out}")
    return 0


def _chosen(names: list[str], only: list[str] | None) -> list[str]:
    """The report's files ``--only`` keeps (every one without it); refused if none is."""
    chosen = [name for name in names if not only or name.endswith(tuple(only))]
    if not chosen:
        raise PosekitError(
            f"--only {' '.join(only or [])}: no file of the report ends so "
            f"(its files end {', '.join(_endings(names))})"
        )
    return chosen


def _endings(names) -> list[str]:
    """The suffixes of ``names`` (``.md``, ``.png``, ...), each once, sorted."""
    return sorted({Path(name).suffix or name for name in names})


def _study(args) -> list[str]:
    """The arguments that name the study ``args`` name: a profile, a config, or none."""
    return ["--profile", args.profile] if args.profile else [args.config] if args.config else []


def _run_command(args) -> str:
    """The ``posekit run`` that computes the study ``args`` name, into the store they name."""
    return shlex.join(["posekit", "run", *_study(args), "--store", str(args.store)])


def _rebuild_report(cfg: StudyConfig, node, store: ArtifactStore, out: Path, args) -> int:
    from posekit import report
    from posekit.report.rebuild import (
        check_inputs,
        newest_report,
        rebuild_notice,
        rebuilt_params,
        source_inputs,
    )

    planned = {role: up.params for role, up in node.inputs.items()}
    if args.rebuild == NEWEST:
        source = newest_report(store, node.params, planned)
    else:
        source = _rebuild_source(store, args.rebuild)
    inputs = source_inputs(node.params, source)
    check_inputs(store, source, inputs, planned)
    command = ["posekit", "report", *_study(args), "--store", str(args.store), "--out", str(out)]
    params = rebuilt_params(node.params, shlex.join([*command, "--rebuild", source.key]))
    made = writable_folder(out)  # before the build: a bad --out fails before any figure is drawn
    print(f"rebuilding the report of {cfg.name} from report {source.key} ({len(inputs)} inputs)")
    try:
        built = report.build_report(params, inputs, store, notice=rebuild_notice(params, source))
    except BaseException as failed:
        _remove_empty(made)
        if isinstance(failed, PosekitError) or not isinstance(
            failed, (KeyError, ValueError, TypeError, AttributeError)
        ):
            raise
        where = traceback.extract_tb(failed.__traceback__)[-1]
        raise PosekitError(
            f"this posekit's report code could not read the artifacts report {source.key} "
            f"read: {type(failed).__name__}: {failed} (in {Path(where.filename).name}:"
            f"{where.lineno}, {where.name}); artifacts older than this report code may lack "
            "what it reads"
        ) from failed
    try:
        with written_into(out) as stage:
            report.save(built, stage)
            names = sorted(p.name for p in stage.iterdir())
            kept = _chosen(names, args.only)
            for name in set(names) - set(kept):
                (stage / name).unlink()
    except PosekitError:
        _remove_empty(made)  # as for a failed build
        raise
    print(f"report of {cfg.name} rebuilt from {source.key}: {plural(len(kept), 'file')} into {out}")
    return 0


def _remove_empty(made: list[Path]) -> None:
    """Remove the folders ``writable_folder`` made that are still empty, innermost first: a
    rebuild that fails leaves no empty ``--out`` behind."""
    for folder in reversed(made):
        if not any(folder.iterdir()):
            folder.rmdir()


def _rebuild_source(store: ArtifactStore, key: str):
    """The report node ``--rebuild KEY`` names (a key prefix, among report nodes only)."""
    if not key:
        raise PosekitError("--rebuild= needs a KEY; without one, write --rebuild alone")
    if key.endswith((".yaml", ".yml")) or Path(key).is_file():
        raise PosekitError(
            f"--rebuild took {key!r} as a report key: put the study config before --rebuild, "
            "or write --rebuild=KEY"
        )
    if not any(k.startswith(key) for k in store.keys("report")):
        other = [s for s in store.stages() for k in store.keys(s) if k.startswith(key)]
        if other:
            raise PosekitError(f"{key!r} is not a report node but a {other[0]} node")
    stage, found = find_artifact(store, key, ["report"])  # none, or ambiguous: it says
    problem = store.manifest_problem(stage, found)
    if problem is not None:
        raise PosekitError(f"report {found}: {problem}")
    manifest = store.manifest(stage, found)
    assert manifest is not None  # keys() lists committed artifacts
    return manifest
