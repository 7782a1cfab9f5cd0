"""The real estimator's report tables on hand-made detect tables."""

from __future__ import annotations

import pandas as pd
import pytest

from posekit.report.sections.detector import alignment_table, pitch_table, summary_table


def test_the_pitch_table_weights_the_error_by_each_keypoints_used_frames():
    pitch = pd.DataFrame(
        {
            "keypoint": ["a", "b", "a"],
            "pitch_bin": [0.0, 0.0, 15.0],
            "frames": [10, 10, 4],
            "found_rate": [1.0, 1.0, 0.5],
            "missing_rate": [0.0, 0.5, 0.5],
            "used": [10, 5, 2],
            "bias_x": [0.0] * 3,
            "bias_z": [0.0] * 3,
            "mean_error": [0.1, 0.4, 0.3],
        }
    )
    table, shown = pitch_table({"Humanoid-v5": {"pitch": pitch}})
    first = table.iloc[0]
    assert first.mean_error == pytest.approx((10 * 0.1 + 5 * 0.4) / 15)
    assert first.missing_rate == pytest.approx(0.25) and first.frames == 10
    assert list(shown["torso pitch (°, bin from)"]) == ["0", "15"]


def test_summary_and_alignment_tables_show_every_env_and_source():
    summary = pd.DataFrame(
        [
            {
                "frames": 20,
                "found": 15,
                "detection_rate": 0.75,
                "seconds_per_frame": 0.2,
                "render_seconds": 0.1,
                "detect_seconds": 0.1,
                "mean_error": 0.05,
                "frames_with_swap": 3,
                "mode": "tracking",
            }
        ]
    )
    _, shown = summary_table({"Humanoid-v5": {"summary": summary}})
    assert shown.iloc[0]["pose found"] == "15 (75%)"
    alignment = pd.DataFrame(
        {
            "source": ["detector", "detector-fitted", "detector-fitted"],
            "condition": ["detector (masked)", "detector-fitted", "detector-fitted"],
            "rule": ["masked"] * 3,
            "spearman": [0.5, 0.4, 0.6],
            "n_steps": [20] * 3,
        }
    )
    _, shown = alignment_table({"Humanoid-v5": {"alignment": alignment}})
    assert list(shown["spearman"]) == ["0.500", "0.500 ± 0.141 (n=2)"]
