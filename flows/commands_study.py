"""The study commands: ``posekit run``, ``plan``, ``status`` and ``config``, and ``ui`` (the
Prefect server that ``run`` records to)."""

from __future__ import annotations

import importlib.util
import json
import os
import sys
import time
from collections import Counter
from pathlib import Path

from posekit.errors import PosekitError
from posekit.flows.commands_common import (
    DEFAULT_PROFILE,
    existing_store,
    open_store,
    resolve_study,
)
from posekit.pipeline.loading import load_profile
from posekit.pipeline.store import absolute_url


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
    from posekit.pipeline.decide import decide
    from posekit.pipeline.plan import build_plan

    cfg = resolve_study(args)
    if args.workers is not None and args.workers < 1:
        raise PosekitError(f"--workers must be >= 1, got {args.workers}")
    tensorboard = _tensorboard_folder(args.tensorboard) if args.tensorboard else None
    store_url = absolute_url(args.store)  # the flow run records where the store is
    store = open_store(store_url)
    nodes = build_plan(cfg)
    if any(d.status == "run" for d in decide(nodes, store)):
        store.check_writable()  # a fully cached run only reads: a read-only store will do
    api_url = os.environ.get("PREFECT_API_URL")
    own_server = not api_url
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
    config_path = str(Path(args.config).resolve()) if args.config else None
    profile = None if config_path else (args.profile or DEFAULT_PROFILE)
    print(
        f"study {cfg.name}: "
        + (f"config {config_path}" if config_path else f"profile {profile}")
        + f", store {store_url}"
    )
    runner = {"workers": args.workers, "runner": args.runner, "address": args.address}
    state = study(
        profile=profile,
        config_path=config_path,
        store_url=store_url,
        **runner,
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
        f"({len(runs)} task runs recorded at {api_url.removesuffix('/api')}"
        + (
            ", a local server that keeps running for the UI: `posekit ui --stop` stops it)"
            if own_server
            else ")"
        )
    )
    if str(report).endswith("report.md"):
        page = "the report with its clips (HTML)" if cfg.videos.enabled else "the report (HTML)"
        print(f"{page}: {str(report).removesuffix('report.md')}report.html")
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


#: a changed-input reason naming more inputs than this is counted by stage instead
LISTED_INPUTS = 4


def _brief(reason: str) -> str:
    """``reason`` as one plan line shows it: a report's "input changed" over many inputs
    (``align/Hopper-v5 | clean | seed 0 | main, ...``) is counted by stage."""
    head, sep, listed = reason.partition(": ")
    roles = listed.split(", ")
    if head != "input changed" or not sep or len(roles) <= LISTED_INPUTS:
        return reason
    by_stage = Counter(role.split("/", 1)[0] for role in roles)
    counted = ", ".join(f"{n} {stage}" for stage, n in sorted(by_stage.items()))
    return f"{len(roles)} inputs changed: {counted} (`--json` names them)"


def cmd_plan(args) -> int:
    """List every node with its key, and whether it is cached or will run, and why."""
    from posekit.pipeline.decide import decide
    from posekit.pipeline.plan import build_plan

    cfg = resolve_study(args)
    store = open_store(args.store)
    decisions = decide(build_plan(cfg), store, verify=args.verify)
    if args.json:
        print(json.dumps([d.to_dict() for d in decisions], indent=1))
        return 0
    for d in decisions:
        why = f"  ({'; '.join(_brief(r) for r in d.reasons)})" if d.reasons else ""
        print(f"{d.status:6} {d.node.stage:9} {d.node.key}  {d.node.cell}{why}")
    n_run = sum(d.status == "run" for d in decisions)
    where = f"in {store.url}"
    if not store.fs.exists(store.root):
        where += " (no store there yet: is --store the one you meant?)"
    print(f"{len(decisions)} nodes: {n_run} to run, {len(decisions) - n_run} cached, {where}")
    return 0


def cmd_status(args) -> int:
    """Where a study stands, from its store alone (no Prefect server): every node not cached
    with its state (running with its steps, interrupted, failed with its error, waiting, done),
    the share done and an ETA. Works during a run, after it was killed, and from any machine
    that reaches the store."""
    from posekit.pipeline.plan import build_plan
    from posekit.pipeline.status import study_status

    cfg = resolve_study(args)
    store = existing_store(args.store)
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
