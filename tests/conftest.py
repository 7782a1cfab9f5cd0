"""Shared fixtures: short references on the real envs, and small studies computed once per
session whose stores the tests read (tests/studies.py)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from filelock import FileLock

from posekit.envs import ENVS
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.loading import load_profile
from posekit.pipeline.store import ArtifactStore
from posekit.policy import ActionReplay
from posekit.reference import Reference, collect_reference
from tests.studies import VIDEOS, Study, compute_study, copy_store, files_of

#: env id -> keypoint count
#: keypoints per env, as the registry gives them
NUM_KEYPOINTS = {env_id: len(profile.bodies) for env_id, profile in ENVS.items()}


def small_actions(env_id: str, length: int, seed: int = 123, scale: float = 0.1) -> np.ndarray:
    """Fixed random actions small enough that none of the three envs falls within 20 steps."""
    shape = gym.make(env_id).action_space.shape
    assert shape is not None
    return np.random.default_rng(seed).uniform(-scale, scale, (length, *shape))


@pytest.fixture(scope="session")
def short_reference():
    """``short_reference(env_id, length=20, seed=0)``: a cached reference of fixed small actions."""
    cache: dict[tuple[str, int, int], Reference] = {}

    def make(env_id: str, length: int = 20, seed: int = 0) -> Reference:
        key = (env_id, length, seed)
        if key not in cache:
            policy = ActionReplay(small_actions(env_id, length))
            cache[key] = collect_reference(gym.make(env_id), policy, seed=seed, length=length)
        return cache[key]

    return make


def _shared(study: Study) -> Iterator[Study]:
    """Yield ``study``; after the session, fail if any test changed a file of its store."""
    before = files_of(study.store)
    yield study
    after = files_of(study.store)
    changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    assert not changed, f"a test changed the shared {study.cfg.name} store: {changed[:5]}"


def _computed_once(tmp_path_factory, worker_id: str, name: str, cfg: StudyConfig) -> Study:
    """``cfg`` computed once per test run into a store every xdist worker reads: the first
    worker to get here computes it under a file lock, the others find it cached."""
    root = tmp_path_factory.getbasetemp()
    if worker_id != "master":  # the workers' temporary folders share their parent
        root = root.parent
    with FileLock(root / f"{name}.lock"):
        return compute_study(cfg, root / name / "store")


@pytest.fixture(scope="session")
def smoke_study(tmp_path_factory, worker_id) -> Iterator[Study]:
    """The smoke profile, every node computed once per test run (about 30 s on 2 cores).
    Shared: read it; to change it, take ``smoke_copy``."""
    yield from _shared(
        _computed_once(tmp_path_factory, worker_id, "smoke-study", load_profile("smoke"))
    )


@pytest.fixture
def smoke_copy(smoke_study, tmp_path: Path) -> ArtifactStore:
    """A copy of the smoke study's store, this test's to change."""
    return copy_store(smoke_study.store, tmp_path / "smoke-copy")


@pytest.fixture(scope="session")
def videos_study(tmp_path_factory, worker_id) -> Iterator[Study]:
    """The tiny study with clips (:data:`tests.studies.VIDEOS`: two envs, two conditions, a
    render node per evaluated cell), computed once per test run. Shared: read it."""
    cfg = StudyConfig.from_dict(VIDEOS)
    yield from _shared(_computed_once(tmp_path_factory, worker_id, "videos-study", cfg))


#: fixtures that run a whole study, train, or recompute plans in subprocesses: a test that
#: uses one is left out of the fast tier (``make test-fast``)
HEAVY_FIXTURES = frozenset(
    {"smoke_study", "smoke_copy", "videos_study", "baseline", "study", "quick", "user_expert"}
)


def pytest_collection_modifyitems(config, items):
    """Mark ``heavy`` what the fast tier leaves out: orchestration tests (a real Prefect
    server), and tests that use a :data:`HEAVY_FIXTURES` fixture."""
    for item in items:
        used = set(getattr(item, "fixturenames", ()))
        if "orchestration" in item.path.parts or used & HEAVY_FIXTURES:
            item.add_marker(pytest.mark.heavy)


#: the test modules that use ``smoke_run`` (a whole smoke study through the CLI, with the
#: Prefect server that recorded it): one xdist work unit, so it is run once
SMOKE_RUN_MODULES = frozenset(
    {
        "tests/orchestration/test_study_flow.py",
        "tests/orchestration/test_ui_browser.py",
    }
)


def pytest_xdist_make_scheduler(config, log):
    """``--dist loadscope`` (the default, pyproject.toml) with :data:`SMOKE_RUN_MODULES` as
    one scope; any other ``--dist`` is xdist's own."""
    if config.getoption("dist") != "loadscope":
        return None
    from xdist.scheduler import LoadScopeScheduling

    class Scheduling(LoadScopeScheduling):
        def _split_scope(self, nodeid: str) -> str:
            if nodeid.split("::", 1)[0] in SMOKE_RUN_MODULES:
                return "smoke_run"
            return super()._split_scope(nodeid)

    return Scheduling(config, log)
