"""posekit.detector: MediaPipe Pose on rendered bodies, back-projection, matching, measurement.

The estimator's tests run the real MediaPipe (the ``detector`` extra, which the dev install and
CI bring); nothing here mocks it. The geometry and measurement tests need no estimator: they
use true pixels (an oracle) and synthetic error tracks with known parameters.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest

from posekit.detector import detection as det
from posekit.detector import geometry, landmarks, measure
from posekit.detector.__main__ import main as detector_main
from posekit.detector.estimator import PoseEstimator
from posekit.envs import env_profile
from posekit.errors import PosekitError
from posekit.keypoints import KeypointExtractor, keypoint_spec, known_envs, mujoco_env
from posekit.render import CameraInfo, StateRenderer, project
from posekit.render import EpisodeStates as States
from tests.conftest import small_actions

#: the estimator tests' frame size: 480 x 480, the issue's (at 256 MediaPipe already loses
#: some of these upright Humanoid frames, at 192 half of them)
SIZE = 480


def _states(env_id: str, steps: int, seed: int = 0) -> States:
    env = gym.make(env_id)
    env.reset(seed=seed)
    qpos, qvel = [], []
    for action in small_actions(env_id, steps):
        env.step(action)
        qpos.append(mujoco_env(env).data.qpos.copy())
        qvel.append(mujoco_env(env).data.qvel.copy())
    return States(np.array(qpos), np.array(qvel))


@pytest.fixture(scope="module")
def humanoid() -> States:
    return _states("Humanoid-v5", 8)


@pytest.fixture(scope="module")
def humanoid_found(humanoid) -> dict[str, det.Detections]:
    """Both modes on the same four Humanoid frames."""
    return {
        mode: det.detect("Humanoid-v5", [humanoid], mode=mode, width=SIZE, height=SIZE, every=2)
        for mode in ("tracking", "per-frame")
    }


# -- the optional extra ---------------------------------------------------------------------

_NO_MEDIAPIPE = """
import json, sys
import posekit, posekit.pipeline.stages, posekit.pipeline.config, posekit.detector
import posekit.detector.estimator, posekit.detector.measure, posekit.detector.__main__
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in ("mediapipe", "cv2"))))
"""

_MISSING = """
import sys
sys.modules["mediapipe"] = None  # import mediapipe now raises ImportError, as when not installed
from posekit.detector.estimator import PoseEstimator
from posekit.errors import PosekitError
try:
    PoseEstimator()
except PosekitError as err:
    print(err)
