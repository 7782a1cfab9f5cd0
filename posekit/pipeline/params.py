"""Typed parameters of each stage: one frozen model per stage, hashed into its nodes' keys.

A node's key hashes ``params.model_dump(mode="json")`` (:func:`posekit.pipeline.plan.content_key`),
so a parameter is either in the model, and changes the key, or among the run-only
:class:`RunOptions`, and does not. :mod:`posekit.pipeline.plan` builds these from the study config;
:mod:`posekit.pipeline.stages` and :mod:`posekit.report` read them as attributes.

Example:
    >>> p = ReferenceParams(env="Hopper-v5", seed=0, length=30)
    >>> p.model_dump()
    {'env': 'Hopper-v5', 'seed': 0, 'length': 30}
    >>> ReferenceParams(env="Hopper-v5", seed=0, length=0)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    pydantic_core._pydantic_core.ValidationError: 1 validation error for ReferenceParams
    length
      Input should be greater than 0 ...
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from posekit.condition import Condition, ConditionField
from posekit.corruption import Corruption
from posekit.errors import PosekitError
from posekit.pipeline.config import HybridConfig, PhaseConfig, PPOConfig, SACConfig
from posekit.report.config import ReportConfig

__all__ = [
    "CONFIG_FILE",
    "StageParams",
    "ExpertParams",
    "SelectionParams",
    "ReferenceParams",
    "TrainParams",
    "EvaluateParams",
    "AlignParams",
    "SweepParams",
    "RenderParams",
    "DetectParams",
    "ExpertEntry",
    "CellEntry",
    "ReportParams",
    "RunOptions",
]


class StageParams(BaseModel):
    """The parameters of one node: frozen, no unknown fields."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    def families(self) -> frozenset[type[Corruption]] | None:
        """The corruption families the node runs, if its stage says which: its code version
        covers those (``None``: every family, for a stage that does not say;
        :func:`posekit.pipeline.stages.Stage.node_code_version`)."""
        return None

    def learners(self) -> tuple[str, ...] | None:
        """The expert learners (``algo``) the node trains with, if its stage says which: its
        code version covers only those (:meth:`posekit.pipeline.stages.Stage.node_code_version`)."""
        return None

    def envs(self) -> tuple[str, ...] | None:
        """The envs the node runs: its code version covers their registered profiles and no
        other env's (``None``: every env's). A node of one env says its ``env``."""
        env = getattr(self, "env", None)
        return None if env is None else (env,)


def _families(condition: Condition) -> frozenset[type[Corruption]]:
    """The family of each part of ``condition``'s corruption."""
    return frozenset(type(part) for part in condition.corruption.parts)


def _is_none(value: object) -> bool:
    return value is None


def _is_empty_text(value: object) -> bool:
    return value == ""


def _is_false(value: object) -> bool:
    return value is False


def _is_ppo(value: object) -> bool:
    return value == "ppo"


class _Scored(StageParams):
    """Parameters of the pose reward that a stage scores with."""

    alpha: float = Field(gt=0)
    weights: list[float] | None = None


class SelectionParams(StageParams):
    """Evaluate every ``every`` steps on ``seeds`` (episodes capped at ``max_steps``); keep
    the model with the highest mean env return."""

    every: int = Field(gt=0)
    seeds: list[int] = Field(min_length=1)
    max_steps: int = Field(gt=0)


class ExpertParams(StageParams):
    """A default-reward expert: trained (``source="train"``) by the learner ``algo`` names,
    with its settings (``ppo`` or ``sac``), or a user's SB3 PPO zip."""

    env: str
    source: Literal["train", "file"]
    budget: int | None = Field(None, gt=0)
    seed: int | None = None
    #: the learner (:mod:`posekit.learners`); left out of the key while it is PPO
    algo: Literal["ppo", "sac"] = Field("ppo", exclude_if=_is_ppo)
    ppo: PPOConfig | None = None
    sac: SACConfig | None = Field(None, exclude_if=_is_none)
    normalize: bool = False
    norm_reward: bool = False
    selection: SelectionParams | None = None
    #: the user's files, by content (their paths are run options)
    sha256: str | None = None
    vecnormalize_sha256: str | None = None

    def learners(self) -> tuple[str, ...]:
        return (self.algo,) if self.source == "train" else ()


class ReferenceParams(StageParams):
    env: str
    seed: int
    length: int = Field(gt=0)


def _is_plain(value: object) -> bool:
    return value == "plain"


def _is_empty(value: object) -> bool:
    return value == []


# Options beyond the reference setting are left out of the hashed parameters while they are
# off (``exclude_if``), so a study that does not use them keeps its keys.
Observe = Literal["plain", "keypoints"]


def _observe() -> Any:
    return Field("plain", exclude_if=_is_plain, description="plain, or keypoints appended")


class _Indexed(_Scored):
    """A pose reward that may be phase-aligned and sampled at a camera rate."""

    phase: PhaseConfig | None = Field(None, exclude_if=_is_none, description="None: fixed")
    camera_hz: float | None = Field(None, gt=0, exclude_if=_is_none, description="None: every step")


class TrainParams(_Indexed):
    """One PPO cell on the (corrupted) pose reward."""

    env: str
    condition: ConditionField
    seed: int
    budget: int = Field(gt=0)
    ppo: PPOConfig
    terminate_on_reference_end: bool = True
    hybrid: HybridConfig | None = Field(None, exclude_if=_is_none)
    observe: Observe = _observe()

    def families(self) -> frozenset[type[Corruption]]:
        return _families(self.condition)


class EvaluateParams(_Scored):
    env: str
    eval_seeds: list[int] = Field(min_length=1)
    terminate_on_reference_end: bool = True
    observe: Observe = _observe()


