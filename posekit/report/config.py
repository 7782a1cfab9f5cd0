"""The report's config: which sections a study's report has beyond the ones every report has,
what they compare, and the statistics they use. It is the ``report`` field of the study
config, so it is part of the report node's key."""

from __future__ import annotations

from typing import Any, Literal, get_args

from pydantic import Field, field_validator, model_validator

from posekit.condition import (
    Condition,
    ConditionField,
    PatternField,
    parse_condition,
    parse_pattern,
)
from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec
from posekit.pipeline.fields import _known_env, _Model

#: a report section; REPORT_SECTIONS lists them in order (a trajectory figure follows the one
#: it names)
Section = Literal[
    "experts",
    "sweep",
    "camera",
    "detector",
    "mitigation",
    "differences",
    "comparisons",
    "conditions",
    "learning",
    "matrices",
]

__all__ = [
    "ReportConfig",
    "MitigationTable",
    "TrajectoryFigure",
    "Difference",
    "Comparison",
    "ComparisonPair",
    "Arm",
    "CameraSection",
    "Statistics",
    "Section",
    "REPORT_SECTIONS",
    "REPORT_METRICS",
]


REPORT_SECTIONS: tuple[Section, ...] = get_args(Section)


#: the per-cell metrics a report aggregates over seeds
REPORT_METRICS = (
    "pose_return",
    "env_return",
    "keypoint_mse",
    "keypoint_mse_dtw",
    "keypoint_mse_horizon",
    "length",
    "distance",
    "spearman",
)


def _known_metrics(value: list[str]) -> list[str]:
    """``value`` if every metric is one the report knows (:data:`REPORT_METRICS`)."""
    unknown = [m for m in value if m not in REPORT_METRICS]
    if unknown:
        raise ValueError(f"unknown metrics {unknown}; known: {', '.join(REPORT_METRICS)}")
    return value


class MitigationTable(_Model):
    """Table 3: one env's clean evaluation under a few conditions of one group."""

    group: str = Field("followup", description="the cell group the table reads")
    env: str = Field("Walker2d-v5", description="the env whose cells it shows")
    conditions: list[ConditionField] = Field(
        default_factory=lambda: [
            parse_condition(text)
            for text in ("clean", "dropout-zero p=0.3", "dropout-masked p=0.3")
        ],
        min_length=1,
        description="the table's rows, in this order",
    )
    reference: str | None = Field(
        "Table 3", description="the reference study's table it corresponds to (null: new)"
    )

    @field_validator("env")
    @classmethod
    def _env(cls, value: str) -> str:
        return _known_env(value)

    @field_validator("conditions", mode="before")
    @classmethod
    def _conditions(cls, value: Any) -> Any:
        if not isinstance(value, list):
            return value
        conditions: list[Condition] = []
        for text in value:
            try:
                conditions.append(text if isinstance(text, Condition) else parse_condition(text))
            except PosekitError as exc:
                raise ValueError(f"condition {text!r}: {exc}") from None
        return conditions


class TrajectoryFigure(_Model):
    """A figure of keypoints' x and z against step in the first evaluation episode: the
    expert's reference and one trained cell per condition (a column of panels per keypoint)."""

    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$", description="figure name (its file stem)")
    reference: str | None = Field(
        None, description="the reference study's figure it corresponds to, e.g. 'Figure 5'"
    )
    env: str
    keypoints: list[str] = Field(
        min_length=1, description="bodies of the env's keypoint set (`keypoint: foot` for one)"
    )
    conditions: list[PatternField] = Field(
        min_length=1, description="conditions or families (bias-arms: every bias-arms level)"
    )
    groups: list[str] = Field(
        default_factory=list, description="groups to take each cell from first, then any group"
    )
    after: Section = Field("conditions", description="the report section the figure follows")
    title: str | None = Field(
        None, description="heading after 'ENV' (default: 'KEYPOINTS trajectories')"
    )
    shows: str | None = Field(
        None, description="the caption's account of what is drawn (default: from conditions)"
    )

    @model_validator(mode="before")
    @classmethod
    def _one_keypoint(cls, data: Any) -> Any:
        """``keypoint: foot`` is ``keypoints: [foot]``."""
        if isinstance(data, dict) and "keypoint" in data:
            data = dict(data)
            one = data.pop("keypoint")
            if "keypoints" in data:
                raise ValueError("give keypoint or keypoints, not both")
            data["keypoints"] = [one]
        return data

    @model_validator(mode="after")
    def _keypoint(self) -> TrajectoryFigure:
        _known_env(self.env)
        if len(set(self.keypoints)) != len(self.keypoints):
            raise ValueError(f"duplicate keypoints {self.keypoints}")
        try:
            for keypoint in self.keypoints:
                keypoint_spec(self.env).index(keypoint)
        except PosekitError as exc:
            raise ValueError(str(exc)) from None
        return self


