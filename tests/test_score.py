"""``posekit score``: a recorded track against a reference track, with hand-computed errors."""

from __future__ import annotations

import json
import shutil
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from matplotlib.patches import Rectangle

from posekit.errors import PosekitError
from posekit.flows.cli import main
from posekit.phase import PhaseWindow
from posekit.pipeline.store import ArtifactStore
from posekit.score import (
    ScoreOptions,
    Track,
    align_tracks,
    load_score_config,
    parse_map,
    read_reference_artifact,
    read_track,
    score_figure,
    score_tracks,
    track_from_coco,
    track_from_table,
)

#: frame -> keypoint -> (x, y, confidence); a keypoint left out of a frame is absent
Frames = Mapping[int, Mapping[str, tuple[float, float, float]]]

REFERENCE: Frames = {
    0: {"hip": (0.0, 1.0, 0.9), "knee": (0.1, 0.5, 0.8), "ankle": (0.2, 0.0, 0.7)},
    1: {"hip": (0.3, 1.1, 0.9), "knee": (0.5, 0.6, 0.6), "ankle": (0.4, 0.1, 1.0)},
    2: {"hip": (0.6, 1.0, 0.5), "knee": (0.9, 0.4, 0.9), "ankle": (0.9, 0.0, 0.9)},
    3: {"hip": (0.9, 0.9, 1.0), "knee": (1.2, 0.5, 0.7), "ankle": (1.4, 0.1, 0.8)},
}

# The hand-computed case: keypoints a and b over three frames.
SMALL_REFERENCE: Frames = {
    0: {"a": (0, 0, 1), "b": (1, 0, 1)},
    1: {"a": (0, 0, 1), "b": (1, 1, 1)},
    2: {"a": (0, 0, 1), "b": (1, 2, 1)},
}
SMALL_TRACK: Frames = {
    0: {"a": (0, 0, 1.0), "b": (1, 0, 1.0)},  # exact
    1: {"a": (1, 0, 0.5)},  # a one unit off (d = 1), b absent
    2: {"a": (0, 0, 1.0), "b": (2, 2, 0.5)},  # b one unit off (d = 1)
}


def table(frames: Frames) -> pd.DataFrame:
    rows = [
        {"frame": f, "keypoint": name, "x": x, "y": y, "confidence": c}
        for f, kps in frames.items()
        for name, (x, y, c) in kps.items()
    ]
    return pd.DataFrame(rows, columns=["frame", "keypoint", "x", "y", "confidence"])


def coco(frames: Frames, names: list[str], categories: bool = True) -> dict | list:
    entries = []
    for f, kps in frames.items():
        values: list[float] = []
        for name in names:
            values += list(kps[name]) if name in kps else [0.0, 0.0, 0.0]
        entries.append({"image_id": f, "category_id": 1, "keypoints": values})
    if not categories:
        return entries
    return {"annotations": entries, "categories": [{"id": 1, "keypoints": names}]}


def write(path: Path, frames: Frames) -> Path:
    """``frames`` as a file in the format ``path``'s suffix names."""
    if path.suffix == ".csv":
        table(frames).to_csv(path, index=False)
    elif path.suffix == ".parquet":
        table(frames).to_parquet(path, index=False)
    else:
        names = list(dict.fromkeys(n for kps in frames.values() for n in kps))
        path.write_text(json.dumps(coco(frames, names)))
    return path


def score(track: Frames, reference: Frames, **options) -> tuple[pd.DataFrame, pd.DataFrame]:
    t, r = align_tracks(track_from_table(table(track)), track_from_table(table(reference)))
    result = score_tracks(t, r, ScoreOptions(**options))
    return result.per_frame, result.per_keypoint


def message(exc: pytest.ExceptionInfo[PosekitError]) -> str:
    return str(exc.value)


# --- a track equal to the reference ---------------------------------------------------------


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".json"])
@pytest.mark.parametrize("rule", ["zero", "hold", "masked"])
def test_a_track_equal_to_the_reference_scores_zero_in_every_format(tmp_path, suffix, rule):
    path = write(tmp_path / f"track{suffix}", REFERENCE)
    track, reference = align_tracks(read_track(path), read_track(path))
    for weighting in (False, True):
        result = score_tracks(track, reference, ScoreOptions(rule, confidence_weighting=weighting))
        assert result.per_frame["error"].tolist() == [0.0] * 4
        assert result.per_frame["reward"].tolist() == [1.0] * 4
        assert result.per_frame["reference_frame"].tolist() == [0, 1, 2, 3]
        assert result.per_frame["visible"].tolist() == [3] * 4
        assert result.per_keypoint["keypoint"].tolist() == ["hip", "knee", "ankle"]
        assert result.per_keypoint["mse"].tolist() == [0.0] * 3
        assert result.per_keypoint["missing"].tolist() == [0] * 3


def test_the_three_formats_read_to_the_same_track(tmp_path):
    tracks = [
        read_track(write(tmp_path / f"t{s}", REFERENCE)) for s in (".csv", ".parquet", ".json")
    ]
    for other in tracks[1:]:
        assert other.names == tracks[0].names
        np.testing.assert_array_equal(other.frames, tracks[0].frames)
        np.testing.assert_allclose(other.xy, tracks[0].xy)
        np.testing.assert_allclose(other.confidence, tracks[0].confidence)


