"""The differences section: condition a minus condition b per env, group and metric, paired
by training seed, with the claim statistics of :mod:`posekit.report.stats`, and their forest
plot (:mod:`posekit.report.sections.differences_figure`).

Table: ``differences``; figure: ``fig_differences``. A report has the section when the study
has cells of both conditions of a configured difference in one env and group
(:attr:`Sections.differences`).
"""

from __future__ import annotations

import math

import pandas as pd

from posekit.report.blocks import BuiltReport, heading, paragraph
from posekit.report.config import Statistics
from posekit.report.data import StudyData
from posekit.report.formatting import DIGITS, LABELS, _decimals, mean_std, words
from posekit.report.sections.base import Colours, Section
from posekit.report.sections.derive import Pair, Sections
from posekit.report.sections.differences_figure import IQM_VISIBLE, differences_figure
from posekit.report.stats import BETTER, IQM_CUT, difference

__all__ = [
    "differences",
    "DIFFERENCE_COLUMNS",
    "power_heading",
    "differences_text",
    "differences_caption",
    "SECTION",
]

DIFFERENCES = "Differences between conditions"
_NAN = float("nan")


def _per_seed(data: StudyData, env: str, group: str, condition: str, metric: str) -> dict:
    ok = data.ok()
    part = ok[(ok["env"] == env) & (ok["group"] == group) & (ok["condition"] == condition)]
    return part.groupby("seed", sort=True)[metric].mean().to_dict()


def _difference_digits(row: pd.Series, digits: int | None) -> int | None:
    """Decimals of a difference's numbers: ``digits``, else from its spread (a difference
    near 0 takes its decimals from its std and interval, not from its mean)."""
    if digits is not None:
        return digits
    spread = [abs(v) for v in (row["mean"], row["std"], row["ci_low"], row["ci_high"])]
    top = max((v for v in spread if math.isfinite(v)), default=0.0)
    return None if top < 1e-3 else _decimals(top)


def _difference_text(row: pd.Series, digits: int | None) -> str:
    """``0.530 ± 0.100 [0.430, 0.630] (n=3 paired)``; unpaired: no std; too few: the mean."""
    counts = f"n={int(row['n_a'])} vs {int(row['n_b'])}"
    if not row["n"]:
        return f"— ({counts})"
    n = int(row["n"]) if row["pairing"] else 1  # no pairing: too few seeds for an interval
    digits = _difference_digits(row, digits)
    text = mean_std(row["mean"], row["std"], n, digits, row["ci_low"], row["ci_high"])
    text = text[: text.rindex(" (")]
    if row["pairing"] == "paired":
        return f"{text} (n={n} paired)"
    return f"{text} ({counts}{', unpaired' if row['pairing'] else ''})"


def _iqm_text(row: pd.Series, digits: int | None) -> str:
    """``0.512 [0.430, 0.630]``, in the decimals of the mean difference beside it."""
    if not row["n"] or not math.isfinite(row["iqm"]):
        return "—"
    n = int(row["n"]) if row["pairing"] else 1  # no pairing: no interval
    low, high = row["iqm_ci_low"], row["iqm_ci_high"]
    text = mean_std(row["iqm"], _NAN, n, _difference_digits(row, digits), low, high)
    return text[: text.rindex(" (")]


def _improvement_text(row: pd.Series) -> str:
    """``0.67 [0.33, 1.00]``: a probability, two decimals."""
    if not math.isfinite(row["poi"]):
        return "—"
    text = f"{row['poi']:.2f}"
    if math.isfinite(row["poi_ci_low"]) and math.isfinite(row["poi_ci_high"]):
        text += f" [{row['poi_ci_low']:.2f}, {row['poi_ci_high']:.2f}]"
    return text


def _test_text(row: pd.Series) -> str:
    """``0.25 (exact, 8)`` or ``0.0002 (Monte Carlo, 9,999)``; ``—`` without a test."""
    if not row["permutations"] or not math.isfinite(row["p_value"]):
        return "—"
    kind = "exact" if row["exact"] else "Monte Carlo"
    return f"{row['p_value']:.3g} ({kind}, {int(row['permutations']):,})"


def _power_text(seeds: float, max_seeds: int) -> str:
    """``10``; ``> 10000`` beyond the search; ``n/a`` for no effect or no spread."""
    if math.isnan(seeds):
        return "n/a"
    if math.isinf(seeds):
        return f"> {max_seeds}"
    return f"{int(seeds):,}"


#: the data table of :func:`differences`, in order
DIFFERENCE_COLUMNS = [
    "env",
    "group",
    "a",
    "b",
    "metric",
    "better",
    "pairing",
    "n",
    "n_a",
    "n_b",
    "mean",
    "std",
    "ci_low",
    "ci_high",
    "ci_method",
    "iqm",
    "iqm_ci_low",
    "iqm_ci_high",
    "iqm_ci_method",
    "poi",
    "poi_ci_low",
    "poi_ci_high",
    "poi_ci_method",
    "p_value",
    "permutations",
    "exact",
    "effect_size",
    "power_seeds",
]


def power_heading(stats: Statistics) -> str:
    """The display column of the power analysis: ``seeds for 80% power``."""
    return f"seeds for {stats.power:.0%} power"