"""


def _python(code: str) -> str:
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True
    )
    return done.stdout.strip().splitlines()[-1]


def test_importing_posekit_imports_no_mediapipe():
    assert json.loads(_python(_NO_MEDIAPIPE)) == []


def test_a_missing_mediapipe_is_an_error_naming_the_extra():
    message = _python(_MISSING)
    assert "MediaPipe" in message and "posekit[detector]" in message
    assert 'pip install -c constraints.txt -e ".[detector]"' in message


# -- the landmark table ---------------------------------------------------------------------


@pytest.mark.parametrize("env_id", known_envs())
def test_the_landmark_table_covers_each_body_set_once(env_id):
    spec = keypoint_spec(env_id)
    table = landmarks.landmark_table(env_id)
    assert tuple(table) == spec.names
    for body, recipe in table.items():
        assert all(name in landmarks.LANDMARK_NAMES for name, _ in recipe), body
        assert sum(w for _, w in recipe) == pytest.approx(1.0), body
        assert all(w > 0 for _, w in recipe), body
    weights = landmarks.landmark_weights(env_id)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0)
    for right, left in env_profile(env_id).pairs:
        assert right in spec.names and left in spec.names
        # the pair's landmarks mirror each other: right_* for the right body, left_* for the left
        mirrored = {n.replace("right_", "left_"): w for n, w in table[right]}
        assert mirrored == dict(table[left])


def test_the_table_puts_the_humanoid_trunk_on_its_bodies_at_rest():
    """The trunk weights reproduce torso, lwaist and pelvis from the shoulder and hip joints of
    the model at rest (within 1 cm: the weights are rounded to hundredths)."""
    env = gym.make("Humanoid-v5")
    base = mujoco_env(env)
    import mujoco

    base.data.qpos[:] = base.model.qpos0
    mujoco.mj_forward(base.model, base.data)
    xpos = {base.model.body(i).name: base.data.xpos[i].copy() for i in range(base.model.nbody)}
    # the anatomical points the landmarks stand for: shoulders are the upper arms' origins,
    # hips the thighs'
    joint = {
        "left_shoulder": xpos["left_upper_arm"],
        "right_shoulder": xpos["right_upper_arm"],
        "left_hip": xpos["left_thigh"],
        "right_hip": xpos["right_thigh"],
    }
    table = landmarks.landmark_table("Humanoid-v5")
    for body in ("torso", "lwaist", "pelvis"):
        point = sum(w * joint[name] for name, w in table[body])
        assert np.linalg.norm((point - xpos[body])[[0, 2]]) < 0.01, body


def test_keypoint_pixels_are_weighted_means_with_the_worst_visibility():
    pixels = np.arange(66, dtype=float).reshape(33, 2)
    visibility = np.linspace(0.0, 1.0, 33)
    px, conf = landmarks.keypoint_pixels(pixels, visibility, "Humanoid-v5")
    names = keypoint_spec("Humanoid-v5").names
    i = landmarks.landmark_index
    np.testing.assert_allclose(px[names.index("right_shin")], pixels[i("right_knee")])
    trunk = 0.445 * (pixels[i("left_shoulder")] + pixels[i("right_shoulder")])
    trunk += 0.055 * (pixels[i("left_hip")] + pixels[i("right_hip")])
    np.testing.assert_allclose(px[0], trunk)
    assert conf[0] == pytest.approx(visibility[i("left_shoulder")])  # the smallest of the four
    with pytest.raises(PosekitError, match="33 landmarks"):
        landmarks.keypoint_pixels(pixels[:20], visibility, "Humanoid-v5")
    with pytest.raises(PosekitError, match="unknown landmark"):
        landmarks.landmark_index("left_tail")


# -- back-projection ------------------------------------------------------------------------


def _cameras() -> list[CameraInfo]:
    """The renderer's own cameras on two envs, and a rolled, pitched synthetic one."""
    cameras = []
    for env_id in ("Walker2d-v5", "Humanoid-v5"):
        states = _states(env_id, 3)
        with StateRenderer(env_id, width=64, height=48, shadows=False) as renderer:
            cameras.append(renderer.render(states.qpos[-1]).camera)
    a, b = 0.3, -0.2
    roll = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    pitch = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    base = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    intrinsics = np.array([[400.0, 0, 239.5], [0, 410.0, 200.5], [0, 0, 1]])
    cameras.append(
        CameraInfo(
            480, 400, 50.0, np.array([0.4, -2.5, 1.1]), roll @ pitch @ base, intrinsics, 0.01, 50
        )
    )
    return cameras


@pytest.mark.parametrize("plane", geometry.PLANES)
def test_back_projection_inverts_projection_on_the_plane(plane):
    rng = np.random.default_rng(7)
    for camera in _cameras():
        root = camera.position + 3.0 * camera.rotation[2] + rng.normal(0, 0.2, 3)
        point, normal = geometry.body_plane(camera, root, plane)
        # random points of the plane, within about a metre of the root
        basis = np.linalg.svd(normal[None, :])[2][1:]
        world = root + rng.uniform(-1.0, 1.0, (200, 2)) @ basis
        assert np.allclose((world - point) @ normal, 0.0, atol=1e-12)
        back = geometry.backproject(project(world, camera), camera, point, normal)
        np.testing.assert_allclose(back, world, atol=1e-9, rtol=0)
        # the root-relative x-z form, relative to the first point
        rel = geometry.backproject_keypoints(project(world, camera), camera, root, plane)
        np.testing.assert_allclose(rel, (world - world[0])[:, [0, 2]], atol=1e-9, rtol=0)


