"""The study configuration: one typed, frozen model that is the YAML file, the CLI input and
the hash input at once.

A study lists its envs, one expert per env (trained by posekit, or a user's SB3 zip), the
reference, the pose reward, groups of cells (env x condition x seed, each group with its own
PPO budget), the clean evaluation and the dropout sweep. ``StudyConfig.from_dict`` rejects a bad
file before anything runs, with the field's path and what is allowed
(:mod:`posekit.pipeline.loading` reads one from YAML). The expert's and the learners'
settings are in :mod:`posekit.pipeline.learning`, the cell groups in
:mod:`posekit.pipeline.groups`.

Example:
    >>> from posekit.pipeline.loading import load_profile
    >>> cfg = load_profile("smoke")
    >>> cfg.name, len(cfg.cells()) > 0
    ('smoke', True)
"""

from __future__ import annotations

import math
from typing import Any, Literal

import yaml
from pydantic import Field, ValidationError, field_validator, model_validator

from posekit.errors import ConfigError, PosekitError
from posekit.keypoints import keypoint_spec, known_envs
from posekit.pipeline.fields import _is_none, _Model
from posekit.pipeline.groups import Cell, CellGroup, CellReward, HybridConfig, PhaseConfig
from posekit.pipeline.learning import ExpertConfig, ExpertSelection, PPOConfig, SACConfig
from posekit.report.config import ReportConfig
from posekit.validation import _refuse_booleans, check_net_arch, format_validation_error

__all__ = [
    "StudyConfig",
    "ExpertConfig",
    "SACConfig",
    "ExpertSelection",
    "VideoConfig",
    "DetectorConfig",
    "PPOConfig",
    "CellGroup",
    "Cell",
    "PhaseConfig",
    "HybridConfig",
    "CellReward",
]


class ReferenceConfig(_Model):
    length: int = Field(1000, gt=0, description="at most this many frames")
    seed: int = Field(0, ge=0, description="reset seed of the expert's reference rollout")


class RewardConfig(_Model):
    alpha: float = Field(5.0, gt=0, allow_inf_nan=False, description="sharpness in exp(-alpha E)")
    weights: dict[str, dict[str, float]] | None = Field(
        None, description="per-body weights by env id, e.g. {Walker2d-v5: {foot: 2.0}}"
    )
    terminate_on_reference_end: bool = True


class EvaluationConfig(_Model):
    seeds: list[int] = Field(
        default_factory=lambda: [10_000 + i for i in range(5)],
        min_length=1,
        description="one deterministic episode per seed; distinct from training seeds",
    )


class SweepConfig(_Model):
    rules: list[str] = Field(default_factory=lambda: ["zero", "masked", "hold"], min_length=1)
    rates: list[float] = Field(default_factory=lambda: [0.1, 0.2, 0.3, 0.5, 0.7], min_length=1)
    seeds: list[int] = Field(default_factory=lambda: [0, 1, 2, 3, 4], min_length=1)
    camera_rates: list[float] = Field(
        default_factory=list,
        description="camera rates in Hz to sweep besides the simulator's own (e.g. 60, 30, 15)",
    )

    @field_validator("camera_rates")
    @classmethod
    def _camera_rates(cls, value: list[float]) -> list[float]:
        for hz in value:
            if not (hz > 0 and math.isfinite(hz)):
                raise ValueError(f"camera rate {hz!r} must be a finite number > 0")
        if len(set(value)) != len(value):
            raise ValueError(f"duplicate camera rates in {value}")
        return value

    @field_validator("rules")
    @classmethod
    def _rules(cls, value: list[str]) -> list[str]:
        from posekit.corruption import known_names

        rules = [
            name.removeprefix("dropout-") for name in known_names() if name.startswith("dropout-")
        ]
        for rule in value:
            if rule not in rules:
                raise ValueError(f"unknown rule {rule!r}; rules are {', '.join(rules)}")
        return value

    @field_validator("rates")
    @classmethod
    def _rates(cls, value: list[float]) -> list[float]:
        for p in value:
            if not 0 <= p <= 1:
                raise ValueError(f"rate {p!r} is outside [0, 1]")
        return value


class TrainingConfig(_Model):
    checkpoint_every: int = Field(0, ge=0, description="checkpoint interval in steps (0: off)")
    log_every: int = Field(10_000, gt=0, description="progress log interval in steps")
    retries: int = Field(0, ge=0, le=10, description="Prefect retries of a failed stage")


