"""Rendering stored MuJoCo states offscreen, one :class:`Frame` per state drawn.

States come one per env step (``dt`` = 0.008 s for Walker2d and Hopper, 0.015 s
for Humanoid); rendering every ``k``-th gives a camera rate of ``1 / (k dt)`` frames per second,
which is the MP4's frame rate (:func:`camera_fps`, :func:`frame_stride`).
"""

from __future__ import annotations

from collections.abc import Generator, Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from posekit.envs import CameraSpec
from posekit.errors import PosekitError
from posekit.framerate import step_seconds
from posekit.keypoints import keypoint_spec, mujoco_env
from posekit.render.camera import CameraInfo, default_camera, project
from posekit.render.gl import _gl_context, gl_backend


@dataclass(frozen=True, eq=False)
class Frame:
    """One rendered state.

    :param image: ``(H, W, 3)`` uint8 RGB, row 0 at the top
    :param camera: the camera that drew it
    :param xpos: ``(nbody, 3)`` body centres of the drawn state (world frame, ``mj_forward``)
    :param body_names: the model's body names, indexing ``xpos``
    :param index: the state's index in the sequence it was rendered from
    """

    image: np.ndarray
    camera: CameraInfo
    xpos: np.ndarray
    body_names: tuple[str, ...]
    index: int

    def body_pixels(self, names: Sequence[str]) -> np.ndarray:
        """Pixels ``(len(names), 2)`` (col, row) of the named bodies' centres in this image."""
        unknown = [n for n in names if n not in self.body_names]
        if unknown:
            raise PosekitError(
                f"no bodies {', '.join(unknown)}; the model has {', '.join(self.body_names)}"
            )
        return project(self.xpos[[self.body_names.index(n) for n in names]], self.camera)


#: scene flags posekit renders with: no floor reflection (a mirrored body under the real one
#: is a second figure to a pose estimator, and costs a second pass), skybox on
_SCENE_FLAGS = {
    mujoco.mjtRndFlag.mjRND_REFLECTION: 0,
    mujoco.mjtRndFlag.mjRND_SKYBOX: 1,
}


#: shadow map size (MuJoCo's default is 4096): with software GL a 4096 map costs most of a
#: frame, and at clip sizes the shadows look the same with this one (docs/performance.md);
#: ``shadows=False`` skips the shadow pass altogether
SHADOW_SIZE = 512


def _check_size(width: int, height: int) -> None:
    if width < 2 or height < 2 or width % 2 or height % 2:
        raise PosekitError(
            f"frame size must be even and at least 2 x 2 (H.264 yuv420p), got {width} x {height}"
        )