# --- the rules, by hand ---------------------------------------------------------------------


def test_zero_puts_a_missing_keypoint_at_the_origin():
    # frame 1: a d=1, b (0,0) vs (1,1): 2 -> 3; frame 2: b d=1 -> 1 (sum form)
    per_frame, per_keypoint = score(SMALL_TRACK, SMALL_REFERENCE, rule="zero")
    assert per_frame["error"].tolist() == [0.0, 3.0, 1.0]
    assert per_frame["visible"].tolist() == [2, 1, 2]
    assert per_frame["reward"].tolist() == pytest.approx([1.0, np.exp(-15.0), np.exp(-5.0)])
    assert per_keypoint["mse"].tolist() == pytest.approx([1 / 3, 1.0])
    assert per_keypoint["missing"].tolist() == [0, 1]
    assert per_keypoint["missing_rate"].tolist() == pytest.approx([0.0, 1 / 3])
    assert per_keypoint["mean_confidence"].tolist() == pytest.approx([2.5 / 3, 0.75])


def test_hold_keeps_the_last_value_seen():
    # frame 1: b holds (1,0) vs (1,1): 1, plus a's 1 -> 2
    per_frame, per_keypoint = score(SMALL_TRACK, SMALL_REFERENCE, rule="hold")
    assert per_frame["error"].tolist() == [0.0, 2.0, 1.0]
    assert per_keypoint["mse"].tolist() == pytest.approx([1 / 3, 2 / 3])


def test_masked_is_the_mean_over_the_visible_keypoints():
    # frame 1: a alone, 1 / 1; frame 2: (0 + 1) / 2
    per_frame, per_keypoint = score(SMALL_TRACK, SMALL_REFERENCE, rule="masked")
    assert per_frame["error"].tolist() == pytest.approx([0.0, 1.0, 0.5], abs=1e-7)
    assert per_keypoint["mse"].tolist() == pytest.approx([1 / 3, 0.5])  # b over frames 0, 2


@pytest.mark.parametrize(
    "rule, expected",
    [
        # frame 1: c_a = 0.5 (d = 1), b absent; frame 2: c_a = 1 (d = 0), c_b = 0.5 (d = 1)
        ("masked", [0.0, 0.5 / 0.5, 0.5 / 1.5]),
        ("zero", [0.0, (0.5 * 1 + 1.0 * 2) / 1.5, 0.5 / 1.5]),  # the zeroed b weighs 1
        ("hold", [0.0, (0.5 * 1 + 1.0 * 1) / 1.5, 0.5 / 1.5]),  # b held with frame 0's c = 1
    ],
)
def test_confidence_weighting_weights_each_keypoint_by_its_confidence(rule, expected):
    per_frame, _ = score(SMALL_TRACK, SMALL_REFERENCE, rule=rule, confidence_weighting=True)
    assert per_frame["error"].tolist() == pytest.approx(expected, abs=1e-7)


def test_a_confidence_below_the_threshold_is_missing():
    # min 0.6: frame 1 has nothing visible (a at 0.5, b absent), frame 2 loses b (0.5)
    per_frame, per_keypoint = score(SMALL_TRACK, SMALL_REFERENCE, rule="masked", min_confidence=0.6)
    np.testing.assert_array_equal(per_frame["error"], [0.0, np.nan, 0.0])  # nothing visible
    assert per_frame["visible"].tolist() == [2, 0, 1]
    assert per_keypoint["missing"].tolist() == [1, 2]
    # hold: frame 1 a holds (0,0) (0), b holds (1,0) vs (1,1) (1); frame 2 b holds it vs (1,2)
    per_frame, _ = score(SMALL_TRACK, SMALL_REFERENCE, rule="hold", min_confidence=0.6)
    assert per_frame["error"].tolist() == [0.0, 1.0, 4.0]


def test_hold_before_a_keypoint_is_first_seen_holds_its_first_value():
    track = {0: {"a": (0, 0, 1)}, 1: {"a": (0, 0, 1), "b": (1, 1, 1)}, 2: SMALL_REFERENCE[2]}
    per_frame, _ = score(track, SMALL_REFERENCE, rule="hold")
    assert per_frame["error"].tolist() == [1.0, 0.0, 0.0]  # frame 0: b = (1,1) vs (1,0)


def test_hold_of_a_keypoint_never_seen_is_an_error():
    track = {f: {"a": (0, 0, 1), "b": (1, 0, 0.2)} for f in range(3)}
    with pytest.raises(PosekitError) as exc:
        score(track, SMALL_REFERENCE, rule="hold", min_confidence=0.5)
    assert "b never seen with confidence >= 0.5: hold has no value to hold" in message(exc)
    per_frame, per_keypoint = score(track, SMALL_REFERENCE, rule="zero", min_confidence=0.5)
    assert per_keypoint["missing_rate"].tolist() == [0.0, 1.0]


def test_a_gap_in_the_frame_numbers_is_a_frame_with_every_keypoint_missing():
    track = {0: SMALL_REFERENCE[0], 2: SMALL_REFERENCE[2]}
    per_frame, _ = score(track, SMALL_REFERENCE, rule="zero")
    assert per_frame["frame"].tolist() == [0, 1, 2]
    assert per_frame["visible"].tolist() == [2, 0, 2]
    assert per_frame["error"].tolist() == [0.0, 0.0 + 2.0, 0.0]  # a at (0,0) already; b 1+1


