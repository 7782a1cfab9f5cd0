"""The camera-rate section: the dropout sweep repeated with the reward's keypoints captured at
camera rates (``sweep.camera_rates``).

At one dropout rate (``report.camera.p``): Spearman by env, rule and camera rate, and the
difference between two rules (hold minus masked by default) with its interval, paired by
sweep seed, at every dropout rate. Tables: ``camera_sweep`` and ``camera_rule_difference``;
figure: ``fig_camera``. A report has the section when the sweep has rows at a camera rate
other than the simulator's. A verdict is read off an interval: a difference is "above 0" or
"below 0" when its whole interval is, and "not settled" otherwise.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from posekit.report.blocks import BuiltReport, heading, paragraph
from posekit.report.config import CameraSection, Statistics
from posekit.report.data import StudyData
from posekit.report.formatting import verdict, with_ci
from posekit.report.plotting import pyplot
from posekit.report.sections.base import Colours, Section
from posekit.report.sections.derive import Sections
from posekit.report.stats import difference, interval, sample_std

__all__ = ["has_camera_rows", "camera_tables", "camera_text", "camera_figure", "SECTION"]

CAMERA = "Dropout at camera rates"
CAMERA_TEXT = (
    "The dropout sweep repeated with the reward's keypoints captured at camera rates: a camera "
    "at f Hz refreshes the keypoints at its frames and holds them in between, and a keypoint "
    "drops out per camera frame, not per simulator step (hold-last then holds a value for a "
    "whole camera frame or more). The clean reward is the true state's at every step. Same "
    "expert states and sweep seeds as the sweep above."
)


def has_camera_rows(sweep: pd.DataFrame) -> bool:
    """Whether the sweep has rows at a camera rate other than the simulator's."""
    return "simulator" in sweep.columns and bool((~sweep["simulator"].astype(bool)).any())


def _rate(hz: float, simulator: bool) -> str:
    text = f"{hz:.4g} Hz"
    return f"{text} (simulator)" if simulator else text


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
                    else with_ci(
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
                else with_ci(g["difference"].iloc[0], g["ci_low"].iloc[0], g["ci_high"].iloc[0], 3)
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
            f"{env}: {a} − {b} is {with_ci(s['difference'], s['ci_low'], s['ci_high'], 3)} "
            f"at the simulator's {s['camera_hz']:.4g} Hz ({s['verdict']}) and "
            f"{with_ci(c['difference'], c['ci_low'], c['ci_high'], 3)} at {c['camera_hz']:.4g}"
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
    envs = list(dict.fromkeys(table["env"]))
    fig, axes = pyplot().subplots(2, len(envs), figsize=(4.2 * len(envs), 6.4), squeeze=False)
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


def build(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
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


def present(data: StudyData, s: Sections) -> bool:
    """Whether the report has this section."""
    return bool(has_camera_rows(data.sweep))


SECTION = Section("camera", present=present, build=build)
