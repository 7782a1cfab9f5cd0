"""The smoke, quick and paper plans are snapshot-tested: a change that invalidates caches
shows up in review, and a pure refactoring changes no key."""

import json

import pytest

from tests.snapshots.update import PROFILES, current, snapshot


@pytest.mark.parametrize("profile", PROFILES)
def test_the_plan_matches_the_checked_in_snapshot(profile):
    expected = json.loads(snapshot(profile).read_text())
    got = current(profile)
    changed = [(e["stage"], e["cell"]) for e, g in zip(expected, got) if e != g]
    assert got == expected, (
        f"{profile}: {len(changed)} node keys changed (e.g. {changed[:5]}); if intended, "
        "regenerate with `python -m tests.snapshots.update` and commit the snapshots"
    )