def test_root_and_scale_normalisation_remove_a_shift_and_a_size():
    moved = {
        f: {n: (3 + 2 * x, -1 + 2 * y, c) for n, (x, y, c) in kps.items()}
        for f, kps in REFERENCE.items()
    }
    per_frame, _ = score(moved, REFERENCE, rule="zero")
    assert (per_frame["error"] > 1).all()
    per_frame, _ = score(moved, REFERENCE, rule="zero", root="hip", segment=("hip", "knee"))
    assert per_frame["error"].tolist() == pytest.approx([0.0] * 4, abs=1e-12)


# --- fixed and phase-aligned indexing -------------------------------------------------------


def test_phase_aligned_indexing_scores_a_delayed_copy_zero_where_fixed_does_not():
    reference = {i: {"a": (i, 0, 1), "b": (i, 1, 1)} for i in range(5)}
    delayed = {t: reference[max(t - 1, 0)] for t in range(5)}  # one frame late
    per_frame, _ = score(delayed, reference, rule="zero")
    # fixed: from t = 1 on, a and b are each one unit behind in x: 1 + 1
    assert per_frame["error"].tolist() == [0.0, 2.0, 2.0, 2.0, 2.0]
    assert per_frame["reference_frame"].tolist() == [0, 1, 2, 3, 4]
    per_frame, _ = score(delayed, reference, rule="zero", phase=PhaseWindow(window=2))
    assert per_frame["error"].tolist() == [0.0] * 5
    assert per_frame["reference_frame"].tolist() == [0, 0, 1, 2, 3]


def test_fixed_indexing_scores_frames_past_the_reference_against_its_last():
    track = {f: SMALL_REFERENCE[2] for f in range(5)}
    per_frame, _ = score(track, SMALL_REFERENCE, rule="zero")
    assert per_frame["reference_frame"].tolist() == [0, 1, 2, 2, 2]
    assert per_frame["error"].tolist() == [4.0, 1.0, 0.0, 0.0, 0.0]


# --- mapping --------------------------------------------------------------------------------


def test_a_mapping_renames_drops_and_orders_by_the_body_set():
    hopper = {  # the reference in Hopper-v5's body names, listed out of the body set's order
        f: {"foot": (x, 0, 1), "torso": (x, 1.2, 1), "thigh": (x, 0.9, 1), "leg": (x, 0.5, 1)}
        for f, x in enumerate((0.0, 0.1, 0.2))
    }
    rename = {"foot": "toe", "torso": "neck", "thigh": "hip", "leg": "knee"}
    track = {
        f: {rename[n]: v for n, v in kps.items()} | {"nose": (9, 9, 1)} for f, kps in hopper.items()
    }
    mapping = parse_map(["toe=foot", "neck=torso", "hip=thigh", "knee=leg", "nose="])
    t, r = align_tracks(
        track_from_table(table(track)), track_from_table(table(hopper)), mapping, "Hopper-v5"
    )
    assert t.names == r.names == ("torso", "thigh", "leg", "foot")
    dropped = {**mapping, "nose": ""}  # a config's "" drops a keypoint as --map nose= does
    assert align_tracks(track_from_table(table(track)), track_from_table(table(hopper)), dropped)
    result = score_tracks(t, r, ScoreOptions("zero"))
    assert result.per_frame["error"].tolist() == [0.0] * 3


def test_unequal_keypoint_sets_name_the_extra_and_the_missing_names():
    track = track_from_table(table({0: {"a": (0, 0, 1), "c": (0, 0, 1)}}), "track.csv")
    reference = track_from_table(table({0: {"a": (0, 0, 1), "b": (0, 0, 1)}}), "ref.csv")
    with pytest.raises(PosekitError) as exc:
        align_tracks(track, reference)
    assert (
        "the keypoint sets differ after mapping: in track.csv but not in ref.csv: c; "
        "in ref.csv but not in track.csv: b"
    ) in message(exc)
    with pytest.raises(PosekitError) as exc:
        align_tracks(track, reference, {"z": "b"})
    assert "map: 'z' is not a keypoint of track.csv (its keypoints: a, c)" in message(exc)
    with pytest.raises(PosekitError) as exc:
        align_tracks(track, reference, {"c": "a"})
    assert "map: 'a' and 'c' map to one name, 'a'" in message(exc)
    with pytest.raises(PosekitError) as exc:
        align_tracks(track, reference, {"c": "b"}, "Hopper-v5")
    assert "body set Hopper-v5: a, b are not its bodies (its bodies: torso, " in message(exc)


def test_a_bad_map_option_says_what_is_expected():
    with pytest.raises(PosekitError, match="--map 'knee': expected TRACK_NAME=REFERENCE_NAME"):
        parse_map(["knee"])
    with pytest.raises(PosekitError, match="--map: 'knee' is mapped twice"):
        parse_map(["knee=leg", "knee=thigh"])