class StateRenderer:
    """Renders an env's model at given states through the side camera.

    Owns a GL context, a MuJoCo render context and its own ``MjData``; close it (or use it as a
    context manager) to free them. Not thread-safe: use one per thread.

    :param env_id: a gymnasium MuJoCo env with a keypoint body set
    :param width: and ``height``: image size in pixels, both even
    :param camera: the camera; by default :func:`default_camera`
    :param shadows: draw shadows (a second pass; ``False`` skips it, the faster choice in
        software rendering)
    :param model: the ``MjModel`` to draw (default: ``gym.make(env_id)``'s); its offscreen
        buffer is enlarged to the image size if needed and its shadow map set to
        :data:`SHADOW_SIZE`
    """

    def __init__(
        self,
        env_id: str,
        *,
        width: int = 480,
        height: int = 480,
        camera: CameraSpec | None = None,
        shadows: bool = True,
        model: mujoco.MjModel | None = None,
    ) -> None:
        _check_size(width, height)
        self.env_id = env_id
        self.spec = camera if camera is not None else default_camera(env_id)
        self.width, self.height = width, height
        self._gl: Any = None
        self._con: mujoco.MjrContext | None = None
        if model is None:
            env = gym.make(env_id)
            model = mujoco_env(env).model
            env.close()
        self.model = model
        self.data = mujoco.MjData(model)
        self.body_names = tuple(model.body(i).name for i in range(model.nbody))
        body = self.spec.body or keypoint_spec(env_id).root
        if body not in self.body_names:
            raise PosekitError(
                f"camera body {body!r} is not in {env_id}; it has {', '.join(self.body_names)}"
            )
        self._body = self.body_names.index(body)
        vis = model.vis.global_
        vis.offwidth, vis.offheight = max(vis.offwidth, width), max(vis.offheight, height)
        model.vis.quality.shadowsize = SHADOW_SIZE
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.distance = self.spec.distance
        self.camera.azimuth = self.spec.azimuth
        self.camera.elevation = self.spec.elevation
        self.option = mujoco.MjvOption()
        self.scene = mujoco.MjvScene(model, maxgeom=max(1000, 4 * model.ngeom + 200))
        for flag, value in _SCENE_FLAGS.items():
            self.scene.flags[flag] = value
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(shadows)
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)
        self.backend = gl_backend()
        self._gl = _gl_context(self.backend, width, height)
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray | None = None) -> None:
        """Put the model in state (``qpos``, ``qvel``) and recompute positions (``mj_forward``)."""
        qpos = np.asarray(qpos, dtype=float)
        if qpos.shape != (self.model.nq,):
            raise PosekitError(f"{self.env_id} qpos has {self.model.nq} entries, got {qpos.shape}")
        self.data.qpos[:] = qpos
        if qvel is None:
            self.data.qvel[:] = 0.0
        else:
            qvel = np.asarray(qvel, dtype=float)
            if qvel.shape != (self.model.nv,):
                raise PosekitError(
                    f"{self.env_id} qvel has {self.model.nv} entries, got {qvel.shape}"
                )
            self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)

    def lookat(self) -> np.ndarray:
        """The camera's lookat point for the current state."""
        point = self.data.subtree_com[self._body].copy()
        if self.spec.height is not None:
            point[2] = self.spec.height
        return point + np.asarray(self.spec.lookat_offset, dtype=float)

    def render(
        self,
        qpos: np.ndarray,
        qvel: np.ndarray | None = None,
        *,
        markers: np.ndarray | None = None,
        marker_radius: float = 0.03,
        marker_rgba: Sequence[float] = (0.0, 0.0, 1.0, 1.0),
        index: int = -1,
    ) -> Frame:
        """Render one state; ``markers`` ``(M, 3)`` draws unlit spheres at world points;
        ``index`` is recorded in the frame."""
        if self._con is None:
            raise PosekitError("this StateRenderer is closed")
        self.set_state(qpos, qvel)
        self.camera.lookat[:] = self.lookat()
        mujoco.mjv_updateScene(
            self.model,
            self.data,
            self.option,
            None,
            self.camera,
            mujoco.mjtCatBit.mjCAT_ALL.value,
            self.scene,
        )
        if markers is not None:
            self._add_markers(
                np.asarray(markers, dtype=float).reshape(-1, 3), marker_radius, marker_rgba
            )
        self._gl.make_current()
        mujoco.mjr_render(self._rect, self.scene, self._con)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, self._con)
        return Frame(
            image=np.flipud(self._pixels).copy(),
            camera=CameraInfo.from_scene(self.scene, self.width, self.height),
            xpos=self.data.xpos.copy(),
            body_names=self.body_names,
            index=index,
        )

    def _add_markers(self, points: np.ndarray, radius: float, rgba: Sequence[float]) -> None:
        if self.scene.ngeom + len(points) > self.scene.maxgeom:
            raise PosekitError(f"too many markers: the scene holds {self.scene.maxgeom} geoms")
        for point in points:
            geom = self.scene.geoms[self.scene.ngeom]
            mujoco.mjv_initGeom(
                geom,
                mujoco.mjtGeom.mjGEOM_SPHERE.value,
                np.array([radius, 0.0, 0.0]),
                point,
                np.eye(3).ravel(),
                np.asarray(rgba, dtype=np.float32),
            )
            geom.emission = 1.0
            geom.shininess = 0.0
            geom.specular = 0.0
            self.scene.ngeom += 1

    def close(self) -> None:
        """Free the MuJoCo and GL contexts (idempotent)."""
        if self._con is not None:
            if self._gl is not None:
                self._gl.make_current()
            self._con.free()
            self._con = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __enter__(self) -> StateRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown may have freed GL already
            pass


