"""The report's sentences: headings, paragraphs and captions, from what the study has.

Captions carry no number: :meth:`posekit.report.blocks.BuiltReport.add_table` and
``add_figure`` put ``Table N:`` / ``Figure N:`` in front (in order of appearance) and the
reference study's counterpart behind.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pandas as pd

from posekit.pipeline.params import ReportParams
from posekit.report.config import Statistics
from posekit.report.data import Provenance, StudyData, Video
from posekit.report.formatting import CURVE_LABELS, duration, family, setting, words
from posekit.report.sections import Mitigation, Trajectory

if TYPE_CHECKING:
    import pandas as pd
from posekit.report.stats import DDOF, IQM_CUT

__all__ = [
    "title",
    "provenance",
    "introduction",
    "statistics",
    "incomplete",
    "references",
    "experts_caption",
    "sweep_caption",
    "mitigation_heading",
    "mitigation_caption",
    "mitigation_text",
    "differences_text",
    "differences_caption",
    "conditions_text",
    "trajectory_heading",
    "trajectory_caption",
    "trajectory_not_drawn",
    "learning_caption",
    "matrix_caption",
    "all_complete",
    "video_title",
    "video_caption",
    "video_outcome",
    "video_not_rendered",
    "NOT_UNDER_PREFECT",
]

PROVENANCE = "Provenance"
STUDY = "The study and its statistics"
EXPERTS = "Experts and references"
EXPERTS_CAPTION = "experts and references: the model kept from each training run"
SWEEP = "Dropout sweep"
SWEEP_TEXT = (
    "Spearman ρ between clean and dropout-corrupted pose rewards on the expert's own "
    "clean evaluation states, by env, rule and dropout rate p; over sweep seeds (corruption "
    "draws on the same expert rollouts), not training seeds."
)
SWEEP_TABLE = "Spearman ρ of the dropout sweep by env, rule and dropout rate p"
NO_SWEEP = "No sweep is available (see 'Missing or failed cells')."
DIFFERENCES = "Differences between conditions"
CONDITIONS = "Training conditions across envs"
CONDITIONS_CAPTION = "Spearman ρ by training condition and env"
SPEARMAN_CAPTION = (
    "Spearman ρ by training condition across envs; bars are means over training seeds and "
    "error bars their bootstrap interval."
)
KEYPOINT_MSE_CAPTION = (
    "clean-evaluation keypoint MSE to the reference by training condition across envs (lower "
    "imitates better); bars are means over training seeds and error bars their bootstrap "
    "interval."
)
LEARNING = "Learning curves"
MATRICES = "Full matrices"
#: what the distance and falls columns mean (Table 3 and the full matrices)
OUTCOMES_TEXT = (
    "Distance is how far the body's root moved forward over an evaluation episode (metres, "
    "mean over seeds of each seed's mean over its episodes; Table 1 has the reference's); "
    "episodes that fell are those the env ended because the body fell, counted over the "
    "episodes of the complete cells whose evaluation kept its states. A policy that stands "
    "still lasts the whole episode and goes nowhere: read episode length with distance beside "
    "it."
)
MATRICES_TEXT = (
    "Every (group, condition) of each env, sorted by keypoint MSE (lower first). " + OUTCOMES_TEXT
)
VIDEOS = "Videos"
VIDEOS_TEXT = (
    "One clean evaluation episode per env, training condition and group (the group's first "
    "training seed), re-rendered from the MuJoCo states the evaluation stored: the expert's "
    "reference on the left, the policy on the right, filmed by a side camera that tracks the "
    "body. The side that ends first holds its last frame, greyed, and says when it ended. The "
    "HTML report embeds the clips; the Markdown links the MP4 files beside it."
)
VIDEOS_MISSING = "Not rendered:"
MISSING = "Missing or failed cells"
LEFT_OUT = "Left out of this report"
LEFT_OUT_TEXT = (
    "The report config asks for these, but the study has no cells for them, so the report "
    "leaves them out:"
)
MISSING_ARTIFACTS = "missing expert-side artifacts and why"
MISSING_CELLS = "cells that are missing or failed, and why"
NOT_UNDER_PREFECT = "not run under Prefect"
#: the reference study's per-env matrices
MATRIX_REFERENCE = "Tables 5 and 6, the per-env matrices"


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


def references(short: list[str]) -> str:
    """Which references are shorter than requested."""
    if not short:
        return "Every reference has the requested length."
    return (
        f"{len(short)} reference(s) are shorter than requested because the expert fell: "
        f"{', '.join(short)}. Their cells imitate the shorter reference."
    )


def fewer_evaluations(rows: list[dict]) -> str:
    """Why an expert ran fewer selection evaluations than its interval asks for, from what
    ran (``env``, ``budget``, ``selection_evaluations``, ``selection_every``,
    ``rollout_steps`` of Table 1's rows); empty if none did."""
    said = []
    for r in rows:
        names = ("selection_evaluations", "selection_every", "budget", "rollout_steps")
        values = [r.get(k) for k in names]
        if any(v is None or pd.isna(v) for v in values):
            continue
        ran, every, budget, rollout = (int(v) for v in values)  # type: ignore[arg-type]
        asked = budget // every
        if ran < asked and rollout > every:
            said.append(
                f"{r['env']}'s expert ran {ran} selection evaluations where its interval of "
                f"{every:,} steps over {budget:,} asks for {asked}: an evaluation waits "
                f"for the next rollout start, and its rollouts are {rollout:,} steps long, "
                "so evaluations due within one rollout are one."
            )
    return " ".join(said)


def experts_caption(selected: bool, eval_length: int) -> str:
    """The experts' training figure: with selection evaluations where the study has them."""
    chosen = (
        " Points are the periodic selection evaluations (mean and std, ddof = 0, over "
        f"deterministic episodes capped at {eval_length} frames; lengths also their shortest "
        "episode); the star is the model kept as the expert."
        if selected
        else " No expert of this study recorded selection evaluations: each is its final model."
    )
    return (
        "the experts' training runs, one column per env: env return (top) and episode length "
        "(bottom) of training episodes (SB3's mean over its last 100 episodes); the dashed "
        f"line is the requested reference length.{chosen}"
    )


def sweep_caption(envs: list[str], missing: list[str]) -> str:
    """The sweep figure's caption: a panel per env, those without a sweep named."""
    note = f" No sweep artifact: {', '.join(missing)}." if missing else ""
    return (
        f"dropout sweep, one panel per env ({', '.join(envs)}): Spearman ρ against dropout "
        "rate p, one line per rule; error bars are the bootstrap interval of the mean over "
        f"sweep seeds.{note}"
    )


def mitigation_heading(m: Mitigation) -> str:
    return f"{m.env} mitigation{setting(list(m.conditions))} ({m.group} group)"


def mitigation_caption(m: Mitigation) -> str:
    return f"{m.env} mitigation{setting(list(m.conditions))}: clean evaluation ({m.group} group)"


def mitigation_text(m: Mitigation) -> str:
    families = words(list(dict.fromkeys(family(c) for c in m.conditions)))
    return (
        f"Clean evaluation of {m.env} policies trained in the '{m.group}' group with "
        f"{families} rewards. {OUTCOMES_TEXT}"
    )


def differences_text() -> str:
    return (
        "The comparisons the study's claims rest on, per env and group: Δ is condition a minus "
        "condition b, taken per training seed and averaged (n = seed pairs), with the std of "
        "the per-seed differences and the bootstrap interval of their mean; where the two "
        "conditions share fewer than 2 complete seeds, each is taken over its own seeds "
        "(unpaired). An interval that excludes 0 says the seeds agree on the sign. The "
        "permutation test and the power analysis say how far the seeds settle a claim: with 2 "
        "paired seeds no two-sided permutation p-value is below 0.5, with 3 none is below "
        "0.25. Spearman ρ of a clean cell is 1 by construction (its reward is the clean one)."
    )


def _permutations_text(table: pd.DataFrame, stats: Statistics) -> str:
    """Whether the rows' permutation tests were exact or Monte Carlo, with their counts."""
    tested = table[table["permutations"] > 0]
    exact = tested[tested["exact"]]
    drawn = tested[~tested["exact"]]
    parts = []
    if len(exact):
        low, high = int(exact["permutations"].min()), int(exact["permutations"].max())
        counts = f"{low:,}" if low == high else f"{low:,} to {high:,}"
        where = "every row" if len(exact) == len(tested) else f"{len(exact)} rows"
        parts.append(f"exact in {where} (every distinct permutation once: {counts})")
    if len(drawn):
        where = "every row" if len(drawn) == len(tested) else f"{len(drawn)} rows"
        parts.append(
            f"Monte Carlo in {where} ({stats.permutations:,} random permutations, "
            f"drawn with numpy.random.default_rng({stats.seed}))"
        )
    if not parts:
        return "no row has the seeds for one"
    return words(parts)


def differences_caption(table: pd.DataFrame, stats: Statistics) -> str:
    """The differences table's caption: what each column is, from the data table ``table``
    (:func:`posekit.report.tables.differences`) and the study's statistics."""
    level = f"{stats.level:.0%}"
    method = "BCa" if stats.method == "BCa" else "percentile"
    cut = f"{IQM_CUT:.0%}"
    return (
        "differences between training conditions, per env, group and metric. Δ mean ± std "
        f"[CI]: the mean of a − b with the std of the per-seed differences and the {level} "
        f"{method} bootstrap interval of the mean. Δ IQM [CI]: the interquartile mean "
        f"(scipy.stats.trim_mean, {cut} of the seeds cut from each end; below 4 seeds it is "
        "the mean) of the per-seed differences, or, unpaired, the IQM of a minus the IQM of b "
        "(each side resampled on its own), with its bootstrap interval. P(a better) [CI]: the "
        "probability of improvement, the chance that a is better than b in the metric's good "
        "direction (column 'better': lower keypoint MSE, higher Spearman ρ, returns, "
        "episode length and distance), with its bootstrap interval; paired, the fraction of "
        "seeds where a is better, unpaired, the Mann-Whitney U statistic over n_a × n_b "
        "(every pair of seeds); a tie counts 1/2. permutation p: a two-sided permutation "
        "test of the mean difference (scipy.stats.permutation_test; paired, the signs of the "
        "per-seed differences flipped, 2^n ways; unpaired, the pooled seeds split between a "
        "and b), "
        f"{_permutations_text(table, stats)}. {_power_caption(stats)}"
    )


def _power_caption(stats: Statistics) -> str:
    return (
        f"Seeds for {stats.power:.0%} power: the fewest seeds per condition (pairs, when "
        f"paired) with which a two-sided t-test at α = {stats.alpha:g} (the "
        f"{1 - stats.alpha:.0%} level) would detect a difference of the observed size with "
        f"probability {stats.power:g}: paired t on the per-seed differences, unpaired a "
        "two-sample t with equal counts, the effect size being the observed |mean| over the "
        "std of the per-seed differences (unpaired: the pooled std), the power from the "
        f"noncentral t distribution (scipy.stats.nct), searched up to {stats.max_seeds} "
        f"seeds ('> {stats.max_seeds}': more; 'n/a': a difference of 0, no spread or too few "
        "seeds for a test)."
    )


def conditions_text(excluded: tuple[str, ...]) -> str:
    """The per-condition table's paragraph, naming the groups it leaves out."""
    quoted = [f"'{g}'" for g in excluded]
    others = f" (groups other than {words(quoted)})" if excluded else ""
    return (
        "Alignment of each training condition's corrupted reward with the clean reward on the "
        f"trained policy's own clean states{others}."
    )


def trajectory_heading(t: Trajectory) -> str:
    return f"{t.env} {t.title}"


def trajectory_caption(t: Trajectory, absent: list[str]) -> str:
    """The caption; ``absent`` are the conditions without a complete cell to draw."""
    missing = f" Not drawn (no complete cell): {', '.join(absent)}." if absent else ""
    bodies = words([k.replace("_", " ") for k in t.keypoints])
    noun = "keypoint" if len(t.keypoints) == 1 else "keypoints (a column each)"
    return (
        f"{t.env} {bodies} {noun}: x (top) and z (bottom) relative to the {t.root} against step "
        f"in the first evaluation episode, {t.shows}.{missing}"
    )


def trajectory_not_drawn(t: Trajectory) -> str:
    return (
        f"The {t.env} {t.title} figure is not drawn: the study has no complete {t.env} cells "
        f"with {' or '.join(t.conditions)}."
    )


def learning_caption(env: str, columns: list[str]) -> str:
    names = words([CURVE_LABELS.get(c, c) for c in columns])
    return (
        f"{env} learning curves: {names} of training episodes (SB3's mean over its last 100 "
        "episodes) against env steps, a panel each. The reward trained on is the condition's "
        "corrupted pose reward; the clean pose return scores the same episodes with clean "
        "keypoints. One line per training condition: the mean over seeds, shaded from the "
        "lowest to the highest seed; line style tells groups apart."
    )


def matrix_caption(env: str) -> str:
    return f"full matrix of {env}: every (group, condition), sorted by keypoint MSE"


def video_title(v: Video) -> str:
    """What a clip's Markdown link says after its label."""
    return f"{v.env}, {v.condition}, {v.group} group, seed {v.seed}"


def video_outcome(v: Video) -> str:
    """Whether the policy fell in the clip's episode, and when."""
    if v.steps is None or v.fell is None:
        return "whether the policy fell is not recorded (its evaluation kept no states)"
    seconds = v.seconds
    when = f"{v.steps} steps" + ("" if seconds is None else f", {seconds:.2f} s")
    if v.fell:
        return f"the policy fell after {when}"
    end = ", with the reference" if v.steps == v.reference_steps else ""
    return f"the policy did not fall (its episode ended after {when}{end})"


def video_caption(v: Video) -> str:
    """A clip's caption: env, condition, group, seeds, the outcome and the clip's format."""
    which = "first" if v.episode == 0 else f"episode {v.episode} (from 0) of its"
    eval_seed = "" if v.eval_seed is None else f" (reset seed {v.eval_seed})"
    text = (
        f"{v.env}, trained with {v.condition} ({v.group} group, seed {v.seed}): the expert's "
        f"reference (left) beside the policy (right) in its {which} clean evaluation "
        f"episode{eval_seed}; {video_outcome(v)}."
    )
    if v.reference_steps is not None:
        fell = " (the expert fell while recording it)" if v.reference_fell else ""
        text += f" The reference has {v.reference_steps} frames{fell}."
    c = v.clip
    if {"frames", "width", "height", "fps", "every"} <= set(c):
        text += (
            f" {c['frames']} frames of {c['width']}×{c['height']} pixels (two panels) at "
            f"{float(c['fps']):.4g} fps, one every {c['every']} env steps."
        )
    return text


def video_not_rendered(v: Video) -> str:
    """A planned clip the store lacks, and why."""
    return f"{v.env}, {v.condition} ({v.group} group, seed {v.seed}): {v.reason}"


def all_complete(cells: int) -> str:
    return f"None: all {cells} cells and every expert-side artifact are complete."
