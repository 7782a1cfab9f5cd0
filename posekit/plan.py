"""The study as a DAG of content-addressed nodes, and what a run would do with a given store.

Each node's key is the sha256 of its stage name, the stage's code version, its canonical
parameters and the keys of its inputs. Run-only options (log interval, checkpoint interval,
a user file's path) are kept out of the key. A node is *cached* when its artifact is in the
store and none of its inputs will run; otherwise it *runs*, for one or more reasons:
``new``, ``parameters changed``, ``code changed``, ``input changed`` (compared with the
newest artifact of the same cell in the store), or ``inputs rerun``.

Example:
    >>> from posekit.config import load_profile
    >>> nodes = build_plan(load_profile("smoke"))
    >>> sorted({n.stage for n in nodes})
    ['align', 'evaluate', 'expert', 'reference', 'report', 'sweep', 'train']
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from posekit.config import StudyConfig
from posekit.stages import STAGES, NodeSpec
from posekit.store import ArtifactStore, Manifest

__all__ = ["Node", "Decision", "build_plan", "decide", "canonical_json"]


def canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)


def content_key(stage: str, code_version: str, params: dict, inputs: dict[str, str]) -> str:
    payload = canonical_json(
        {"stage": stage, "code": code_version, "params": params, "inputs": inputs}
    )
    return hashlib.sha256(payload.encode()).hexdigest()[:24]


@dataclass(frozen=True, eq=False)
class Node:
    """One stage applied to one cell.

    :param cell: the node's stable identity within its stage (same across parameter changes)
    :param name: the task-run name shown in the Prefect UI
    :param params: canonical parameters (hashed into the key)
    :param options: run-only options (not hashed)
    :param inputs: upstream nodes by role
    """

    stage: str
    cell: str
    name: str
    params: dict[str, Any]
    inputs: dict[str, Node] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def code_version(self) -> str:
        return STAGES[self.stage].code_version

    @property
    def input_keys(self) -> dict[str, str]:
        return {role: node.key for role, node in self.inputs.items()}

    @property
    def key(self) -> str:
        cached = self.__dict__.get("_key")
        if cached is None:
            cached = content_key(self.stage, self.code_version, self.params, self.input_keys)
            object.__setattr__(self, "_key", cached)
        return cached

    def spec(self) -> NodeSpec:
        """The node without its upstream graph: what a worker needs to compute it."""
        return NodeSpec(self.stage, self.cell, self.name, self.key, self.code_version,
                        self.params, self.options, self.input_keys)  # fmt: skip


def _file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def build_plan(cfg: StudyConfig) -> list[Node]:
    """Every node of the study, in an order where inputs come before their users."""
    nodes: list[Node] = []
    reward = {"alpha": cfg.reward.alpha, "terminate_on_reference_end":
              cfg.reward.terminate_on_reference_end}  # fmt: skip
    run_opts = {"checkpoint_every": cfg.training.checkpoint_every,
                "log_every": cfg.training.log_every}  # fmt: skip
    report_entries: list[dict[str, Any]] = []
    report_inputs: dict[str, Node] = {}
    per_env: dict[str, dict[str, Node]] = {}

    for env in cfg.envs:
        ex = cfg.expert(env)
        if ex.path is not None:
            params = {"env": env, "source": "file", "sha256": _file_sha256(ex.path),
                      "vecnormalize_sha256": _file_sha256(ex.vecnormalize)
                      if ex.vecnormalize else None}  # fmt: skip
            options = {"path": str(ex.path),
                       "vecnormalize": str(ex.vecnormalize) if ex.vecnormalize else None}
        else:
            params = {"env": env, "source": "train", "budget": ex.budget, "seed": ex.seed,
                      "ppo": ex.ppo.model_dump(), "normalize": ex.normalize,
                      "norm_reward": ex.norm_reward}  # fmt: skip
            options = dict(run_opts)
        expert = Node("expert", env, f"expert {env}", params, {}, options)
        ref = Node("reference", env, f"reference {env}",
                   {"env": env, "seed": cfg.reference.seed, "length": cfg.reference.length},
                   {"expert": expert})  # fmt: skip
        weights = cfg.weights(env)
        eval_params = {"env": env, "eval_seeds": list(cfg.evaluation.seeds),
                       "alpha": reward["alpha"], "weights": weights,
                       "terminate_on_reference_end": reward["terminate_on_reference_end"]}
        expert_eval = Node("evaluate", f"{env} | expert", f"evaluate {env} | expert",
                           eval_params, {"expert": expert, "reference": ref})  # fmt: skip
        sweep = Node("sweep", env, f"sweep {env}",
                     {"env": env, "rules": list(cfg.sweep.rules),
                      "rates": [float(p) for p in cfg.sweep.rates],
                      "seeds": list(cfg.sweep.seeds), "alpha": reward["alpha"],
                      "weights": weights},
                     {"evaluation": expert_eval, "reference": ref})  # fmt: skip
        nodes += [expert, ref, expert_eval, sweep]
        per_env[env] = {"expert": expert, "reference": ref}
        report_inputs.update({f"expert/{env}": expert, f"reference/{env}": ref,
                              f"evaluate/{env} | expert": expert_eval, f"sweep/{env}": sweep})
        report_entries.append({"kind": "expert", "env": env, "source": params["source"],
                               "budget": params.get("budget")})  # fmt: skip

    for cell in cfg.cells():
        ref = per_env[cell.env]["reference"]
        weights = cfg.weights(cell.env)
        train = Node("train", cell.label, f"train {cell.label}",
                     {"env": cell.env, "condition": cell.condition, "seed": cell.seed,
                      "budget": cell.budget, "ppo": cell.ppo.model_dump(), "weights": weights,
                      **reward},
                     {"reference": ref}, {**run_opts, "label": cell.label})  # fmt: skip
        ev = Node("evaluate", cell.label, f"evaluate {cell.label}",
                  {"env": cell.env, "eval_seeds": list(cfg.evaluation.seeds),
                   "alpha": reward["alpha"], "weights": weights,
                   "terminate_on_reference_end": reward["terminate_on_reference_end"]},
                  {"train": train, "reference": ref})  # fmt: skip
        al = Node("align", cell.label, f"align {cell.label}",
                  {"env": cell.env, "condition": cell.condition, "seed": cell.seed,
                   "alpha": reward["alpha"], "weights": weights},
                  {"evaluation": ev, "reference": ref})  # fmt: skip
        nodes += [train, ev, al]
        report_inputs.update({f"evaluate/{cell.label}": ev, f"align/{cell.label}": al})
        report_entries.append({"kind": "cell", "label": cell.label, "group": cell.group,
                               "env": cell.env, "condition": cell.condition,
                               "seed": cell.seed, "budget": cell.budget})  # fmt: skip

    nodes.append(Node("report", cfg.name, f"report {cfg.name}",
                      {"study": cfg.name, "entries": report_entries,
                       "reference_length": cfg.reference.length,
                       "eval_episodes": len(cfg.evaluation.seeds)},
                      report_inputs))  # fmt: skip
    return nodes


@dataclass(frozen=True)
class Decision:
    """What a run would do with a node: ``cached`` or ``run``, and why."""

    node: Node
    status: str
    reasons: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {"stage": self.node.stage, "cell": self.node.cell, "name": self.node.name,
                "key": self.node.key, "status": self.status, "reasons": list(self.reasons)}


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
            manifest = store.manifest(stage, key)
            if manifest is None:
                continue
            ident = (stage, manifest.data.get("cell", ""))
            old = newest.get(ident)
            if old is None or manifest.data.get("created", "") > old.data.get("created", ""):
                newest[ident] = manifest
    return newest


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
        damaged = store.verify(node.stage, node.key) if have and verify else []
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
                if old.data.get("code_version") != node.code_version:
                    reasons.append("code changed")
                changed = sorted(k for k in {**old.params, **node.params}
                                 if old.params.get(k) != node.params.get(k))  # fmt: skip
                if changed:
                    reasons.append(f"parameters changed: {', '.join(changed)}")
                moved = sorted(r for r, k in node.input_keys.items() if old.inputs.get(r) != k)
                if moved:
                    reasons.append(f"input changed: {', '.join(moved)}")
                if not reasons:
                    reasons.append("new")
        runs.add(id(node))
        out.append(Decision(node, "run", tuple(reasons)))
    return out