class VideoConfig(_Model):
    """MP4 clips of one clean evaluation episode per cell group, env and condition (its first
    seed, its first evaluation episode), the expert's reference beside the policy."""

    enabled: bool = Field(False, description="render the clips (a render stage per clip)")
    width: int = Field(320, gt=0, le=4096, multiple_of=2, description="pixels per panel")
    height: int = Field(320, gt=0, le=4096, multiple_of=2)
    fps: float = Field(30.0, gt=0, description="camera rate (every k-th simulator step)")
    shadows: bool = True


class DetectorConfig(_Model):
    """The real pose estimator (MediaPipe Pose, the optional ``detector`` extra) on renders of
    each env's expert in its clean evaluation episodes: one ``detect`` node per env of
    ``envs``, whose measurement the conditions ``detector-fitted``, ``detector-replay`` and
    ``offset`` are bound to (docs/detector.md)."""

    width: int = Field(480, gt=0, le=4096, description="rendered frame width in pixels")
    height: int = Field(480, gt=0, le=4096, description="rendered frame height in pixels")
    fps: float = Field(
        30.0, gt=0, description="camera rate: every k-th simulator step, k nearest this rate"
    )
    mode: Literal["tracking", "per-frame"] = Field(
        "tracking", description="MediaPipe's video mode (tracking) or a detection per frame"
    )
    plane: Literal["side", "facing"] = Field(
        "side", description="the plane the landmarks are back-projected onto"
    )
    visibility_threshold: float = Field(
        0.5, ge=0, le=1, description="a keypoint under this visibility is missing"
    )
    episodes: int | None = Field(
        None, gt=0, description="the expert's first N evaluation episodes (null: all)"
    )
    max_frames: int | None = Field(
        None, gt=0, description="at most this many rendered frames per episode (null: all)"
    )
    shadows: bool = True
    envs: list[str] | None = Field(
        None, description="the envs that get a detect node (default: every study env)"
    )
    alignment_seeds: list[int] = Field(
        default_factory=lambda: [0, 1, 2, 3, 4],
        min_length=1,
        description="corruption seeds of the fitted and replayed models' alignment rows",
    )
    replay_blocks: list[int] = Field(
        default_factory=lambda: [10],
        min_length=1,
        description="blocks (camera frames) of the replay's alignment rows",
    )

    @field_validator("replay_blocks")
    @classmethod
    def _blocks(cls, value: list[int]) -> list[int]:
        if any(b < 1 for b in value) or len(set(value)) != len(value):
            raise ValueError(f"replay blocks must be distinct whole numbers >= 1, got {value}")
        return value

    @field_validator("alignment_seeds")
    @classmethod
    def _seeds(cls, value: list[int]) -> list[int]:
        if any(s < 0 for s in value) or len(set(value)) != len(value):
            raise ValueError(f"alignment seeds must be distinct and >= 0, got {value}")
        return value


