"""The report's sections for options beyond the reference setting.

- **Camera rates**: the dropout sweep repeated at camera rates (``sweep.camera_rates``):
  Spearman by env, rule and camera rate at one dropout rate, and the difference between two
  rules (hold minus masked by default) with its interval, paired by sweep seed.
- **Comparisons** (``report.comparisons``): cells of one group and condition against
  another's (an option against the reference setting), per env and metric: both sides'
  means with intervals and the difference with its interval, paired by training seed.

Every verdict the prose states is read off an interval: a difference is "above 0" or "below
0" when its whole interval is, and "not settled" otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from posekit.report.blocks import BuiltReport, heading, paragraph
from posekit.report.config import CameraSection, Comparison, Statistics
from posekit.report.data import StudyData
from posekit.report.formatting import LABELS, _decimals, words
from posekit.report.sections import Sections
from posekit.report.stats import BETTER, difference, interval, sample_std

__all__ = [
    "add_camera",
    "add_comparisons",
    "simulator_rows",
    "camera_tables",
    "camera_figure",
    "camera_text",
    "comparison_tables",
    "comparison_figure",
    "comparison_text",
    "has_camera_rows",
    "verdict",
]


def has_camera_rows(sweep: pd.DataFrame) -> bool:
    """Whether the sweep has rows at a camera rate other than the simulator's."""
    return "simulator" in sweep.columns and bool((~sweep["simulator"].astype(bool)).any())


def simulator_rows(sweep: pd.DataFrame) -> pd.DataFrame:
    """The sweep at the simulator's own rate (all of a sweep made before camera rates)."""
    if "simulator" not in sweep.columns:
        return sweep
    return sweep[sweep["simulator"].astype(bool)]


def verdict(low: float, high: float) -> str:
    """``above 0``, ``below 0`` or ``not settled`` (an interval containing 0, or none)."""
    if not (math.isfinite(low) and math.isfinite(high)):
        return "not settled"
    if low > 0:
        return "above 0"
    if high < 0:
        return "below 0"
    return "not settled"


def _num(value: float, digits: int | None = None) -> str:
    if not math.isfinite(value):
        return "—"
    return f"{value:.{_decimals(value) if digits is None else digits}f}"


def _with_ci(mean: float, low: float, high: float, digits: int | None = None) -> str:
    if not math.isfinite(mean):
        return "—"
    d = _decimals(mean) if digits is None else digits
    if not (math.isfinite(low) and math.isfinite(high)):
        return _num(mean, d)
    return f"{_num(mean, d)} [{_num(low, d)}, {_num(high, d)}]"


def _rate(hz: float, simulator: bool) -> str:
    text = f"{hz:.4g} Hz"
    return f"{text} (simulator)" if simulator else text


# -- camera rates -------------------------------------------------------------------------


def camera_tables(
    sweep: pd.DataFrame, section: CameraSection, stats: Statistics
) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """The camera-rate sweep at ``section.p``: the data table (env, rule, camera_hz,
    simulator, spearman mean / std / interval, n), the difference table (env, camera_hz, p,
    the two rules, mean difference and interval, verdict) over every p, and the display table.
    """
    a, b = section.advantage
    rows = []
    for (env, hz, simulator, rule), part in sweep[sweep["p"] == section.p].groupby(
        ["env", "camera_hz", "simulator", "rule"], sort=False
    ):
        values = part["spearman"].to_numpy(dtype=float)
        finite = values[np.isfinite(values)]
        ci = interval(values, stats)
        rows.append(
            {
                "env": env,
                "rule": rule,
                "camera_hz": float(str(hz)),
                "simulator": bool(simulator),
                "p": section.p,
                "spearman_mean": float(finite.mean()) if len(finite) else math.nan,
                "spearman_std": sample_std(finite),
                "spearman_ci_low": ci.low,
                "spearman_ci_high": ci.high,
                "n_seeds": len(finite),
            }
        )
    table = pd.DataFrame(rows)
    gaps = []
    for (env, hz, simulator, p), part in sweep.groupby(
        ["env", "camera_hz", "simulator", "p"], sort=False
    ):
        by_rule = {
            rule: dict(zip(r["seed"].astype(int), r["spearman"].astype(float)))
            for rule, r in part.groupby("rule")
        }
        if a not in by_rule or b not in by_rule:
            continue
        d = difference(by_rule[a], by_rule[b], stats)
        gaps.append(
            {
                "env": env,
                "camera_hz": float(str(hz)),
                "simulator": bool(simulator),
                "p": float(str(p)),
                "a": a,
                "b": b,
                "difference": d.mean,
                "ci_low": d.low,
                "ci_high": d.high,
                "pairing": d.pairing,
                "n": d.n,
                "verdict": verdict(d.low, d.high),
            }
        )
    gap = pd.DataFrame(gaps)
    return table, gap, _camera_shown(table, gap, section)


