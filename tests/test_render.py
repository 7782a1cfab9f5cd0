"""posekit.render: GL backend choice, deterministic frames, the camera's projection, clips, MP4."""

from __future__ import annotations

import ctypes.util
import json
import os
import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from posekit import render
from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec, mujoco_env
from posekit.policy import ActionReplay
from posekit.rollout import rollout
from tests.conftest import small_actions


@pytest.fixture(scope="module")
def walker_states() -> tuple[np.ndarray, np.ndarray]:
    """Twelve consecutive Walker2d states under small fixed actions."""
    env = gym.make("Walker2d-v5")
    env.reset(seed=0)
    qpos, qvel = [], []
    for action in small_actions("Walker2d-v5", 12):
        env.step(action)
        qpos.append(mujoco_env(env).data.qpos.copy())
        qvel.append(mujoco_env(env).data.qvel.copy())
    return np.array(qpos), np.array(qvel)


# -- GL backend ----------------------------------------------------------------------------


def _never(backend: str) -> str | None:
    raise AssertionError(f"probed {backend} although MUJOCO_GL was set")


def test_a_users_mujoco_gl_is_used_without_probing():
    assert render.choose_gl_backend({"MUJOCO_GL": "osmesa"}, _never) == "osmesa"
    assert render.choose_gl_backend({"MUJOCO_GL": " EGL "}, _never) == "egl"
    for bad in ("disable", "wgl", "vulkan"):
        with pytest.raises(PosekitError, match="MUJOCO_GL="):
            render.choose_gl_backend({"MUJOCO_GL": bad}, _never)


def test_egl_first_then_osmesa_then_a_clear_error():
    tried: list[str] = []

    def probe(answers):
        def run(backend: str) -> str | None:
            tried.append(backend)
            return answers[backend]

        return run

    assert render.choose_gl_backend({}, probe({"egl": None, "osmesa": "x"})) == "egl"
    assert tried == ["egl"]
    tried.clear()
    assert render.choose_gl_backend({}, probe({"egl": "no device", "osmesa": None})) == "osmesa"
    assert tried == ["egl", "osmesa"]
    with pytest.raises(PosekitError) as err:
        render.choose_gl_backend({}, probe({"egl": "no EGL device", "osmesa": "no libOSMesa"}))
    message = str(err.value)
    assert "egl: no EGL device" in message and "osmesa: no libOSMesa" in message
    assert "libosmesa6" in message and "MUJOCO_GL" in message
    # a PYOPENGL_PLATFORM the user set narrows the choice to it
    tried.clear()
    env = {"PYOPENGL_PLATFORM": "osmesa"}
    assert render.choose_gl_backend(env, probe({"egl": None, "osmesa": None})) == "osmesa"
    assert tried == ["osmesa"]


_CHILD = """
import json, os
from posekit import render
from posekit.errors import PosekitError
try:
    backend = render.gl_backend()
    frame = next(render.render_states("Hopper-v5", [[0, 1.25, 0, 0, 0, 0]], width=32, height=32))
    print(json.dumps({"backend": backend, "exported": os.environ.get("MUJOCO_GL"),
                      "mean": float(frame.mean())}))
except PosekitError as err:
    print(json.dumps({"error": str(err)}))
"""


