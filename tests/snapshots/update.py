"""Regenerate the plan snapshots: ``python -m tests.snapshots.update``.

Each snapshot lists (stage, cell, key) of every node of one profile (smoke, quick, paper).
A change to code or parameters that invalidates cached artifacts changes keys here, so it
shows up in review; a pure refactoring (moving or renaming definitions and modules) changes
none.
"""

from __future__ import annotations

import json
from pathlib import Path

from posekit.pipeline.loading import load_profile
from posekit.pipeline.plan import build_plan

PROFILES = ("smoke", "quick", "paper")


def snapshot(profile: str) -> Path:
    return Path(__file__).with_name(f"{profile}_plan.json")


def current(profile: str) -> list[dict[str, str]]:
    return [
        {"stage": n.stage, "cell": n.cell, "key": n.key} for n in build_plan(load_profile(profile))
    ]


if __name__ == "__main__":
    for name in PROFILES:
        snapshot(name).write_text(json.dumps(current(name), indent=1) + "\n")
        print(f"wrote {snapshot(name)}")