def test_a_score_config_is_checked_by_key(tmp_path):
    path = tmp_path / "map.yaml"
    path.write_text("map: {toe: foot}\nbody_set: Hopper-v5\nnames: [a, b]\n")
    config = load_score_config(path)
    assert config.map == {"toe": "foot"} and config.body_set == "Hopper-v5"
    path.write_text("maps: {toe: foot}\n")
    with pytest.raises(PosekitError) as exc:
        load_score_config(path)
    assert "is not a valid score config:\n  maps: Extra inputs are not permitted" in message(exc)
    assert "did you mean 'map'?" in message(exc)


def test_a_reference_with_a_missing_keypoint_is_refused():
    reference = {0: SMALL_REFERENCE[0], 1: {"a": (0, 0, 1)}, 2: SMALL_REFERENCE[2]}
    with pytest.raises(PosekitError) as exc:
        score(SMALL_TRACK, reference)
    assert "a reference must hold every keypoint in every frame" in message(exc)
    assert "keypoint 'b' is missing in frames 1" in message(exc)


# --- malformed input: which row, which column -----------------------------------------------


def csv_error(tmp_path: Path, text: str) -> str:
    path = tmp_path / "track.csv"
    path.write_text(text)
    with pytest.raises(PosekitError) as exc:
        read_track(path)
    return message(exc)


def test_missing_columns_are_listed_with_the_columns_found(tmp_path):
    text = csv_error(tmp_path, "frame,name,x\n0,a,1.0\n")
    assert text == (
        f"{tmp_path / 'track.csv'}: missing columns keypoint, y (columns found: frame, name, x); "
        "a track has columns frame, keypoint, x, y (or x, z) and optionally confidence"
    )


@pytest.mark.parametrize(
    "value, shown", [("nan", "'nan'"), ("inf", "'inf'"), ("", "an empty cell")]
)
def test_a_non_finite_coordinate_names_its_row_line_column_frame_and_keypoint(
    tmp_path, value, shown
):
    text = csv_error(tmp_path, f"frame,keypoint,x,y\n0,a,0,0\n0,b,1,0\n1,a,0,{value}\n1,b,1,0\n")
    assert text.splitlines() == [
        f"{tmp_path / 'track.csv'} is not a valid keypoint track:",
        f"  row 3 (line 4), column y (frame 1, keypoint 'a'): {shown} is not a finite number",
    ]


def test_every_bad_cell_is_listed_one_line_each(tmp_path):
    text = csv_error(
        tmp_path,
        "frame,keypoint,x,y,confidence\n0,a,0,0,1\n1.5,a,0,0,1\n2,,0,0,1\n3,a,x,0,-1\n",
    )
    assert text.splitlines()[1:] == [
        "  row 2 (line 3), column frame (keypoint 'a'): '1.5' is not an integer frame number",
        "  row 3 (line 4), column keypoint (frame 2): an empty cell is not a keypoint name",
        "  row 4 (line 5), column x (frame 3, keypoint 'a'): 'x' is not a finite number",
        "  row 4 (line 5), column confidence (frame 3, keypoint 'a'): '-1' is not a finite "
        "confidence >= 0",
    ]


def test_parquet_rows_are_numbered_from_1(tmp_path):
    path = tmp_path / "track.parquet"
    rows = table(SMALL_REFERENCE)
    rows.loc[1, "x"] = np.nan
    rows.to_parquet(path, index=False)
    with pytest.raises(PosekitError) as exc:
        read_track(path)
    assert "  row 2, column x (frame 0, keypoint 'b'): NaN is not a finite number" in (message(exc))


def test_duplicate_frame_keypoint_rows_are_named(tmp_path):
    text = csv_error(tmp_path, "frame,keypoint,x,y\n0,a,0,0\n0,b,0,0\n0,a,1,1\n")
    assert "  rows 1, 3 (lines 2, 4): frame 0, keypoint 'a' appears more than once" in text


def test_an_empty_track_is_refused(tmp_path):
    assert "the track is empty (no data rows)" in csv_error(tmp_path, "frame,keypoint,x,y\n")
    path = tmp_path / "track.json"
    path.write_text("[]")
    with pytest.raises(PosekitError, match="the track is empty"):
        read_track(path, ["a"])


def test_an_unknown_format_or_a_missing_file_is_refused(tmp_path):
    with pytest.raises(PosekitError, match="unknown track format '.txt'"):
        read_track(tmp_path / "track.txt")
    with pytest.raises(PosekitError, match="no such file"):
        read_track(tmp_path / "track.csv")


def coco_error(data, names: list[str] | None = None) -> str:
    with pytest.raises(PosekitError) as exc:
        track_from_coco(data, "track.json", names)
    return message(exc)


def test_coco_names_come_from_the_caller_or_the_categories():
    entries = coco(SMALL_REFERENCE, ["a", "b"], categories=False)
    assert track_from_coco(entries, "t.json", ["a", "b"]).names == ("a", "b")
    assert track_from_coco(coco(SMALL_REFERENCE, ["a", "b"]), "t.json").names == ("a", "b")
    assert "carries no keypoint names" in coco_error(entries)
    unnumbered = [{"keypoints": e["keypoints"]} for e in entries]  # frames by position
    assert track_from_coco(unnumbered, "t.json", ["a", "b"]).frames.tolist() == [0, 1, 2]