def test_back_projection_refuses_what_it_cannot_meet():
    camera = _cameras()[-1]
    point, normal = camera.position + camera.rotation[2], camera.rotation[2]
    centre = np.array([[239.5, 200.5], [np.nan, 3.0]])
    back = geometry.backproject(centre, camera, point, normal)
    np.testing.assert_allclose(back[0], point, atol=1e-12)
    assert np.isnan(back[1]).all()
    behind = geometry.backproject(centre[:1], camera, camera.position - camera.rotation[2], normal)
    assert np.isnan(behind).all()
    with pytest.raises(PosekitError, match="unknown plane"):
        geometry.body_plane(camera, point, "frontal")


def _quantisation_bound(pixels: np.ndarray, camera: CameraInfo, point, normal) -> np.ndarray:
    """``(K, 2)``: the largest x-z error a half-pixel rounding of each pixel can cause,
    ``0.5 |dX/du| + 0.5 |dX/dv|`` per coordinate (central differences over one pixel)."""
    bound = np.zeros((len(pixels), 2))
    for axis in (0, 1):
        step = np.zeros(2)
        step[axis] = 0.5
        ahead = geometry.backproject(pixels + step, camera, point, normal)[:, [0, 2]]
        behind = geometry.backproject(pixels - step, camera, point, normal)[:, [0, 2]]
        bound += 0.5 * np.abs(ahead - behind)
    return bound


@pytest.mark.parametrize("env_id", known_envs())
def test_the_true_centres_pixels_give_back_the_keypoints(env_id):
    """Project the true body centres, round to whole pixels, back-project on the y = y_root
    plane: posekit's keypoints come back to within the quantisation bound (half a pixel at
    each end, root and keypoint: about 5 mm at 480 x 480), plus, for Humanoid-v5, the exact
    off-plane displacement ``dy (d_x, d_z) / d_y`` of bodies that are not in the plane."""
    spec = keypoint_spec(env_id)
    states = _states(env_id, 6)
    env = gym.make(env_id)
    extractor = KeypointExtractor(env)
    with StateRenderer(env_id, width=480, height=480, shadows=False) as renderer:
        for t in (0, 5):
            frame = renderer.render(states.qpos[t], states.qvel[t])
            truth = geometry.true_keypoints(frame.xpos, frame.body_names, env_id)
            np.testing.assert_array_equal(truth, extractor.from_xpos(frame.xpos))
            exact = frame.body_pixels(spec.names)
            pixels = np.round(exact)
            root = frame.xpos[frame.body_names.index(spec.root)]
            point, normal = geometry.body_plane(frame.camera, root)
            back = geometry.backproject_keypoints(pixels, frame.camera, root)
            bound = _quantisation_bound(pixels, frame.camera, point, normal)
            bound = bound + bound[0]  # the root's rounding moves every keypoint
            centres = frame.xpos[[frame.body_names.index(n) for n in spec.names]]
            rays = geometry.pixel_rays(exact, frame.camera)
            off = (root[1] - centres[:, 1])[:, None] * rays[:, [0, 2]] / rays[:, 1:2]
            if env_id != "Humanoid-v5":
                np.testing.assert_allclose(off, 0.0, atol=1e-12)  # every body is in the plane
            assert bound.max() < 0.006
            error = back - truth
            assert (np.abs(error - (off - off[0])) <= 1.01 * bound + 1e-12).all(), (
                t,
                np.abs(error - (off - off[0])) / bound,
            )


# -- the estimator on rendered frames -------------------------------------------------------


