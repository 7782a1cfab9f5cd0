"""The report's opening: its notices, title, provenance header and introduction.

The notices are a rebuilt report's (:mod:`posekit.report.rebuild`) and the study config's.
The provenance header says what the study is, which code made it (config hash, posekit, code
and library versions), when (the newest input artifact's creation), the compute time summed
over the input nodes, the Prefect flow run and the command that regenerates it. The
introduction states the envs, cells and evaluation, and how the numbers are made. The
``cells`` and ``episodes`` tables are added here.
"""

from __future__ import annotations

from posekit.pipeline.params import ReportParams
from posekit.report.blocks import BuiltReport, heading, items, notice, paragraph
from posekit.report.config import Statistics
from posekit.report.data import Provenance, StudyData
from posekit.report.formatting import duration
from posekit.report.sections.derive import Sections
from posekit.report.stats import DDOF

__all__ = [
    "add_header",
    "title",
    "provenance",
    "introduction",
    "statistics",
    "incomplete",
    "NOT_UNDER_PREFECT",
]

PROVENANCE = "Provenance"
STUDY = "The study and its statistics"
NOT_UNDER_PREFECT = "not run under Prefect"


def title(data: StudyData) -> str:
    return f"posekit study: {data.params.study}"


def _or_unknown(value: str) -> str:
    return value or "not recorded"


def provenance(params: ReportParams, prov: Provenance, flow_run_url: str | None) -> list[str]:
    """The header's entries: what the study is, which code made it, when, and how to rerun."""
    codes = ", ".join(f"{stage} {v}" for stage, v in params.code_versions.items())
    libraries = ", ".join(f"{name} {v}" for name, v in params.libraries.items())
    if prov.newest:
        date = (
            f"{prov.newest} (the newest input artifact's creation; the report node's own "
            "manifest records when this file was written)"
        )
    else:
        date = "no input artifact exists yet"
    found = (
        f"{prov.found} of {prov.inputs} input artifacts"
        if prov.found != prov.inputs
        else f"all {prov.inputs} input artifacts"
    )
    return [
        f"study: {params.study}",
        f"config hash (sha256 of the study config): {_or_unknown(params.config_hash)}",
        f"posekit version: {_or_unknown(params.posekit_version)}",
        f"code versions (per stage): {_or_unknown(codes)}",
        f"library versions: {_or_unknown(libraries)}",
        f"date: {date}",
        f"compute time, summed over nodes: {duration(prov.compute_s)} ({found}; wall time is "
        "shorter when nodes ran in parallel)",
        f"Prefect flow run: {flow_run_url or NOT_UNDER_PREFECT}",
        f"regenerate with: {_or_unknown(params.command)}",
    ]


def introduction(data: StudyData) -> str:
    """What the study is."""
    groups = ", ".join(dict.fromkeys(data.cells["group"])) or "none"
    return (
        f"{len(data.envs)} environments ({', '.join(data.envs)}); {len(data.cells)} training "
        f"cells in groups {groups}; each cell evaluated on {data.params.eval_episodes} clean "
        f"deterministic episode(s) against a reference of at most "
        f"{data.params.reference_length} frames."
    )


def statistics(stats: Statistics) -> str:
    """How the numbers are made: which std, which interval, and what it can mean."""
    level = f"{stats.level:.0%}"
    if stats.method == "BCa":
        method = "bias-corrected and accelerated (BCa)"
        fell = (
            " Where BCa cannot be computed (identical or too few values, a degenerate "
            "bootstrap distribution) the interval is the percentile one."
        )
    else:
        method, fell = "percentile", ""
    return (
        "A number is written mean ± std [low, high] (n=seeds). The mean is over training "
        "seeds of each seed's mean over its evaluation episodes; n=2 of 3 says the metric "
        "is defined for 2 of the condition's 3 complete seeds (a Spearman correlation is "
        "undefined where a reward is constant, a distance where an evaluation kept no "
        "states) and the statistics are over those 2; std is the sample standard "
        f"deviation over seeds (ddof = {DDOF}); [low, high] is a {level} {method} bootstrap "
        "confidence interval of the mean over seeds (scipy.stats.bootstrap, "
        f"{stats.resamples:,} resamples, each interval drawn with "
        f"numpy.random.default_rng({stats.seed}), so the tables are deterministic). One seed "
        f"gives neither std nor interval.{fell} With 2 or 3 seeds a percentile interval spans "
        "about the range of the seeds and covers the true mean less often than its level "
        "says: read it as the spread of the seeds, not as a test. Differences between two "
        "conditions are taken per training seed (cells of the two conditions with the same "
        "seed are paired) and the interval is that of the mean per-seed difference; where the "
        "two conditions share fewer than 2 complete seeds, the interval is unpaired (each "
        "condition resampled on its own) and no std is given."
    )


def incomplete(bad: int, cells: int, problems: int) -> str:
    return (
        f"{bad} of {cells} cells and {problems} expert-side artifacts are missing or failed; "
        "they are listed under 'Missing or failed cells' and left out of every mean."
    )


def add_header(
    data: StudyData,
    built: BuiltReport,
    s: Sections,
    flow_run_url: str | None,
    first: str | None,
) -> None:
    """The notices (``first``, then the study config's), the title, the provenance header
    (naming the flow run at ``flow_run_url``) and the introduction.

    :param flow_run_url: the Prefect flow run computing the report (None: not run under
        Prefect)
    :param first: a notice before the study's own (a rebuilt report's provenance)
    """
    for text in (first, s.notice):
        if text:
            built.add(notice(text))
    built.add(heading(title(data), 1))
    built.add(heading(PROVENANCE))
    built.add(items(provenance(data.params, data.provenance, flow_run_url)))
    cells = data.cells
    bad = int((cells["status"] != "ok").sum())
    built.add(heading(STUDY), paragraph(introduction(data)))
    built.add(paragraph(statistics(s.statistics)))
    if bad or data.problems:
        built.add(paragraph(incomplete(bad, len(cells), len(data.problems))))
    built.tables["cells"] = cells.reset_index(drop=True)
    built.tables["episodes"] = data.episodes.reset_index(drop=True)
