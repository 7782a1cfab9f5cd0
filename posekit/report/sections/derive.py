"""What a study's report has, derived from its report config and its plan (no store).

:func:`derive_sections` reads the report node's parameters: the cells the study plans and its
:class:`posekit.report.config.ReportConfig`. Its :class:`Sections` say which of the optional
parts the study has cells for: the mitigation table if the study has cells of its group, env
and conditions; the differences between conditions it has cells of both sides of, in one env
and group; the per-condition table and figures if it has cells outside the excluded groups; a
trajectory figure if its env has cells of each of its conditions; a comparison across groups
if some env has cells of both sides of one of its pairs; a full matrix and learning curves
per env with cells; the clips. What the config asks for and the study lacks is listed, with
why, in :attr:`Sections.left_out`. Each section's registry entry reads these
(:data:`posekit.report.sections.SECTIONS`); whether the cells are complete comes from the
store, and a section says what it lacks.

Example:
    >>> from posekit.pipeline.loading import load_profile
    >>> from posekit.pipeline.plan import build_plan
    >>> report = [n for n in build_plan(load_profile("smoke")) if n.stage == "report"][0]
    >>> s = derive_sections(report.params)
    >>> s.mitigation is None, [t.name for t in s.trajectories]
    (True, ['fig_walker_feet'])
    >>> [f"{p.a} - {p.b}" for p in s.differences][:2]
    ['dropout-masked p=0.3 - dropout-zero p=0.3', 'dropout-zero p=0.3 - clean']
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, fields

from posekit.condition import Condition
from posekit.corruption import compose
from posekit.corruption.text import family_named
from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec
from posekit.pipeline.params import CellEntry, ReportParams
from posekit.report.config import (
    CameraSection,
    Comparison,
    Difference,
    ReportConfig,
    Statistics,
    TrajectoryFigure,
)
from posekit.report.formatting import setting, words

__all__ = [
    "Sections",
    "Mitigation",
    "Trajectory",
    "Pair",
    "derive_sections",
    "report_config",
]


@dataclass(frozen=True)
class Mitigation:
    """Table 3: ``env``'s cells of ``group`` under ``conditions`` (its rows, in order)."""

    group: str
    env: str
    conditions: tuple[Condition, ...]
    reference: str | None = "Table 3"


@dataclass(frozen=True)
class Pair:
    """Condition ``a`` minus condition ``b`` in ``env``'s cells of ``group``."""

    env: str
    group: str
    a: str
    b: str
    metrics: tuple[str, ...]


@dataclass(frozen=True)
class Trajectory:
    """A figure of ``keypoints`` against step in ``env``: one cell per condition.

    :param conditions: the study's conditions it draws, in order (families expanded)
    :param groups: the groups to take each condition's cell from, in order of preference
    :param root: the body the keypoints are relative to
    :param title: the heading after ``ENV``
    :param shows: the caption's account of what is drawn
    :param reference: the reference study's figure it corresponds to (None: new)
    """

    name: str
    reference: str | None
    env: str
    keypoints: tuple[str, ...]
    conditions: tuple[str, ...]
    groups: tuple[str, ...]
    after: str
    root: str
    title: str
    shows: str


@dataclass(frozen=True)
class Sections:
    """The optional sections of one study's report.

    :param envs: the study's envs (the sweep figure has a panel for each)
    :param mitigation: the mitigation table, or None
    :param differences: the condition pairs with an interval on their difference
    :param excluded: the study's groups left out of the per-condition table and figures
    :param conditions: whether the per-condition table and figures are in the report
    :param matrix_envs: the envs with cells (a full matrix and learning curves each)
    :param trajectories: the trajectory figures, in config order
    :param curves: the learning-curve columns drawn, one panel each
    :param statistics: how intervals are made
    :param notice: the warning the report opens with, if any
    :param clips: the labels of the cells with a clip (the Videos section, if any)
    :param comparisons: the comparisons across groups that have cells of a pair's both sides
    :param camera: how the camera-rate sweep is shown (if the sweep has camera rates)
    :param left_out: what the report config asks for that the study has no cells for, each
        with why (the report lists them in a section of their own)
    """

    envs: tuple[str, ...]
    mitigation: Mitigation | None
    differences: tuple[Pair, ...]
    excluded: tuple[str, ...]
    conditions: bool
    matrix_envs: tuple[str, ...]
    trajectories: tuple[Trajectory, ...]
    curves: tuple[str, ...] = ()
    statistics: Statistics = Statistics()
    notice: str | None = None
    clips: tuple[str, ...] = ()
    comparisons: tuple[Comparison, ...] = ()
    camera: CameraSection = CameraSection()
    left_out: tuple[str, ...] = ()

    def following(self, section: str) -> tuple[Trajectory, ...]:
        """The trajectory figures placed after section ``section`` (a name of
        :data:`posekit.report.config.REPORT_SECTIONS`)."""
        return tuple(t for t in self.trajectories if t.after == section)