def test_the_estimator_finds_the_humanoid_with_its_shoulders_near_the_truth(humanoid):
    """A pose in at least 3 of 4 upright frames per mode; in each, both shoulder landmarks within
    0.3 m (about one upper arm; 58 px here) of the true shoulders (the upper arms' origins) and
    0.15 m horizontally, and 0.2 m on average, in metres at the root's depth. MediaPipe puts
    the capsule body's shoulders 5-25 cm lower than the model's joints (measured on these
    frames): a bias of the estimator on this body, which docs/detector.md reports."""
    with StateRenderer("Humanoid-v5", width=SIZE, height=SIZE) as renderer:
        frames = [renderer.render(q, v) for q, v in zip(humanoid.qpos[::2], humanoid.qvel[::2])]
    for mode in ("per-frame", "tracking"):
        distances = []
        with PoseEstimator(mode) as estimator:
            poses = [estimator(frame.image) for frame in frames]
        assert sum(pose is not None for pose in poses) >= 3, mode
        for frame, pose in zip(frames, poses):
            if pose is None:
                continue
            assert pose.pixels.shape == (33, 2) and pose.visibility.shape == (33,)
            assert ((0 <= pose.visibility) & (pose.visibility <= 1)).all()
            cam = frame.camera
            root = frame.xpos[frame.body_names.index("torso")]
            metres_per_pixel = ((root - cam.position) @ cam.rotation[2]) / cam.intrinsics[0, 0]
            for side in ("left", "right"):
                truth = frame.body_pixels([f"{side}_upper_arm"])[0]
                shoulder = landmarks.landmark_index(f"{side}_shoulder")
                offset = (pose.pixels[shoulder] - truth) * metres_per_pixel
                assert np.linalg.norm(offset) < 0.3 and abs(offset[0]) < 0.15, (mode, offset)
                assert pose.visibility[shoulder] > 0.5
                distances.append(float(np.linalg.norm(offset)))
        assert np.mean(distances) < 0.2, (mode, distances)


def test_the_estimator_refuses_bad_frames_and_modes():
    with pytest.raises(PosekitError, match="unknown estimator mode"):
        PoseEstimator("video")
    with pytest.raises(PosekitError, match="min_detection_confidence"):
        PoseEstimator(min_detection_confidence=1.5)
    with PoseEstimator("per-frame") as estimator:
        with pytest.raises(PosekitError, match="uint8 RGB"):
            estimator(np.zeros((32, 32), np.uint8))
        assert estimator(np.zeros((64, 64, 3), np.uint8)) is None  # nobody there
    with pytest.raises(PosekitError, match="closed"):
        estimator(np.zeros((64, 64, 3), np.uint8))


def test_detect_keeps_tables_only_and_tracking_restarts_per_episode(humanoid, humanoid_found):
    for mode, found in humanoid_found.items():
        assert found.mode == mode and found.env_id == "Humanoid-v5"
        assert len(found.frames) == 4 and found.frames["frame"].tolist() == [0, 2, 4, 6]
        hits = int(found.frames["found"].sum())
        assert hits >= 3 and found.detection_rate == hits / 4
        assert len(found.landmarks) == hits * 33 and len(found.truth) == 4 * 13
        for table in (found.frames, found.landmarks, found.truth):  # no images kept
            assert all(table[c].dtype != object or c in ("landmark", "keypoint") for c in table)
        cam = det.camera_of(found.frames.iloc[0])
        assert cam.width == SIZE and np.allclose(cam.rotation @ cam.rotation.T, np.eye(3))
    # tracking: one estimator per episode, reset between them, so a repeated episode repeats
    twice = det.detect(
        "Humanoid-v5", [humanoid, humanoid], mode="tracking", width=SIZE, height=SIZE, every=4
    )
    marks = twice.landmarks
    first = marks[marks["episode"] == 0][["col", "row", "visibility"]].to_numpy()
    second = marks[marks["episode"] == 1][["col", "row", "visibility"]].to_numpy()
    np.testing.assert_allclose(first, second, atol=1e-6)
    assert twice.frames["step"].tolist() == [0, 1, 0, 1]


