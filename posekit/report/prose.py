"""The report's sentences: headings, paragraphs and captions, from what the study has."""

from __future__ import annotations

from posekit.report.data import StudyData
from posekit.report.formatting import family, setting, words
from posekit.report.sections import Mitigation, Trajectory

__all__ = [
    "title",
    "introduction",
    "incomplete",
    "references",
    "sweep_caption",
    "mitigation_heading",
    "mitigation_text",
    "conditions_text",
    "trajectory_heading",
    "trajectory_caption",
    "trajectory_not_drawn",
    "all_complete",
]

EXPERTS = "Table 1: experts and references"
SWEEP = "Table 2: dropout sweep"
SWEEP_TEXT = (
    "Spearman ρ between clean and dropout-corrupted pose rewards on the expert's own "
    "clean evaluation states, by env, rule and dropout rate p (over sweep seeds)."
)
NO_SWEEP = "No sweep is available."
NO_SWEEP_FIGURE = "Figure 2 is not drawn: no env has a sweep."
CONDITIONS = "Table 4: Spearman ρ by training condition and env"
FIG3_CAPTION = (
    "Figure 3: Spearman ρ by training condition across envs; bars are means and error bars "
    "the std over training seeds."
)
FIG4_CAPTION = (
    "Figure 4: clean-evaluation keypoint MSE to the reference by training condition across "
    "envs (lower imitates better); error bars are the std over training seeds."
)
MATRICES = "Table 5: full matrix per env"
MATRICES_TEXT = "Every (group, condition) of each env, sorted by keypoint MSE (lower first)."
MISSING = "Missing or failed cells"


def title(data: StudyData) -> str:
    return f"posekit study: {data.params.study}"


def introduction(data: StudyData) -> str:
    """What the study is and how its numbers are made."""
    groups = ", ".join(dict.fromkeys(data.cells["group"])) or "none"
    return (
        f"{len(data.envs)} environments ({', '.join(data.envs)}); {len(data.cells)} training "
        f"cells in groups {groups}; each cell evaluated on {data.params.eval_episodes} clean "
        f"deterministic episode(s) against a reference of at most "
        f"{data.params.reference_length} frames. Numbers are mean ± std over training seeds "
        f"(n = seeds) of each seed's mean over its episodes."
    )


def incomplete(bad: int, cells: int, problems: int) -> str:
    return (
        f"{bad} of {cells} cells and {problems} expert-side artifacts are missing or failed; "
        "they are listed under 'Missing or failed cells' and left out of every mean."
    )


def references(short: list[str]) -> str:
    """Which references are shorter than requested."""
    if not short:
        return "Every reference has the requested length."
    return (
        f"{len(short)} reference(s) are shorter than requested because the expert fell: "
        f"{', '.join(short)}. Their cells imitate the shorter reference."
    )


def sweep_caption(env: str, wanted: str) -> str:
    """Figure 2's caption: it shows ``env``, standing in for ``wanted`` if they differ."""
    note = "" if env == wanted else f" {wanted} is not in this study's sweeps; showing {env}."
    return (
        f"Figure 2: dropout sweep on {env}: Spearman ρ against dropout rate p, one line per "
        f"rule; error bars are the std over sweep seeds.{note}"
    )


def mitigation_heading(m: Mitigation) -> str:
    return f"Table 3: {m.env} mitigation{setting(list(m.conditions))} ({m.group} group)"


def mitigation_text(m: Mitigation) -> str:
    families = words(list(dict.fromkeys(family(c) for c in m.conditions)))
    return (
        f"Clean evaluation of {m.env} policies trained in the '{m.group}' group with "
        f"{families} rewards."
    )


def conditions_text(excluded: tuple[str, ...]) -> str:
    """Table 4's paragraph, naming the groups it leaves out."""
    quoted = [f"'{g}'" for g in excluded]
    others = f" (groups other than {words(quoted)})" if excluded else ""
    return (
        "Alignment of each training condition's corrupted reward with the clean reward on the "
        f"trained policy's own clean states{others}."
    )


def trajectory_heading(t: Trajectory) -> str:
    return f"Figure {t.number}: {t.env} {t.title}"


def trajectory_caption(t: Trajectory, absent: list[str]) -> str:
    """The caption; ``absent`` are the conditions without a complete cell to draw."""
    missing = f" Not drawn (no complete cell): {', '.join(absent)}." if absent else ""
    return (
        f"Figure {t.number}: {t.env} {t.keypoint.replace('_', ' ')} keypoint (x and z "
        f"relative to the {t.root}) against step in the first evaluation episode, "
        f"{t.shows}.{missing}"
    )


def trajectory_not_drawn(t: Trajectory) -> str:
    return (
        f"Figure {t.number} is not drawn: the study has no complete {t.env} cells with "
        f"{' or '.join(t.conditions)}."
    )


def all_complete(cells: int) -> str:
    return f"None: all {cells} cells and every expert-side artifact are complete."