class AlignParams(_Indexed):
    env: str
    condition: ConditionField
    seed: int

    def families(self) -> frozenset[type[Corruption]]:
        return _families(self.condition)


class SweepParams(_Scored):
    env: str
    rules: list[str] = Field(min_length=1)
    rates: list[float] = Field(min_length=1)
    seeds: list[int] = Field(min_length=1)
    #: camera rates swept besides the simulator's own
    camera_rates: list[float] = Field(default_factory=list, exclude_if=_is_empty)

    def families(self) -> frozenset[type[Corruption]]:
        """The families of the swept rules' names (``dropout-{rule}``)."""
        from posekit.corruption.text import family_named

        families = []
        for rule in self.rules:
            found = family_named(f"dropout-{rule}")
            if found is None:
                raise PosekitError(f"sweep: no corruption family is named dropout-{rule}")
            families.append(found[0])
        return frozenset(families)


class RenderParams(StageParams):
    """One clip: episode ``episode`` of an evaluation beside the expert's reference."""

    env: str
    caption: str
    episode: int = Field(0, ge=0)
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    fps: float = Field(gt=0)
    shadows: bool = True


class DetectParams(_Scored):
    """The real pose estimator on renders of the expert's clean evaluation episodes of ``env``
    (:class:`posekit.pipeline.config.DetectorConfig`); ``alpha`` and ``weights`` score its
    alignment."""

    env: str
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    fps: float = Field(gt=0)
    mode: Literal["tracking", "per-frame"]
    plane: Literal["side", "facing"]
    visibility_threshold: float = Field(ge=0, le=1)
    episodes: int | None = Field(None, gt=0)
    max_frames: int | None = Field(None, gt=0)
    shadows: bool = True
    alignment_seeds: list[int] = Field(min_length=1)
    replay_blocks: list[int] = Field(min_length=1)


class ExpertEntry(StageParams):
    """An expert as the report lists it: the env's own, or (``seed``) another one of it,
    trained the same way with that training seed."""

    env: str
    source: Literal["train", "file"]
    budget: int | None = None
    #: its training seed (None: a file)
    seed: int | None = None
    #: another expert of the env, trained the same way with training seed ``seed``
    other: bool = Field(False, exclude_if=_is_false)
    algo: Literal["ppo", "sac"] = Field("ppo", exclude_if=_is_ppo)
    #: why it departs from the method's recipe (the study config's words)
    deviation: str = Field("", exclude_if=_is_empty_text)

    @property
    def tag(self) -> str:
        """The expert's name in input roles: the env, or ``{env} | expert seed {seed}``."""
        return f"{self.env} | expert seed {self.seed}" if self.other else self.env


class CellEntry(StageParams):
    """A training cell as the report lists it."""

    label: str
    group: str
    env: str
    condition: ConditionField
    seed: int
    budget: int
    #: the training seed of the other expert it trained on (None: the env's expert)
    expert_seed: int | None = Field(None, exclude_if=_is_none)


#: the file name of the study config a report saves beside ``report.md``
CONFIG_FILE = "study.yaml"


class ReportParams(StageParams):
    """The whole study as its report sees it; input roles follow from the entries."""

    study: str
    experts: list[ExpertEntry]
    cells: list[CellEntry]
    reference_length: int
    eval_episodes: int
    #: which sections the report has (a mitigation table, trajectory figures...)
    report: ReportConfig = Field(default_factory=ReportConfig)
    #: provenance for the report's header: sha256 of the study config, posekit's version,
    #: every stage's code version and library versions, the command that regenerates it
    config_hash: str = ""
    posekit_version: str = ""
    code_versions: dict[str, str] = Field(default_factory=dict)
    libraries: dict[str, str] = Field(default_factory=dict)
    command: str = ""
    #: the study config as `posekit config` prints it, saved as ``study.yaml`` beside the
    #: report (empty in reports made before posekit saved it)
    config_yaml: str = Field("", exclude_if=_is_empty_text)
    #: cell labels that have a clip (input role ``render/{label}``)
    clips: list[str] = Field(default_factory=list)
    #: envs with a detect node (input role ``detect/{env}``)
    detectors: list[str] = Field(default_factory=list, exclude_if=_is_empty)

    def envs(self) -> tuple[str, ...]:
        named = [e.env for e in self.experts] + [c.env for c in self.cells] + self.detectors
        return tuple(dict.fromkeys(named))

    def input_roles(self) -> set[str]:
        """The report's input roles: per env and per cell, named by what they are."""
        roles = {f"detect/{env}" for env in self.detectors}
        for e in self.experts:
            stages = ("expert", "reference") if e.other else ("expert", "reference", "sweep")
            roles |= {f"{stage}/{e.tag}" for stage in stages}
            roles.add(f"evaluate/{e.tag} | expert")
        for c in self.cells:
            roles |= {f"train/{c.label}", f"evaluate/{c.label}", f"align/{c.label}"}
        return roles | {f"render/{label}" for label in self.clips}


class RunOptions(StageParams):
    """How a node runs, not what it computes: never part of a key."""

    checkpoint_every: int = Field(0, ge=0)
    log_every: int = Field(10_000, gt=0)
    #: the cell's name in logs and progress records
    label: str = ""
    #: a user's expert zip and VecNormalize statistics (their sha256 is in the params)
    path: str | None = None
    vecnormalize: str | None = None
    #: a folder for SB3's TensorBoard logs (one run per training node)
    tensorboard: str | None = None
    #: the Prefect flow run computing the node, for the report's header (None outside Prefect)
    flow_run_url: str | None = None
