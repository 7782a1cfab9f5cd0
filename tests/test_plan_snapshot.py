"""The smoke, quick and paper plans are snapshot-tested: a change that invalidates caches
shows up in review, and a pure refactoring changes no key."""

import json

import pytest

from tests.snapshots.update import PROFILES, current, snapshot


@pytest.mark.parametrize("profile", PROFILES)
def test_the_plan_matches_the_checked_in_snapshot(profile):
    expected = json.loads(snapshot(profile).read_text())
    got = current(profile)
    before = {(e["stage"], e["cell"]): e["key"] for e in expected}
    now = {(g["stage"], g["cell"]): g["key"] for g in got}
    changed = sorted(n for n in before.keys() & now.keys() if before[n] != now[n])
    new, gone = sorted(now.keys() - before.keys()), sorted(before.keys() - now.keys())
    assert got == expected, (
        f"{profile}: {len(changed)} node keys changed (e.g. {changed[:5]}), {len(new)} nodes "
        f"new (e.g. {new[:3]}), {len(gone)} gone (e.g. {gone[:3]}); if intended, regenerate "
        "with `python -m tests.snapshots.update` and commit the snapshots"
    )
