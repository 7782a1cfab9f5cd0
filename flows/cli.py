"""The ``posekit`` command line.

    posekit run [CONFIG | --profile NAME] [--store URL] [--workers N]
                [--runner process|thread|dask|ray] [--address ADDR] [--tensorboard DIR]
    posekit report [CONFIG | --profile NAME] [--store URL] --out DIR [--only ...] [--rebuild [KEY]]
    posekit plan [CONFIG | --profile NAME] [--store URL] [--json] [--verify]
    posekit status [CONFIG | --profile NAME] [--store URL] [--json]
    posekit config --profile NAME
    posekit show KEY | ls | verify [--against URL] | gc [CONFIG...] [--dry-run]
    posekit ui [--stop]
    posekit sweep --env ENV --expert ZIP [...]      (a dropout sweep without training)
    posekit score TRACK REFERENCE [...]             (score a recorded keypoint track)
    posekit score TRACK --reference-artifact KEY [--store URL] [...]

Every command takes ``--help``; the README's table says what each does.

A study command given neither CONFIG nor --profile works on the ``smoke`` profile, and says so.

Every command validates its input before doing any work; a bad input prints what is wrong
(the field's path, the value, what is allowed) and exits with status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import atexit
import gc
import importlib.util
import json
import math
import os
import shlex
import sys
import time
import traceback
from pathlib import Path

from pydantic import ValidationError

from posekit.corruption import RULES
from posekit.errors import PosekitError
from posekit.pipeline.config import StudyConfig, SweepConfig
from posekit.pipeline.loading import load_config, load_profile, profile_names
from posekit.pipeline.store import ArtifactStore, VerifiedStore, absolute_url
from posekit.pipeline.validation import format_validation_error

DEFAULT_STORE = os.environ.get("POSEKIT_STORE", "./artifacts")
#: the profile a study command works on when given neither CONFIG nor --profile
DEFAULT_PROFILE = "smoke"


#: what ``--store`` says in every command's help
STORE_HELP = "artifact store: a folder or an fsspec URL (default %(default)s, or $POSEKIT_STORE)"

#: ``--rebuild`` without a key: the study's newest report that matches its config
NEWEST = "newest"


def _study_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", nargs="?", help="a study YAML file (see `posekit config`)")
    p.add_argument("--profile", help=f"a packaged profile: {', '.join(profile_names())}")
    p.add_argument(
        "--store",
        default=DEFAULT_STORE,
        help=STORE_HELP,
    )


def _resolve(args) -> StudyConfig:
    if args.config and args.profile:
        raise PosekitError("give a CONFIG file or --profile, not both")
    if args.config:
        return load_config(args.config)
    if not args.profile:
        print(
            f"posekit {args.command}: no CONFIG or --profile given: using the "
            f"{DEFAULT_PROFILE!r} profile",
            file=sys.stderr,
        )
    return load_profile(args.profile or DEFAULT_PROFILE)


def _store(url: str) -> ArtifactStore:
    """The store at ``url``; a local path that is there must be a folder (every command)."""
    store = ArtifactStore(absolute_url(url))
    if store.fs.exists(store.root) and not store.fs.isdir(store.root):
        raise PosekitError(f"--store {url!r} is a file, not a store folder")
    return store


def _existing_store(url: str) -> ArtifactStore:
    """The store at ``url``, which must be there (a command that reads one)."""
    store = _store(url)
    if not store.fs.exists(store.root):
        raise PosekitError(f"there is no store at {url!r} (nothing has run there)")
    return store


def _tensorboard_folder(folder: str) -> str:
    """``--tensorboard DIR`` checked before anything runs: tensorboard installed, DIR
    writable; returned as an absolute path (workers may run elsewhere)."""
    if importlib.util.find_spec("tensorboard") is None:
        raise PosekitError(
            "--tensorboard needs the tensorboard package: "
            "pip install -c constraints.txt -e '.[tensorboard]'"
        )
    path = Path(folder).expanduser().resolve()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PosekitError(f"--tensorboard {folder!r} cannot be created: {exc}") from None
    if not path.is_dir() or not os.access(path, os.W_OK):
        raise PosekitError(f"--tensorboard {folder!r} is not a writable folder")
    return str(path)


def _configure_prefect_env(api_url: str | None) -> None:
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "90")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    if api_url:
        os.environ["PREFECT_API_URL"] = api_url


def cmd_run(args) -> int:
    """Run the study flow; prints where the report is."""
    from posekit.pipeline.plan import build_plan, decide

    cfg = _resolve(args)
    if args.workers is not None and args.workers < 1:
        raise PosekitError(f"--workers must be >= 1, got {args.workers}")
    tensorboard = _tensorboard_folder(args.tensorboard) if args.tensorboard else None
    store_url = absolute_url(args.store)  # the flow run records where the store is
    store = _store(store_url)
    nodes = build_plan(cfg)
    if any(d.status == "run" for d in decide(nodes, store)):
        store.check_writable()  # a fully cached run only reads: a read-only store will do
    api_url = os.environ.get("PREFECT_API_URL")
    if not api_url:
        from posekit.flows.server import ensure_server

        api_url = ensure_server()
    _configure_prefect_env(api_url)
    from posekit.flows.resources import task_runner
    from posekit.flows.server import crash_orphaned_run, expected_task_runs, wait_for_task_runs

    crashed = crash_orphaned_run(store.run_record(nodes[-1].key))
    if crashed:
        print(crashed)

    task_runner(args.workers, args.runner, args.address)  # a bad choice fails here
    from posekit.flows.study import study

    t0 = time.perf_counter()
    profile = None if args.config else (args.profile or DEFAULT_PROFILE)
    print(
        f"study {cfg.name}: "
        + (f"config {Path(args.config).resolve()}" if args.config else f"profile {profile}")
        + f", store {store_url}"
    )
    state = study(
        profile=profile,
        config_path=str(Path(args.config).resolve()) if args.config else None,
        store_url=store_url,
        workers=args.workers,
        runner=args.runner,
        address=args.address,
        tensorboard=tensorboard,
        return_state=True,
    )
    runs = wait_for_task_runs(
        state.state_details.flow_run_id, expected=lambda runs: expected_task_runs(nodes, runs)
    )
    if not state.is_completed():
        print(f"study {cfg.name} did not complete: {state.message}", file=sys.stderr)
        return 1
    report = state.result()
    print(
        f"study {cfg.name} finished in {time.perf_counter() - t0:.1f} s "
        f"({len(runs)} task runs recorded at {api_url.removesuffix('/api')})"
    )
    if str(report).endswith("report.md"):
        print(
            f"the report with its clips (HTML): {str(report).removesuffix('report.md')}report.html"
        )
    print(f"report: {report}")  # the last line: scripts read the Markdown's path from it
    failed = sorted(r.name for r in runs if r.state is not None and not r.state.is_completed())
    if failed:
        print(
            f"{len(failed)} task run(s) did not complete (shown as missing in the report):",
            file=sys.stderr,
        )
        for name in failed:
            print(f"  {name}", file=sys.stderr)
        return 1
    return 0


def cmd_plan(args) -> int:
    """List every node with its key, and whether it is cached or will run, and why."""
    from posekit.pipeline.plan import build_plan, decide

    cfg = _resolve(args)
    decisions = decide(build_plan(cfg), _store(args.store), verify=args.verify)
    if args.json:
        print(json.dumps([d.to_dict() for d in decisions], indent=1))
        return 0
    for d in decisions:
        why = f"  ({'; '.join(d.reasons)})" if d.reasons else ""
        print(f"{d.status:6} {d.node.stage:9} {d.node.key}  {d.node.cell}{why}")
    n_run = sum(d.status == "run" for d in decisions)
    print(f"{len(decisions)} nodes: {n_run} to run, {len(decisions) - n_run} cached")
    return 0


def cmd_status(args) -> int:
    """Where a study stands, from its store alone (no Prefect server): every node not cached
    with its state (running with its steps, interrupted, failed with its error, waiting, done),
    the share done and an ETA. Works during a run, after it was killed, and from any machine
    that reaches the store."""
    from posekit.pipeline.plan import build_plan
    from posekit.pipeline.status import study_status

    cfg = _resolve(args)
    store = _existing_store(args.store)
    status = study_status(build_plan(cfg), store)
    if args.json:
        print(json.dumps(status.to_dict(), indent=1, default=str))
    else:
        print(status.render())
    return 0


def cmd_config(args) -> int:
    """Print a profile as the YAML a user edits into their own study."""
    print(load_profile(args.profile).to_yaml(), end="")
    return 0


def _find(store: ArtifactStore, key: str, stages: list[str] | None = None):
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


def cmd_report(args) -> int:
    """Copy a study's report (Markdown, HTML, figures, tables as CSV and Parquet) to a folder.
    With --rebuild, build it instead with this posekit's report code from the artifacts an
    existing report node of the study read (a store written by an older posekit, whose keys
    this one does not reuse); nothing is recomputed or written to the store."""
    from posekit.pipeline.plan import build_plan

    cfg = _resolve(args)
    node = build_plan(cfg)[-1]
    out = Path(args.out)
    if args.rebuild is not None:
        store = _existing_store(args.store)
        return _rebuild_report(cfg, node, store, out, args)
    store = _existing_store(args.store)
    problem = store.manifest_problem(node.stage, node.key)
    if problem is not None:
        raise PosekitError(f"report {node.key} in {args.store}: {problem}; nothing copied")
    manifest = store.manifest(node.stage, node.key)
    if manifest is None:
        raise PosekitError(
            f"study {cfg.name} has no report in {args.store} for its current config and code "
            f"(key {node.key}); run `posekit run` first, or `--rebuild` from an older report"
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
    chosen = [name for name in manifest.files if _wanted(name, args.only)]
    blobs = {name: store.read_bytes(node.stage, node.key, name) for name in sorted(chosen)}
    out.mkdir(parents=True, exist_ok=True)
    for name, blob in blobs.items():
        (out / name).write_bytes(blob)
    print(f"report of {cfg.name} ({node.key}) copied to {out}")
    return 0


def _wanted(name: str, only: list[str] | None) -> bool:
    return not only or name.endswith(tuple(only))


def _rebuild_report(cfg: StudyConfig, node, store: ArtifactStore, out: Path, args) -> int:
    import tempfile

    from posekit import report
    from posekit.report.rebuild import (
        newest_report,
        rebuild_notice,
        rebuilt_params,
        source_inputs,
    )

    if args.rebuild == NEWEST:
        source = newest_report(store, node.params)
    else:
        source = _rebuild_source(store, args.rebuild)
    inputs = source_inputs(node.params, source)
    study = ["--profile", args.profile] if args.profile else [args.config] if args.config else []
    command = ["posekit", "report", *study, "--store", str(args.store), "--out", str(out)]
    params = rebuilt_params(node.params, shlex.join([*command, "--rebuild", source.key]))
    made = _writable_folder(out)  # before the build: a bad --out fails before any figure is drawn
    print(f"rebuilding the report of {cfg.name} from report {source.key} ({len(inputs)} inputs)")
    try:
        built = report.build_report(params, inputs, store, notice=rebuild_notice(params, source))
    except BaseException as failed:
        for folder in reversed(made):  # a failed build leaves no empty --out behind
            if not any(folder.iterdir()):
                folder.rmdir()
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
    with tempfile.TemporaryDirectory() as tmp:
        report.save(built, Path(tmp))
        for path in sorted(Path(tmp).iterdir()):
            if _wanted(path.name, args.only):
                (out / path.name).write_bytes(path.read_bytes())
    print(f"report of {cfg.name} rebuilt from {source.key} into {out}")
    return 0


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
    manifest = store.manifest(*_find(store, key, ["report"]))  # none, or ambiguous: it says
    assert manifest is not None  # keys() lists committed artifacts
    return manifest


def _writable_folder(out: Path) -> list[Path]:
    """Make ``out`` (and its parents) or fail with a PosekitError if files cannot go there.
    Returns the folders it made, outermost first."""
    made = [folder for folder in [*reversed(out.parents), out] if not folder.exists()]
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as failed:
        raise PosekitError(f"--out {out}: cannot write there ({failed.strerror})") from failed
    if not os.access(out, os.W_OK | os.X_OK):
        raise PosekitError(f"--out {out}: cannot write there (permission denied)")
    return made


def cmd_show(args) -> int:
    """Print an artifact's folder, its files and its manifest (an expert's model.zip is the
    file to give `posekit sweep --expert`)."""
    store = _existing_store(args.store)
    stage, key = _find(store, args.key)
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
        print(
            f"  {name:<{width}}  {record.get('bytes', 0):>12,} bytes  "
            f"sha256 {str(record.get('sha256', ''))[:16]}"
        )
    print(f"  {'manifest.json':<{width}}  (below; `--json` prints it alone)")
    print(json.dumps(data, indent=2, sort_keys=True))
    return 0


def cmd_ls(args) -> int:
    """List artifacts by stage."""
    store = _existing_store(args.store)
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
    store = _existing_store(args.store)
    other = None
    if args.against:
        other = _existing_store(args.against)
        if (other.fs.protocol, other.root) == (store.fs.protocol, store.root):
            raise PosekitError(f"--against {args.against!r} is the store being verified")
    damaged = checked = 0
    for stage in store.stages():
        for key in store.keys(stage):
            checked += 1
            bad = store.verify(stage, key)
            if bad:
                damaged += 1
                print(f"DAMAGED {stage}/{key}: {', '.join(bad)} at {store.url_of(stage, key)}")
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
    store = _existing_store(args.store)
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


def cmd_sweep(args) -> int:
    """Audit a pose reward without training: the dropout sweep on an expert's own rollouts."""
    from posekit.audit import audit_reward
    from posekit.keypoints import known_envs
    from posekit.reference import Reference
    from posekit.sb3zip import check_expert_files, load_expert

    for flag, value in (
        ("--episodes", args.episodes),
        ("--seeds", args.seeds),
        ("--reference-length", args.reference_length),
    ):
        if value < 1:
            raise PosekitError(f"{flag} must be >= 1, got {value}")
    if not (args.alpha > 0 and math.isfinite(args.alpha)):
        raise PosekitError(f"--alpha must be a finite number > 0, got {args.alpha}")
    if args.env not in known_envs():
        raise PosekitError(
            f"--env: unknown env {args.env!r}; known envs are {', '.join(known_envs())}"
        )
    try:
        sweep = SweepConfig(rules=args.rules, rates=args.rates, seeds=list(range(args.seeds)))
    except ValidationError as exc:
        names = {"rules": "--rules", "rates": "--rates", "seeds": "--seeds"}
        raise PosekitError(
            format_validation_error(exc, "sweep", heading="bad arguments:", names=names)
        ) from None
    if args.reference:
        folder = Path(args.reference)
        missing = [n for n in ("keypoints.parquet", "frames.parquet") if not (folder / n).is_file()]
        if missing:
            raise PosekitError(
                f"--reference {args.reference!r} has no {' or '.join(missing)} "
                "(give a posekit reference artifact's folder)"
            )
    vecnormalize = Path(args.vecnormalize) if args.vecnormalize else None
    check_expert_files(Path(args.expert), args.env, vecnormalize)  # without torch, before work
    expert = load_expert(Path(args.expert), args.env, vecnormalize)
    reference = None
    if args.reference:
        import pandas as pd

        folder = Path(args.reference)
        reference = Reference.from_tables(
            args.env,
            0,
            pd.read_parquet(folder / "keypoints.parquet"),
            pd.read_parquet(folder / "frames.parquet"),
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    reference, table = audit_reward(
        args.env,
        expert,
        reference,
        reference_length=args.reference_length,
        eval_seeds=[10_000 + i for i in range(args.episodes)],
        rules=sweep.rules,
        rates=sweep.rates,
        seeds=sweep.seeds,
        alpha=args.alpha,
    )
    table.to_parquet(out / "sweep.parquet", index=False)
    table.to_csv(out / "sweep.csv", index=False)
    reference.keypoint_table().to_parquet(out / "reference_keypoints.parquet", index=False)
    from posekit import report

    figure = report.sweep_figure(table, args.env)
    figure.savefig(out / "sweep.png", dpi=120, bbox_inches="tight")
    summary = table.groupby(["rule", "p"])["spearman"].mean().unstack("p")
    print(f"reference: {reference.length} frames (return {reference.env_return:.1f})")
    if not args.reference and reference.length < args.reference_length:
        why = "the expert fell" if reference.terminated else "its episode ended"
        print(
            f"warning: the reference is shorter than asked: {why} after {reference.length} "
            f"of the {args.reference_length} frames asked, so the sweep scores "
            f"{reference.length} frames",
            file=sys.stderr,
        )
    print(f"Spearman (mean over {len(sweep.seeds)} seeds), rows: rule, columns: p")
    print(summary.round(3).to_string())
    print(
        f"wrote {out / 'sweep.parquet'} and {out / 'sweep.png'} in {time.perf_counter() - t0:.1f} s"
    )
    return 0


def cmd_score(args) -> int:
    """Score a recorded keypoint track against a reference track, frame by frame (the coaching
    use case, offline): pose error and reward per frame, error per keypoint, a figure."""
    from posekit.phase import PhaseWindow
    from posekit.score import (
        ScoreOptions,
        align_tracks,
        load_score_config,
        parse_map,
        read_reference_artifact,
        read_track,
        score_tracks,
        write_score,
    )

    if (args.reference is None) == (args.reference_artifact is None):
        raise PosekitError(
            "give the reference as a file (REFERENCE) or as a study's reference artifact "
            "(--reference-artifact KEY [--store URL]), "
            + ("not both" if args.reference is not None else "one of them")
        )
    if args.store is not None and args.reference_artifact is None:
        raise PosekitError("--store is read only with --reference-artifact KEY")
    if args.reference_artifact is not None and args.reference_names:
        raise PosekitError("--reference-names is for a COCO JSON reference file, not an artifact")

    for flag, count in (("--phase-window", args.phase_window), ("--max-lag", args.max_lag)):
        if count is not None and count < 0:
            raise PosekitError(f"{flag} must be >= 0 frames, got {count}")
    if args.max_lag is not None and args.phase_window is None:
        raise PosekitError("--max-lag needs --phase-window (it bounds the phase-aligned index)")
    phase = None if args.phase_window is None else PhaseWindow(args.phase_window, args.max_lag)
    segment = None
    if args.scale is not None:
        ends = tuple(part.strip() for part in args.scale.split(","))
        if len(ends) != 2 or not all(ends) or ends[0] == ends[1]:
            raise PosekitError(f"--scale {args.scale!r}: expected two keypoint names, A,B")
        segment = (ends[0], ends[1])
    for flag, value in (("--alpha", args.alpha), ("--min-confidence", args.min_confidence)):
        if not math.isfinite(value) or value < 0 or (flag == "--alpha" and value == 0):
            bound = "> 0" if flag == "--alpha" else ">= 0"
            raise PosekitError(f"{flag} must be a finite number {bound}, got {value}")
    options = ScoreOptions(
        rule=args.rule,
        min_confidence=args.min_confidence,
        confidence_weighting=args.confidence_weighting,
        phase=phase,
        alpha=args.alpha,
        root=args.root,
        segment=segment,
    )
    config = load_score_config(args.config) if args.config else None
    mapping = dict(config.map) if config else {}
    mapping.update(parse_map(args.map))
    names = _names(args.names, "--names") or (config.names if config else None)
    reference_names = _names(args.reference_names, "--reference-names") or (
        config.reference_names if config else None
    )
    body_set = args.body_set or (config.body_set if config else None)
    if body_set is not None:
        from posekit.keypoints import keypoint_spec

        keypoint_spec(body_set)  # an unknown one fails here, before the files are read
    names_from = "--names" if args.names else f"names in {args.config}"
    track = read_track(args.track, names, names_from)
    reference_from = (
        "--reference-names" if args.reference_names else f"reference_names in {args.config}"
    )
    if args.reference_artifact is not None:
        store = _existing_store(args.store if args.store is not None else DEFAULT_STORE)
        reference = read_reference_artifact(store, args.reference_artifact)
    else:
        reference = read_track(args.reference, reference_names, reference_from)
    track, reference = align_tracks(track, reference, mapping, body_set)
    result = score_tracks(track, reference, options)  # every check passed: now write
    written = write_score(result, args.out)
    print(result.summary_text())
    print(f"wrote {', '.join(p.name for p in written)} to {Path(args.out)}")
    return 0


def _names(text: str | None, flag: str) -> list[str] | None:
    if text is None:
        return None
    names = [name.strip() for name in text.split(",")]
    if not all(names):
        raise PosekitError(f"{flag} {text!r}: expected comma-separated keypoint names, a,b,c")
    return names


def cmd_ui(args) -> int:
    """Start (or find) the local Prefect server that `posekit run` records to; print its URL."""
    from posekit.flows.server import ensure_server, stop_server

    if args.stop:
        print("stopped" if stop_server() else "no posekit-managed server is running")
        return 0
    url = ensure_server(for_ui=True)
    print(f"Prefect UI: {url.removesuffix('/api')}  (stop it with `posekit ui --stop`)")
    print(f"api: {url}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="posekit",
        description="Measure how pose-estimation errors corrupt dense imitation rewards, and "
        "what PPO learns from them. A study is a Prefect DAG of cached, content-addressed "
        "stages; reruns recompute only what changed.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help=cmd_run.__doc__, description=cmd_run.__doc__)
    _study_args(p)
    p.add_argument("--workers", type=int, help="worker processes (default: one per core)")
    p.add_argument(
        "--runner",
        default="process",
        choices=["process", "thread", "dask", "ray"],
        help="task runner: local worker processes (default), threads, a Dask "
        "cluster (prefect-dask) or a Ray cluster (prefect-ray)",
    )
    p.add_argument(
        "--address",
        metavar="ADDR",
        help="the cluster to run on with --runner dask (a scheduler, e.g. "
        "tcp://10.0.0.5:8786) or ray (e.g. ray://10.0.0.5:10001); a local cluster "
        "of --workers processes if not given",
    )
    p.add_argument(
        "--tensorboard",
        metavar="DIR",
        help="also write SB3's TensorBoard logs to DIR, one run per training node "
        "named after its cell (needs tensorboard; not part of any key)",
    )
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("status", help=cmd_status.__doc__, description=cmd_status.__doc__)
    _study_args(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_status)

    p = sub.add_parser("plan", help=cmd_plan.__doc__, description=cmd_plan.__doc__)
    _study_args(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument(
        "--verify",
        action="store_true",
        help="also check cached artifacts' sha256 (a damaged one will run)",
    )
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("report", help=cmd_report.__doc__, description=cmd_report.__doc__)
    _study_args(p)
    p.add_argument("--out", required=True, help="folder to copy the report files to")
    p.add_argument(
        "--only", nargs="+", metavar="EXT", help="only files ending so, e.g. --only .md .png .csv"
    )
    p.add_argument(
        "--rebuild",
        nargs="?",
        const=NEWEST,
        metavar="KEY",
        help="build the report with this posekit's report code from the inputs that report "
        "node KEY (a key prefix; default: the study's newest report in the store that "
        "matches) read, for a store an older posekit wrote; its input roles, budgets, "
        "reference length and episode counts must be this config's. Put the config before "
        "it, or write --rebuild=KEY",
    )
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("config", help=cmd_config.__doc__, description=cmd_config.__doc__)
    p.add_argument("--profile", required=True, choices=profile_names())
    p.set_defaults(func=cmd_config)

    for name, func in (("ls", cmd_ls), ("verify", cmd_verify)):
        p = sub.add_parser(name, help=func.__doc__, description=func.__doc__)
        p.add_argument(
            "--store",
            default=DEFAULT_STORE,
            help=STORE_HELP,
        )
        p.set_defaults(func=func)
    p.add_argument(
        "--against",
        metavar="URL",
        help="another store (folder or fsspec URL) whose copies of the same keys "
        "must hold the same content",
    )

    p = sub.add_parser("show", help=cmd_show.__doc__, description=cmd_show.__doc__)
    p.add_argument("key", help="an artifact key (or a unique prefix)")
    p.add_argument(
        "--store",
        default=DEFAULT_STORE,
        help=STORE_HELP,
    )
    p.add_argument("--json", action="store_true", help="print the manifest alone, as JSON")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("gc", help=cmd_gc.__doc__, description=cmd_gc.__doc__)
    p.add_argument("configs", nargs="*", help="study YAML files whose artifacts are kept")
    p.add_argument("--profile", action="append", default=[], help="a profile to keep")
    p.add_argument(
        "--store",
        default=DEFAULT_STORE,
        help=STORE_HELP,
    )
    p.add_argument("--dry-run", action="store_true", help="list, remove nothing")
    p.set_defaults(func=cmd_gc)

    p = sub.add_parser(
        "sweep",
        help=cmd_sweep.__doc__,
        description=(cmd_sweep.__doc__ or "")
        + (" Writes sweep.parquet/.csv (one row per rule x rate x seed) and sweep.png."),
    )
    p.add_argument("--env", required=True, help="gymnasium id, e.g. Walker2d-v5")
    p.add_argument("--expert", required=True, help="an SB3 PPO zip (posekit's or your own)")
    p.add_argument("--vecnormalize", help="the expert's VecNormalize statistics (.pkl)")
    p.add_argument(
        "--reference",
        help="a folder with keypoints.parquet and frames.parquet "
        "(a posekit reference artifact); default: collect one from the expert",
    )
    p.add_argument(
        "--reference-length",
        type=int,
        default=1000,
        help="frames of the reference collected from the expert, >= 1 "
        "(default %(default)s; fewer if the expert falls, with a warning)",
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=5,
        help="deterministic expert episodes, >= 1 (default %(default)s)",
    )
    sweep_defaults = SweepConfig()
    p.add_argument(
        "--rules",
        nargs="+",
        default=list(sweep_defaults.rules),
        choices=RULES,
        metavar="RULE",
        help=f"dropout rules, of {', '.join(RULES)} (default: {' '.join(sweep_defaults.rules)})",
    )
    p.add_argument(
        "--rates",
        nargs="+",
        type=float,
        default=list(sweep_defaults.rates),
        metavar="P",
        help="dropout rates, each in [0, 1] "
        f"(default: {' '.join(f'{r:g}' for r in sweep_defaults.rates)})",
    )
    p.add_argument(
        "--seeds", type=int, default=5, help="corruption seeds 0..N-1, N >= 1 (default %(default)s)"
    )
    p.add_argument(
        "--alpha",
        type=float,
        default=5.0,
        help="reward sharpness in exp(-alpha * error), > 0 (default %(default)s)",
    )
    p.add_argument("--out", default="sweep-out", help="output folder (default %(default)s)")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser(
        "score",
        help=cmd_score.__doc__,
        description=(cmd_score.__doc__ or "")
        + " Tracks are CSV or Parquet (columns frame, keypoint, x, y, or x, z as posekit stores"
        " keypoints, and optionally confidence) or COCO-style keypoint JSON (per frame,"
        " keypoints: [x, y, c, ...]; c = 0 is absent). The reference is a file or, with"
        " --reference-artifact KEY, a study's reference artifact in --store (its"
        " keypoints.parquet, checked against its manifest's sha256)."
        " A track keypoint is missing where its row is absent or its confidence is below"
        " --min-confidence; frame-number gaps are frames with every keypoint missing. The"
        " reference must hold every keypoint in every frame. Under --rule masked a frame with"
        " no visible keypoint is not scored: NaN error and reward, left out of the means."
        " Coordinates are used as given (pixels or metres, the same in both files): --root"
        " and --scale optionally normalise them. Writes per_frame.csv/.parquet,"
        " per_keypoint.csv/.parquet and score.png to --out; a malformed file exits with"
        " status 2, naming its rows and columns.",
    )
    p.add_argument("track", help="the recorded track: .csv, .parquet or COCO-style .json")
    p.add_argument(
        "reference",
        nargs="?",
        help="the reference track, in any of the same formats (or give --reference-artifact)",
    )
    p.add_argument(
        "--reference-artifact",
        metavar="KEY",
        help="instead of REFERENCE: a study's reference artifact, by its key or a unique "
        "prefix (`posekit ls` lists them), read from --store",
    )
    p.add_argument(
        "--store",
        help="with --reference-artifact: the "
        + STORE_HELP.replace("%(default)s", DEFAULT_STORE.replace("%", "%%")),
    )
    p.add_argument(
        "--map",
        action="append",
        default=[],
        metavar="TRACK_NAME=REFERENCE_NAME",
        help="rename a track keypoint to the reference's name (repeat it; TRACK_NAME= drops "
        "one); names not mapped keep theirs, and the two keypoint sets must then be equal",
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        help="a YAML or JSON file with any of: map (track name: reference name), names, "
        "reference_names, body_set; the options given here take precedence",
    )
    p.add_argument(
        "--names",
        metavar="A,B,C",
        help="the track's keypoint names, for COCO JSON (default: its categories[0].keypoints)",
    )
    p.add_argument(
        "--reference-names",
        metavar="A,B,C",
        help="the reference's keypoint names, for COCO JSON (default: its categories[0].keypoints)",
    )
    p.add_argument(
        "--body-set",
        metavar="ENV",
        help="check the reference's names against an env's keypoint bodies, e.g. Humanoid-v5 "
        "(and order the tables as its body set)",
    )
    p.add_argument(
        "--rule",
        default="masked",
        choices=RULES,
        help="missing keypoints: zero puts them at (0, 0), hold keeps the last value seen (the "
        "first seen before it is seen), masked leaves them out of a weighted mean over the "
        "visible ones (default %(default)s)",
    )
    p.add_argument(
        "--min-confidence",
        type=float,
        default=0.0,
        metavar="C",
        help="a keypoint whose confidence is below C is missing, >= 0 (default %(default)s: "
        "only absent keypoints are missing)",
    )
    p.add_argument(
        "--confidence-weighting",
        action="store_true",
        help="weight each keypoint by the track's confidence (the weighted-mean form; a "
        "zeroed keypoint weighs 1, a held one its held confidence)",
    )
    p.add_argument(
        "--phase-window",
        type=int,
        metavar="W",
        help="phase-aligned indexing: each frame is scored against the best-matching "
        "reference frame in [j, j + W] after the last matched j, W >= 0 (default: fixed "
        "indexing, track frame t against reference frame min(t, T-1))",
    )
    p.add_argument(
        "--max-lag",
        type=int,
        metavar="L",
        help="with --phase-window, keep the index within L frames of the frame count",
    )
    p.add_argument(
        "--alpha",
        type=float,
        default=5.0,
        help="reward sharpness in exp(-alpha * error), > 0, in 1/units² (default %(default)s)",
    )
    p.add_argument(
        "--root",
        metavar="NAME",
        help="optional: subtract this (reference-named) keypoint from every keypoint, per frame "
        "(a frame whose root is missing has every keypoint missing)",
    )
    p.add_argument(
        "--scale",
        metavar="A,B",
        help="optional: divide each track by its own median length of segment A-B "
        "(reference names), for bodies or cameras of different sizes",
    )
    p.add_argument("--out", default="score-out", help="output folder (default %(default)s)")
    p.set_defaults(func=cmd_score)

    p = sub.add_parser("ui", help=cmd_ui.__doc__, description=cmd_ui.__doc__)
    p.add_argument(
        "--stop", action="store_true", help="stop the server; returns once it has exited"
    )
    p.set_defaults(func=cmd_ui)
    return parser


def main(argv: list[str] | None = None) -> int:
    # Freeze the heap at exit so the interpreter's last full collections skip it (Prefect's
    # and pydantic's objects: about 0.8 s of every `posekit run` here, docs/performance.md);
    # every exit handler still runs and the operating system frees the memory.
    atexit.register(gc.freeze)
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except PosekitError as exc:
        print(f"posekit {args.command}: {exc}", file=sys.stderr)
        return 2
    except ValidationError as exc:
        message = format_validation_error(exc, "arguments", heading="invalid arguments:")
        print(f"posekit {args.command}: {message}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `posekit plan | head`: the reader left; not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