def report_config(params: ReportParams) -> ReportConfig:
    """The report config the report node carries (``params.report``), else the defaults."""
    given = getattr(params, "report", None)
    if given is None:
        return ReportConfig()
    return given if isinstance(given, ReportConfig) else ReportConfig.model_validate(given)


def _by_text(conditions: Iterable[Condition]) -> list[Condition]:
    """``conditions`` once each (by text form), in order."""
    return list({c.text(): c for c in conditions}.values())


def _trajectory(
    figure: TrajectoryFigure, planned: list[CellEntry], groups: list[str]
) -> Trajectory | None:
    """The figure as the study has it; None unless each of its conditions has a cell."""
    conditions = _by_text(c.condition for c in planned if c.env == figure.env)
    drawn: list[Condition] = []
    for pattern in figure.conditions:
        matched = [c for c in conditions if pattern.matches(c)]
        if not matched:
            return None
        drawn += [c for c in matched if c not in drawn]
    corrupted = list(dict.fromkeys(c.family for c in drawn))
    shows = figure.shows or (
        f"for policies trained with {words(corrupted)} rewards{setting(drawn)}, "
        "and the expert's reference"
    )
    bodies = words([k.replace("_", " ") for k in figure.keypoints])
    return Trajectory(
        name=figure.name,
        reference=figure.reference,
        env=figure.env,
        keypoints=tuple(figure.keypoints),
        conditions=tuple(c.text() for c in drawn),
        groups=tuple(dict.fromkeys([*figure.groups, *groups])),
        after=figure.after,
        root=keypoint_spec(figure.env).root,
        title=figure.title or f"{bodies} trajectories",
        shows=shows,
    )


def _mitigation(config: ReportConfig, planned: list[CellEntry]) -> Mitigation | None:
    """Table 3 if the study has a cell of its group, env and conditions."""
    m = config.mitigation
    if m is None:
        return None
    rows = {c.text() for c in m.conditions}
    if not any(
        c.group == m.group and c.env == m.env and c.condition.text() in rows for c in planned
    ):
        return None
    return Mitigation(m.group, m.env, tuple(m.conditions), m.reference)


def _counterpart(condition: Condition, d: Difference) -> Condition | None:
    """The condition ``condition`` (of ``d.a``) is compared with, None if it is not ``d.a``'s.

    A family ``a`` matches its conditions, and the counterpart is the same condition with
    family ``b`` in place of ``a`` (same settings); a ``b`` that is a condition or ``clean``
    is the counterpart of every match.
    """
    if not d.a.matches(condition):
        return None
    if d.b.condition is not None:
        return d.b.condition
    # a condition compared with a family: the family at its settings, on b's channel
    if len(d.a.families) != 1 or len(d.b.families) != 1:
        return None  # a composition of families: no one part to put in its place
    named = d.a.families[0]
    if named not in [part.name for part in condition.corruption.parts]:
        return None
    found = family_named(d.b.families[0])
    if found is None:
        return None
    cls, variant = found
    parts = []
    for part in condition.corruption.parts:
        if part.name != named:
            parts.append(part)
            continue
        # every registered family is a dataclass
        kept = [f.name for f in fields(part) if f.name not in part.variants]  # type: ignore[arg-type]
        numbers = {name: getattr(part, name) for name in kept}
        try:
            parts.append(cls(**numbers, **variant))
        except (TypeError, ValueError, PosekitError):  # b's family has other settings
            return None
    return Condition(compose(*parts), d.b.channel)


def _pairs(config: ReportConfig, planned: list[CellEntry], envs: list[str]) -> list[Pair]:
    """Every (env, group, a, b) of the configured differences that the study has cells of."""
    have = {(c.env, c.group, c.condition.text()) for c in planned}
    pairs: list[Pair] = []
    for env in envs:
        groups = list(dict.fromkeys(c.group for c in planned if c.env == env))
        for group in groups:
            conditions = _by_text(c.condition for c in planned if c.env == env and c.group == group)
            for d in config.differences:
                for a in conditions:
                    counterpart = _counterpart(a, d)
                    b = None if counterpart is None else counterpart.text()
                    if b is not None and b != a.text() and (env, group, b) in have:
                        pair = Pair(env, group, a.text(), b, tuple(d.metrics))
                        if pair not in pairs:
                            pairs.append(pair)
    return pairs