def _default_trajectories() -> list[TrajectoryFigure]:
    walker = TrajectoryFigure(
        name="fig_walker_feet",
        reference="Figure 5",
        env="Walker2d-v5",
        keypoints=["foot", "foot_left"],
        conditions=[
            parse_pattern(t) for t in ("clean", "dropout-zero p=0.3", "dropout-masked p=0.3")
        ],
        groups=["followup", "main"],
        after="mitigation",
        title="foot trajectories (both feet)",
    )
    humanoid = TrajectoryFigure(
        name="fig_humanoid_arm",
        reference="Figure 6",
        env="Humanoid-v5",
        keypoints=["right_lower_arm"],
        conditions=[parse_pattern("clean"), parse_pattern("bias-arms")],
        groups=["main", "arms"],
        title="arm trajectories",
        shows="clean vs arm-bias training, with the reference",
    )
    return [walker, humanoid]


class Difference(_Model):
    """A difference a study's claims rest on: condition ``a`` minus condition ``b``, per env
    and group, with an interval on the difference (paired by seed where the seeds match).

    ``a`` and ``b`` are conditions or families; a family pairs each of its conditions with the
    condition of the other family at the same setting (``dropout-masked`` vs ``dropout-zero``:
    ``dropout-masked p=0.3`` with ``dropout-zero p=0.3``); ``clean`` pairs with every one.
    """

    a: PatternField
    b: PatternField
    metrics: list[str] = Field(
        default_factory=lambda: ["spearman", "keypoint_mse", "pose_return", "env_return"],
        min_length=1,
        description=f"of {', '.join(REPORT_METRICS)}",
    )

    _metrics = field_validator("metrics")(_known_metrics)


class Arm(_Model):
    """One side of a comparison: the cells of ``condition`` in ``group``."""

    group: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    condition: ConditionField

    @property
    def label(self) -> str:
        return f"{self.group}/{self.condition.text()}"


class ComparisonPair(_Model):
    """``a`` minus ``b``, each a group and condition, written ``GROUP/CONDITION``."""

    a: Arm
    b: Arm

    @model_validator(mode="before")
    @classmethod
    def _arms(cls, data: Any) -> Any:
        """``"phase/clean"`` is ``{group: phase, condition: clean}``."""
        if isinstance(data, dict):
            data = dict(data)
            for side in ("a", "b"):
                text = data.get(side)
                if isinstance(text, str):
                    group, sep, condition = text.partition("/")
                    if not sep:
                        raise ValueError(f"{side}: {text!r} is not GROUP/CONDITION")
                    data[side] = {"group": group.strip(), "condition": condition.strip()}
        return data


class Comparison(_Model):
    """A table and a figure comparing cells across groups (an option against the reference
    setting): per env, each pair's ``a`` and ``b`` with their intervals and the difference
    ``a - b`` with its interval (paired by seed where the seeds match)."""

    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$", description="the figure's file stem")
    title: str = Field(description="the section's heading")
    explains: str = Field("", description="a paragraph before the table")
    pairs: list[ComparisonPair] = Field(min_length=1)
    metrics: list[str] = Field(
        default_factory=lambda: [
            "keypoint_mse",
            "keypoint_mse_dtw",
            "keypoint_mse_horizon",
            "pose_return",
            "env_return",
            "length",
        ],
        min_length=1,
    )
    envs: list[str] | None = Field(None, description="default: every env with cells of both")

    _metrics = field_validator("metrics")(_known_metrics)


