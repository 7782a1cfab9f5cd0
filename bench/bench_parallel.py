"""Parallel efficiency: a grid of equal cells on the default workers against one process.

A study of ``--cells`` equal Hopper-v5 cells (clean, one seed each) shares one expert and
reference, computed first (a warm-up run, not timed). Then, from copies of that store:

- one process computes each cell's nodes (train, evaluate, align) in turn; their times sum
  to ``T_seq``;
- a bare ``concurrent.futures.ProcessPoolExecutor`` of one single-thread worker per core,
  no Prefect, computes the same cells, one job per cell (its train, evaluate and align in
  turn); its wall time from creating the pool to the last cell is ``T_pool``. It is what
  this machine gives when the same work runs in as many processes as cores: the floor under
  any orchestration here;
- ``posekit run`` (the Prefect flow on the default process pool, one worker per core)
  computes the same cells; ``T_par`` is the CLI's "finished in" time (the flow, including
  planning and the report, and the wait until the server has recorded its task runs), and
  the whole command's wall time is printed too.

Efficiency ratio = ``T_par / (T_seq / cores)``: 1.0 is perfect scaling. The bare pool's
ratio ``T_pool / (T_seq / cores)`` and ``T_par / T_pool`` (what the orchestration adds) are
printed beside it.

Run:  python bench/bench_parallel.py [--cells 4] [--budget 8192]
Target: ratio <= 1.15.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import yaml

from posekit.pipeline.decide import decide
from posekit.pipeline.execute import execute
from posekit.pipeline.loading import load_config
from posekit.pipeline.plan import build_plan
from posekit.pipeline.store import ArtifactStore


def config(folder: Path, seeds: list[int], budget: int) -> Path:
    data = {
        "name": "bench-parallel",
        "envs": ["Hopper-v5"],
        "experts": {"Hopper-v5": {"budget": 2048, "ppo": {"n_steps": 512, "n_epochs": 2}}},
        "reference": {"length": 200, "seed": 0},
        "seeds": seeds,
        "groups": [{"name": "main", "budget": budget, "conditions": ["clean"]}],
        "evaluation": {"seeds": [10000, 10001]},
        "sweep": {"rules": ["zero"], "rates": [0.3], "seeds": [0]},
        "training": {"log_every": budget},
    }
    path = folder / f"study-{len(seeds)}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def posekit(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}
    return subprocess.run(
        [sys.executable, "-m", "posekit.flows.cli", *args],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )


def _one_thread() -> None:
    import torch

    torch.set_num_threads(1)


def _compute(specs: list, store_url: str) -> None:
    store = ArtifactStore(store_url)
    for spec in specs:
        execute(spec, store)


def bare_pool(cells: list[list], store_url: str, workers: int) -> float:
    """Wall time of computing ``cells`` (lists of node specs) on a bare process pool."""
    t0 = time.perf_counter()
    with ProcessPoolExecutor(
        workers, mp_context=get_context("spawn"), initializer=_one_thread
    ) as pool:
        for future in [pool.submit(_compute, specs, store_url) for specs in cells]:
            future.result()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=4)
    ap.add_argument("--budget", type=int, default=8192, help="PPO steps per cell")
    args = ap.parse_args()
    cores = os.cpu_count() or 1
    folder = Path(tempfile.mkdtemp(prefix="posekit-bench-"))
    warm = folder / "warm"
    # warm-up: expert, reference and sweep, plus a cell of a seed outside the timed grid
    posekit("run", str(config(folder, [999], args.budget)), "--store", str(warm))
    seeds = list(range(args.cells))
    study = config(folder, seeds, args.budget)
    shutil.copytree(warm, folder / "seq")
    shutil.copytree(warm, folder / "pool")
    shutil.copytree(warm, folder / "par")

    store = ArtifactStore(folder / "seq")
    todo = [
        d.node
        for d in decide(build_plan(load_config(study)), store)
        if d.status == "run" and d.node.stage in ("train", "evaluate", "align")
    ]
    assert len(todo) == 3 * args.cells, [n.name for n in todo]
    t_seq = 0.0
    for node in todo:  # in plan order: each cell's train before its evaluate and align
        t0 = time.perf_counter()
        execute(node.spec(), store)
        t_seq += time.perf_counter() - t0
    print(f"one process: {len(todo)} nodes of {args.cells} cells in {t_seq:.1f} s")

    cells: dict[str, list] = {}
    for node in todo:
        cells.setdefault(node.cell, []).append(node.spec())
    t_pool = bare_pool(list(cells.values()), str(folder / "pool"), cores)
    print(f"bare process pool of {cores} workers: {t_pool:.1f} s")

    t0 = time.perf_counter()
    out = posekit("run", str(study), "--store", str(folder / "par"))
    wall = time.perf_counter() - t0
    t_par = float(re.search(r"finished in ([0-9.]+) s", out.stdout).group(1))
    ran = len(re.findall(r"computing (train|evaluate|align) ", out.stdout + out.stderr))
    print(
        f"posekit run on {cores} workers: flow {t_par:.1f} s, command {wall:.1f} s, "
        f"{ran} nodes computed"
    )
    ratio = t_par / (t_seq / cores)
    print(
        f"efficiency ratio T_par / (T_seq / {cores} cores) = {ratio:.3f} "
        f"(command wall time: {wall / (t_seq / cores):.3f}); the bare pool's: "
        f"{t_pool / (t_seq / cores):.3f}; T_par / T_pool = {t_par / t_pool:.3f}"
    )
    print(f"target ratio <= 1.15: {'MET' if ratio <= 1.15 else 'MISSED'}")
    shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
