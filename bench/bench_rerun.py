"""Nothing-changed rerun: wall time of a fully cached `posekit run`, and how much of it is
Prefect's own start-up.

Given a store that holds a finished study (``--store``, default the quick study's
``/work/runs/quick-store``, and ``--profile``, default ``quick``):

1. checks the plan is all cached, with the same check the flow makes
   (``python -m posekit.flows.cli plan --profile P --store S --json --verify``: every node
   ``cached``, none damaged); otherwise it stops with a clear message, because a rerun would
   then train;
2. finds the local Prefect server ``posekit run`` records to (``python -m posekit.flows.cli ui``
   starts or reuses it and prints ``api: URL``); every subprocess below gets that URL as
   ``PREFECT_API_URL``, so all of them talk to the same running server;
3. times, end to end in a subprocess (wall time, interpreter and Prefect start-up included),
   ``posekit run --profile P --store S``: once as a warm-up (reported as "first": OS file
   cache, server-side caches) unless ``--no-warmup``, then once more ("warm"); each must exit
   0, and the store must hold the same artifacts afterwards (nothing recomputed);
4. times Prefect's own start-up the same way: a subprocess that runs an empty Prefect
   ``@flow`` against the same API (first and warm), and ``python -c "import prefect"`` alone;

and prints the share of the warm `posekit run` spent outside Prefect's start-up:
``(posekit time - empty-flow time) / posekit time`` (posekit's own imports, planning with
``--verify``, the cached task runs, waiting for their records, and publishing).

Side effects: the runs record flow and task runs and result artifacts in the Prefect server
(as every `posekit run` does); the store is only read.

Run:  python bench/bench_rerun.py [--store /work/runs/quick-store] [--profile quick]
      [--no-warmup]
Target: the warm fully cached `posekit run` under 15 s in all (end to end).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 15.0
EMPTY_FLOW = """
from prefect import flow

@flow(name="bench-empty-flow")
def empty():
    return None

state = empty(return_state=True)
assert state.is_completed(), state
"""


def run(
    cmd: list[str], env: dict[str, str], timeout: float
) -> tuple[float, subprocess.CompletedProcess]:
    """Run ``cmd`` in the repository; (wall seconds, the finished process)."""
    t0 = time.perf_counter()
    try:
        done = subprocess.run(
            cmd, capture_output=True, text=True, cwd=ROOT, env=env, timeout=timeout
        )
    except subprocess.TimeoutExpired as exc:
        raise SystemExit(f"{' '.join(cmd)} did not finish within {timeout:.0f} s") from exc
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(
            f"{' '.join(cmd)} exited {done.returncode}:\n"
            f"{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
        )
    return seconds, done


def posekit_command() -> list[str]:
    """The installed ``posekit`` script next to this interpreter (else ``-m posekit.flows.cli``)."""
    script = Path(sys.executable).parent / "posekit"
    return [str(script)] if script.is_file() else [sys.executable, "-m", "posekit.flows.cli"]


def artifact_count(store_url: str) -> dict[str, int]:
    from posekit.pipeline.store import ArtifactStore

    store = ArtifactStore(store_url)
    return {stage: len(store.keys(stage)) for stage in store.stages()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--store", default="/work/runs/quick-store", help="a finished store")
    parser.add_argument("--profile", default="quick", help="the study profile of that store")
    parser.add_argument("--no-warmup", action="store_true", help="time one posekit run only")
    parser.add_argument("--timeout", type=float, default=600, help="per subprocess, seconds")
    args = parser.parse_args()

    env = {**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}
    cli = [sys.executable, "-m", "posekit.flows.cli"]

    # 1. the plan must be all cached (the flow plans with verify=True, so check the same)
    t_plan, done = run(
        cli + ["plan", "--profile", args.profile, "--store", args.store, "--json", "--verify"],
        env,
        args.timeout,
    )
    rows = json.loads(done.stdout)
    to_run = [r for r in rows if r["status"] != "cached"]
    if not rows or to_run:
        lines = [f"  {r['status']} {r['name']}: {'; '.join(r['reasons'])}" for r in to_run[:10]]
        more = f"\n  ... and {len(to_run) - 10} more" if len(to_run) > 10 else ""
        raise SystemExit(
            f"not a nothing-changed rerun: {len(to_run)} of {len(rows)} nodes of profile "
            f"{args.profile!r} would run against store {args.store!r} (it would compute, not "
            f"rerun); finish the study first.\n" + "\n".join(lines) + more
        )
    print(
        f"plan: all {len(rows)} nodes cached in {args.store} (profile {args.profile}; "
        f"`plan --json --verify` took {t_plan:.1f} s)"
    )

    # 2. the running server's API URL
    t_ui, done = run(cli + ["ui"], env, args.timeout)
    match = re.search(r"^api: (\S+)\s*$", done.stdout, re.MULTILINE)
    if match is None:
        raise SystemExit(f"`posekit ui` printed no 'api: URL' line:\n{done.stdout}")
    api_url = match.group(1)
    env["PREFECT_API_URL"] = api_url
    print(f"Prefect API: {api_url} (`posekit ui` took {t_ui:.1f} s)")

    # 3. the fully cached posekit run
    before = artifact_count(args.store)
    posekit = posekit_command() + ["run", "--profile", args.profile, "--store", args.store]
    runs = []
    for _ in range(1 if args.no_warmup else 2):
        seconds, done = run(posekit, env, args.timeout)
        found = re.search(r"finished in ([\d.]+) s \((\d+) task runs", done.stdout)
        runs.append((seconds, found))
    after = artifact_count(args.store)
    if after != before:
        raise SystemExit(f"the rerun changed the store: {before} -> {after}")

    # 4. Prefect's own start-up: an empty flow against the same server, and the import
    empty = [sys.executable, "-c", EMPTY_FLOW]
    t_empty = [run(empty, env, args.timeout)[0] for _ in range(1 if args.no_warmup else 2)]
    t_import = run([sys.executable, "-c", "import prefect"], env, args.timeout)[0]

    print(f"command: {' '.join(posekit)}  (PREFECT_API_URL={api_url})")
    for label, (seconds, found) in zip(("first", "warm") if len(runs) > 1 else ("only",), runs):
        inside = (
            f"; the flow itself {float(found.group(1)):.1f} s, {found.group(2)} task runs"
            if found
            else ""
        )
        print(f"posekit run ({label}): {seconds:6.2f} s wall{inside}")
    stages = ", ".join(f"{stage} {n}" for stage, n in after.items())
    print(f"store unchanged: {sum(after.values())} artifacts ({stages})")
    for label, seconds in zip(("first", "warm") if len(t_empty) > 1 else ("only",), t_empty):
        print(f"empty Prefect flow ({label}): {seconds:6.2f} s wall")
    print(f"`import prefect` alone: {t_import:6.2f} s wall")

    posekit_s, empty_s = runs[-1][0], t_empty[-1]
    share = (posekit_s - empty_s) / posekit_s
    print(
        f"outside Prefect's start-up: ({posekit_s:.2f} - {empty_s:.2f}) / {posekit_s:.2f} = "
        f"{share:.0%} of the {'warm ' if len(runs) > 1 else ''}posekit run"
    )
    verdict = "MET" if posekit_s < TARGET_S else "MISSED"
    first = f"; first run {runs[0][0]:.2f} s" if len(runs) > 1 else ""
    print(
        f"target fully cached posekit run under {TARGET_S:.0f} s in all "
        f"({posekit_s:.2f} s{first}): {verdict}"
    )


if __name__ == "__main__":
    main()
