"""The time-warped keypoint MSE (posekit.timewarp) and its column in the clean evaluation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from dtaidistance import dtw, dtw_ndim

from posekit import evaluation
from posekit.errors import PosekitError
from posekit.policy import ActionReplay
from posekit.reference import Reference
from posekit.rollout import Rollout, rollout
from posekit.timewarp import dtw_mse, warping_path
from tests.conftest import NUM_KEYPOINTS, small_actions


def line(*xs: float) -> np.ndarray:
    """A 1-D track: one keypoint whose x is ``xs`` and whose z is 0, shape ``(n, 1, 2)``."""
    return np.array([[[x, 0.0]] for x in xs])


def circles(n: int, k: int, period: float, radius: float, delay: int = 0) -> np.ndarray:
    """``k`` keypoints each on a circle of ``radius`` (a phase apart), ``(n, k, 2)``; delayed
    by ``delay`` frames with the first frame repeated: frame ``t`` shows ``max(t - delay, 0)``."""
    t = np.maximum(np.arange(n) - delay, 0)[:, None]
    angle = 2 * np.pi * t / period + np.arange(k)[None, :]
    return radius * np.stack([np.sin(angle), np.cos(angle)], axis=-1)


def cell(table: pd.DataFrame, row: int, column: str) -> float:
    return float(table[column].to_numpy()[row])


def fixed_index_mse(track: np.ndarray, reference: np.ndarray) -> float:
    return float(np.mean((track - reference) ** 2))


def array_rollout(env_id: str, tracks: list[np.ndarray]) -> Rollout:
    """A rollout of the given per-episode keypoint tracks (no simulator)."""
    return Rollout(
        env_id=env_id,
        keypoints=np.concatenate(tracks),
        initial=np.stack([t[0] for t in tracks]),
        episode=np.concatenate([np.full(len(t), i) for i, t in enumerate(tracks)]),
        step=np.concatenate([np.arange(len(t)) for t in tracks]),
        env_reward=np.zeros(sum(len(t) for t in tracks)),
        seeds=tuple(range(len(tracks))),
    )


def array_reference(env_id: str, keypoints: np.ndarray) -> Reference:
    t, empty = len(keypoints), np.zeros((len(keypoints), 1))
    return Reference(env_id, 0, keypoints, empty, empty, empty, np.zeros(t))


# -- the definition ------------------------------------------------------------------------


def test_dtw_of_a_track_with_itself_is_zero():
    track = np.random.default_rng(0).normal(size=(50, 13, 2))
    assert dtw_mse(track, track) == 0.0
    assert warping_path(track, track) == [(t, t) for t in range(50)]


def test_the_mean_along_the_path_on_hand_computed_cases():
    # a = 0 1 3, b = 0 3 3. Squared x distances C[i][j]: [0 9 9], [1 4 4], [9 0 0]; the
    # cumulative costs D: [0 9 18], [1 4 8], [10 1 1], with no ties on the way back, so the
    # path is (0,0) (1,0) (2,1) (2,2): sum 0 + 1 + 0 + 0 = 1 over L = 4 pairs and D = 2
    # coordinates (z is 0 in both): 1 / 8. Fixed-index: (1 - 3)^2 / (3 * 2) = 2 / 3.
    a, b = line(0, 1, 3), line(0, 3, 3)
    assert warping_path(a, b) == [(0, 0), (1, 0), (2, 1), (2, 2)]
    assert dtw_mse(a, b) == 0.125
    assert fixed_index_mse(a, b) == pytest.approx(2 / 3)
    # unequal lengths, b = 0 3: C [0 9], [1 4], [9 0]; D [0 9], [1 4], [10 1]; path
    # (0,0) (1,0) (2,1): sum 1 over 3 pairs and 2 coordinates
    assert warping_path(a, line(0, 3)) == [(0, 0), (1, 0), (2, 1)]
    assert dtw_mse(a, line(0, 3)) == pytest.approx(1 / 6, abs=1e-15)
    # the coordinates are averaged, not summed: two keypoints with the same error, same MSE
    two = np.concatenate([a, a], axis=1), np.concatenate([b, b], axis=1)
    assert dtw_mse(*two) == 0.125


def test_the_path_is_the_c_implementations_optimum_of_the_summed_squared_distance(monkeypatch):
    from dtaidistance import dtw_cc  # the compiled extension is importable

    assert dtw_cc is not None
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(30, 4, 2)), rng.normal(size=(25, 4, 2))
    flat_a, flat_b = a.reshape(30, -1), b.reshape(25, -1)
    # the pure-Python DTW agrees with the C one (path and objective)
    py_path, py_dist = dtw_ndim.warping_path(flat_a, flat_b, use_c=False, include_distance=True)
    c_path, c_dist = dtw_ndim.warping_path(flat_a, flat_b, use_c=True, include_distance=True)
    assert [tuple(p) for p in c_path] == [tuple(p) for p in py_path]
    assert c_dist == pytest.approx(py_dist, rel=1e-12)
    # dtaidistance's distance is the square root of the summed squared distances on the path
    i, j = np.array(c_path).T
    assert np.sum((flat_a[i] - flat_b[j]) ** 2) == pytest.approx(c_dist**2, rel=1e-12)
    assert dtw_mse(a, b) == pytest.approx(c_dist**2 / (len(c_path) * 8), rel=1e-12)

    # dtw_mse never takes the Python path
    def python_dtw(*args, **kwargs):
        raise AssertionError("the pure-Python DTW was called")

    monkeypatch.setattr(dtw, "warping_paths", python_dtw)
    monkeypatch.setattr(dtw, "distance", python_dtw)
    assert dtw_mse(a, b) == pytest.approx(c_dist**2 / (len(c_path) * 8), rel=1e-12)


@pytest.mark.parametrize("seed", range(20))
def test_on_equal_lengths_the_time_warped_mse_is_at_most_the_fixed_index_one(seed):
    # the diagonal is a path: the optimal sum S <= n * D * mse and the path has L >= n pairs,
    # so S / (L * D) <= mse: checked to float rounding, and its two halves (L >= n, S at
    # most the diagonal's sum) separately
    rng = np.random.default_rng(seed)
    n, k = int(rng.integers(1, 80)), int(rng.integers(1, 14))
    a, b = rng.normal(size=(n, k, 2)), rng.normal(size=(n, k, 2))
    if seed % 2:  # smooth tracks, where warping helps most
        a, b = np.cumsum(a, axis=0) * 0.1, np.cumsum(b, axis=0) * 0.1
    warped, fixed = dtw_mse(a, b), fixed_index_mse(a, b)
    assert warped <= fixed * (1 + 1e-12)
    path = warping_path(a, b)
    assert len(path) >= n
    i, j = np.array(path).T
    summed = float(np.sum((a[i] - b[j]) ** 2))
    assert summed <= float(np.sum((a - b) ** 2)) * (1 + 1e-12)


def test_a_delayed_replay_is_near_zero_time_warped_and_large_fixed_index():
    # 4 keypoints on circles of radius A = 0.1 m, period 50 frames, 200 frames; the replay is
    # the reference delayed by k = 5 frames (its first frame repeated). Fixed-index, a point
    # and its copy are delta = 2 pi k / 50 apart on the circle: per coordinate
    # A^2 (1 - cos delta) = 0.01 * 0.19098 = 1.91e-3 (a little less over the first k frames).
    # Time-warped, only the reference's last k frames have no exact partner: the path
    # (0..k, 0), diagonal, (n-1, n-k..n-1) costs, per keypoint, 2 A^2 sum_s (1 - cos(s w))
    # with w = 2 pi / 50, s = 1..k, i.e. 0.02 * 0.4242; the optimal sum is at most that and
    # the path has at least n pairs, so per coordinate <= 0.01 * 0.4242 / 200 = 2.1e-5.
    n, k, delay, radius, period = 200, NUM_KEYPOINTS["Hopper-v5"], 5, 0.1, 50.0
    ref_track = circles(n, k, period, radius)
    replay = circles(n, k, period, radius, delay)
    ref = array_reference("Hopper-v5", ref_track)
    rows = evaluation.episode_metrics(array_rollout("Hopper-v5", [ref_track, replay]), ref)

    assert list(rows.columns) == [
        "episode",
        "eval_seed",
        "pose_return",
        "env_return",
        "length",
        "keypoint_mse",
        "keypoint_mse_dtw",
        "keypoint_mse_horizon",
    ]
    # episodes as long as the reference: the horizon form is the fixed-index one
    assert cell(rows, 1, "keypoint_mse_horizon") == pytest.approx(cell(rows, 1, "keypoint_mse"))
    assert cell(rows, 0, "keypoint_mse") == 0.0 and cell(rows, 0, "keypoint_mse_dtw") == 0.0
    fixed, warped = cell(rows, 1, "keypoint_mse"), cell(rows, 1, "keypoint_mse_dtw")
    delta, w = 2 * np.pi * delay / period, 2 * np.pi / period
    assert fixed == pytest.approx(radius**2 * (1 - np.cos(delta)), rel=0.03)
    assert 1.85e-3 < fixed < 1.92e-3
    bound = radius**2 * np.sum(1 - np.cos(w * np.arange(1, delay + 1))) / n
    assert bound == pytest.approx(2.12e-5, rel=0.01)
    assert 0 < warped <= bound
    assert warped < fixed / 50


def test_episode_metrics_compares_each_episode_with_the_reference_prefix():
    # an episode shorter than the reference is warped against the reference's first n
    # frames (those the fixed-index MSE uses), not against the whole reference
    ref_track = circles(60, 4, 50.0, 0.1)
    ref = array_reference("Hopper-v5", ref_track)
    short = ref_track[:20]
    rows = evaluation.episode_metrics(array_rollout("Hopper-v5", [short]), ref)
    assert cell(rows, 0, "keypoint_mse_dtw") == 0.0 and cell(rows, 0, "keypoint_mse") == 0.0
    assert dtw_mse(short, ref_track) > 0  # against the whole reference it would not be 0
    # one longer than the reference is compared with the last frame repeated, as fixed-index
    long = np.concatenate([ref_track, ref_track[-1:].repeat(10, axis=0)])
    rows = evaluation.episode_metrics(array_rollout("Hopper-v5", [long]), ref)
    assert cell(rows, 0, "keypoint_mse_dtw") == 0.0 and cell(rows, 0, "length") == 70


def test_a_real_hopper_rollout_gains_the_column_and_the_summary_reports_it(short_reference):
    ref = short_reference("Hopper-v5", 20)
    other = small_actions("Hopper-v5", 20, seed=7, scale=0.5)
    played = [
        rollout(lambda: gym.make("Hopper-v5"), ActionReplay(actions), ref, [ref.seed])
        for actions in (ref.actions, other)
    ]
    replay, wander = (evaluation.episode_metrics(p, ref) for p in played)
    assert cell(replay, 0, "keypoint_mse") == 0.0 and cell(replay, 0, "keypoint_mse_dtw") == 0.0
    fixed, warped = cell(wander, 0, "keypoint_mse"), cell(wander, 0, "keypoint_mse_dtw")
    assert 0 < warped <= fixed * (1 + 1e-12)
    track = played[1].keypoints
    assert warped == dtw_mse(track, played[1].targets(ref))

    assert "keypoint_mse_dtw" in evaluation.METRICS
    per_seed = wander.assign(seed=0, condition="c")
    summary = evaluation.summarize(per_seed, ["condition"])
    assert cell(summary, 0, "keypoint_mse_dtw_mean") == warped


@pytest.mark.parametrize(
    ("track", "reference", "message"),
    [
        (np.zeros((5, 4)), np.zeros((5, 4, 2)), r"track must be a \(frames, K, 2\) array"),
        (np.zeros((0, 4, 2)), np.zeros((5, 4, 2)), "track must be"),
        (np.zeros((5, 4, 2)), np.zeros((5, 3, 2)), "track has 4 keypoints, reference 3"),
        (np.zeros((5, 4, 2)), np.full((5, 4, 2), np.nan), "reference has a non-finite"),
    ],
)
def test_malformed_tracks_are_refused(track, reference, message):
    with pytest.raises(PosekitError, match=message):
        dtw_mse(track, reference)


def test_the_horizon_mse_counts_the_frames_after_a_fall_with_the_last_pose():
    # a replay of the reference's first 50 of 200 frames, then the episode ended: its own
    # steps match the reference exactly, so the fixed-index MSE is 0, but the frames 50..199
    # it never reached are scored with its last pose held
    n, k, radius, period = 200, NUM_KEYPOINTS["Hopper-v5"], 0.1, 50.0
    ref_track = circles(n, k, period, radius)
    fallen = ref_track[:50]
    ref = array_reference("Hopper-v5", ref_track)
    rows = evaluation.episode_metrics(array_rollout("Hopper-v5", [fallen]), ref)
    assert cell(rows, 0, "keypoint_mse") == 0.0
    held = np.repeat(fallen[-1:], n - 50, axis=0)
    expected = float(np.sum((held - ref_track[50:]) ** 2) / (n * k * 2))
    assert cell(rows, 0, "keypoint_mse_horizon") == pytest.approx(expected, rel=1e-12)
    assert expected > 1e-3
