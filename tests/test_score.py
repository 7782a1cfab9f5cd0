"""``posekit score``: a recorded track against a reference track, with hand-computed errors."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from posekit.errors import PosekitError
from posekit.flows.cli import main
from posekit.phase import PhaseWindow
from posekit.score import (
    ScoreOptions,
    Track,
    align_tracks,
    load_score_config,
    parse_map,
    read_track,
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
    assert per_frame["error"].tolist() == [0.0, 0.0, 0.0]  # masked with nothing visible: 0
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
        "a track has columns frame, keypoint, x, y and optionally confidence"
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


@pytest.mark.parametrize(
    "args, expected",
    [
        (["--alpha", "0"], "--alpha must be a finite number > 0, got 0.0"),
        (["--min-confidence", "nan"], "--min-confidence must be a finite number >= 0"),
        (["--max-lag", "2"], "--max-lag needs --phase-window"),
        (["--phase-window", "-1"], "--phase-window must be >= 0 frames, got -1"),
        (["--scale", "a"], "--scale 'a': expected two keypoint names, A,B"),
        (["--map", "a"], "--map 'a': expected TRACK_NAME=REFERENCE_NAME"),
        (["--body-set", "Walker3d-v5"], "no keypoint body set for env 'Walker3d-v5'"),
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