def differences(
    data: StudyData, pairs: tuple[Pair, ...], stats: Statistics | None = None
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``a − b`` per pair and metric: paired by training seed where the seeds match, with the
    claim statistics of :mod:`posekit.report.stats`.

    The data table has one row per (env, group, a, b, metric) with ``better`` (which way the
    metric improves), ``pairing``, ``n`` (pairs, or the smaller seed count when unpaired),
    ``n_a``, ``n_b``, ``mean``, ``std`` (of the per-seed differences, ``ddof=1``; NaN
    unpaired), ``ci_low``, ``ci_high``, ``ci_method``; the IQM difference ``iqm`` and its
    interval (``iqm_ci_*``); the probability that ``a`` is better than ``b`` in the metric's
    good direction, ``poi``, and its interval (``poi_ci_*``); the two-sided permutation test's
    ``p_value``, its number of ``permutations`` and whether it was ``exact``; the observed
    ``effect_size`` (``|mean| / std``) and ``power_seeds``, the seeds per condition the power
    analysis asks for (NaN: no effect or no spread; ``inf``: more than
    ``Statistics.max_seeds``).

    The display table has one row per (env, group, difference, metric).
    """
    stats = stats or Statistics()
    rows = []
    for p in pairs:
        for m in p.metrics:
            a = _per_seed(data, p.env, p.group, p.a, m)
            b = _per_seed(data, p.env, p.group, p.b, m)
            d = difference(a, b, stats, higher=BETTER[m] == "higher")
            rows.append(
                {
                    "env": p.env,
                    "group": p.group,
                    "a": p.a,
                    "b": p.b,
                    "metric": m,
                    "better": BETTER[m],
                    "pairing": d.pairing,
                    "n": d.n,
                    "n_a": d.n_a,
                    "n_b": d.n_b,
                    "mean": d.mean,
                    "std": d.std,
                    "ci_low": d.low,
                    "ci_high": d.high,
                    "ci_method": d.method,
                    "iqm": d.iqm.value,
                    "iqm_ci_low": d.iqm.low,
                    "iqm_ci_high": d.iqm.high,
                    "iqm_ci_method": d.iqm.method,
                    "poi": d.poi.value,
                    "poi_ci_low": d.poi.low,
                    "poi_ci_high": d.poi.high,
                    "poi_ci_method": d.poi.method,
                    "p_value": d.test.p_value,
                    "permutations": d.test.permutations,
                    "exact": d.test.exact,
                    "effect_size": d.power.effect,
                    "power_seeds": d.power.seeds,
                }
            )
    table = pd.DataFrame(rows, columns=DIFFERENCE_COLUMNS)
    floats = [
        "mean",
        "std",
        "ci_low",
        "ci_high",
        "iqm",
        "iqm_ci_low",
        "iqm_ci_high",
        "poi",
        "poi_ci_low",
        "poi_ci_high",
        "p_value",
        "effect_size",
        "power_seeds",
    ]
    table = table.astype({c: float for c in floats})
    table = table.astype({c: int for c in ("n", "n_a", "n_b", "permutations")})
    table = table.astype({"exact": bool})
    shown_rows = []
    for _, r in table.iterrows():
        digits = DIGITS.get(r["metric"])
        shown_rows.append(
            {
                "env": r["env"],
                "group": r["group"],
                "difference": f"{r['a']} − {r['b']}",
                "metric": LABELS.get(r["metric"], r["metric"]),
                "better": r["better"],
                "Δ mean ± std [CI]": _difference_text(r, digits),
                "Δ IQM [CI]": _iqm_text(r, digits),
                "P(a better) [CI]": _improvement_text(r),
                "permutation p": _test_text(r),
                power_heading(stats): _power_text(r["power_seeds"], stats.max_seeds),
            }
        )
    columns = ["env", "group", "difference", "metric", "better", "Δ mean ± std [CI]"]
    columns += ["Δ IQM [CI]", "P(a better) [CI]", "permutation p", power_heading(stats)]
    shown = pd.DataFrame(shown_rows, columns=columns)
    return table, shown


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
    (:func:`differences`) and the study's statistics."""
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


def build(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    """The differences table and its forest plot (none without a row)."""
    data_table, shown = differences(data, s.differences, s.statistics)
    built.tables["differences"] = data_table
    built.add(heading(DIFFERENCES), paragraph(differences_text()))
    built.add_table(shown, differences_caption(data_table, s.statistics), None)
    if len(data_table):
        built.add_figure(
            "fig_differences",
            differences_figure(data_table),
            "the differences of the table above as a forest plot, a panel per metric and a row "
            "per env, group and pair a − b. On every row, the mean difference with its "
            f"{s.statistics.level:.0%} bootstrap interval (filled marker, thick line). Only on "
            "rows where the interquartile mean (IQM) or an end of its interval is more than "
            f"{IQM_VISIBLE:.0%} of the panel's x span from the mean's, the IQM with its "
            "interval (hollow marker, thin line, just below the mean); below 4 seeds the IQM is "
            "the mean, so it is never drawn there. The grey line is no difference.",
            None,
        )


def present(data: StudyData, s: Sections) -> bool:
    """Whether the report has this section."""
    return bool(s.differences)


SECTION = Section("differences", present=present, build=build)