def _child(**env_changes: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    for key, value in env_changes.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    done = subprocess.run(
        [sys.executable, "-c", _CHILD],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_the_backend_is_chosen_and_exported_in_a_fresh_process():
    # MUJOCO_GL is read when the GL context is first made, so each case is its own process
    child = _child()
    if "error" in child:
        pytest.skip(f"no OpenGL backend renders on this machine: {child['error']}")
    assert child["backend"] in render.AUTO_BACKENDS
    assert child["exported"] == child["backend"] and child["mean"] > 0


def test_without_egl_it_falls_back_to_osmesa_or_says_what_to_install():
    # glvnd finds no EGL vendor library: EGL fails as where it is missing
    child = _child(__EGL_VENDOR_LIBRARY_FILENAMES="/nonexistent/egl_vendor.json")
    if ctypes.util.find_library("OSMesa"):
        assert child.get("backend") == "osmesa", child
        assert child["exported"] == "osmesa" and child["mean"] > 0
    else:
        assert "error" in child, child
        assert "egl:" in child["error"] and "osmesa:" in child["error"]
        assert "libosmesa6" in child["error"]


def test_a_users_backend_that_cannot_render_is_an_error_naming_it():
    child = _child(MUJOCO_GL="egl", __EGL_VENDOR_LIBRARY_FILENAMES="/nonexistent/egl_vendor.json")
    assert "MUJOCO_GL=egl cannot create an OpenGL context" in child["error"]


# -- frames --------------------------------------------------------------------------------


def test_rendering_is_deterministic(walker_states):
    qpos, qvel = walker_states
    first = list(render.render_states("Walker2d-v5", qpos, qvel, width=96, height=64, every=4))
    again = list(render.render_states("Walker2d-v5", qpos, qvel, width=96, height=64, every=4))
    assert len(first) == 3 and first[0].shape == (64, 96, 3) and first[0].dtype == np.uint8
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert not np.array_equal(first[0], first[2])  # the body moved
    frames = list(render.render_frames("Walker2d-v5", qpos, qvel, width=96, height=64, every=5))
    assert [f.index for f in frames] == [0, 5, 10]


def test_a_frame_shows_the_body_in_its_centre(walker_states):
    qpos, _ = walker_states
    with render.StateRenderer("Walker2d-v5", width=96, height=96) as renderer:
        frame = renderer.render(qpos[0]).image
        # the same view with the body's geoms moved to a hidden group: floor and sky only
        renderer.model.geom_group[renderer.model.geom_bodyid > 0] = 3
        empty = renderer.render(qpos[0]).image
    body = np.abs(frame.astype(int) - empty.astype(int)).max(axis=2) > 30
    centre = body[16:80, 32:64]
    assert centre.mean() > 0.03
    assert centre.sum() > 0.8 * body.sum()  # the body, and its shadow, are in the centre


def test_the_camera_tracks_the_root_like_mujocos_tracking_camera(walker_states):
    qpos, _ = walker_states
    spec = render.CameraSpec(distance=3.0, elevation=-10.0, height=None)
    with render.StateRenderer("Walker2d-v5", width=64, height=64, camera=spec) as renderer:
        ours = renderer.render(qpos[-1]).camera
        tracking = mujoco.MjvCamera()
        tracking.type = mujoco.mjtCamera.mjCAMERA_TRACKING
        tracking.trackbodyid = renderer.model.body("torso").id
        tracking.distance, tracking.azimuth, tracking.elevation = 3.0, 90.0, -10.0
        mujoco.mjv_updateScene(
            renderer.model,
            renderer.data,
            renderer.option,
            None,
            tracking,
            mujoco.mjtCatBit.mjCAT_ALL.value,
            renderer.scene,
        )
        theirs = render.CameraInfo.from_scene(renderer.scene, 64, 64)
    np.testing.assert_allclose(ours.position, theirs.position, atol=1e-6)
    np.testing.assert_allclose(ours.rotation, theirs.rotation, atol=1e-6)
    # azimuth 90: the camera stands on -y, image right is world +x, image down is world -z
    assert ours.position[1] < -2.5
    np.testing.assert_allclose(ours.rotation[0], [1, 0, 0], atol=1e-6)
    assert ours.rotation[1][2] < -0.9


@pytest.mark.parametrize(
    ("env_id", "size"), [("Walker2d-v5", (160, 120)), ("Humanoid-v5", (96, 128))]
)
def test_a_marker_is_drawn_where_project_puts_it(env_id, size):
    width, height = size
    env = gym.make(env_id)
    env.reset(seed=0)
    for action in small_actions(env_id, 5):
        env.step(action)
    qpos = mujoco_env(env).data.qpos.copy()
    # no shadows: the marker's own shadow would move the centre of what changed
    with render.StateRenderer(env_id, width=width, height=height, shadows=False) as renderer:
        plain = renderer.render(qpos)
        names = plain.body_names
        # in front of the body (towards the camera, -y), off the image centre
        points = [
            plain.xpos[names.index(body)] + np.array([dx, -0.5, 0.0])
            for body, dx in (("torso", 0.4), (keypoint_spec(env_id).groups["feet"][0], -0.5))
        ]
        for point in points:
            marked = renderer.render(qpos, markers=point[None], marker_radius=0.04)
            assert np.array_equal(marked.camera.projection, plain.camera.projection)
            diff = np.abs(marked.image.astype(int) - plain.image.astype(int)).max(axis=2)
            rows, cols = np.nonzero(diff > 40)
            assert len(rows) >= 4
            col, row = render.project(point, marked.camera)
            assert abs(cols.mean() - col) < 2 and abs(rows.mean() - row) < 2
            assert abs(col - width / 2) > 5  # not trivially the image centre
    # the projection matrix gives the same pixels as project()
    homogeneous = plain.camera.projection @ np.append(points[0], 1.0)
    np.testing.assert_allclose(
        homogeneous[:2] / homogeneous[2], render.project(points[0], plain.camera)
    )
    np.testing.assert_array_equal(
        plain.body_pixels(["torso"])[0],
        render.project(plain.xpos[names.index("torso")], plain.camera),
    )
    behind = plain.camera.position - 2 * plain.camera.rotation[2]
    assert np.isnan(render.project(behind, plain.camera)).all()


def test_bad_sizes_and_states_are_refused(walker_states):
    qpos, qvel = walker_states
    with pytest.raises(PosekitError, match="even"):
        render.StateRenderer("Walker2d-v5", width=63, height=64)
    with pytest.raises(PosekitError, match="qpos"):
        next(render.render_states("Walker2d-v5", qpos[:, :3]))
    with pytest.raises(PosekitError, match="qvel"):
        next(render.render_states("Walker2d-v5", qpos, qvel[:3]))
    with pytest.raises(PosekitError, match="distance"):
        render.CameraSpec(distance=0.0)


def test_camera_rate():
    assert render.env_dt("Walker2d-v5") == pytest.approx(0.008)
    assert render.camera_fps("Humanoid-v5", 2) == pytest.approx(100 / 3)
    assert render.frame_stride("Hopper-v5", 30.0) == 4
    assert render.frame_stride("Hopper-v5", 1000.0) == 1


# -- clips ---------------------------------------------------------------------------------


def _clip(n: int, value: int, width: int = 40, height: int = 32) -> list[np.ndarray]:
    return [np.full((height, width, 3), value + i, np.uint8) for i in range(n)]


def test_side_by_side_holds_the_shorter_clip_greyed_with_its_caption():
    out = list(
        side := render.side_by_side(
            _clip(5, 100),
            _clip(2, 10, width=24),
            ("ref", "pol"),
            end_captions=(None, "fell at step 7"),
        )
    )
    del side
    assert len(out) == 5 and all(f.shape == (32, 64, 3) for f in out)
    # the label is drawn at the top of both panels, the body of the frame is untouched
    assert (out[0][:4, :40] != 100).any() and (out[0][:4, 40:] != 10).any()
    assert (out[0][12:20, 20:40] == 100).all() and (out[1][12:20, 52:] == 11).all()
    # from frame 2 on the right panel holds its last frame, greyed and captioned: all the same
    held = [f[:, 40:] for f in out[2:]]
    assert all(np.array_equal(held[0], h) for h in held)
    assert not np.array_equal(held[0][12:20], out[1][12:20, 40:])
    assert (held[0][-4:] != held[0][12]).any()  # the caption at the bottom
    grey = held[0][14, 20]
    assert grey[0] == grey[1] == grey[2]
    # the caption differs from the default one
    default = list(render.side_by_side(_clip(5, 100), _clip(2, 10, width=24), ("ref", "pol")))
    assert not np.array_equal(default[3][-8:, 40:], out[3][-8:, 40:])
    # the longer clip goes on moving
    assert out[4][16, 30, 0] == 104


def test_side_by_side_needs_frames_of_one_height():
    with pytest.raises(PosekitError, match="one height"):
        list(render.side_by_side(_clip(2, 0), _clip(2, 0, height=30)))
    with pytest.raises(PosekitError, match="no frames"):
        list(render.side_by_side([], _clip(2, 0)))


def test_write_mp4_decodes_back_and_is_byte_identical(tmp_path, walker_states):
    import imageio.v2 as imageio

    qpos, qvel = walker_states
    frames = list(render.render_states("Walker2d-v5", qpos, qvel, width=64, height=48))
    fps = render.camera_fps("Walker2d-v5", 1)
    assert render.write_mp4(frames, tmp_path / "a.mp4", fps) == 12
    assert render.write_mp4(iter(frames), tmp_path / "b.mp4", fps) == 12
    assert (tmp_path / "a.mp4").read_bytes() == (tmp_path / "b.mp4").read_bytes()
    reader = imageio.get_reader(str(tmp_path / "a.mp4"), format="FFMPEG")
    try:
        decoded = [np.asarray(f) for f in reader.iter_data()]
        meta = reader.get_meta_data()
    finally:
        reader.close()
    assert len(decoded) == 12 and decoded[0].shape == (48, 64, 3)
    assert meta["fps"] == pytest.approx(fps) and meta["codec"] == "h264"
    # lossy, but close to what was rendered
    assert np.abs(decoded[5].astype(int) - frames[5].astype(int)).mean() < 8


def test_write_mp4_refuses_odd_sizes_and_no_frames(tmp_path):
    with pytest.raises(PosekitError, match="even"):
        render.write_mp4([np.zeros((31, 32, 3), np.uint8)], tmp_path / "odd.mp4", 30)
    with pytest.raises(PosekitError, match="no frames"):
        render.write_mp4([], tmp_path / "none.mp4", 30)
    assert not (tmp_path / "none.mp4").exists()


# -- the policy's states -------------------------------------------------------------------


def test_episode_states_replay_the_evaluation_episode(short_reference):
    reference = short_reference("Hopper-v5", 15)
    actions = small_actions("Hopper-v5", 15, seed=5)
    played = rollout(lambda: gym.make("Hopper-v5"), ActionReplay(actions), reference, [10000])
    states = render.episode_states(
        lambda: gym.make("Hopper-v5"), ActionReplay(actions), reference, 10000
    )
    assert states.keypoints is not None
    assert states.qpos.shape == (15, 6) and states.qvel.shape == (15, 6)
    assert not states.terminated  # truncated at the reference's end
    np.testing.assert_array_equal(states.keypoints, played.keypoints)


def test_write_comparison_puts_the_policy_beside_the_reference(tmp_path, short_reference):
    import imageio.v2 as imageio

    reference = short_reference("Hopper-v5", 20)
    fell = render.EpisodeStates(reference.qpos[:9], reference.qvel[:9], terminated=True)
    clip = render.write_comparison(
        tmp_path / "clip.mp4",
        "Hopper-v5",
        reference,
        fell,
        width=64,
        height=48,
        labels=("expert reference", "clean, seed 0"),
    )
    # Hopper: dt 0.008 s, so 30 fps asks every 4th state: frames 0, 4, ..., 16 of 20
    assert clip == render.Clip(frames=5, width=128, height=48, fps=31.25, every=4)
    reader = imageio.get_reader(str(tmp_path / "clip.mp4"), format="FFMPEG")
    try:
        decoded = [np.asarray(f) for f in reader.iter_data()]
    finally:
        reader.close()
    assert len(decoded) == 5 and decoded[0].shape == (48, 128, 3)
    # the policy's side is held (and greyed) from its 4th clip frame on (9 states, every 4th)
    right = [f[12:36, 64:].astype(int) for f in decoded]
    assert np.abs(right[3] - right[4]).mean() < 2
    assert np.abs(right[3] - right[3][..., ::-1]).mean() < 4  # grey: R, G and B alike
    assert np.abs(decoded[4][12:36, 20:44].astype(int) - decoded[4][12:36, 20:44, ::-1]).mean() > 4