def _camera_shown(table: pd.DataFrame, gap: pd.DataFrame, section: CameraSection) -> pd.DataFrame:
    if table.empty:
        return pd.DataFrame()
    # one column for each env's own simulator rate (125 Hz or 66.7 Hz), then the cameras
    cameras = sorted(set(table.loc[~table["simulator"], "camera_hz"]), reverse=True)
    rates: list[tuple[float | None, bool]] = [(None, True), *((hz, False) for hz in cameras)]
    columns = ["simulator's rate"] + [_rate(hz, False) for hz in cameras]
    a, b = section.advantage
    shown = []
    for env in dict.fromkeys(table["env"]):
        sim_hz = table.loc[(table["env"] == env) & table["simulator"], "camera_hz"]
        for rule in dict.fromkeys(table["rule"]):
            row: dict[str, str] = {
                "env": env,
                "simulator (Hz)": f"{sim_hz.iloc[0]:.4g}" if len(sim_hz) else "—",
                "rule": rule,
            }
            for (hz, sim), col in zip(rates, columns):
                r = table[(table["env"] == env) & (table["rule"] == rule)]
                r = r[r["simulator"]] if sim else r[(r["camera_hz"] == hz) & ~r["simulator"]]
                row[col] = (
                    "—"
                    if r.empty
                    else _with_ci(
                        r["spearman_mean"].iloc[0],
                        r["spearman_ci_low"].iloc[0],
                        r["spearman_ci_high"].iloc[0],
                        3,
                    )
                )
            shown.append(row)
        if gap.empty:
            continue
        row = {"env": env, "simulator (Hz)": shown[-1]["simulator (Hz)"], "rule": f"{a} − {b}"}
        for (hz, sim), col in zip(rates, columns):
            g = gap[(gap["env"] == env) & (gap["p"] == section.p)]
            g = g[g["simulator"]] if sim else g[(g["camera_hz"] == hz) & ~g["simulator"]]
            row[col] = (
                "—"
                if g.empty
                else _with_ci(g["difference"].iloc[0], g["ci_low"].iloc[0], g["ci_high"].iloc[0], 3)
            )
        shown.append(row)
    return pd.DataFrame(shown)


def camera_text(gap: pd.DataFrame, section: CameraSection) -> str:
    """What the rule difference does at the slowest camera, per env, read off its interval."""
    a, b = section.advantage
    at = gap[gap["p"] == section.p] if len(gap) else gap
    if at.empty:
        return f"The sweep has no {a} and {b} rows at p = {section.p} to compare."
    parts = []
    for env, rows in at.groupby("env", sort=False):
        sim = rows[rows["simulator"]]
        slowest = rows[~rows["simulator"]].sort_values("camera_hz").head(1)
        if sim.empty or slowest.empty:
            continue
        s, c = sim.iloc[0], slowest.iloc[0]
        parts.append(
            f"{env}: {a} − {b} is {_with_ci(s['difference'], s['ci_low'], s['ci_high'], 3)} "
            f"at the simulator's {s['camera_hz']:.4g} Hz ({s['verdict']}) and "
            f"{_with_ci(c['difference'], c['ci_low'], c['ci_high'], 3)} at {c['camera_hz']:.4g}"
            f" Hz ({c['verdict']})"
        )
    lead = (
        f"Whether {a}'s advantage over {b} in Spearman ρ survives at video rates, at "
        f"p = {section.p} (interval over sweep seeds, paired by seed; a verdict is 'above 0' "
        "or 'below 0' only when the whole interval is): "
    )
    return lead + "; ".join(parts) + "."