def test_coco_c_zero_is_an_absent_keypoint():
    track = track_from_coco(coco(SMALL_TRACK, ["a", "b"]), "t.json")
    assert track.present.tolist() == [[True, True], [True, False], [True, True]]


def test_malformed_coco_entries_name_the_entry_frame_and_value():
    names = ["a", "b"]
    assert "entry 2 (frame 1): no 'keypoints' (entry keys: image_id)" in coco_error(
        [{"image_id": 0, "keypoints": [0, 0, 1, 0, 0, 1]}, {"image_id": 1}], names
    )
    assert "entry 1 (frame 0), keypoints: 5 values, not a multiple of 3" in coco_error(
        [{"image_id": 0, "keypoints": [0, 0, 1, 0, 0]}], names
    )
    assert "entry 1 (frame 0), keypoints: 9 values, 3 keypoints, but --names names 2" in (
        coco_error([{"image_id": 0, "keypoints": [0, 0, 1] * 3}], names)
    )
    text = coco_error([{"frame": 7, "keypoints": [0, 0, 1, 0, float("nan"), 1]}], names)
    assert "entry 1 (frame 7), keypoints[4] (y of 'b'): NaN is not a finite number" in text
    text = coco_error([{"frame": 7, "keypoints": [0, None, 1, 0, 0, 1]}], names)
    assert "entry 1 (frame 7), keypoints[1] (y of 'a'): null is not a finite number" in text
    text = coco_error([{"frame": 0.5, "keypoints": [0, 0, 1, 0, 0, 1]}], names)
    assert "entry 1, frame: 0.5 is not an integer frame number" in text
    text = coco_error([{"image_id": 3, "keypoints": [0, 0, 1, 0, 0, 1]}] * 2, names)
    assert "entries 1, 2: frame 3 appears more than once" in text
    assert "this object has keys images" in coco_error({"images": []}, names)


# --- the command ----------------------------------------------------------------------------


