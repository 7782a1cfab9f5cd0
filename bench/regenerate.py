"""Regenerate a committed results folder from an empty store and compare every table.

    python bench/regenerate.py docs/results/quick                 # profile "quick"
    python bench/regenerate.py docs/results/paper --config walker.yaml --workers 1
    python bench/regenerate.py docs/results/quick --against /tmp/regen   # compare only

Runs ``posekit run`` into a new, empty store (``--store``, default a temporary folder), copies
the report's CSV tables out with ``posekit report --only .csv``, and compares each with the
committed CSV of the same name, cell by cell as text. It names the first table and row that
differ and exits 1, or says that every table is identical and exits 0. Wall time is printed,
so the README can quote it.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def first_difference(committed: Path, regenerated: Path) -> str | None:
    """Where two CSV files first differ (header or row, with both versions), or None."""
    with open(committed, newline="") as a, open(regenerated, newline="") as b:
        old, new = list(csv.reader(a)), list(csv.reader(b))
    for i, (x, y) in enumerate(zip(old, new, strict=False)):
        if x != y:
            where = "header" if i == 0 else f"row {i}"
            columns = old[0] if old else []
            cells = [
                f"{columns[j] if j < len(columns) else j}: {p!r} -> {q!r}"
                for j, (p, q) in enumerate(zip(x, y, strict=False))
                if p != q
            ]
            return f"{where}: " + ("; ".join(cells) or f"{x} -> {y}")
    if len(old) != len(new):
        return f"{len(old) - 1} rows committed, {len(new) - 1} regenerated"
    return None


def compare(committed: Path, regenerated: Path) -> list[str]:
    """Every difference between the CSV tables of two folders, one line each."""
    old = {p.name for p in committed.glob("*.csv")}
    new = {p.name for p in regenerated.glob("*.csv")}
    problems = [f"{name}: only in {committed}" for name in sorted(old - new)]
    problems += [f"{name}: only in {regenerated}" for name in sorted(new - old)]
    for name in sorted(old & new):
        diff = first_difference(committed / name, regenerated / name)
        if diff is not None:
            problems.append(f"{name}: {diff}")
    return problems


def posekit(*args: str) -> None:
    cmd = [sys.executable, "-m", "posekit.flows.cli", *args]
    print("$ posekit " + " ".join(args), flush=True)
    done = subprocess.run(cmd, check=False)
    if done.returncode != 0:
        raise SystemExit(f"posekit {args[0]} failed with exit status {done.returncode}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("results", type=Path, help="the committed results folder")
    parser.add_argument("--profile", help="the study's profile (default: the folder's name)")
    parser.add_argument("--config", help="the study's YAML instead of a profile")
    parser.add_argument("--store", type=Path, help="the store to regenerate into (must be empty)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--against", type=Path, help="only compare with this folder of CSVs")
    args = parser.parse_args(argv)
    if not args.results.is_dir():
        parser.error(f"{args.results} is not a folder")
    if args.against is not None:
        out = args.against
    else:
        store = args.store or Path(tempfile.mkdtemp(prefix="posekit-regenerate-"))
        if store.exists() and any(store.iterdir()):
            parser.error(f"the store {store} is not empty: regenerate into an empty one")
        study = [args.config] if args.config else ["--profile", args.profile or args.results.name]
        t0 = time.perf_counter()
        posekit("run", *study, "--store", str(store), "--workers", str(args.workers))
        seconds = time.perf_counter() - t0
        out = store.parent / f"{store.name}-tables"
        posekit("report", *study, "--store", str(store), "--out", str(out), "--only", ".csv")
        print(f"regenerated {args.results} in {seconds:.0f} s of wall time into {store}")
    problems = compare(args.results, out)
    tables = len(list(args.results.glob("*.csv")))
    if problems:
        print(f"{len(problems)} of {tables} tables differ from {args.results}:")
        for line in problems:
            print(f"  {line}")
        return 1
    print(f"all {tables} tables of {args.results} are identical to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