def _excluded(config: ReportConfig, groups: list[str]) -> tuple[str, ...]:
    """The study's groups left out of Table 4: as configured, by default the mitigation's."""
    exclude = config.exclude_groups
    if exclude is None:
        exclude = [config.mitigation.group] if config.mitigation is not None else []
    return tuple(g for g in groups if g in exclude)


def derive_sections(params: ReportParams, config: ReportConfig | None = None) -> Sections:
    """The sections of the report of ``params``' study.

    :param params: the report node's parameters (its ``cells`` and ``experts`` entries)
    :param config: the report config (default: :func:`report_config` of ``params``)
    """
    if config is None:
        config = report_config(params)
    planned = list(params.cells)
    groups = list(dict.fromkeys(c.group for c in planned))
    envs = [e.env for e in params.experts if not e.other]
    excluded = _excluded(config, groups)
    # a trajectory figure draws the env's reference: only groups on the env's own expert
    own = [g for g in groups if all(c.expert_seed is None for c in planned if c.group == g)]
    trajectories = [_trajectory(f, planned, own) for f in config.trajectories]
    pairs = _pairs(config, planned, envs)
    comparisons = tuple(c for c in config.comparisons if _compared(c, planned))
    conditions = any(c.group not in excluded for c in planned)
    left_out = [
        *_mitigation_left_out(config, planned),
        *(
            _trajectory_left_out(f, planned, envs)
            for f, t in zip(config.trajectories, trajectories)
            if t is None or t.env not in envs
        ),
        *(
            f"the difference {d.a} − {d.b}: no group of the study has cells of both"
            for d in config.differences
            if not _pairs(config.model_copy(update={"differences": [d]}), planned, envs)
        ),
        *(
            f"the comparison {c.name} ({c.title}): no env has cells of both sides of a pair"
            for c in config.comparisons
            if c not in comparisons
        ),
    ]
    if planned and not conditions:
        left_out.append(
            "the per-condition table and figures: every group of the study is excluded "
            f"from them ({words(list(excluded))})"
        )
    return Sections(
        envs=tuple(envs),
        mitigation=_mitigation(config, planned),
        differences=tuple(pairs),
        excluded=excluded,
        conditions=conditions,
        matrix_envs=tuple(e for e in envs if any(c.env == e for c in planned)),
        trajectories=tuple(t for t in trajectories if t is not None and t.env in envs),
        curves=tuple(config.learning_curves),
        statistics=config.statistics,
        notice=config.notice,
        clips=tuple(c for c in getattr(params, "clips", ()) if c in {p.label for p in planned}),
        comparisons=comparisons,
        camera=config.camera,
        left_out=tuple(left_out),
    )


def _mitigation_left_out(config: ReportConfig, planned: list[CellEntry]) -> list[str]:
    m = config.mitigation
    if m is None or _mitigation(config, planned) is not None:
        return []
    return [
        f"the mitigation table ({m.env}, group {m.group}): the study has no cell of group "
        f"{m.group} in {m.env} under {words([c.text() for c in m.conditions])}"
    ]


def _trajectory_left_out(
    figure: TrajectoryFigure, planned: list[CellEntry], envs: list[str]
) -> str:
    what = f"the figure {figure.name} ({figure.env}, {figure.title or 'trajectories'})"
    if figure.env not in envs:
        return f"{what}: the study has no {figure.env}"
    conditions = _by_text(c.condition for c in planned if c.env == figure.env)
    lacking = [p.text for p in figure.conditions if not any(p.matches(c) for c in conditions)]
    return f"{what}: the study has no {figure.env} cell trained with {words(lacking)}"


def _compared(comparison: Comparison, planned: list[CellEntry]) -> bool:
    """Whether some env has cells of both sides of one of the comparison's pairs."""
    have = {(c.env, c.group, c.condition.text()) for c in planned}
    envs = comparison.envs or list(dict.fromkeys(c.env for c in planned))
    return any(
        (env, p.a.group, p.a.condition.text()) in have
        and (env, p.b.group, p.b.condition.text()) in have
        for env in envs
        for p in comparison.pairs
    )
