"""How far each evaluated policy of the paper study went, and how often it fell.

Run:  python docs/results/paper/outcomes.py STORE STUDY [--out DIR]

The paper study runs at commit 07f2e65, whose report has no distance or falls columns; main's
report has them (``posekit.evaluation.episode_outcomes``, docs/method.md "Evaluation and
alignment"), but main keys nodes by a newer code-version scheme, so main cannot reuse the
study's artifacts. This script computes those columns with main's functions from the
study's own stored artifacts, as main's report would: STUDY's newest report node in STORE
names the evaluate and reference artifacts it read (its manifest's inputs), and each
evaluation's ``states`` gives each episode's distance and fall.

Writes to ``--out`` (default: the current folder):

- ``outcomes_episodes.csv``: one row per evaluation episode (``label``, ``group``, ``env``,
  ``condition``, ``seed``, ``episode``, ``distance`` in metres, ``fell``);
- ``outcomes.csv``: per (group, env, condition), the distance over seeds (mean, ``ddof=1``
  std, the study's 95% percentile bootstrap interval: ``posekit.report.aggregate``) and the
  episodes that fell over all seeds' episodes (``falls`` of ``episodes``);
- ``outcomes_references.csv``: each env's reference distance over its frames;

and prints ``outcomes.csv`` as a Markdown table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd

from posekit.evaluation import episode_outcomes
from posekit.report.aggregate import KEY, aggregate
from posekit.report.formatting import mean_std
from posekit.report.tables import falls_text, with_falls


def report_manifest(store: Path, study: str) -> dict:
    """The newest report manifest of ``study`` in ``store``."""
    found = [
        m
        for m in (json.loads(p.read_text()) for p in store.glob("report/*/manifest.json"))
        if m.get("cell") == study
    ]
    if not found:
        raise SystemExit(f"no report of study {study!r} in {store}")
    return max(found, key=lambda m: m["created"])


def episodes(store: Path, manifest: dict) -> pd.DataFrame:
    rows = []
    for entry in manifest["params"]["cells"]:
        key = manifest["inputs"][f"evaluate/{entry['label']}"]
        folder = store / "evaluate" / key
        if not (folder / "states.parquet").exists():
            continue  # not evaluated (yet): the report lists it as missing
        outcomes = episode_outcomes(pd.read_parquet(folder / "states.parquet"))
        cell = {k: entry[k] for k in ("label", "group", "env", "condition", "seed")}
        rows.append(outcomes.assign(**cell))
    table = pd.concat(rows, ignore_index=True)
    first = ["label", "group", "env", "condition", "seed", "episode"]
    return table[[*first, "distance", "fell"]]


def by_condition(eps: pd.DataFrame) -> pd.DataFrame:
    cells = (
        eps.groupby(["label", *KEY, "seed"], sort=False)
        .agg(distance=("distance", "mean"), falls=("fell", "sum"), n_episodes=("fell", "size"))
        .reset_index()
        .assign(status="ok")
    )
    table = aggregate(cells, KEY, ("distance",))
    return with_falls(table, cells.astype({"falls": "Int64"}), KEY)


def references(store: Path, manifest: dict) -> pd.DataFrame:
    rows = []
    for role, key in manifest["inputs"].items():
        if role.startswith("reference/"):
            x = pd.read_parquet(store / "reference" / key / "frames.parquet")["qpos_0"]
            rows.append(
                {"env": role.split("/", 1)[1], "frames": len(x), "distance": x.iloc[-1] - x.iloc[0]}
            )
    return pd.DataFrame(rows)


def markdown(table: pd.DataFrame, refs: pd.DataFrame) -> str:
    lines = [
        "| env | group | condition | distance (m) | episodes that fell |",
        "|---|---|---|---|---|",
    ]
    falls = falls_text(table)
    for r, fell in zip(table.itertuples(), falls, strict=True):
        text = mean_std(
            r.distance_mean, r.distance_std, r.n_seeds, 2, r.distance_ci_low, r.distance_ci_high
        )
        lines.append(f"| {r.env} | {r.group} | {r.condition} | {text} | {fell} |")
    lines += ["", "| env | reference frames | reference distance (m) |", "|---|---|---|"]
    lines += [f"| {r.env} | {r.frames} | {r.distance:.2f} |" for r in refs.itertuples()]
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("store", type=Path, help="the study's store (a local folder)")
    ap.add_argument("study", help="the study's name (its config's name:, e.g. paper)")
    ap.add_argument("--out", type=Path, default=Path("."), help="where to write the CSVs")
    args = ap.parse_args()
    manifest = report_manifest(args.store, args.study)
    eps = episodes(args.store, manifest)
    table = by_condition(eps)
    refs = references(args.store, manifest)
    args.out.mkdir(parents=True, exist_ok=True)
    eps.to_csv(args.out / "outcomes_episodes.csv", index=False)
    table.to_csv(args.out / "outcomes.csv", index=False)
    refs.to_csv(args.out / "outcomes_references.csv", index=False)
    print(f"report {manifest['key']} of {args.study} ({manifest['created']})\n")
    print(markdown(table, refs))


if __name__ == "__main__":
    main()
