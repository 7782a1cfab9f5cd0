"""Planning at scale: `posekit plan` of a 10,000-cell study against a half-filled store.

Builds a study config with ``--cells`` training cells (one env, Hopper-v5; ``--cells /
--seeds`` jitter conditions ``jitter sigma=0.001``, ``0.002``, ...; ``--seeds`` seeds), writes
it as YAML to a temporary folder, and fills a temporary :class:`ArtifactStore` with committed
fake artifacts: for every other cell its train, evaluate and align nodes, and the env's
expert, reference, expert evaluation and sweep nodes. Each fake artifact holds one tiny file
and the manifest :func:`posekit.pipeline.execute.execute` writes (cell, name, params, inputs,
code_version, seed, summary), at the node's (stage, key), so :func:`posekit.pipeline.decide.decide`
treats it as cached. About half the nodes are then cached; the other cells' nodes and the
report run (reason ``new``).

Then it times, ``--repeats`` times each:

* the whole command, end to end, in a subprocess (wall time):
  ``python -m posekit.flows.cli plan CONFIG --store STORE --json``; its JSON is checked (node count,
  exactly the expected nodes cached, about half);
* the interpreter start-up and imports alone
  (``python -c "import posekit.flows.cli, posekit.pipeline.plan"``), to show how much of the command
  is fixed cost;
* in this process: loading and validating the YAML (``load_config``), ``build_plan`` and
  ``decide`` on a fresh store object;

and, once, ``python -X importtime`` of the same imports: the slowest modules the command
imports (cumulative, i.e. with what they import), so a miss can be traced to its imports.

Run:  python bench/bench_plan.py [--cells 10000] [--seeds 100] [--repeats 3] [--keep]
Target: the CLI plan (median wall time) under 5 s at 10,000 cells.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from posekit.pipeline.config import StudyConfig
from posekit.pipeline.decide import decide
from posekit.pipeline.execute import manifest_fields
from posekit.pipeline.loading import load_config
from posekit.pipeline.plan import build_plan
from posekit.pipeline.store import ArtifactStore

ENV_ID = "Hopper-v5"
ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 5.0
#: stages of the env's own nodes (cached in full); "evaluate" of the expert is among them
ENV_STAGES = ("expert", "reference", "sweep")


def make_config(cells: int, seeds: int) -> StudyConfig:
    """``cells`` cells: one env, ``cells // seeds`` jitter conditions, ``seeds`` seeds."""
    if seeds < 1 or cells < seeds or cells % seeds:
        raise SystemExit(f"--cells ({cells}) must be a positive multiple of --seeds ({seeds})")
    if seeds > 10_000:
        raise SystemExit("--seeds must be <= 10000 (evaluation seeds start at 10000)")
    conditions = [f"jitter sigma={i / 1000:g}" for i in range(1, cells // seeds + 1)]
    data = {
        "name": "bench-plan",
        "envs": [ENV_ID],
        "experts": {ENV_ID: {"budget": 2048, "ppo": {"n_steps": 512, "n_epochs": 2}}},
        "reference": {"length": 40, "seed": 0},
        "seeds": list(range(seeds)),
        "ppo": {"n_steps": 256, "batch_size": 64, "n_epochs": 2},
        "groups": [{"name": "main", "budget": 512, "conditions": conditions}],
    }
    cfg = StudyConfig.from_dict(data, "bench config")
    assert len(cfg.cells()) == cells, (len(cfg.cells()), cells)
    return cfg


def commit_fake(store: ArtifactStore, node) -> None:
    """A committed artifact at the node's (stage, key) with the manifest ``execute`` writes."""
    with store.writer(node.stage, node.key) as out:
        out.file("fake.json").write_text('{"bench": true}')
        out.commit(**manifest_fields(node.spec()), summary={"fake": True})


def is_env_node(node) -> bool:
    return node.stage in ENV_STAGES or (node.stage == "evaluate" and "expert" in node.inputs)


def timed_subprocess(cmd: list[str]) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr}")
    return seconds, done


def import_breakdown(statement: str, depth: int = 3, top: int = 10) -> list[tuple[float, str]]:
    """The ``top`` slowest imports (cumulative seconds) at most ``depth`` levels deep."""
    done = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", statement],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    rows = []
    for line in done.stderr.splitlines():
        parts = line.removeprefix("import time:").split("|")
        if len(parts) != 3 or not parts[1].strip().isdigit():
            continue
        name = parts[2].rstrip()
        level = (len(name) - len(name.lstrip()) - 1) // 2
        if level <= depth:
            rows.append((int(parts[1]) / 1e6, "  " * level + name.strip()))
    return sorted(rows, reverse=True)[:top]


def fmt(values: list[float]) -> str:
    each = ", ".join(f"{v:.3f}" for v in values)
    return f"median {statistics.median(values):6.3f} s  (runs: {each})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, default=10_000, help="training cells")
    parser.add_argument("--seeds", type=int, default=100, help="seeds (cells / seeds conditions)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs of each part")
    parser.add_argument("--keep", action="store_true", help="keep the temporary folder")
    args = parser.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="bench-plan-"))
    try:
        t0 = time.perf_counter()
        cfg = make_config(args.cells, args.seeds)
        config_path = tmp / "study.yaml"
        config_path.write_text(cfg.to_yaml())
        t_config = time.perf_counter() - t0

        t0 = time.perf_counter()
        store_path = tmp / "store"
        store = ArtifactStore(store_path)
        nodes = build_plan(cfg)
        cached_cells = {c.label for c in cfg.cells()[::2]}
        to_cache = [n for n in nodes if is_env_node(n) or n.cell in cached_cells]
        for node in to_cache:
            commit_fake(store, node)
        t_fill = time.perf_counter() - t0
        expected_cached = {(n.stage, n.key) for n in to_cache}

        print(
            f"study: {len(cfg.cells())} cells ({len(cfg.groups[0].conditions)} conditions x "
            f"{len(cfg.seeds)} seeds on {ENV_ID}), {len(nodes)} nodes; config "
            f"{config_path.stat().st_size / 1e6:.2f} MB YAML, written in {t_config:.2f} s"
        )
        print(
            f"store: {len(to_cache)} committed fake artifacts "
            f"({len(cached_cells)} of {len(cfg.cells())} cells + {ENV_ID}'s own nodes), "
            f"filled in {t_fill:.1f} s, at {store_path}"
        )

        cli = [
            sys.executable,
            "-m",
            "posekit.flows.cli",
            "plan",
            str(config_path),
            "--store",
            str(store_path),
            "--json",
        ]
        statement = "import posekit.flows.cli, posekit.pipeline.plan"
        imports = [sys.executable, "-c", statement]
        t_cli, t_imports, t_load, t_build, t_decide = [], [], [], [], []
        output = ""
        for _ in range(args.repeats):
            seconds, done = timed_subprocess(cli)
            t_cli.append(seconds)
            output = done.stdout
            t_imports.append(timed_subprocess(imports)[0])

            t0 = time.perf_counter()
            loaded = load_config(config_path)
            t_load.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            planned = build_plan(loaded)
            t_build.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            decisions = decide(planned, ArtifactStore(store_path))
            t_decide.append(time.perf_counter() - t0)

        rows = json.loads(output)
        cached = {(r["stage"], r["key"]) for r in rows if r["status"] == "cached"}
        if len(rows) != len(nodes):
            raise SystemExit(f"CLI planned {len(rows)} nodes, expected {len(nodes)}")
        if cached != expected_cached:
            raise SystemExit(
                f"CLI says {len(cached)} cached, expected {len(expected_cached)} "
                f"({len(cached ^ expected_cached)} differ)"
            )
        share = len(cached) / len(rows)
        if not 0.45 <= share <= 0.55:
            raise SystemExit(f"{share:.1%} of nodes cached, expected about half")
        in_process_cached = sum(d.status == "cached" for d in decisions)
        if in_process_cached != len(cached):
            raise SystemExit(f"in-process decide: {in_process_cached} cached, CLI {len(cached)}")
        reasons = sorted({"; ".join(r["reasons"]) for r in rows if r["status"] == "run"})

        print(
            f"plan JSON: {len(rows)} nodes, {len(cached)} cached ({share:.1%}), "
            f"{len(rows) - len(cached)} to run (reasons: {', '.join(reasons)}), "
            f"{len(output) / 1e6:.1f} MB of JSON"
        )
        rest = [
            c - i - ld - b - d
            for c, i, ld, b, d in zip(t_cli, t_imports, t_load, t_build, t_decide)
        ]
        for label, values in (
            ("CLI `posekit plan --json` (subprocess, wall)", t_cli),
            ("  of which python start-up + imports", t_imports),
            ("  in process: load_config (YAML + validation)", t_load),
            (f"  in process: build_plan ({len(nodes)} nodes)", t_build),
            ("  in process: decide", t_decide),
            ("  the rest (CLI minus the above: JSON output...)", rest),
        ):
            print(f"{label:48s} {fmt(values)}")
        print(f"slowest imports of `{statement}` (cumulative, one -X importtime run):")
        for seconds, name in import_breakdown(statement):
            print(f"  {seconds:6.3f} s  {name}")
        median = statistics.median(t_cli)
        verdict = "MET" if median < TARGET_S else "MISSED"
        print(
            f"target CLI plan under {TARGET_S:.0f} s at {args.cells} cells "
            f"(median {median:.2f} s): {verdict}"
        )
    finally:
        if args.keep:
            print(f"kept {tmp}")
        else:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
