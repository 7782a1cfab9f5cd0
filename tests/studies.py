"""Small studies computed in this process, for the tests that read their artifacts.

``tests/conftest.py`` computes each once per session (the ``smoke_study`` and ``videos_study``
fixtures). Their stores are shared, so a test only reads them; one that changes a store works
on a copy (:func:`copy_store`: the files are small).
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any, NamedTuple

from posekit.pipeline.config import StudyConfig
from posekit.pipeline.decide import decide
from posekit.pipeline.execute import execute
from posekit.pipeline.plan import Node, build_plan
from posekit.pipeline.store import ArtifactStore

#: the smallest whole study on Hopper-v5: an expert of 256 steps, a 20-frame reference, one
#: clean cell of 64 steps, one evaluation episode, a one-rate sweep
TINY_STUDY: dict[str, Any] = {
    "name": "tiny",
    "envs": ["Hopper-v5"],
    "experts": {"Hopper-v5": {"budget": 256, "ppo": {"n_steps": 128, "n_epochs": 1}}},
    "reference": {"length": 20, "seed": 0},
    "seeds": [0],
    "ppo": {"n_steps": 64, "batch_size": 32, "n_epochs": 1},
    "groups": [{"name": "main", "budget": 64, "conditions": ["clean"]}],
    "evaluation": {"seeds": [10000]},
    "sweep": {"rules": ["zero"], "rates": [0.3], "seeds": [0]},
}

#: the tiny study at twice the sizes (an expert of 512 steps, a 30-frame reference, cells of
#: 256 steps with PPO rollouts of 128), for tests whose training must log and checkpoint
LARGER_TINY_SIZES: dict[str, Any] = {
    "experts": {"Hopper-v5": {"budget": 512, "ppo": {"n_steps": 256, "n_epochs": 1}}},
    "reference": {"length": 30, "seed": 0},
    "ppo": {"n_steps": 128, "batch_size": 64, "n_epochs": 1},
}


def tiny_study(**sections: Any) -> dict[str, Any]:
    """A copy of :data:`TINY_STUDY` with whole top-level sections replaced or added."""
    import copy

    return copy.deepcopy({**TINY_STUDY, **sections})


#: two envs, two conditions and 64x64 clips: the report's Videos section has something to show
ENVS = ["Hopper-v5", "Walker2d-v5"]
CONDITIONS = ["clean", "dropout-hold p=0.3"]
VIDEOS: dict[str, Any] = {
    "name": "videos",
    "envs": ENVS,
    "experts": {env: {"budget": 256, "ppo": {"n_steps": 128, "n_epochs": 1}} for env in ENVS},
    "reference": {"length": 20, "seed": 0},
    "seeds": [0],
    "ppo": {"n_steps": 64, "batch_size": 32, "n_epochs": 1},
    "groups": [{"name": "main", "budget": 128, "conditions": CONDITIONS}],
    "evaluation": {"seeds": [10000]},
    "sweep": {"rules": ["zero"], "rates": [0.3], "seeds": [0]},
    "videos": {"enabled": True, "width": 64, "height": 64},
}


class Study(NamedTuple):
    """A study computed into a store: every node of its plan, the report among them."""

    cfg: StudyConfig
    store: ArtifactStore
    nodes: list[Node]
    report: Node

    def of(self, stage: str) -> list[Node]:
        """The nodes of ``stage``, in plan order."""
        return [n for n in self.nodes if n.stage == stage]


def compute_study(cfg: StudyConfig, folder: Path) -> Study:
    """Every node of ``cfg`` that ``folder``'s store lacks computed in plan order (all of them
    into a new store)."""
    store = ArtifactStore(folder)
    nodes = build_plan(cfg)
    for d in decide(nodes, store):
        if d.status != "cached":
            execute(d.node.spec(), store)
    (report,) = [n for n in nodes if n.stage == "report"]
    return Study(cfg, store, nodes, report)


def copy_store(
    store: ArtifactStore, folder: Path, only: Iterable[tuple[str, str]] | None = None
) -> ArtifactStore:
    """A copy of the local ``store`` at ``folder``: all of it, or the artifacts ``only`` names
    as (stage, key) (no progress or failure records then)."""
    if only is None:
        shutil.copytree(store.root, folder)
    else:
        for stage, key in only:
            shutil.copytree(Path(store.root) / stage / key, folder / stage / key)
    return ArtifactStore(folder)


def files_of(store: ArtifactStore) -> dict[str, tuple[int, int]]:
    """Every file below the local ``store`` as (size, mtime in ns), by its relative path."""
    root = Path(store.root)
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in root.rglob("*")
        if p.is_file()
    }