def test_match_and_measure_on_real_detections(humanoid_found):
    for found in humanoid_found.values():
        track = det.match(found)
        names = keypoint_spec("Humanoid-v5").names
        assert len(track) == 4 * len(names)
        assert track["keypoint"].tolist()[: len(names)] == list(names)
        seen = track[track["found"]]
        root = seen[seen["keypoint"] == "torso"]
        assert (root["dx"] == 0).all() and (root["dz"] == 0).all()
        assert seen["confidence"].between(0, 1).all()
        np.testing.assert_array_equal(
            track["visible"], track["found"] & (track["confidence"] >= 0.5)
        )
        assert track[~track["found"]][["dx", "dz", "confidence"]].isna().all().all()
        # the estimates are metres near the body: a person-sized error, not a unit slip
        assert seen["error"].max() < 0.8 and seen["error"].mean() < 0.4
        tables = measure.measure_errors(track)
        assert tables.keypoints["keypoint"].tolist() == list(names)
        assert (tables.keypoints["segment_length"] > 0.1).all()
        summary = measure.detection_summary(found, track)
        assert summary["found"].to_numpy()[0] == found.frames["found"].sum()
        assert summary["seconds_per_frame"].to_numpy()[0] > 0


# -- matching with an oracle estimator ------------------------------------------------------


def _oracle(found: det.Detections, exchange: bool = False) -> det.Detections:
    """``found`` with landmarks placed so that the table gives back the true keypoint pixels
    (Walker2d-v5), every frame found; ``exchange`` swaps the left and right labels."""
    rows = []
    for (episode, frame), truth in found.truth.groupby(["episode", "frame"]):
        px = dict(zip(truth["keypoint"], truth[["col", "row"]].to_numpy()))
        marks = {name: np.array([-50.0, -50.0]) for name in landmarks.LANDMARK_NAMES}
        for side, suffix in (("right", ""), ("left", "_left")):
            hip, leg, foot = px[f"thigh{suffix}"], px[f"leg{suffix}"], px[f"foot{suffix}"]
            marks[f"{side}_hip"] = hip
            marks[f"{side}_shoulder"] = 2 * px["torso"] - hip  # torso = mean of the four
            marks[f"{side}_knee"] = marks[f"{side}_ankle"] = leg
            marks[f"{side}_foot_index"] = 2 * foot - leg
        if exchange:
            marks = {
                n.replace("left_", "@").replace("right_", "left_").replace("@", "right_"): m
                for n, m in marks.items()
            }
        for name in landmarks.LANDMARK_NAMES:
            rows.append(
                {
                    "episode": episode,
                    "frame": frame,
                    "landmark": name,
                    "col": marks[name][0],
                    "row": marks[name][1],
                    "visibility": 0.9,
                }
            )
    frames = found.frames.assign(found=True)
    return dataclasses.replace(found, frames=frames, landmarks=pd.DataFrame(rows))


@pytest.fixture(scope="module")
def walker_found() -> det.Detections:
    """Walker2d frames with the legs apart (a stride), real detections (likely none)."""
    env = gym.make("Walker2d-v5")
    env.reset(seed=0)
    base = mujoco_env(env)
    qpos = []
    for angle in (0.0, 0.4, 0.8):
        q = base.data.qpos.copy()
        q[3], q[6] = -angle, angle * 0.5  # thigh joints: the right leg forward, the left back
        qpos.append(q)
    states = States(np.array(qpos), np.zeros((3, base.model.nv)))
    return det.detect("Walker2d-v5", [states], mode="per-frame", width=96, height=96)


def test_an_oracle_estimator_has_no_error_and_no_swap(walker_found):
    track = det.match(_oracle(walker_found))
    np.testing.assert_allclose(track[["dx", "dz", "dx_world", "dz_world"]], 0.0, atol=1e-9)
    assert not track["swapped"].any()
    assert track["visible"].all()


