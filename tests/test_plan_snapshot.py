"""The smoke plan is snapshot-tested: a change that invalidates caches shows up in review."""

import json

from tests.snapshots.update import SNAPSHOT, current


def test_smoke_plan_matches_the_checked_in_snapshot():
    expected = json.loads(SNAPSHOT.read_text())
    got = current()
    changed = [(e["stage"], e["cell"]) for e, g in zip(expected, got) if e != g]
    assert got == expected, (
        f"{len(changed)} node keys changed (e.g. {changed[:5]}); if intended, regenerate with "
        "`python -m tests.snapshots.update` and commit the snapshot"
    )