class CameraSection(_Model):
    """The dropout sweep at camera rates (shown when the sweep has ``camera_rates``)."""

    p: float = Field(0.3, ge=0, le=1, description="the dropout rate the table and figure show")
    advantage: tuple[str, str] = Field(
        ("hold", "masked"), description="the rules whose difference in Spearman is shown"
    )


def _default_differences() -> list[Difference]:
    return [
        Difference(a=parse_pattern("dropout-masked"), b=parse_pattern("dropout-zero")),
        Difference(a=parse_pattern("dropout-zero"), b=parse_pattern("clean")),
    ]


class Statistics(_Model):
    """How the report's intervals are made: a bootstrap over seeds (``scipy.stats.bootstrap``).

    Standard deviations are always the sample std (``ddof=1``). A BCa interval that cannot be
    computed (too few or identical values) falls back to the percentile interval, and the
    report counts how many did. The differences also get a permutation test
    (``scipy.stats.permutation_test``) and a power analysis: the seeds per condition a
    two-sided t-test at ``alpha`` needs to reach ``power`` (``scipy.stats.nct``).
    """

    method: Literal["percentile", "BCa"] = Field("percentile", description="bootstrap interval")
    level: float = Field(0.95, gt=0, lt=1, description="confidence level")
    resamples: int = Field(9999, ge=100, le=1_000_000, description="bootstrap resamples")
    seed: int = Field(
        0, ge=0, le=2**32 - 1, description="seed of each interval's resampling generator"
    )
    permutations: int = Field(
        9999,
        ge=99,
        le=1_000_000,
        description="permutation test: exact when this covers every distinct permutation, "
        "else this many random ones (each test's generator seeded with `seed`)",
    )
    alpha: float = Field(0.05, gt=0, lt=1, description="power analysis: two-sided t-test level")
    power: float = Field(0.8, gt=0, lt=1, description="power analysis: the power to reach")
    max_seeds: int = Field(
        10_000, ge=2, le=10**9, description="power analysis: most seeds searched"
    )


class ReportConfig(_Model):
    """The report's optional sections and statistics. A section whose group, env or
    conditions the study does not have is left out of the report; the defaults give the
    reference study's report."""

    notice: str | None = Field(
        None, description="a warning, the report's first line (smoke: its numbers mean nothing)"
    )
    mitigation: MitigationTable | None = Field(
        default_factory=MitigationTable, description="Table 3 (null: none)"
    )
    exclude_groups: list[str] | None = Field(
        None,
        description="groups left out of Table 4 and Figures 3 and 4 (default: the mitigation "
        "group, which repeats conditions at another budget)",
    )
    trajectories: list[TrajectoryFigure] = Field(
        default_factory=_default_trajectories, description="keypoint trajectory figures"
    )
    differences: list[Difference] = Field(
        default_factory=_default_differences,
        description="differences between conditions with an interval on the difference",
    )
    comparisons: list[Comparison] = Field(
        default_factory=list, description="tables and figures comparing groups"
    )
    camera: CameraSection = Field(default_factory=CameraSection)
    learning_curves: list[str] = Field(
        default_factory=lambda: [
            "rollout/ep_trained_return_mean",
            "rollout/ep_pose_clean_return_mean",
            "rollout/ep_env_return_mean",
        ],
        min_length=1,
        description="learning-curve columns drawn per env, one panel each",
    )
    statistics: Statistics = Field(default_factory=Statistics)

    @model_validator(mode="after")
    def _distinct_figures(self) -> ReportConfig:
        names = [t.name for t in self.trajectories] + [c.name for c in self.comparisons]
        if len(set(names)) != len(names):
            raise ValueError(f"figures need distinct names: {names}")
        return self
