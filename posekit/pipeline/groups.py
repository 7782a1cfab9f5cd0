"""Groups of training cells: each group crosses envs, conditions and seeds under one PPO
budget and one reward setting (fixed or phase-aligned index, camera rate, hybrid reward);
:class:`Cell` is one cell of the grid the study config expands them into
(:meth:`posekit.pipeline.config.StudyConfig.cells`).

Example:
    >>> group = CellGroup(name="main", budget=1000, conditions=["clean", "dropout-zero p=0.3"])
    >>> group.condition_texts
    ['clean', 'dropout-zero p=0.3']
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, TypeVar

from pydantic import Field, field_validator, model_validator

from posekit.condition import Condition, ConditionField, parse_condition
from posekit.errors import PosekitError
from posekit.pipeline.fields import _Model
from posekit.pipeline.learning import PPOConfig

__all__ = ["CellGroup", "Cell", "CellReward", "PhaseConfig", "HybridConfig"]

_T = TypeVar("_T")


class PhaseConfig(_Model):
    """The phase-aligned reference index (:mod:`posekit.phase`): step ``t`` is scored against
    the best-matching frame in ``[j, j + window]`` after the last matched frame ``j``."""

    window: int = Field(ge=0, description="frames the index may advance per step")
    max_lag: int | None = Field(
        None, ge=0, description="also keep the index within this many frames of the clock"
    )


class HybridConfig(_Model):
    """``reward = w_pose * pose_reward + w_task * env_reward / scale``."""

    w_pose: float = Field(1.0, ge=0, description="weight of the (corrupted) pose reward")
    w_task: float = Field(ge=0, description="weight of the env's own reward")
    scale: float = Field(1.0, gt=0, description="the env reward is divided by this")


class CellReward(_Model):
    """A cell group's reward options beyond the reference setting (all off by default)."""

    phase: PhaseConfig | None = Field(None, description="phase-aligned index (null: fixed)")
    camera_hz: float | None = Field(
        None,
        gt=0,
        description="the reward's keypoints are refreshed at this camera rate and held in "
        "between; corruption applies per camera frame (null: every simulator step)",
    )
    hybrid: HybridConfig | None = Field(None, description="add the env reward (null: pose only)")


class CellGroup(_Model):
    """Cells that share a PPO budget: envs x conditions x seeds."""

    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    budget: int = Field(gt=0, description="PPO env steps per cell")
    envs: list[str] | None = Field(None, description="default: every study env")
    conditions: list[ConditionField] = Field(
        min_length=1, description="conditions in their text form, parsed when the config is read"
    )
    seeds: list[int] | None = Field(None, description="default: the study's seeds")
    condition_seeds: dict[str, list[int]] = Field(
        default_factory=dict,
        description="seeds of particular conditions, by condition text (default: the group's)",
    )
    condition_envs: dict[str, list[str]] = Field(
        default_factory=dict,
        description="envs of particular conditions, by condition text (default: the group's)",
    )
    expert_seed: int | None = Field(
        None,
        ge=0,
        description="train the group's cells on another expert of each env, trained the "
        "same way with this training seed (null: the env's expert)",
    )
    ppo: PPOConfig | None = Field(None, description="default: the study's ppo settings")
    reward: CellReward = Field(
        default_factory=CellReward, description="phase index, camera rate, hybrid reward"
    )
    observe: Literal["plain", "keypoints"] = Field(
        "plain",
        description="what the policy observes: the env's observation (plain), or that with "
        "the root-relative keypoints and their visibility appended (keypoints)",
    )

    @field_validator("conditions")
    @classmethod
    def _distinct_conditions(cls, value: list[Condition]) -> list[Condition]:
        texts = [c.text() for c in value]
        duplicates = sorted({t for t in texts if texts.count(t) > 1})
        if duplicates:
            raise ValueError(f"duplicate conditions {duplicates}")
        return value

    @property
    def condition_texts(self) -> list[str]:
        """The canonical text form of each of :attr:`conditions`."""
        return [c.text() for c in self.conditions]

    @model_validator(mode="after")
    def _condition_seeds(self) -> CellGroup:
        def seeds_ok(text: str, seeds: list[int]) -> None:
            if not seeds or len(set(seeds)) != len(seeds) or any(s < 0 for s in seeds):
                raise ValueError(f"condition_seeds {text!r}: distinct seeds >= 0, got {seeds}")

        def envs_ok(text: str, chosen: list[str]) -> None:
            if not chosen or len(set(chosen)) != len(chosen):
                raise ValueError(f"condition_envs {text!r}: distinct envs, got {chosen}")
            if self.envs is not None and set(chosen) - set(self.envs):
                raise ValueError(f"condition_envs {text!r}: {chosen} are not all of {self.envs}")

        # the canonical text forms as keys (the model is frozen: set through the dict)
        self.__dict__["condition_seeds"] = self._by_condition(
            "condition_seeds", self.condition_seeds, seeds_ok
        )
        self.__dict__["condition_envs"] = self._by_condition(
            "condition_envs", self.condition_envs, envs_ok
        )
        return self

    def _by_condition(
        self, name: str, given: dict[str, list[_T]], check: Callable[[str, list[_T]], None]
    ) -> dict[str, list[_T]]:
        """``given`` keyed by the canonical text of each condition it names, each value
        checked; a key that is no condition of the group is refused."""
        canonical: dict[str, list[_T]] = {}
        for text, values in given.items():
            try:
                condition = parse_condition(text).text()
            except PosekitError as exc:
                raise ValueError(f"{name} {text!r}: {exc}") from None
            if condition not in self.condition_texts:
                raise ValueError(f"{name} {text!r} is not one of the group's conditions")
            check(text, values)
            if condition in canonical:
                raise ValueError(f"{name} names {condition!r} twice")
            canonical[condition] = list(values)
        return canonical

    def runs(self, condition: Condition, env: str) -> bool:
        """Whether the group has cells of ``condition`` on ``env`` (one of its envs)."""
        chosen = self.condition_envs.get(condition.text())
        return chosen is None or env in chosen

    def seeds_of(self, condition: Condition, default: list[int]) -> list[int]:
        """The seeds of ``condition``'s cells: its own, else the group's, else ``default``."""
        return self.condition_seeds.get(condition.text()) or self.seeds or default

    @model_validator(mode="after")
    def _observed(self) -> CellGroup:
        if self.observe == "plain":
            needs = [c.text() for c in self.conditions if c.observes]
            if needs:
                raise ValueError(
                    f"conditions {needs} corrupt the observation, which needs observe: keypoints"
                )
        return self


@dataclass(frozen=True)
class Cell:
    """One PPO training cell of the grid."""

    group: str
    env: str
    condition: Condition
    seed: int
    budget: int
    ppo: PPOConfig
    reward: CellReward = CellReward()
    observe: Literal["plain", "keypoints"] = "plain"
    #: the training seed of the other expert it trains on (None: the env's expert)
    expert_seed: int | None = None

    @property
    def label(self) -> str:
        return f"{self.env} | {self.condition.text()} | seed {self.seed} | {self.group}"