def test_exchanged_labels_are_counted_as_swaps(walker_found):
    track = det.match(_oracle(walker_found, exchange=True), swap_min_separation=0.05)
    feet = track[track["keypoint"] == "foot"]
    # frame 0 stands with the legs together: not compared; the strides are swapped
    assert feet["compared"].tolist() == [False, True, True]
    assert feet["swapped"].tolist() == [False, True, True]
    assert (track[track["keypoint"] == "foot_left"]["swapped"] == feet["swapped"].to_numpy()).all()
    tables = measure.measure_errors(track)
    swaps = tables.swaps.set_index("pair")
    assert swaps.loc["foot / foot_left", "swapped"] == 2 and swaps.loc["(any)", "rate"] == 1.0
    # a swapped limb is kept out of the bias: what is left of the foot's error is frame 0's,
    # where the exchanged legs differ only by the env's reset noise (millimetres)
    row = tables.keypoints.set_index("keypoint").loc["foot"]
    assert row["swaps"] == 2 and row["used"] == 1 and abs(row["bias_x"]) < 0.01
    assert row["mean_error_all"] > 0.1
    # a common displacement of both feet is not a swap
    shifted = _oracle(walker_found)
    marks = shifted.landmarks.copy()
    feet_marks = marks["landmark"].str.contains("foot_index|ankle|knee")
    marks.loc[feet_marks, "col"] += 40.0
    track = det.match(dataclasses.replace(shifted, landmarks=marks))
    assert not track["swapped"].any() and track["error"].max() > 0.3


# -- measurement on synthetic tracks --------------------------------------------------------


def _synthetic_track(
    n: int, bias: tuple[float, float], sigma: float, phi: float, seed: int = 0
) -> pd.DataFrame:
    """One keypoint ('foot', after a root row) with AR(1) errors of known parameters, two
    episodes, and missing frames in bursts of 3 every 20 frames."""
    rng = np.random.default_rng(seed)
    rows = []
    for episode in (0, 1):
        e = np.zeros((n, 2))
        e[0] = rng.normal(0, sigma, 2)
        for t in range(1, n):
            e[t] = phi * e[t - 1] + rng.normal(0, sigma * np.sqrt(1 - phi**2), 2)
        missing = (np.arange(n) % 20) >= 17
        for t in range(n):
            for name, (dx, dz) in (("torso", (0.0, 0.0)), ("foot", bias + e[t])):
                rows.append(
                    {
                        "episode": episode,
                        "frame": 2 * t,
                        "step": t,
                        "keypoint": name,
                        "dx": dx,
                        "dz": dz,
                        "dx_world": dx,
                        "dz_world": dz,
                        "error": float(np.hypot(dx, dz)),
                        "confidence": 0.2 if missing[t] else 0.9,
                        "pair": "",
                        "found": True,
                        "visible": not missing[t],
                        "swapped": False,
                        "compared": False,
                        "pitch": -20.0 if t < n // 2 else 5.0,
                        "segment": 0.5,
                    }
                )
    return pd.DataFrame(rows)