def camera_figure(table: pd.DataFrame, gap: pd.DataFrame, section: CameraSection) -> Any:
    """Per env: Spearman against camera rate, a line per rule (top), and the rule difference
    against camera rate, a line per dropout rate p (bottom); error bars are the intervals."""
    import matplotlib.pyplot as plt

    envs = list(dict.fromkeys(table["env"]))
    fig, axes = plt.subplots(2, len(envs), figsize=(4.2 * len(envs), 6.4), squeeze=False)
    a, b = section.advantage
    for j, env in enumerate(envs):
        top, bottom = axes[0][j], axes[1][j]
        rows = table[table["env"] == env]
        for rule, r in rows.groupby("rule", sort=False):
            r = r.sort_values("camera_hz")
            err = _errors(r["spearman_mean"], r["spearman_ci_low"], r["spearman_ci_high"])
            top.errorbar(r["camera_hz"], r["spearman_mean"], yerr=err, marker="o", capsize=3)
            top.lines[-1].set_label(str(rule))
        _rate_axis(top, rows["camera_hz"])
        top.set_title(env)
        top.set_ylabel(f"Spearman ρ (p = {section.p})")
        top.legend(fontsize=8)
        g = gap[gap["env"] == env] if len(gap) else gap
        for p, r in g.groupby("p", sort=True) if len(g) else []:
            r = r.sort_values("camera_hz")
            err = _errors(r["difference"], r["ci_low"], r["ci_high"])
            bottom.errorbar(
                r["camera_hz"],
                r["difference"],
                yerr=err,
                marker="o",
                capsize=3,
                label=f"p={float(str(p)):g}",
            )
        bottom.axhline(0.0, color="grey", lw=0.8)
        _rate_axis(bottom, rows["camera_hz"])
        bottom.set_xlabel("camera rate (Hz)")
        bottom.set_ylabel(f"ρ({a}) − ρ({b})")
        bottom.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return fig


def _rate_axis(ax: Any, rates: pd.Series) -> None:
    """A log axis ticked at the rates themselves (``15 30 60 125``)."""
    ticks = sorted({float(r) for r in rates})
    ax.set_xscale("log")
    ax.set_xticks(ticks)
    ax.set_xticklabels([f"{t:.3g}" for t in ticks])
    ax.minorticks_off()


def _errors(mean: pd.Series, low: pd.Series, high: pd.Series) -> np.ndarray:
    m, lo, hi = (s.to_numpy(dtype=float) for s in (mean, low, high))
    return np.nan_to_num(np.vstack([m - lo, hi - m]), nan=0.0)


# -- comparisons across groups ------------------------------------------------------------


def _per_seed(cells: pd.DataFrame, env: str, group: str, condition: str, metric: str) -> dict:
    rows = cells[
        (cells["env"] == env)
        & (cells["group"] == group)
        & (cells["condition"] == condition)
        & (cells["status"] == "ok")
    ]
    if metric not in rows.columns:
        return {}
    values = rows[metric].astype(float)
    keep = np.isfinite(values)  # a seed without the metric (an evaluation without states)
    return dict(zip(rows["seed"][keep].astype(int), values[keep]))


