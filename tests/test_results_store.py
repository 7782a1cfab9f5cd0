"""docs/results/paper/store: the paper run's costly nodes, kept with the results, are intact."""

from __future__ import annotations

from posekit.pipeline.store import ArtifactStore
from tests.scripts import ROOT, load_script

KEPT = ROOT / "docs" / "results" / "paper" / "store"


def test_every_kept_artifact_matches_its_manifest_and_is_of_a_costly_stage():
    store = ArtifactStore(KEPT)
    costly = load_script("docs/results/paper/keep.py").COSTLY
    assert set(store.stages()) <= set(costly)
    for stage in store.stages():
        for key in store.keys(stage):
            assert store.verify(stage, key) == [], f"{stage}/{key}"
    # only committed artifacts, no staging folders, checkpoints or records
    folders = {p.relative_to(KEPT).parts[:2] for p in KEPT.rglob("*") if p.is_file()}
    assert folders == {(s, k) for s in store.stages() for k in store.keys(s)}
    size = sum(p.stat().st_size for p in KEPT.rglob("*") if p.is_file())
    assert size < 200e6, f"{size / 1e6:.0f} MB kept: more than the costly nodes should take"