def test_measurement_recovers_known_bias_jitter_autocorrelation_and_bursts():
    n = 2000
    track = _synthetic_track(n, bias=(0.05, -0.1), sigma=0.02, phi=0.7)
    tables = measure.measure_errors(track)
    foot = tables.keypoints.set_index("keypoint").loc["foot"]
    used = 2 * n * 17 // 20
    assert foot["used"] == used and foot["missing_rate"] == pytest.approx(0.15)
    # standard error of the mean of an AR(1): sigma sqrt((1 + phi) / (1 - phi) / n), ~0.0011
    assert foot["bias_x"] == pytest.approx(0.05, abs=0.005)
    assert foot["bias_z"] == pytest.approx(-0.1, abs=0.005)
    assert foot["bias_z_frac"] == pytest.approx(-0.2, abs=0.01)
    assert foot["jitter_x"] == pytest.approx(0.02, rel=0.1)
    assert foot["jitter_z"] == pytest.approx(0.02, rel=0.1)
    assert foot["autocorr_x"] == pytest.approx(0.7, abs=0.05)
    assert foot["autocorr_z"] == pytest.approx(0.7, abs=0.05)
    bursts = tables.bursts.set_index("keypoint").loc[["foot"]]
    assert bursts["length"].tolist() == [3] and bursts["count"].tolist() == [2 * n // 20]
    assert "(pose)" not in tables.bursts["keypoint"].tolist()  # a pose was found everywhere
    pitch = tables.pitch[tables.pitch["keypoint"] == "foot"]
    assert pitch["pitch_bin"].tolist() == [-30.0, 0.0]
    assert pitch["frames"].tolist() == [n, n]
    root = tables.keypoints.set_index("keypoint").loc["torso"]
    assert root["bias_x"] == 0 and np.isnan(root["autocorr_x"])
    # a threshold above every confidence misses everything
    none = measure.measure_errors(track, visibility_threshold=0.95)
    assert (none.keypoints["missing_rate"] == 1.0).all()


def test_white_errors_have_no_autocorrelation_and_confidence_relates_to_error():
    track = _synthetic_track(1500, bias=(0.0, 0.0), sigma=0.03, phi=0.0, seed=3)
    foot = measure.measure_errors(track).keypoints.set_index("keypoint").loc["foot"]
    assert abs(foot["autocorr_x"]) < 0.06 and abs(foot["autocorr_z"]) < 0.06
    # confidence as a predictor: make the error grow as confidence falls
    track["confidence"] = np.where(track["keypoint"] == "foot", 1.0 - track["error"], 1.0)
    foot = measure.measure_errors(track).keypoints.set_index("keypoint").loc["foot"]
    assert foot["confidence_error_spearman"] == pytest.approx(-1.0)


def test_helpers_and_bad_tracks():
    steps, episodes = np.array([0, 1, 2, 0, 1]), np.array([0, 0, 0, 1, 1])
    assert measure.burst_lengths(np.array([1, 1, 1, 1, 0], bool), steps, episodes) == [3, 1]
    assert np.isnan(measure.lag1_autocorrelation(np.ones(2), np.arange(2), np.zeros(2)))
    with pytest.raises(PosekitError, match="columns"):
        measure.measure_errors(pd.DataFrame({"keypoint": ["torso"]}))
    tree = {"torso": None, "lwaist": "torso", "pelvis": "lwaist", "right_thigh": "pelvis"}
    tree |= {"right_shin": "right_thigh", "right_foot": "right_shin"}
    tree |= {n.replace("right", "left"): p.replace("right", "left") for n, p in tree.items() if p}
    tree |= {"right_upper_arm": "torso", "right_lower_arm": "right_upper_arm"}
    tree |= {"left_upper_arm": "torso", "left_lower_arm": "left_upper_arm"}
    partners = det.segment_partners("Humanoid-v5", tree)
    assert partners["torso"] == "lwaist" and partners["right_foot"] == "right_shin"
    assert partners["pelvis"] == "right_thigh" and partners["left_lower_arm"] == "left_upper_arm"


def test_random_episodes_hold_the_frames_asked():
    episodes = det.random_episodes("Hopper-v5", 7, every=3, seed=1)
    assert sum(-(-len(e.qpos) // 3) for e in episodes) == 7


def test_the_command_line_prints_and_writes_the_tables(tmp_path, capsys):
    code = detector_main(
        ["--env", "Humanoid-v5", "--frames", "3", "--mode", "per-frame", "--width", "128"]
        + ["--height", "128", "--out", str(tmp_path)]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "Humanoid-v5" in out and "detection_rate" in out and "right_foot" in out
    folder = tmp_path / "Humanoid-v5" / "per-frame"
    for name in ("summary.csv", "keypoints.csv", "swaps.csv", "track.parquet", "frames.parquet"):
        assert (folder / name).is_file(), name
    assert len(pd.read_parquet(folder / "track.parquet")) == 3 * 13
    assert detector_main(["--env", "Hopper-v5", "--env", "Walker2d-v5", "--expert", "x.zip"]) == 2