def comparison_tables(
    cells: pd.DataFrame, comparison: Comparison, envs: Sequence[str], stats: Statistics
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One row per env, pair and metric: both sides' mean and interval over seeds, the
    difference ``a - b`` with its interval and pairing, its verdict and whether ``a`` is the
    better side by that interval (lower MSE, higher everything else)."""
    rows = []
    for env in comparison.envs or envs:
        for pair in comparison.pairs:
            for metric in comparison.metrics:
                a = _per_seed(cells, env, pair.a.group, pair.a.condition, metric)
                b = _per_seed(cells, env, pair.b.group, pair.b.condition, metric)
                if not a or not b:
                    continue
                ia, ib = interval(list(a.values()), stats), interval(list(b.values()), stats)
                lower = BETTER[metric] == "lower"
                d = difference(a, b, stats, higher=not lower)
                v = verdict(d.low, d.high)
                better = {"above 0": "b" if lower else "a", "below 0": "a" if lower else "b"}
                rows.append(
                    {
                        "env": env,
                        "a": pair.a.label,
                        "b": pair.b.label,
                        "metric": metric,
                        "a_mean": float(np.mean(list(a.values()))),
                        "a_ci_low": ia.low,
                        "a_ci_high": ia.high,
                        "n_a": len(a),
                        "b_mean": float(np.mean(list(b.values()))),
                        "b_ci_low": ib.low,
                        "b_ci_high": ib.high,
                        "n_b": len(b),
                        "difference": d.mean,
                        "ci_low": d.low,
                        "ci_high": d.high,
                        "pairing": d.pairing,
                        "verdict": v,
                        "better": better.get(v, ""),
                    }
                )
    table = pd.DataFrame(rows)
    if table.empty:
        return table, table
    shown = pd.DataFrame(
        {
            "env": table["env"],
            "metric": [LABELS.get(m, m) for m in table["metric"]],
            "a": table["a"],
            "a: mean [CI]": [
                _with_ci(m, lo, hi)
                for m, lo, hi in zip(table.a_mean, table.a_ci_low, table.a_ci_high)
            ],
            "b": table["b"],
            "b: mean [CI]": [
                _with_ci(m, lo, hi)
                for m, lo, hi in zip(table.b_mean, table.b_ci_low, table.b_ci_high)
            ],
            "a − b [CI]": [
                _with_ci(m, lo, hi)
                for m, lo, hi in zip(table.difference, table.ci_low, table.ci_high)
            ],
            "n (pairing)": [
                f"{min(x, y)} ({p or 'none'})"
                for x, y, p in zip(table.n_a, table.n_b, table.pairing)
            ],
            "better": [{"a": "a", "b": "b"}.get(w, "not settled") for w in table["better"]],
        }
    )
    return table, shown


def comparison_text(table: pd.DataFrame, comparison: Comparison, stats: Statistics) -> str:
    """Which side each interval favours, counted over envs and metrics; below 4 seeds, what
    an interval and a permutation test can say at that many."""
    if table.empty:
        return "The study has no complete cells of both sides of any pair yet."
    settled = table[table["better"] != ""]
    parts = []
    for (a, b), rows in table.groupby(["a", "b"], sort=False):
        s = settled[(settled["a"] == a) & (settled["b"] == b)]
        wins_a = [f"{r.metric} on {r.env}" for r in s.itertuples() if r.better == "a"]
        wins_b = [f"{r.metric} on {r.env}" for r in s.itertuples() if r.better == "b"]
        text = f"{a} against {b}: of {len(rows)} env and metric rows, "
        text += f"{len(wins_a)} favour {a}" + (f" ({words(wins_a)})" if wins_a else "")
        text += f", {len(wins_b)} favour {b}" + (f" ({words(wins_b)})" if wins_b else "")
        text += f" and {len(rows) - len(s)} are not settled"
        parts.append(text)
    lead = f"{comparison.explains} " if comparison.explains else ""
    text = (
        lead
        + "; ".join(parts)
        + ". A row favours a side only when the whole interval of the difference lies on its "
        "side of 0."
    )
    seeds = table[["n_a", "n_b"]].min(axis=1)
    fewest = int(seeds.min())
    if fewest < 4:
        row = table.iloc[int(np.argmin(seeds.to_numpy()))]
        if row["pairing"] == "paired":  # sign flips of at most `fewest` pairs
            floor, spread = 2 / 2**fewest, "every seed pair agrees in sign"
        else:  # splits of the pooled seeds
            n_a, n_b = int(row["n_a"]), int(row["n_b"])
            floor = 2 / math.comb(n_a + n_b, n_a)
            spread = "the few seeds of the two sides happen to separate"
        method = (
            "the percentile interval spans about the range of the per-seed differences"
            if stats.method == "percentile"
            else f"a {stats.method} interval from {fewest} values is no test either"
        )
        text += (
            f" With {fewest} seeds a side that is favoured means only that {spread}: "
            f"{method}, and no two-sided permutation p-value can be below {floor:.3g}."
        )
    return text


def comparison_figure(table: pd.DataFrame, comparison: Comparison) -> Any:
    """A panel per metric (rows) and env (columns): a bar per side of each pair, with its
    interval."""
    import matplotlib.pyplot as plt

    envs = list(dict.fromkeys(table["env"]))
    metrics = [m for m in comparison.metrics if m in set(table["metric"])]
    fig, axes = plt.subplots(
        len(metrics), len(envs), figsize=(3.6 * len(envs), 2.4 * len(metrics)), squeeze=False
    )
    arms = list(dict.fromkeys([*table["a"], *table["b"]]))
    colours = plt.get_cmap("tab10")
    for i, metric in enumerate(metrics):
        for j, env in enumerate(envs):
            ax = axes[i][j]
            rows = table[(table["env"] == env) & (table["metric"] == metric)]
            values: dict[str, tuple[float, float, float]] = {}
            for r in rows.itertuples():
                values[str(r.a)] = (float(r.a_mean), float(r.a_ci_low), float(r.a_ci_high))
                values[str(r.b)] = (float(r.b_mean), float(r.b_ci_low), float(r.b_ci_high))
            for arm in arms:
                if arm not in values:
                    continue
                m, lo, hi = values[arm]
                err = np.nan_to_num([[m - lo], [hi - m]], nan=0.0)
                k = arms.index(arm)
                ax.bar(k, m, color=colours(k % 10), yerr=err, capsize=3)
            ax.set_xticks([])
            if i == 0:
                ax.set_title(env)
            if j == 0:
                ax.set_ylabel(LABELS.get(metric, metric), fontsize=8)
    handles = [plt.Rectangle((0, 0), 1, 1, color=colours(k % 10)) for k in range(len(arms))]
    fig.legend(handles, arms, loc="lower center", ncol=min(3, len(arms)), fontsize=8)
    fig.tight_layout(rect=(0, 0.04 * math.ceil(len(arms) / 3), 1, 1))
    return fig


# -- the sections -------------------------------------------------------------------------

CAMERA = "Dropout at camera rates"
CAMERA_TEXT = (
    "The dropout sweep repeated with the reward's keypoints captured at camera rates: a camera "
    "at f Hz refreshes the keypoints at its frames and holds them in between, and a keypoint "
    "drops out per camera frame, not per simulator step (hold-last then holds a value for a "
    "whole camera frame or more). The clean reward is the true state's at every step. Same "
    "expert states and sweep seeds as the sweep above."
)


def add_camera(data: StudyData, built: BuiltReport, s: Sections) -> None:
    """The camera-rate sweep: a table at one dropout rate, the rule difference, a figure."""
    table, gap, shown = camera_tables(data.sweep, s.camera, s.statistics)
    built.tables["camera_sweep"] = table
    built.tables["camera_rule_difference"] = gap
    built.add(heading(CAMERA), paragraph(CAMERA_TEXT))
    if shown.empty:
        return
    a, b = s.camera.advantage
    method = s.statistics.method
    built.add_table(
        shown,
        f"Spearman ρ of clean against dropout-corrupted pose rewards at p = {s.camera.p}, by "
        f"env, rule and camera rate: mean over sweep seeds [{s.statistics.level:.0%} {method} "
        f"bootstrap interval]; the {a} − {b} rows are the mean per-seed difference (paired by "
        "sweep seed) with its interval.",
        None,
    )
    built.add(paragraph(camera_text(gap, s.camera)))
    built.add_figure(
        "fig_camera",
        camera_figure(table, gap, s.camera),
        f"dropout at camera rates, one column per env. Top: Spearman ρ at p = {s.camera.p} "
        f"against the camera rate (log scale), a line per rule. Bottom: ρ({a}) − ρ({b}) "
        "against the camera rate, a line per dropout rate p. Error bars are the bootstrap "
        "intervals over sweep seeds.",
        None,
    )


def add_comparisons(data: StudyData, built: BuiltReport, s: Sections) -> None:
    """Each comparison across groups: its table, what it shows, its figure."""
    for comparison in s.comparisons:
        table, shown = comparison_tables(data.cells, comparison, data.envs, s.statistics)
        built.tables[comparison.name] = table
        built.add(heading(comparison.title))
        built.add(paragraph(comparison_text(table, comparison, s.statistics)))
        if table.empty:
            continue
        built.add_table(
            shown,
            f"{comparison.title}: per env and metric, each side's mean over training "
            f"seeds [{s.statistics.level:.0%} {s.statistics.method} bootstrap interval] and the "
            "difference a − b with its interval (paired by training seed where both sides "
            "have the seeds); 'better' names the side the whole interval favours (lower MSE, "
            "higher returns and lengths).",
            None,
        )
        built.add_figure(
            comparison.name,
            comparison_figure(table, comparison),
            f"{comparison.title}: one panel per metric (rows) and env (columns), a bar "
            "per side (group/condition) with its bootstrap interval over training seeds.",
            None,
        )
