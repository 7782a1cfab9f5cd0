"""The study as a DAG of content-addressed nodes.

Each node's key is the sha256 of its stage name, the stage's code version
(:mod:`posekit.pipeline.codeversion`), the versions of the libraries that change its numbers, its
canonical parameters and the keys of its inputs. Run-only options (log interval, checkpoint
interval, a user file's path) are kept out of the key. What a run would do with these nodes
in a given store is :func:`posekit.pipeline.decide.decide`.

Example:
    >>> from posekit.pipeline.loading import load_profile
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

import posekit
from posekit.corruption.base import binds_to
from posekit.pipeline.codeversion import SCHEME
from posekit.pipeline.config import ExpertConfig, StudyConfig
from posekit.pipeline.execute import NodeSpec
from posekit.pipeline.loading import load_profile, profile_names
from posekit.pipeline.params import (
    CONFIG_FILE,
    AlignParams,
    CellEntry,
    DetectParams,
    EvaluateParams,
    ExpertEntry,
    ExpertParams,
    Observe,
    ReferenceParams,
    RenderParams,
    ReportParams,
    RunOptions,
    SelectionParams,
    StageParams,
    SweepParams,
    TrainParams,
)
from posekit.pipeline.stages import STAGES

__all__ = ["Node", "build_plan", "canonical_json", "content_key", "KEY_DIGITS", "is_key_text"]


#: the characters of an artifact key (:func:`content_key`'s hex digest)
KEY_DIGITS = "0123456789abcdef"


def is_key_text(text: object) -> bool:
    """Whether ``text`` could be a key or a key's prefix: a non-empty string of
    :data:`KEY_DIGITS` (so no path can hide in it)."""
    return isinstance(text, str) and bool(text) and set(text) <= set(KEY_DIGITS)


def canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=str)


def content_key(
    stage: str,
    code_version: str,
    params: dict[str, Any],
    inputs: dict[str, str],
    libraries: dict[str, str],
) -> str:
    """The sha256 (24 hex digits) of everything that decides an artifact's content."""
    payload = {
        "stage": stage,
        "scheme": SCHEME,
        "code": code_version,
        "libraries": libraries,
        "params": params,
        "inputs": inputs,
    }
    return hashlib.sha256(canonical_json(payload).encode()).hexdigest()[:24]


@dataclass(frozen=True, eq=False)
class Node:
    """One stage applied to one cell; its parameters and input roles are checked on creation.

    :param cell: the node's stable identity within its stage (same across parameter changes)
    :param name: the task-run name shown in the Prefect UI
    :param params: the stage's typed parameters (hashed into the key)
    :param inputs: upstream nodes by role
    :param options: run-only options (not hashed)
    """

    stage: str
    cell: str
    name: str
    params: StageParams
    inputs: dict[str, Node] = field(default_factory=dict)
    options: RunOptions = field(default_factory=RunOptions)

    def __post_init__(self) -> None:
        STAGES[self.stage].check(self.name, self.params, set(self.inputs))

    @property
    def code_version(self) -> str:
        return STAGES[self.stage].node_code_version(self.params)

    @property
    def libraries(self) -> dict[str, str]:
        return STAGES[self.stage].library_versions

    @property
    def input_keys(self) -> dict[str, str]:
        return {role: node.key for role, node in self.inputs.items()}

    @property
    def key(self) -> str:
        cached = self.__dict__.get("_key")
        if cached is None:
            cached = content_key(
                self.stage,
                self.code_version,
                self.params.model_dump(mode="json"),
                self.input_keys,
                self.libraries,
            )
            object.__setattr__(self, "_key", cached)
        return cached

    def spec(self) -> NodeSpec:
        """The node without its upstream graph: what a worker needs to compute it."""
        return NodeSpec(
            self.stage,
            self.cell,
            self.name,
            self.key,
            self.code_version,
            self.params,
            self.options,
            self.input_keys,
            self.libraries,
        )


def _file_sha256(path: Path) -> str:
    with open(path, "rb") as f:  # in chunks: a user's file is bounded, not small
        return hashlib.file_digest(f, "sha256").hexdigest()