class StudyConfig(_Model):
    """A whole study. Every number is a parameter; the profiles hold the defaults."""

    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    envs: list[str] = Field(min_length=1)
    experts: dict[str, ExpertConfig] = Field(default_factory=dict)
    reference: ReferenceConfig = Field(default_factory=ReferenceConfig)
    reward: RewardConfig = Field(default_factory=RewardConfig)
    seeds: list[int] = Field(min_length=1)
    ppo: PPOConfig = Field(default_factory=PPOConfig)
    groups: list[CellGroup] = Field(default_factory=list, description="groups of PPO cells")
    evaluation: EvaluationConfig = Field(default_factory=EvaluationConfig)
    sweep: SweepConfig = Field(default_factory=SweepConfig)
    training: TrainingConfig = Field(default_factory=TrainingConfig)
    videos: VideoConfig = Field(default_factory=VideoConfig)
    report: ReportConfig = Field(default_factory=ReportConfig)
    detector: DetectorConfig | None = Field(
        None,
        exclude_if=_is_none,
        description="the real pose estimator on the experts' renders (null: none)",
    )

    @model_validator(mode="before")
    @classmethod
    def _no_booleans_for_numbers(cls, data: Any) -> Any:
        _refuse_booleans(cls, data, [])
        return data

    @field_validator("envs")
    @classmethod
    def _envs(cls, value: list[str]) -> list[str]:
        for env in value:
            if env not in known_envs():
                raise ValueError(f"unknown env {env!r}; known envs are {', '.join(known_envs())}")
        if len(set(value)) != len(value):
            raise ValueError("duplicate envs")
        return value

    @field_validator("seeds")
    @classmethod
    def _seeds(cls, value: list[int]) -> list[int]:
        if len(set(value)) != len(value):
            raise ValueError(f"duplicate seeds in {value}")
        if any(s < 0 for s in value):
            raise ValueError("seeds must be >= 0")
        return value

    @model_validator(mode="after")
    def _consistent(self) -> StudyConfig:
        for env, expert in self.experts.items():
            if env not in self.envs:
                raise ValueError(f"experts.{env}: not one of the study's envs {self.envs}")
            if expert.path is not None:
                from posekit.sb3zip import check_expert_files, zip_algo

                try:
                    algo = zip_algo(expert.path)
                    check_expert_files(expert.path, env, expert.vecnormalize, algo)
                except PosekitError as exc:
                    raise ValueError(f"experts.{env}: {exc}") from None
        if self.reward.weights:
            for env, weights in self.reward.weights.items():
                spec = keypoint_spec(env)
                for body, w in weights.items():
                    spec.index(body)
                    if not (w >= 0 and math.isfinite(w)):
                        message = f"reward.weights.{env}.{body} must be a finite number >= 0"
                        raise ValueError(f"{message}, got {w}")
        names = [g.name for g in self.groups]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate cell group names {names}")
        for i, group in enumerate(self.groups):
            for env in (group.envs or []) + [e for c in group.condition_envs.values() for e in c]:
                if env not in self.envs:
                    raise ValueError(f"groups.{i}.envs: {env!r} is not one of {self.envs}")
            for env in group.envs or self.envs:
                for condition in group.conditions:
                    try:
                        condition.corruption.check(keypoint_spec(env))
                    except PosekitError as exc:
                        message = f"groups.{i}.conditions {condition.text()!r} on {env}: {exc}"
                        raise ValueError(message) from None
            seeds = group.seeds or self.seeds
            if len(set(seeds)) != len(seeds):
                raise ValueError(f"groups.{i}.seeds: duplicate seeds in {seeds}")
            if group.expert_seed is not None:
                for env in group.envs or self.envs:
                    if group.expert_seed == self.expert(env).seed:
                        raise ValueError(
                            f"groups.{i}.expert_seed: {group.expert_seed} is the training seed "
                            f"of the {env} expert itself; leave expert_seed out for it"
                        )
                    if self.expert(env).path is not None:
                        raise ValueError(
                            f"groups.{i}.expert_seed: the {env} expert is a file, which has no "
                            "training seed to vary"
                        )
        for env in self.envs:
            chosen = set(self.expert(env).selection.seeds)
            if self.reference.seed in chosen or chosen & set(self.evaluation.seeds):
                raise ValueError(
                    f"experts.{env}.selection.seeds {sorted(chosen)} must differ from the "
                    f"reference seed {self.reference.seed} and the evaluation seeds"
                )
        conditions = {g.name: set(g.condition_texts) for g in self.groups}
        for i, comparison in enumerate(self.report.comparisons):
            for pair in comparison.pairs:
                for arm in (pair.a, pair.b):
                    if arm.condition.text() not in conditions.get(arm.group, set()):
                        raise ValueError(
                            f"report.comparisons.{i} ({comparison.name}): the study has no "
                            f"group {arm.group!r} with condition {arm.condition.text()!r}"
                        )
        self._check_detector()
        self._check_bounds()
        train_seeds = {
            s for g in self.groups for c in g.conditions for s in g.seeds_of(c, self.seeds)
        }
        overlap = sorted(train_seeds & set(self.evaluation.seeds))
        if overlap:
            raise ValueError(f"evaluation.seeds {overlap} are also training seeds")
        return self

    def _check_bounds(self) -> None:
        """Refuse numbers that pass their types but cannot run (:data:`BOUNDS`)."""
        seeds = {"seeds": self.seeds, "reference.seed": [self.reference.seed]}
        seeds["evaluation.seeds"] = list(self.evaluation.seeds)
        seeds["sweep.seeds"] = list(self.sweep.seeds)
        for env, expert in self.experts.items():
            seeds[f"experts.{env}.seed"] = [expert.seed]
            seeds[f"experts.{env}.selection.seeds"] = list(expert.selection.seeds)
        budgets = {f"experts.{env}.budget": e.budget for env, e in self.experts.items()}
        ppos = {"ppo": self.ppo} | {f"experts.{env}.ppo": e.ppo for env, e in self.experts.items()}
        for i, group in enumerate(self.groups):
            seeds[f"groups.{i}.seeds"] = list(group.seeds or [])
            for text, chosen in group.condition_seeds.items():
                seeds[f"groups.{i}.condition_seeds.{text}"] = list(chosen)
            if group.expert_seed is not None:
                seeds[f"groups.{i}.expert_seed"] = [group.expert_seed]
            budgets[f"groups.{i}.budget"] = group.budget
            if group.ppo is not None:
                ppos[f"groups.{i}.ppo"] = group.ppo
        for where, values in seeds.items():
            bad = [s for s in values if not 0 <= s <= MAX_SEED]
            if bad:
                raise ValueError(f"{where}: seeds must be in [0, 2**32 - 1], got {bad}")
        for where, budget in budgets.items():
            if budget > MAX_BUDGET:
                raise ValueError(f"{where}: {budget:,} steps is above the bound {MAX_BUDGET:,}")
        for where, ppo in ppos.items():
            for name, bound in (("n_steps", MAX_N_STEPS), ("batch_size", MAX_N_STEPS)):
                if getattr(ppo, name) > bound:
                    raise ValueError(f"{where}.{name}: {getattr(ppo, name):,} is above {bound:,}")
            if ppo.n_epochs > MAX_EPOCHS:
                raise ValueError(f"{where}.n_epochs: {ppo.n_epochs} is above {MAX_EPOCHS}")
            check_net_arch(f"{where}.policy_kwargs.net_arch", ppo.policy_kwargs.get("net_arch"))

    def _check_detector(self) -> None:
        """Detector conditions need a ``detector:`` section that covers their env."""
        from posekit.corruption.base import binds_to

        detector = self.detector
        if detector is not None:
            for env in detector.envs or []:
                if env not in self.envs:
                    raise ValueError(f"detector.envs: {env!r} is not one of {self.envs}")
            if detector.envs is not None and len(set(detector.envs)) != len(detector.envs):
                raise ValueError(f"detector.envs: duplicate envs in {detector.envs}")
            if detector.episodes is not None and detector.episodes > len(self.evaluation.seeds):
                raise ValueError(
                    f"detector.episodes: {detector.episodes} episodes, but the expert's clean "
                    f"evaluation has {len(self.evaluation.seeds)} (evaluation.seeds)"
                )
        measured = self.detector_envs
        for i, group in enumerate(self.groups):
            for env in group.envs or self.envs:
                for condition in group.conditions:
                    if "detector" not in binds_to(condition.corruption):
                        continue
                    text = condition.text()
                    if detector is None:
                        raise ValueError(
                            f"groups.{i}.conditions {text!r}: the detector families "
                            "(detector-fitted, detector-replay, offset) are bound to a real pose "
                            "estimator's measurement, and this study has no `detector:` section "
                            "to measure it; add one (docs/detector.md)"
                        )
                    if env not in measured:
                        raise ValueError(
                            f"groups.{i}.conditions {text!r} on {env}: detector.envs "
                            f"{measured} has no detect node for {env}; add it there"
                        )

    # -- derived values (properties, so the hash stays stable) -------------------------
    @property
    def detector_envs(self) -> list[str]:
        """The envs with a detect node, in the study's order (none without ``detector:``)."""
        if self.detector is None:
            return []
        chosen = self.detector.envs
        return [env for env in self.envs if chosen is None or env in chosen]

    def expert(self, env: str) -> ExpertConfig:
        return self.experts.get(env, ExpertConfig())

    def weights(self, env: str) -> list[float] | None:
        """Per-keypoint weights of ``env`` in keypoint order, or None (all ones)."""
        given = (self.reward.weights or {}).get(env)
        if not given:
            return None
        spec = keypoint_spec(env)
        return [float(given.get(name, 1.0)) for name in spec.names]

    def cells(self) -> list[Cell]:
        """Every training cell: group x env x condition x seed, in config order."""
        out = []
        for group in self.groups:
            for env in group.envs or self.envs:
                for condition in group.conditions:
                    if not group.runs(condition, env):
                        continue
                    for seed in group.seeds_of(condition, self.seeds):
                        out.append(
                            Cell(
                                group.name,
                                env,
                                condition,
                                seed,
                                group.budget,
                                group.ppo or self.ppo,
                                group.reward,
                                group.observe,
                                group.expert_seed,
                            )
                        )
        return out

    def expert_seeds(self, env: str) -> list[int]:
        """The training seeds of ``env``'s other experts that groups train on, in order."""
        seeds = [
            g.expert_seed
            for g in self.groups
            if g.expert_seed is not None and env in (g.envs or self.envs)
        ]
        return [s for i, s in enumerate(seeds) if s not in seeds[:i]]

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False)

    @classmethod
    def from_dict(cls, data: Any, source: str = "config") -> StudyConfig:
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: a study config is a mapping, got {type(data).__name__}")
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise ConfigError(format_validation_error(exc, source, model=cls)) from None


#: bounds on numbers that pass their types but cannot run on one machine (docs/method.md)
MAX_SEED = 2**32 - 1  # numpy's and SB3's seeding
MAX_BUDGET = 1_000_000_000
MAX_N_STEPS = 1_000_000
MAX_EPOCHS = 1000
