"""What a run would do with a study's nodes, given a store.

A node is *cached* when its artifact is in the store and none of its inputs will run;
otherwise it *runs*, for one or more reasons: ``new``, ``code changed``, ``library changed``,
``parameters changed``, ``input changed`` (compared with the newest artifact of the same
cell in the store), ``code version scheme changed`` (that artifact's key was made by an
older derivation), ``damaged`` or ``inputs rerun``.

Example:
    >>> import tempfile
    >>> from posekit.pipeline.loading import load_profile
    >>> from posekit.pipeline.plan import build_plan
    >>> from posekit.pipeline.store import ArtifactStore
    >>> nodes = build_plan(load_profile("smoke"))
    >>> decisions = decide(nodes, ArtifactStore(tempfile.mkdtemp()))
    >>> sorted({d.status for d in decisions}), decisions[0].reasons
    (['run'], ('new',))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from posekit.pipeline.codeversion import SCHEME
from posekit.pipeline.plan import Node
from posekit.pipeline.store import MANIFEST, ArtifactStore, Manifest

__all__ = ["Decision", "decide"]


@dataclass(frozen=True)
class Decision:
    """What a run would do with a node: ``cached`` or ``run``, and why."""

    node: Node
    status: str
    reasons: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "stage": self.node.stage,
            "cell": self.node.cell,
            "name": self.node.name,
            "key": self.node.key,
            "status": self.status,
            "reasons": list(self.reasons),
        }


def _previous(
    store: ArtifactStore, present: dict[str, set[str]], current: dict[str, set[str]]
) -> dict[tuple[str, str], Manifest]:
    """The newest manifest of every (stage, cell) among the store's artifacts (``present``,
    by stage) that are not the plan's own (``current``).

    A node that runs for want of its artifact has no artifact of its own key, and the
    plan's other nodes are other cells, so only the rest can be its previous version; a
    mostly cached store is then hardly read at all.
    """
    newest: dict[tuple[str, str], Manifest] = {}
    for stage, keys in present.items():
        for key in keys - current.get(stage, set()):
            if store.manifest_problem(stage, key) is not None:
                continue  # a damaged artifact tells nothing of what changed
            manifest = store.manifest(stage, key)
            if manifest is None:
                continue
            ident = (stage, manifest.data.get("cell", ""))
            old = newest.get(ident)
            if old is None or manifest.data.get("created", "") > old.data.get("created", ""):
                newest[ident] = manifest
    return newest


def _changes(old: Manifest, node: Node) -> list[str]:
    """Why ``node`` differs from ``old``, the newest artifact of its cell."""
    if old.data.get("code_scheme") != SCHEME:  # every key of the older scheme differs
        return ["code version scheme changed"]
    reasons = []
    if old.data.get("code_version") != node.code_version:
        reasons.append("code changed")
    was = old.data.get("libraries", {})
    for name, version in sorted(node.libraries.items()):
        if was.get(name) != version:
            reasons.append(f"library changed: {name} {was.get(name)} -> {version}")
    params = node.params.model_dump(mode="json")
    changed = sorted(k for k in old.params.keys() | params if old.params.get(k) != params.get(k))
    if changed:
        reasons.append(f"parameters changed: {', '.join(changed)}")
    moved = sorted(r for r, k in node.input_keys.items() if old.inputs.get(r) != k)
    if moved:
        reasons.append(f"input changed: {', '.join(moved)}")
    return reasons


def decide(nodes: list[Node], store: ArtifactStore, verify: bool = False) -> list[Decision]:
    """Whether each node is cached in ``store`` or will run, and the reasons it will run.

    :param verify: check every present artifact's files against its manifest's sha256; a
        damaged artifact runs again (reason ``damaged: FILES at PATH``)
    """
    present = {stage: set(store.keys(stage)) for stage in {n.stage for n in nodes}}
    previous: dict[tuple[str, str], Manifest] | None = None
    runs: set[int] = set()
    out = []
    for node in nodes:
        rerun_inputs = sorted(role for role, up in node.inputs.items() if id(up) in runs)
        have = node.key in present[node.stage]
        # an unreadable or malformed manifest is damaged whether or not files are checked
        broken = store.manifest_problem(node.stage, node.key) if have else None
        damaged = (
            [MANIFEST] if broken else store.verify(node.stage, node.key) if have and verify else []
        )
        if have and not rerun_inputs and not damaged:
            out.append(Decision(node, "cached"))
            continue
        reasons: list[str] = []
        if damaged:
            reasons.append(f"damaged: {', '.join(damaged)} at {store.path(node.stage, node.key)}")
        if have and rerun_inputs:
            reasons.append(f"inputs rerun: {', '.join(rerun_inputs)}")
        elif not have:
            if previous is None:
                current: dict[str, set[str]] = {}
                for n in nodes:
                    current.setdefault(n.stage, set()).add(n.key)
                previous = _previous(store, present, current)
            old = previous.get((node.stage, node.cell))
            if old is None:
                reasons.append("new")
            else:
                reasons += _changes(old, node) or ["new"]
        runs.add(id(node))
        out.append(Decision(node, "run", tuple(reasons)))
    return out