def _selection(expert: ExpertConfig, reference_length: int) -> SelectionParams | None:
    """How the expert's training run is evaluated to pick the expert, if it is."""
    n = expert.selection.evaluations
    if n == 0:
        return None
    return SelectionParams(
        every=max(1, expert.budget // n),
        seeds=list(expert.selection.seeds),
        max_steps=reference_length,
    )


def _command(cfg: StudyConfig) -> str:
    """The command that regenerates a study: its profile's, or the one that runs the config
    its report saves (:data:`CONFIG_FILE`)."""
    if cfg.name in profile_names() and load_profile(cfg.name) == cfg:
        return f"posekit run --profile {cfg.name}"
    edited = f", edited from the {cfg.name} profile" if cfg.name in profile_names() else ""
    return f"posekit run {CONFIG_FILE}  # the study config{edited}, saved beside this report"


def build_plan(cfg: StudyConfig) -> list[Node]:
    """Every node of the study, in an order where inputs come before their users."""
    nodes: list[Node] = []
    alpha, until_end = cfg.reward.alpha, cfg.reward.terminate_on_reference_end
    run_opts = RunOptions(
        checkpoint_every=cfg.training.checkpoint_every, log_every=cfg.training.log_every
    )
    experts: list[ExpertEntry] = []
    cells: list[CellEntry] = []
    report_inputs: dict[str, Node] = {}
    references: dict[str, Node] = {}
    detects: dict[str, Node] = {}
    rendered: set[tuple[str, str, str]] = set()
    clips: list[str] = []
    eval_seeds = list(cfg.evaluation.seeds)

    def evaluation(env: str, observe: Observe = "plain") -> EvaluateParams:
        """The clean evaluation of an expert or a cell of ``env`` (the same for both)."""
        return EvaluateParams(
            env=env,
            eval_seeds=eval_seeds,
            alpha=alpha,
            weights=cfg.weights(env),
            terminate_on_reference_end=until_end,
            observe=observe,
        )

    def expert_side(
        env: str, tag: str, params: ExpertParams, options: RunOptions, reference: ReferenceParams
    ) -> tuple[Node, Node, Node]:
        """An expert of ``env`` (``tag`` names it), its reference and their clean evaluation,
        added to the plan and to the report's inputs."""
        expert = Node("expert", tag, f"expert {tag}", params, {}, options)
        ref = Node("reference", tag, f"reference {tag}", reference, {"expert": expert})
        ev = Node(
            "evaluate",
            f"{tag} | expert",
            f"evaluate {tag} | expert",
            evaluation(env),
            {"expert": expert, "reference": ref},
        )
        nodes.extend((expert, ref, ev))
        references[tag] = ref
        report_inputs.update(
            {f"expert/{tag}": expert, f"reference/{tag}": ref, f"evaluate/{tag} | expert": ev}
        )
        return expert, ref, ev

    for env in cfg.envs:
        ex = cfg.expert(env)
        if ex.path is not None:
            from posekit.sb3zip import zip_algo

            params = ExpertParams(
                env=env,
                source="file",
                algo=zip_algo(ex.path),
                sha256=_file_sha256(ex.path),
                vecnormalize_sha256=_file_sha256(ex.vecnormalize) if ex.vecnormalize else None,
            )
            options = RunOptions(
                path=str(ex.path), vecnormalize=str(ex.vecnormalize) if ex.vecnormalize else None
            )
        else:
            params = ExpertParams(
                env=env,
                source="train",
                budget=ex.budget,
                seed=ex.seed,
                algo=ex.algo,
                ppo=ex.ppo if ex.algo == "ppo" else None,
                sac=ex.sac if ex.algo == "sac" else None,
                normalize=ex.normalize,
                norm_reward=ex.norm_reward,
                selection=_selection(ex, cfg.reference.length),
            )
            options = run_opts
        reference = ReferenceParams(env=env, seed=cfg.reference.seed, length=cfg.reference.length)
        expert, ref, expert_eval = expert_side(env, env, params, options, reference)
        weights = cfg.weights(env)
        sweep = Node(
            "sweep",
            env,
            f"sweep {env}",
            SweepParams(
                env=env,
                rules=list(cfg.sweep.rules),
                rates=[float(p) for p in cfg.sweep.rates],
                seeds=list(cfg.sweep.seeds),
                camera_rates=[float(hz) for hz in cfg.sweep.camera_rates],
                alpha=alpha,
                weights=weights,
            ),
            {"evaluation": expert_eval, "reference": ref},
        )
        nodes.append(sweep)
        if cfg.detector is not None and env in cfg.detector_envs:
            d = cfg.detector
            detect = Node(
                "detect",
                env,
                f"detect {env}",
                DetectParams(
                    env=env,
                    width=d.width,
                    height=d.height,
                    fps=d.fps,
                    mode=d.mode,
                    plane=d.plane,
                    visibility_threshold=d.visibility_threshold,
                    episodes=d.episodes,
                    max_frames=d.max_frames,
                    shadows=d.shadows,
                    alignment_seeds=list(d.alignment_seeds),
                    replay_blocks=list(d.replay_blocks),
                    alpha=alpha,
                    weights=weights,
                ),
                {"evaluation": expert_eval, "reference": ref},
            )
            nodes.append(detect)
            detects[env] = detect
            report_inputs[f"detect/{env}"] = detect
        report_inputs[f"sweep/{env}"] = sweep
        entry = ExpertEntry(
            env=env,
            source=params.source,
            budget=params.budget,
            seed=params.seed,
            algo=params.algo,
            deviation=ex.deviation,
        )
        experts.append(entry)
        for seed in cfg.expert_seeds(env):
            # another expert trained the same way, with another training seed
            tag = f"{env} | expert seed {seed}"
            expert_side(env, tag, params.model_copy(update={"seed": seed}), options, reference)
            experts.append(entry.model_copy(update={"seed": seed, "other": True}))

    for cell in cfg.cells():
        tag = (
            cell.env if cell.expert_seed is None else f"{cell.env} | expert seed {cell.expert_seed}"
        )
        ref = references[tag]
        weights = cfg.weights(cell.env)
        condition = cell.condition
        # a condition bound to the estimator's measurement reads the env's detect node
        measured = "detector" in binds_to(condition.corruption)
        detector = {"detector": detects[cell.env]} if measured else {}
        train = Node(
            "train",
            cell.label,
            f"train {cell.label}",
            TrainParams(
                env=cell.env,
                condition=condition,
                seed=cell.seed,
                budget=cell.budget,
                ppo=cell.ppo,
                weights=weights,
                alpha=alpha,
                terminate_on_reference_end=until_end,
                phase=cell.reward.phase,
                camera_hz=cell.reward.camera_hz,
                hybrid=cell.reward.hybrid,
                observe=cell.observe,
            ),
            {"reference": ref, **detector},
            run_opts.model_copy(update={"label": cell.label}),
        )
        ev = Node(
            "evaluate",
            cell.label,
            f"evaluate {cell.label}",
            evaluation(cell.env, cell.observe),
            {"train": train, "reference": ref},
        )
        al = Node(
            "align",
            cell.label,
            f"align {cell.label}",
            AlignParams(
                env=cell.env,
                condition=condition,
                seed=cell.seed,
                alpha=alpha,
                weights=weights,
                phase=cell.reward.phase,
                camera_hz=cell.reward.camera_hz,
            ),
            {"evaluation": ev, "reference": ref, **detector},
        )
        nodes += [train, ev, al]
        first = (cell.group, cell.env, condition.text()) not in rendered
        if cfg.videos.enabled and first:
            rendered.add((cell.group, cell.env, condition.text()))
            clip = Node(
                "render",
                cell.label,
                f"render {cell.label}",
                RenderParams(
                    env=cell.env,
                    caption=f"{condition.text()} (seed {cell.seed}, {cell.group})",
                    width=cfg.videos.width,
                    height=cfg.videos.height,
                    fps=cfg.videos.fps,
                    shadows=cfg.videos.shadows,
                ),
                {"evaluation": ev, "reference": ref},
            )
            nodes.append(clip)
            report_inputs[f"render/{cell.label}"] = clip
            clips.append(cell.label)
        report_inputs |= {
            f"train/{cell.label}": train,
            f"evaluate/{cell.label}": ev,
            f"align/{cell.label}": al,
        }
        cells.append(
            CellEntry(
                label=cell.label,
                group=cell.group,
                env=cell.env,
                condition=condition,
                seed=cell.seed,
                budget=cell.budget,
                expert_seed=cell.expert_seed,
            )
        )

    # the detect stage (and the estimator's library) only where the study measures one
    used = {name: s for name, s in STAGES.items() if detects or name != "detect"}
    report = ReportParams(
        study=cfg.name,
        experts=experts,
        cells=cells,
        reference_length=cfg.reference.length,
        eval_episodes=len(cfg.evaluation.seeds),
        report=cfg.report,
        config_hash=hashlib.sha256(
            canonical_json(cfg.model_dump(mode="json")).encode()
        ).hexdigest(),
        posekit_version=posekit.__version__,
        code_versions={name: stage.code_version for name, stage in used.items()},
        libraries=dict(
            sorted({k: v for s in used.values() for k, v in s.library_versions.items()}.items())
        ),
        command=_command(cfg),
        config_yaml=cfg.to_yaml(),
        clips=clips,
        detectors=list(detects),
    )
    nodes.append(Node("report", cfg.name, f"report {cfg.name}", report, report_inputs))
    return nodes