def _states(env_id: str, qpos: np.ndarray, qvel: np.ndarray | None) -> tuple[np.ndarray, Any]:
    qpos = np.asarray(qpos, dtype=float)
    if qpos.ndim != 2 or len(qpos) == 0:
        raise PosekitError(f"qpos must be (T, nq) with T >= 1 for {env_id}, got {qpos.shape}")
    if qvel is not None:
        qvel = np.asarray(qvel, dtype=float)
        if qvel.ndim != 2 or len(qvel) != len(qpos):
            raise PosekitError(
                f"qvel must be (T, nv) with the T = {len(qpos)} of qpos, got {qvel.shape}"
            )
    return qpos, qvel


def render_frames(
    env_id: str,
    qpos: np.ndarray,
    qvel: np.ndarray | None = None,
    *,
    width: int = 480,
    height: int = 480,
    camera: CameraSpec | None = None,
    every: int = 1,
    shadows: bool = True,
) -> Generator[Frame, None, None]:
    """Render states ``0, every, 2 every, ...`` of ``qpos`` ``(T, nq)`` (and ``qvel``
    ``(T, nv)``), one :class:`Frame` each, lazily; the renderer is freed when the iterator is
    exhausted or closed."""
    qpos, qvel = _states(env_id, qpos, qvel)
    if every < 1:
        raise PosekitError(f"every must be >= 1, got {every}")
    renderer = StateRenderer(env_id, width=width, height=height, camera=camera, shadows=shadows)
    try:
        for t in range(0, len(qpos), every):
            yield renderer.render(qpos[t], None if qvel is None else qvel[t], index=t)
    finally:
        renderer.close()


def render_states(
    env_id: str,
    qpos: np.ndarray,
    qvel: np.ndarray | None = None,
    *,
    width: int = 480,
    height: int = 480,
    camera: CameraSpec | None = None,
    every: int = 1,
    shadows: bool = True,
) -> Generator[np.ndarray, None, None]:
    """The images of :func:`render_frames`: ``(height, width, 3)`` uint8 RGB, lazily."""
    frames = render_frames(
        env_id,
        qpos,
        qvel,
        width=width,
        height=height,
        camera=camera,
        every=every,
        shadows=shadows,
    )
    try:
        for frame in frames:
            yield frame.image
    finally:
        frames.close()


@cache
def env_dt(env_id: str) -> float:
    """Seconds of simulated time per env step (``frame_skip * timestep``): the one
    :func:`posekit.framerate.step_seconds` of a posekit env."""
    keypoint_spec(env_id)
    return step_seconds(env_id)


def camera_fps(env_id: str, every: int) -> float:
    """Frames per second of a clip that renders every ``every``-th env step: ``1/(every dt)``.

    Example:
        >>> camera_fps("Walker2d-v5", 4)
        31.25
    """
    if every < 1:
        raise PosekitError(f"every must be >= 1, got {every}")
    return 1.0 / (every * env_dt(env_id))


def frame_stride(env_id: str, fps: float = 30.0) -> int:
    """The ``every`` whose camera rate is closest to ``fps`` (at least 1).

    Example:
        >>> frame_stride("Walker2d-v5"), frame_stride("Humanoid-v5")
        (4, 2)
    """
    if not fps > 0:
        raise PosekitError(f"fps must be > 0, got {fps}")
    return max(1, round(1.0 / (fps * env_dt(env_id))))
