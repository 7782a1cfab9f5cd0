"""The report's camera-rate and comparison sections on hand-made tables."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from posekit.errors import ConfigError
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.loading import load_profile
from posekit.report.config import CameraSection, Comparison, Statistics
from posekit.report.formatting import verdict
from posekit.report.sections.camera import camera_tables, camera_text, has_camera_rows
from posekit.report.sections.comparisons import comparison_tables, comparison_text
from posekit.report.sections.sweep import simulator_rows

STATS = Statistics(resamples=999)


def sweep_rows() -> pd.DataFrame:
    """Walker2d at its own 125 Hz and a 30 Hz camera, p = 0.3 and 0.5, 4 sweep seeds:
    hold beats masked by 0.1 at 125 Hz (every seed) and loses by 0.05 at 30 Hz (every seed)."""
    rows = []
    for hz, simulator, gap in ((125.0, True, 0.1), (30.0, False, -0.05)):
        for p in (0.3, 0.5):
            for seed in range(4):
                masked = 0.6 + 0.01 * seed
                for rule, value in (("masked", masked), ("hold", masked + gap), ("zero", 0.1)):
                    rows.append(
                        {
                            "env": "Walker2d-v5",
                            "rule": rule,
                            "p": p,
                            "seed": seed,
                            "spearman": value,
                            "camera_hz": hz,
                            "simulator": simulator,
                        }
                    )
    return pd.DataFrame(rows)


def test_the_camera_tables_give_means_and_the_paired_rule_difference():
    sweep = sweep_rows()
    assert has_camera_rows(sweep) and len(simulator_rows(sweep)) == len(sweep) // 2
    table, gap, shown = camera_tables(sweep, CameraSection(p=0.3), STATS)
    masked = table[(table.rule == "masked") & (table.camera_hz == 30.0)].iloc[0]
    assert masked.spearman_mean == pytest.approx(0.615)  # mean of 0.60..0.63
    assert masked.n_seeds == 4
    at = {float(str(r.camera_hz)): r for r in gap[gap.p == 0.3].itertuples()}
    assert at[125.0].difference == pytest.approx(0.1)
    assert at[30.0].difference == pytest.approx(-0.05)
    # every seed has the same difference: the paired interval is that point
    assert at[125.0].ci_low == pytest.approx(0.1)
    assert at[125.0].verdict == "above 0"
    assert at[30.0].verdict == "below 0"
    assert at[30.0].pairing == "paired"
    assert list(shown.columns) == ["env", "simulator (Hz)", "rule", "simulator's rate", "30 Hz"]
    assert shown.iloc[0]["simulator (Hz)"] == "125"
    assert shown.iloc[-1]["rule"] == "hold − masked"
    text = camera_text(gap, CameraSection(p=0.3))
    assert "at the simulator's 125 Hz (above 0)" in text and "at 30 Hz (below 0)" in text


def test_a_sweep_without_camera_rates_is_all_simulator_rows():
    old = sweep_rows().drop(columns=["camera_hz", "simulator"])
    assert not has_camera_rows(old)
    assert len(simulator_rows(old)) == len(old)


def test_verdicts_read_the_whole_interval():
    assert verdict(0.01, 0.2) == "above 0"
    assert verdict(-0.2, -0.01) == "below 0"
    assert verdict(-0.1, 0.1) == "not settled"
    assert verdict(math.nan, math.nan) == "not settled"


def cells() -> pd.DataFrame:
    """Two groups, two seeds: phase/clean has lower MSE on every seed, equal env return."""
    rows = []
    for group, mse in (("reference", 0.02), ("phase", 0.01)):
        for seed in (0, 1):
            rows.append(
                {
                    "env": "Hopper-v5",
                    "group": group,
                    "condition": "clean",
                    "seed": seed,
                    "status": "ok",
                    "keypoint_mse": mse + 0.001 * seed,
                    "env_return": 100.0 + seed,
                }
            )
    return pd.DataFrame(rows)


def phase_vs_reference(*metrics: str) -> Comparison:
    """The comparison of phase/clean against reference/clean in ``metrics``."""
    return Comparison.model_validate(
        {
            "name": "fig_phase",
            "title": "Phase",
            "pairs": [{"a": "phase/clean", "b": "reference/clean"}],
            "metrics": list(metrics),
        }
    )


def test_a_comparison_pairs_by_seed_and_names_the_better_side_by_direction():
    comparison = phase_vs_reference("keypoint_mse", "env_return")
    table, shown = comparison_tables(cells(), comparison, ["Hopper-v5"], STATS)
    mse = table[table.metric == "keypoint_mse"].iloc[0]
    assert mse.difference == pytest.approx(-0.01)
    assert mse.pairing == "paired" and mse.verdict == "below 0"
    assert mse.better == "a"  # lower MSE is better: phase
    ret = table[table.metric == "env_return"].iloc[0]
    assert ret.difference == 0.0 and ret.better == ""
    assert list(shown["better"]) == ["a", "not settled"]
    text = comparison_text(table, comparison, STATS)
    assert "1 favour phase/clean (keypoint_mse on Hopper-v5)" in text
    assert "0 favour reference/clean" in text and "1 are not settled" in text
    assert "no two-sided permutation p-value can be below 0.5" in text  # 2 seeds


def test_a_seed_without_the_metric_is_left_out_of_a_comparison():
    comparison = phase_vs_reference("distance")
    data = cells().assign(distance=[1.0, 1.5, 2.0, float("nan")])  # phase seed 1 has none
    row = comparison_tables(data, comparison, ["Hopper-v5"], STATS)[0].iloc[0]
    assert (row.n_a, row.n_b) == (1, 2)
    assert row.a_mean == pytest.approx(2.0) and row.b_mean == pytest.approx(1.25)
    # one seed on a side: too few seeds for a paired or unpaired interval
    assert row.pairing == "" and row.difference == pytest.approx(0.75)


def test_unpaired_sides_give_the_split_bound_and_the_interval_method_is_named():
    comparison = phase_vs_reference("keypoint_mse")
    data = cells()
    data.loc[data.group == "phase", "seed"] += 10  # no seed shared: unpaired
    bca = STATS.model_copy(update={"method": "BCa"})
    table, _ = comparison_tables(data, comparison, ["Hopper-v5"], bca)
    assert table.pairing.iloc[0] == "unpaired"
    text = comparison_text(table, comparison, bca)
    # 2 seeds a side: 6 splits of the 4 values, the observed one and its mirror extreme
    assert "no two-sided permutation p-value can be below 0.333" in text
    assert "a BCa interval from 2 values is no test either" in text
    assert "percentile" not in text


def test_a_comparison_of_groups_the_study_lacks_is_refused_before_training():
    data = load_profile("beyond").model_dump(mode="json")
    data["report"]["comparisons"][0]["pairs"][0]["a"] = "nosuchgroup/clean"
    with pytest.raises(ConfigError, match="no group 'nosuchgroup' with condition 'clean'"):
        StudyConfig.from_dict(data)
    with pytest.raises(ConfigError, match="is not GROUP/CONDITION"):
        data["report"]["comparisons"][0]["pairs"][0]["a"] = "clean"
        StudyConfig.from_dict(data)
