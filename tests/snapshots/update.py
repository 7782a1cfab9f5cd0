"""Regenerate the smoke plan snapshot: ``python -m tests.snapshots.update``.

The snapshot lists (stage, cell, key) of every node of the smoke profile. A change to code
or parameters that invalidates cached artifacts changes keys here, so it shows up in review.
"""

from __future__ import annotations

import json
from pathlib import Path

from posekit.config import load_profile
from posekit.plan import build_plan

SNAPSHOT = Path(__file__).with_name("smoke_plan.json")


def current() -> list[dict[str, str]]:
    return [
        {"stage": n.stage, "cell": n.cell, "key": n.key} for n in build_plan(load_profile("smoke"))
    ]


if __name__ == "__main__":
    SNAPSHOT.write_text(json.dumps(current(), indent=1) + "\n")
    print(f"wrote {SNAPSHOT}")
