"""Which sections a study's report has, derived from its report config and its cells.

The report always has its introduction, Table 1 (experts), Table 2 and Figure 2 (the dropout
sweep) and the list of missing or failed cells. The other sections are declared by the
study's :class:`posekit.config.ReportConfig` and are in the report only if the study has
what they show: Table 3 (mitigation) if the study has cells of its group, env and
conditions; Table 4 and Figures 3 and 4 if it has cells outside the excluded groups; a
trajectory figure if its env has cells of each of its conditions; Table 5 per env with
cells. A section the study lacks is left out, not replaced by a note. Whether the cells are
complete is another matter: that comes from the store, and a section says what it lacks.

Example:
    >>> from posekit.config import load_profile
    >>> from posekit.plan import build_plan
    >>> report = [n for n in build_plan(load_profile("smoke")) if n.stage == "report"][0]
    >>> s = derive_sections(report.params)
    >>> s.mitigation is None, [t.name for t in s.trajectories]
    (True, ['fig5_walker_feet'])
"""

from __future__ import annotations

from dataclasses import dataclass

from posekit.config import ReportConfig, TrajectoryFigure
from posekit.keypoints import keypoint_spec
from posekit.params import CellEntry, ReportParams
from posekit.report.formatting import family, setting, words

__all__ = ["Sections", "Mitigation", "Trajectory", "derive_sections", "report_config", "ORDER"]

#: the report's sections in order; a trajectory figure follows the one it names
ORDER = ("experts", "sweep", "mitigation", "conditions", "matrices")


@dataclass(frozen=True)
class Mitigation:
    """Table 3: ``env``'s cells of ``group`` under ``conditions`` (its rows, in order)."""

    group: str
    env: str
    conditions: tuple[str, ...]


@dataclass(frozen=True)
class Trajectory:
    """A figure of ``keypoint`` against step in ``env``: one cell per condition.

    :param conditions: the study's conditions it draws, in order (families expanded)
    :param groups: the groups to take each condition's cell from, in order of preference
    :param root: the body the keypoints are relative to
    :param title: the heading after ``Figure N: ENV``
    :param shows: the caption's account of what is drawn
    """

    name: str
    number: int
    env: str
    keypoint: str
    conditions: tuple[str, ...]
    groups: tuple[str, ...]
    after: str
    root: str
    title: str
    shows: str


@dataclass(frozen=True)
class Sections:
    """The optional sections of one study's report.

    :param sweep_env: the env Figure 2 shows: the config's if the study has it, else the
        study's first (if its sweep is missing, the figure shows another and says so)
    :param mitigation: Table 3, or None
    :param excluded: the study's groups left out of Table 4 and Figures 3 and 4
    :param conditions: whether Table 4 and Figures 3 and 4 are in the report
    :param matrix_envs: the envs with a Table 5 matrix (those with cells)
    :param trajectories: the trajectory figures, in config order
    """

    sweep_env: str
    mitigation: Mitigation | None
    excluded: tuple[str, ...]
    conditions: bool
    matrix_envs: tuple[str, ...]
    trajectories: tuple[Trajectory, ...]

    def following(self, section: str) -> tuple[Trajectory, ...]:
        """The trajectory figures placed after ``section`` (one of :data:`ORDER`)."""
        return tuple(t for t in self.trajectories if t.after == section)


def report_config(params: ReportParams) -> ReportConfig:
    """The report config the report node carries (``params.report``), else the defaults."""
    given = getattr(params, "report", None)
    if given is None:
        return ReportConfig()
    return given if isinstance(given, ReportConfig) else ReportConfig.model_validate(given)


def _matches(pattern: str, condition: str) -> bool:
    """A condition matches itself and its family (``bias-arms`` matches ``bias-arms b=0.1``)."""
    return condition == pattern or family(condition) == pattern


def _trajectory(
    figure: TrajectoryFigure, planned: list[CellEntry], groups: list[str]
) -> Trajectory | None:
    """The figure as the study has it; None unless each of its conditions has a cell."""
    conditions = list(dict.fromkeys(c.condition for c in planned if c.env == figure.env))
    drawn: list[str] = []
    for pattern in figure.conditions:
        matched = [c for c in conditions if _matches(pattern, c)]
        if not matched:
            return None
        drawn += [c for c in matched if c not in drawn]
    corrupted = list(dict.fromkeys(family(c) for c in drawn))
    shows = figure.shows or (
        f"for policies trained with {words(corrupted)} rewards{setting(drawn)}, "
        "and the expert's reference"
    )
    return Trajectory(
        name=figure.name,
        number=figure.number,
        env=figure.env,
        keypoint=figure.keypoint,
        conditions=tuple(drawn),
        groups=tuple(dict.fromkeys([*figure.groups, *groups])),
        after=figure.after,
        root=keypoint_spec(figure.env).root,
        title=figure.title or f"{figure.keypoint.replace('_', ' ')} trajectories",
        shows=shows,
    )


def _mitigation(config: ReportConfig, planned: list[CellEntry]) -> Mitigation | None:
    """Table 3 if the study has a cell of its group, env and conditions."""
    m = config.mitigation
    if m is None or not any(
        c.group == m.group and c.env == m.env and c.condition in m.conditions for c in planned
    ):
        return None
    return Mitigation(m.group, m.env, tuple(m.conditions))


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
    envs = [e.env for e in params.experts]
    excluded = _excluded(config, groups)
    trajectories = [_trajectory(f, planned, groups) for f in config.trajectories]
    return Sections(
        sweep_env=config.sweep_env if config.sweep_env in envs or not envs else envs[0],
        mitigation=_mitigation(config, planned),
        excluded=excluded,
        conditions=any(c.group not in excluded for c in planned),
        matrix_envs=tuple(e for e in envs if any(c.env == e for c in planned)),
        trajectories=tuple(t for t in trajectories if t is not None and t.env in envs),
    )