def test_score_end_to_end_writes_the_tables_and_the_figure(tmp_path, capsys):
    track = write(tmp_path / "trainee.json", REFERENCE)
    reference = write(tmp_path / "coach.csv", REFERENCE)
    out = tmp_path / "out"
    assert main(["score", str(track), str(reference), "--rule", "hold", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "scored 4 frames of" in printed and "rule hold, fixed index" in printed
    assert "mean error 0, mean reward 1.0000, missing rate 0.0%" in printed
    names = {"per_frame.csv", "per_frame.parquet", "per_keypoint.csv", "per_keypoint.parquet"}
    assert names | {"score.png"} == {p.name for p in out.iterdir()}
    per_frame = pd.read_csv(out / "per_frame.csv")
    assert list(per_frame.columns) == ["frame", "reference_frame", "error", "reward", "visible"]
    assert per_frame["error"].tolist() == [0.0] * 4
    pd.testing.assert_frame_equal(pd.read_parquet(out / "per_frame.parquet"), per_frame)
    per_keypoint = pd.read_parquet(out / "per_keypoint.parquet")
    assert list(per_keypoint.columns) == [
        "keypoint",
        "mse",
        "missing",
        "missing_rate",
        "mean_confidence",
    ]
    assert per_keypoint["mse"].tolist() == [0.0] * 3
    assert (out / "score.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_score_maps_names_from_the_config_and_the_command_and_aligns_phase(tmp_path, capsys):
    reference = {i: {"a": (i, 0, 1), "b": (i, 1, 1)} for i in range(5)}
    delayed = {
        t: {"A": reference[max(t - 1, 0)]["a"], "B": reference[max(t - 1, 0)]["b"]}
        for t in range(5)
    }
    config = tmp_path / "map.json"
    config.write_text(json.dumps({"map": {"A": "a", "B": "wrong"}}))
    base = ["score", str(write(tmp_path / "t.parquet", delayed))]
    base += [str(write(tmp_path / "r.csv", reference)), "--config", str(config), "--map", "B=b"]
    out = tmp_path / "out"
    assert main([*base, "--rule", "zero", "--out", str(out)]) == 0
    assert pd.read_csv(out / "per_frame.csv")["error"].tolist() == [0.0, 2.0, 2.0, 2.0, 2.0]
    assert main([*base, "--rule", "zero", "--phase-window", "2", "--out", str(out)]) == 0
    per_frame = pd.read_csv(out / "per_frame.csv")
    assert per_frame["error"].tolist() == [0.0] * 5
    assert per_frame["reference_frame"].tolist() == [0, 0, 1, 2, 3]
    assert "phase-aligned (window 2)" in capsys.readouterr().out


def test_score_help_names_the_formats_and_the_outputs(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["score", "--help"])
    assert exit_.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "COCO-style keypoint JSON" in text and "per_keypoint.csv/.parquet and score.png" in text
    assert "(default masked)" in text and "--min-confidence" in text
    assert "--reference-artifact KEY" in text and "columns frame, keypoint, x, y, or x, z" in text


@pytest.mark.parametrize(
    "args, expected",
    [
        (["--alpha", "0"], "--alpha must be a finite number > 0, got 0.0"),
        (["--min-confidence", "nan"], "--min-confidence must be a finite number >= 0"),
        (["--max-lag", "2"], "--max-lag needs --phase-window"),
        (["--phase-window", "-1"], "--phase-window must be >= 0 frames, got -1"),
        (["--scale", "a"], "--scale 'a': expected two keypoint names, A,B"),
        (["--map", "a"], "--map 'a': expected TRACK_NAME=REFERENCE_NAME"),
        (["--body-set", "Walker3d-v5"], "no profile for env 'Walker3d-v5'"),
        (["--map", "b=c"], "ref.parquet but not in "),
        (["--root", "knee"], "'knee' (--root / --scale) is not a keypoint of both tracks"),
        (["BAD"], "row 2 (line 3), column x (frame 0, keypoint 'b'): 'nan' is not a finite"),
    ],
)
def test_score_exits_2_on_bad_input_before_writing_anything(tmp_path, capsys, args, expected):
    track = write(tmp_path / "track.csv", SMALL_REFERENCE)
    if args == ["BAD"]:
        rows = table(SMALL_REFERENCE).astype({"x": object})
        rows.loc[1, "x"] = "nan"
        rows.to_csv(track, index=False)
        args = []
    reference = write(tmp_path / "ref.parquet", SMALL_REFERENCE)
    out = tmp_path / "out"
    assert main(["score", str(track), str(reference), *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("posekit score: ") and expected in err and "Traceback" not in err
    assert not out.exists()


def test_track_select_keeps_frames_and_renames():
    track = track_from_table(table(SMALL_TRACK))
    picked = track.select(["b", "a"], ["B", "A"])
    assert isinstance(picked, Track) and picked.names == ("B", "A")
    np.testing.assert_array_equal(picked.xy[:, 0], track.xy[:, 1])


# --- frames with nothing to score -----------------------------------------------------------

# Five frames of a and b against SMALL_REFERENCE's pattern; under masked with min confidence
# 0.5, frames 1 (no rows: a gap) and 3 (both below 0.5) have no visible keypoint.
GAPPY_REFERENCE: Frames = {f: {"a": (0, 0, 1), "b": (1, f, 1)} for f in range(5)}
GAPPY_TRACK: Frames = {
    0: {"a": (0, 0, 1.0), "b": (1, 0, 1.0)},  # exact: 0
    2: {"a": (1, 0, 1.0), "b": (1, 2, 0.2)},  # a one unit off, b too unsure: 1 / 1
    3: {"a": (5, 5, 0.1), "b": (9, 9, 0.1)},  # nothing visible (and far off)
    4: {"a": (0, 0, 1.0), "b": (1, 6, 1.0)},  # b two units off: (0 + 4) / 2
}
GAPPY_ERRORS = [0.0, np.nan, 1.0, np.nan, 2.0]


def test_a_masked_frame_with_no_visible_keypoint_is_nan_not_a_perfect_match(tmp_path, capsys):
    track = write(tmp_path / "track.csv", GAPPY_TRACK)
    reference = write(tmp_path / "reference.parquet", GAPPY_REFERENCE)
    out = tmp_path / "out"
    args = ["score", str(track), str(reference), "--min-confidence", "0.5", "--out", str(out)]
    assert main(args) == 0
    for written in (pd.read_csv(out / "per_frame.csv"), pd.read_parquet(out / "per_frame.parquet")):
        assert written["visible"].tolist() == [2, 0, 1, 0, 2]
        np.testing.assert_allclose(written["error"], GAPPY_ERRORS, atol=1e-7)
        np.testing.assert_allclose(written["reward"], np.exp(-5.0 * np.array(GAPPY_ERRORS)))
        assert written["error"].isna().tolist() == [False, True, False, True, False]
        assert written["reward"].isna().tolist() == [False, True, False, True, False]
    printed = capsys.readouterr().out
    # the means are over frames 0, 2 and 4 only: (0 + 1 + 2) / 3 and the mean of their rewards
    mean_reward = (1 + np.exp(-5.0) + np.exp(-10.0)) / 3
    assert "scored 3 of 5 frames of" in printed
    assert f"mean error 1, mean reward {mean_reward:.4f} (over the 3 scored frames)" in printed
    assert "2 frames had no visible keypoint and are not scored" in printed
    assert "mean error nan" not in printed and "mean reward nan" not in printed


def test_the_summary_means_skip_the_unscored_frames_and_the_figure_breaks_its_line():
    t, r = align_tracks(
        track_from_table(table(GAPPY_TRACK)), track_from_table(table(GAPPY_REFERENCE))
    )
    result = score_tracks(t, r, ScoreOptions(rule="masked", min_confidence=0.5))
    summary = result.summary()
    assert summary["frames_scored"] == 3 and summary["frames_nothing_visible"] == 2
    assert summary["mean_error"] == pytest.approx((0.0 + 1.0 + 2.0) / 3)
    assert summary["mean_reward"] == pytest.approx((1 + np.exp(-5.0) + np.exp(-10.0)) / 3)
    assert result.unscored_notes() == ["2 frames had no visible keypoint and are not scored"]
    top = score_figure(result).axes[0]
    line = top.lines[0]
    np.testing.assert_array_equal(np.asarray(line.get_xdata(), float), [0, 1, 2, 3, 4])
    drawn = np.asarray(line.get_ydata(), float)
    np.testing.assert_allclose(drawn, GAPPY_ERRORS, atol=1e-7)  # NaN at 1 and 3
    assert np.isnan(drawn).tolist() == [False, True, False, True, False]
    # a scored frame with no scored neighbour has no segment to draw: it is marked
    np.testing.assert_array_equal(np.asarray(top.lines[1].get_xdata(), float), [0, 2, 4])
    # a light band over each run of unscored frames (here two runs of one frame)
    bands = [patch.get_x() for patch in top.patches if isinstance(patch, Rectangle)]
    assert len(top.patches) == 2 and sorted(bands) == [0.5, 2.5]
    legend = top.get_legend()
    assert legend is not None
    assert [text.get_text() for text in legend.get_texts()] == [
        "2 frames had no visible keypoint and are not scored"
    ]


def test_zero_and_hold_still_score_a_frame_with_no_visible_keypoint():
    t, r = align_tracks(
        track_from_table(table(GAPPY_TRACK)), track_from_table(table(GAPPY_REFERENCE))
    )
    for rule in ("zero", "hold"):
        result = score_tracks(t, r, ScoreOptions(rule=rule, min_confidence=0.5))
        assert result.per_frame["error"].notna().all()
        assert "2 frame(s) with no keypoint visible" in result.summary_text()


def test_confidence_weighting_leaves_a_frame_whose_weights_are_all_0_unscored():
    track = {0: SMALL_REFERENCE[0], 1: {"a": (1, 0, 0.0), "b": (1, 1, 0.0)}, 2: SMALL_TRACK[2]}
    per_frame, _ = score(track, SMALL_REFERENCE, rule="masked", confidence_weighting=True)
    np.testing.assert_allclose(per_frame["error"], [0.0, np.nan, 0.5 / 1.5], atol=1e-7)
    assert per_frame["visible"].tolist() == [2, 2, 2]


def test_a_track_with_no_frame_to_score_exits_2_with_one_line(tmp_path, capsys):
    track = write(tmp_path / "track.csv", {f: GAPPY_TRACK[3] for f in range(3)})
    reference = write(tmp_path / "reference.csv", GAPPY_REFERENCE)
    out = tmp_path / "out"
    args = ["score", str(track), str(reference), "--min-confidence", "0.5", "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "no frame can be scored: no frame has a visible keypoint with confidence >= 0.5" in err
    assert not out.exists()


# --- the reference as posekit stores it: x, z columns, or a study's artifact ----------------


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_reference_with_x_z_columns_scores_as_the_same_data_named_x_y(tmp_path, suffix):
    as_xy = write(tmp_path / f"xy{suffix}", REFERENCE)
    as_xz = tmp_path / f"xz{suffix}"
    renamed = table(REFERENCE).rename(columns={"y": "z"}).drop(columns="confidence")
    if suffix == ".csv":
        renamed.to_csv(as_xz, index=False)
    else:
        renamed.to_parquet(as_xz, index=False)
    # the track: the reference 0.1 off in x, its knee absent at frame 1
    moved = {
        f: {name: (x + 0.1, y, c) for name, (x, y, c) in kps.items() if (f, name) != (1, "knee")}
        for f, kps in REFERENCE.items()
    }
    track = read_track(write(tmp_path / "track.json", moved))
    for rule in ("zero", "hold", "masked"):
        by_xy, by_xz = (
            score_tracks(*align_tracks(track, read_track(r)), ScoreOptions(rule=rule)).per_frame
            for r in (as_xy, as_xz)
        )
        pd.testing.assert_frame_equal(by_xz, by_xy)
        assert by_xz["error"].gt(0).all()
    np.testing.assert_array_equal(read_track(as_xz).xy, read_track(as_xy).xy)
    # a table with both y and z keeps using y, as before
    table(REFERENCE).assign(z=99.0).to_csv(tmp_path / "both.csv", index=False)
    np.testing.assert_array_equal(read_track(tmp_path / "both.csv").xy, read_track(as_xy).xy)


def test_a_bad_z_cell_is_named_by_its_column(tmp_path):
    text = csv_error(tmp_path, "frame,keypoint,x,z\n0,a,0,0\n1,a,0,oops\n")
    assert "row 2 (line 3), column z (frame 1, keypoint 'a'): 'oops' is not a finite number" in text


def reference_store(
    folder: Path, reference, key: str = "0123456789abcdef01234567"
) -> ArtifactStore:
    """A store holding one reference artifact, written as the reference stage writes one."""
    store = ArtifactStore(folder)
    with store.writer("reference", key) as w:
        w.write_table("keypoints", reference.keypoint_table())
        w.write_table("frames", reference.frame_table())
        w.commit(params={"env": reference.env_id, "seed": reference.seed})
    return store


def test_score_reads_a_study_reference_artifact_through_its_store(
    tmp_path, short_reference, capsys
):
    reference = short_reference("Hopper-v5", length=8)
    store = reference_store(tmp_path / "store", reference)
    stored = reference.keypoint_table()
    assert list(stored.columns) == ["frame", "keypoint", "x", "z"]  # what posekit stores
    as_file = tmp_path / "reference.csv"
    stored.rename(columns={"z": "y"}).to_csv(as_file, index=False)
    # the track: the reference shifted by a known amount, one keypoint dropped at frame 2
    moved = stored.rename(columns={"z": "y"}).assign(x=stored["x"] + 0.1)
    track = tmp_path / "track.parquet"
    moved.drop(index=[2 * 4 + 1]).to_parquet(track, index=False)
    outs = {}
    for name, source in [
        ("file", [str(as_file)]),
        ("artifact", ["--reference-artifact", "0123456789ab", "--store", str(store.url)]),
    ]:
        outs[name] = tmp_path / name
        assert main(["score", str(track), *source, "--out", str(outs[name])]) == 0
    printed = capsys.readouterr().out
    assert "frames of reference/0123456789abcdef01234567 (rule masked" in printed
    for table_name in ("per_frame", "per_keypoint"):
        by_file = pd.read_parquet(outs["file"] / f"{table_name}.parquet")
        by_artifact = pd.read_parquet(outs["artifact"] / f"{table_name}.parquet")
        pd.testing.assert_frame_equal(by_artifact, by_file)
    errors = pd.read_parquet(outs["artifact"] / "per_frame.parquet")["error"]
    np.testing.assert_allclose(errors, 0.01, rtol=1e-6)  # every visible keypoint 0.1 off in x
    direct = read_reference_artifact(store, "0123456789abcdef01234567")
    np.testing.assert_array_equal(direct.xy, reference.keypoints)


def _damage(store: ArtifactStore, how: str) -> None:
    key = "0123456789abcdef01234567"
    path = Path(store.path("reference", key, "keypoints.parquet"))
    if how == "edited":
        blob = bytearray(path.read_bytes())
        blob[len(blob) // 2] ^= 0xFF
        path.write_bytes(bytes(blob))
    elif how == "truncated":
        path.write_bytes(path.read_bytes()[:100])
    elif how == "removed":
        path.unlink()
    elif how == "manifest":
        Path(store.path("reference", key, "manifest.json")).write_text("{not json")
    elif how == "linked":  # the file is a symlink to a copy outside the store
        outside = Path(store.root).parent / "outside.parquet"
        outside.write_bytes(path.read_bytes())
        path.unlink()
        path.symlink_to(outside)
    elif how == "linked folder":  # the artifact's folder is a symlink to one outside
        folder = path.parent
        outside = Path(store.root).parent / "outside-artifact"
        shutil.copytree(folder, outside)
        shutil.rmtree(folder)
        folder.symlink_to(outside)
    elif how == "second":  # makes the prefix 0123 ambiguous
        with store.writer("reference", "0123ffffffffffffffffffff") as w:
            w.write_table("keypoints", pd.DataFrame({"frame": [0], "keypoint": ["a"], "x": [0.0]}))
            w.commit()


@pytest.mark.parametrize(
    "how, key, expected",
    [
        ("", "fedcba", "no reference artifact with key 'fedcba' in "),
        ("", "../x", "reference key '../x' is not a key: a key (or its prefix) is hexadecimal"),
        ("second", "0123", "reference key prefix '0123' is ambiguous in "),
        ("edited", "0123456789ab", "is damaged: keypoints.parquet does not match the sha256"),
        ("truncated", "0123456789ab", "is damaged: keypoints.parquet is 100 bytes, its manifest"),
        ("removed", "0123456789ab", "is damaged: keypoints.parquet is missing"),
        ("linked", "0123456789ab", "is damaged: its keypoints.parquet leads out of the artifact"),
        ("linked folder", "0123", "is damaged: its keypoints.parquet leads out of the artifact"),
        ("manifest", "0123456789ab", "is damaged: manifest of reference/0123456789abcdef01234567"),
    ],
)
def test_a_bad_key_or_a_damaged_reference_artifact_exits_2_with_one_line(
    tmp_path, short_reference, capsys, how, key, expected
):
    store = reference_store(tmp_path / "store", short_reference("Hopper-v5", length=8))
    _damage(store, how)
    track = tmp_path / "track.parquet"
    short_reference("Hopper-v5", length=8).keypoint_table().to_parquet(track, index=False)
    out = tmp_path / "out"
    code = main(
        ["score", str(track), "--reference-artifact", key, "--store", store.url, "--out", str(out)]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("posekit score: ") and expected in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize(
    "args, expected",
    [
        (["REFERENCE", "--reference-artifact", "abc"], "not both"),
        ([], "give the reference as a file (REFERENCE) or as a study's reference artifact"),
        (["REFERENCE", "--store", "STORE"], "--store is read only with --reference-artifact KEY"),
        (["--reference-artifact", "abc", "--store", "NOWHERE"], "there is no store at"),
    ],
)
def test_score_takes_one_reference_file_or_artifact(tmp_path, capsys, args, expected):
    track = write(tmp_path / "track.csv", SMALL_REFERENCE)
    reference = str(write(tmp_path / "reference.csv", SMALL_REFERENCE))
    args = [reference if a == "REFERENCE" else a for a in args]
    args = [str(tmp_path / "nowhere") if a == "NOWHERE" else a for a in args]
    args = [str(tmp_path) if a == "STORE" else a for a in args]
    assert main(["score", str(track), *args, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert expected in err and err.count("\n") == 1 and "Traceback" not in err
