"""Offscreen MuJoCo rendering of stored states, side-by-side clips and MP4 files.

Nothing here stores frames: a clip is re-rendered, deterministically, from the MuJoCo state
(``qpos``, ``qvel``) of each frame, which the reference artifact already keeps per frame
(:meth:`posekit.reference.Reference.frame_table`). The same renderer serves a later pose
estimator: every rendered :class:`Frame` carries the camera that drew it
(:class:`CameraInfo`: resolution, fovy, position, orientation, intrinsics ``K`` and the
3x4 projection matrix) and the body centres of the drawn state, and :func:`project` maps world
points to pixels.

**OpenGL backend.** MuJoCo renders offscreen through EGL, OSMesa or GLFW. A ``MUJOCO_GL`` the
user set is used as it is (``egl``, ``osmesa``, ``glfw`` or ``glx``; no fallback, and an error
that names the variable if it cannot render). Otherwise posekit tries EGL first and falls back to
OSMesa where EGL cannot create a context (no libEGL, no EGL device), and exports the choice as
``MUJOCO_GL`` so child processes inherit it; if neither works a :class:`PosekitError` says what
each one answered and what to install (Debian: ``libegl1`` + ``libegl-mesa0`` for EGL,
``libosmesa6`` for OSMesa). The trial runs in a fresh Python process, because PyOpenGL binds
one platform per process when it is first imported (a failed EGL attempt in this process
would rule OSMesa out). posekit creates its GL context from ``mujoco.egl`` / ``mujoco.osmesa``
/ ``mujoco.glfw`` directly rather than through :class:`mujoco.Renderer`, whose context class is
fixed when ``mujoco`` is first imported (``gym.make`` of a MuJoCo env imports it, picking GLFW
when ``MUJOCO_GL`` is unset). Software rendering (Mesa's llvmpipe through EGL or OSMesa) gives
the same pixels on every run on one machine; GPUs and other Mesa versions may differ slightly.

**Camera.** A side camera tracks the env's root body like MuJoCo's ``mjCAMERA_TRACKING``
(its lookat is the body's ``subtree_com``), at azimuth 90 (the camera stands on -y and looks
along +y, so world x runs left to right and z bottom to top: the keypoints' x-z plane), at a
fixed distance and elevation chosen per env (:func:`default_camera`). By default the lookat
height is held fixed per env so the floor stays put in the image and a fallen body stays in
view; ``CameraSpec(height=None)`` follows the tracked point's height as well.

**Projection.** For a world point ``X`` and a frame's ``camera``:
``x = camera.projection @ [X, 1]``, pixel ``(col, row) = x[:2] / x[2]``, in the OpenCV
convention (the centre of ``image[r, c]`` is at ``(c, r)``; columns grow rightwards, rows
downwards). ``projection = K @ [R | -R @ position]`` with ``R``'s rows the camera's right,
down and forward axes in world coordinates. :func:`project` does this for ``(..., 3)`` arrays.
Project ``frame.xpos`` (body centres of the rendered state, recomputed by ``mj_forward``),
not the stored keypoints: gymnasium's MuJoCo envs read ``data.xpos`` after ``mj_step``, which
holds the positions of the last substep's start, one substep (2-3 ms) behind the stored
``qpos`` that is rendered.

**Frame rate.** States come one per env step (``dt`` = 0.008 s for Walker2d and Hopper, 0.015 s
for Humanoid); rendering every ``k``-th gives a camera rate of ``1 / (k dt)`` frames per second,
which is the MP4's frame rate (:func:`camera_fps`, :func:`frame_stride`).

Example:
    >>> import gymnasium as gym, numpy as np
    >>> env = gym.make("Hopper-v5")
    >>> _ = env.reset(seed=0)
    >>> qpos = np.array([env.unwrapped.data.qpos.copy()] * 2)
    >>> frames = list(render_frames("Hopper-v5", qpos, width=64, height=48))
    >>> frames[0].image.shape, frames[0].image.dtype.name
    ((48, 64, 3), 'uint8')
    >>> bool(np.array_equal(frames[0].image, frames[1].image))
    True
    >>> torso = frames[0].xpos[frames[0].body_names.index("torso")]
    >>> col, row = project(torso, frames[0].camera)
    >>> bool(0 <= col < 64 and 0 <= row < 48)
    True
    >>> frames[0].body_pixels(["torso", "foot"]).shape  # keypoint bodies in the image
    (2, 2)
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import threading
from collections.abc import Callable, Generator, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cache, lru_cache
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from posekit.envs import CameraSpec, env_profile
from posekit.errors import PosekitError
from posekit.framerate import step_seconds
from posekit.keypoints import keypoint_spec, mujoco_env
from posekit.policy import Policy
from posekit.reference import Reference

__all__ = [
    "GL_BACKENDS",
    "AUTO_BACKENDS",
    "choose_gl_backend",
    "probe_gl_backend",
    "gl_backend",
    "CameraSpec",
    "default_camera",
    "CameraInfo",
    "project",
    "Frame",
    "SHADOW_SIZE",
    "StateRenderer",
    "render_frames",
    "render_states",
    "env_dt",
    "camera_fps",
    "frame_stride",
    "side_by_side",
    "ENCODER",
    "write_mp4",
    "EpisodeStates",
    "episode_states",
    "Clip",
    "write_comparison",
]

# -- OpenGL backend ------------------------------------------------------------------------

#: MUJOCO_GL values posekit renders with, and the module whose ``GLContext`` each one uses
#: (mujoco itself maps ``glx`` to GLFW on Linux)
GL_BACKENDS: dict[str, str] = {
    "egl": "mujoco.egl",
    "osmesa": "mujoco.osmesa",
    "glfw": "mujoco.glfw",
    "glx": "mujoco.glfw",
}
#: what posekit tries, in order, when the user set no MUJOCO_GL
AUTO_BACKENDS = ("egl", "osmesa")
_INSTALL_HINT = (
    "install Mesa's EGL (Debian: libegl1 libegl-mesa0 libgl1-mesa-dri) or OSMesa (Debian: "
    "libosmesa6), or set MUJOCO_GL to a backend that works on this machine"
)
_PROBE = """
import os, sys
try:
    import mujoco
    backend = sys.argv[1]
    module = __import__("mujoco." + backend, fromlist=["GLContext"])
    context = module.GLContext(16, 16)
    context.make_current()
    model = mujoco.MjModel.from_xml_string("<mujoco/>")
    mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value).free()
    context.free()
except Exception as err:
    print(f"{type(err).__name__}: {err}", file=sys.stderr, flush=True)
    os._exit(1)  # no finalizers: their complaints about the half-made context would come last
"""
_chosen: str | None = None
_choice_lock = threading.Lock()


def choose_gl_backend(environ: Mapping[str, str], probe: Callable[[str], str | None]) -> str:
    """The OpenGL backend to render with, given the environment and a way to try a backend.

    A ``MUJOCO_GL`` in ``environ`` is returned as it is (validated, never probed). Otherwise
    each of :data:`AUTO_BACKENDS` is tried in order (only the one ``PYOPENGL_PLATFORM`` names,
    if that is set) and the first that works is returned.

    :param probe: ``probe(backend)`` returns ``None`` if the backend can create a context, else
        a one-line reason
    :raises PosekitError: if the user's MUJOCO_GL is not one posekit renders with, or if no
        backend works (the message lists each one's reason)

    Example:
        >>> choose_gl_backend({}, lambda b: None if b == "osmesa" else "no EGL device")
        'osmesa'
        >>> choose_gl_backend({"MUJOCO_GL": "egl"}, lambda b: "never asked")
        'egl'
    """
    user = environ.get("MUJOCO_GL", "").strip().lower()
    if user:
        if user not in GL_BACKENDS:
            raise PosekitError(
                f"MUJOCO_GL={environ['MUJOCO_GL']!r} cannot render offscreen frames; set it to "
                f"one of {', '.join(GL_BACKENDS)} or unset it (posekit then tries "
                f"{' and '.join(AUTO_BACKENDS)})"
            )
        return user
    candidates: tuple[str, ...] = AUTO_BACKENDS
    platform = environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if platform:
        if platform not in AUTO_BACKENDS:
            raise PosekitError(
                f"PYOPENGL_PLATFORM={environ['PYOPENGL_PLATFORM']!r} rules out EGL and OSMesa; "
                "unset it, or set MUJOCO_GL=glfw to render through it"
            )
        candidates = (platform,)
    reasons: dict[str, str] = {}
    for backend in candidates:
        reason = probe(backend)
        if reason is None:
            return backend
        reasons[backend] = reason
    said = "; ".join(f"{b}: {r}" for b, r in reasons.items())
    raise PosekitError(
        f"no OpenGL backend can render offscreen frames here ({said}); {_INSTALL_HINT}"
    )


def probe_gl_backend(backend: str, timeout: float = 120.0) -> str | None:
    """Try ``backend`` in a fresh Python process: ``None`` if it creates a GL and MuJoCo
    context, else the last line of what it printed (the error)."""
    env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    try:
        done = subprocess.run(
            [sys.executable, "-c", _PROBE, backend],
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return f"no context within {timeout:g} s"
    if done.returncode == 0:
        return None
    lines = [line.strip() for line in done.stderr.splitlines() if line.strip()]
    return lines[-1] if lines else f"exit code {done.returncode}"


def gl_backend() -> str:
    """The OpenGL backend this process renders with, chosen once (:func:`choose_gl_backend`
    with :func:`probe_gl_backend`) and exported as ``MUJOCO_GL`` for child processes."""
    global _chosen
    with _choice_lock:
        if _chosen is None:
            _chosen = choose_gl_backend(os.environ, probe_gl_backend)
            os.environ["MUJOCO_GL"] = _chosen
        return _chosen


def _no_op(self: object) -> None:
    pass


def _gl_context(backend: str, width: int, height: int) -> Any:
    """A current GL context of ``backend``, at least ``width`` x ``height``."""
    where = f"MUJOCO_GL={backend}"
    if backend in ("egl", "osmesa"):
        platform = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
        if platform and platform != backend:
            raise PosekitError(
                f"{where} needs PYOPENGL_PLATFORM={backend} (or unset), but it is {platform!r}"
            )
        os.environ["PYOPENGL_PLATFORM"] = backend
    try:
        module = importlib.import_module(GL_BACKENDS[backend])
        # the renderer frees its context; the backend's own __del__ would run again at
        # interpreter exit, after PyOpenGL's globals are gone (mujoco.Renderer does the same)
        owned = type(f"Owned{module.GLContext.__name__}", (module.GLContext,), {"__del__": _no_op})
        context = owned(width, height)
        context.make_current()
    except Exception as err:  # ImportError, RuntimeError, OpenGL errors: all mean "cannot"
        raise PosekitError(
            f"{where} cannot create an OpenGL context: {err}; {_INSTALL_HINT}"
        ) from err
    return context


# -- camera --------------------------------------------------------------------------------


def default_camera(env_id: str) -> CameraSpec:
    """The side camera posekit renders ``env_id`` with unless told otherwise.

    Example:
        >>> default_camera("Walker2d-v5").azimuth
        90.0
    """
    keypoint_spec(env_id)  # an unknown env raises with the known ones
    return env_profile(env_id).camera


@dataclass(frozen=True, eq=False)
class CameraInfo:
    """The pinhole camera that rendered a frame, in world coordinates (metres).

    :param width: image width in pixels, ``height`` likewise
    :param fovy: vertical field of view in degrees
    :param position: ``(3,)`` the camera centre
    :param rotation: ``(3, 3)`` world to camera: rows are the camera's right, down and forward
        axes (OpenCV convention), so ``X_cam = rotation @ (X - position)``
    :param intrinsics: ``(3, 3)`` ``K``; pixel ``(col, row)`` with pixel centres at integers
    :param near: and ``far``, the clipping distances along the forward axis
    """

    width: int
    height: int
    fovy: float
    position: np.ndarray
    rotation: np.ndarray
    intrinsics: np.ndarray
    near: float
    far: float

    @property
    def extrinsics(self) -> np.ndarray:
        """``(3, 4)`` ``[R | t]`` with ``t = -R @ position``: world to camera coordinates."""
        return np.hstack([self.rotation, (-self.rotation @ self.position)[:, None]])

    @property
    def projection(self) -> np.ndarray:
        """``(3, 4)`` ``K @ [R | t]``: homogeneous world point to homogeneous pixel."""
        return self.intrinsics @ self.extrinsics

    @classmethod
    def from_scene(cls, scene: mujoco.MjvScene, width: int, height: int) -> CameraInfo:
        """The camera of a scene that :func:`mujoco.mjv_updateScene` filled, as ``mjr_render``
        draws it: the average of the two eye cameras, ``glFrustum`` with the half width taken
        from the viewport's aspect ratio when the scene gives none."""
        cam = mujoco.mjv_averageCamera(scene.camera[0], scene.camera[1])
        if cam.orthographic:
            raise PosekitError("orthographic cameras are not supported by posekit.render")
        forward = np.asarray(cam.forward, dtype=float)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(cam.up, dtype=float))
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        bottom, top = float(cam.frustum_bottom), float(cam.frustum_top)
        near, centre = float(cam.frustum_near), float(cam.frustum_center)
        half = float(cam.frustum_width) or 0.5 * width / height * (top - bottom)
        left, rightmost = centre - half, centre + half
        fx = near * width / (rightmost - left)
        fy = near * height / (top - bottom)
        # pixel-edge coordinates put the image's left edge at 0; OpenCV's pixel centres are at
        # integers, half a pixel further left and up
        cx = width * -left / (rightmost - left) - 0.5
        cy = height * top / (top - bottom) - 0.5
        return cls(
            width=width,
            height=height,
            fovy=float(np.degrees(2 * np.arctan2(0.5 * (top - bottom), near))),
            position=np.asarray(cam.pos, dtype=float).copy(),
            rotation=np.stack([right, -up, forward]),
            intrinsics=np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]),
            near=near,
            far=float(cam.frustum_far),
        )


def project(points_world: np.ndarray, camera: CameraInfo) -> np.ndarray:
    """Pixel coordinates ``(..., 2)`` (col, row) of world points ``(..., 3)``.

    Points behind the camera (or on its plane) give NaN.

    Example:
        >>> cam = CameraInfo(64, 48, 45.0, np.zeros(3), np.eye(3),
        ...                  np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]]), 0.01, 100.0)
        >>> project(np.array([0.0, 0.0, 2.0]), cam).tolist()
        [31.5, 23.5]
    """
    points = np.asarray(points_world, dtype=float)
    if points.shape[-1] != 3:
        raise PosekitError(f"points must have 3 coordinates in the last axis, got {points.shape}")
    cam = (points - camera.position) @ camera.rotation.T
    depth = cam[..., 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        pixels = (cam @ camera.intrinsics.T)[..., :2] / depth
    return np.where(depth > 0, pixels, np.nan)


# -- rendering -----------------------------------------------------------------------------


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


# -- composing clips -----------------------------------------------------------------------


@lru_cache(maxsize=8)
def _font(size: int) -> Any:
    return ImageFont.load_default(size=size)


def _text(image: np.ndarray, text: str, where: str) -> np.ndarray:
    """``image`` with ``text`` in a dark box at its top-left (``where="top"``) or bottom-left."""
    picture = Image.fromarray(image)
    draw = ImageDraw.Draw(picture)
    size = max(8, image.shape[0] // 24)
    font = _font(size)
    pad = max(2, size // 4)
    left, top, right, bottom = draw.textbbox((0, 0), text, font=font)
    box_h = bottom - top + 2 * pad
    y = 0 if where == "top" else image.shape[0] - box_h
    draw.rectangle((0, y, right - left + 2 * pad, y + box_h), fill=(0, 0, 0))
    draw.text((pad - left, y + pad - top), text, fill=(255, 255, 255), font=font)
    return np.asarray(picture)


def _greyed(image: np.ndarray) -> np.ndarray:
    """A held frame: grey (luma), faded toward mid-grey."""
    luma = image.astype(np.float32) @ np.array([0.299, 0.587, 0.114], dtype=np.float32)
    grey = (0.5 * luma + 64.0).round().clip(0, 255).astype(np.uint8)
    return np.repeat(grey[:, :, None], 3, axis=2)


def side_by_side(
    left: Iterable[np.ndarray],
    right: Iterable[np.ndarray],
    labels: tuple[str, str] = ("expert reference", "policy"),
    *,
    end_captions: tuple[str | None, str | None] = (None, None),
) -> Iterator[np.ndarray]:
    """Two clips side by side (``left | right``), each labelled at its top, lazily.

    The clip is as long as the longer one. Once the shorter one has run out it holds its last
    frame, greyed, captioned at the bottom with its end caption (default ``"ended at frame
    N"``, N its last frame's index; pass e.g. ``"fell at step 312"``).

    :param left: and ``right``: ``(H, W, 3)`` uint8 frames, the same ``H`` on both sides
    :raises PosekitError: if a clip is empty, or the sides' heights differ

    Example:
        >>> a = [np.zeros((32, 32, 3), np.uint8)] * 3
        >>> b = [np.full((32, 48, 3), 200, np.uint8)]
        >>> out = list(side_by_side(a, b))
        >>> len(out), out[0].shape
        (3, (32, 80, 3))
    """
    streams = [iter(left), iter(right)]
    last: list[np.ndarray | None] = [None, None]
    held: list[np.ndarray | None] = [None, None]
    counts = [0, 0]
    while True:
        for i, stream in enumerate(streams):
            if held[i] is None:
                frame = next(stream, None)
                if frame is not None:
                    last[i] = frame
                    counts[i] += 1
                elif counts[i] == 0:
                    raise PosekitError(f"the {labels[i]!r} clip has no frames")
                else:
                    caption = end_captions[i] or f"ended at frame {counts[i] - 1}"
                    held[i] = _text(
                        _text(_greyed(_rgb(last[i])), labels[i], "top"), caption, "bottom"
                    )
        if held[0] is not None and held[1] is not None:
            return
        panels = [
            panel if panel is not None else _text(_rgb(last[i]), labels[i], "top")
            for i, panel in enumerate(held)
        ]
        if panels[0].shape[0] != panels[1].shape[0]:
            raise PosekitError(
                f"side_by_side needs frames of one height, got {panels[0].shape[0]} and "
                f"{panels[1].shape[0]}"
            )
        yield np.concatenate(panels, axis=1)


def _rgb(frame: np.ndarray | None) -> np.ndarray:
    if frame is None or frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        shape = None if frame is None else (frame.shape, frame.dtype.name)
        raise PosekitError(f"frames must be (H, W, 3) uint8 RGB, got {shape}")
    return frame


# -- MP4 -----------------------------------------------------------------------------------

#: ffmpeg output options of every clip: H.264 (x264, one thread, so the bytes do not depend on
#: the machine's core count), constant quality, BT.709 tagged, moov atom first (plays while
#: loading), and no version strings or dates in the container (bit-exact muxing)
ENCODER: tuple[str, ...] = (
    "-preset",
    "medium",
    "-crf",
    "23",
    "-threads",
    "1",
    "-vf",
    "scale=out_color_matrix=bt709:out_range=tv:flags=bicubic,"
    "setparams=color_primaries=bt709:color_trc=bt709:colorspace=bt709:range=tv",
    "-movflags",
    "+faststart",
    "-fflags",
    "+bitexact",
    "-flags:v",
    "+bitexact",
    "-map_metadata",
    "-1",
)


def write_mp4(frames: Iterable[np.ndarray], path: str | os.PathLike[str], fps: float) -> int:
    """Encode ``frames`` (``(H, W, 3)`` uint8, one size, H and W even) as an H.264 yuv420p MP4
    at ``fps`` through imageio's ffmpeg plugin; returns the number of frames written.

    Encoder settings are fixed (:data:`ENCODER`); with the same imageio-ffmpeg build the same
    frames give the same bytes.
    """
    import imageio.v2 as imageio  # imported here: only clip writing needs imageio-ffmpeg

    if not fps > 0:
        raise PosekitError(f"fps must be > 0, got {fps}")
    path = Path(path)
    count = 0
    size: tuple[int, ...] | None = None
    writer = imageio.get_writer(
        str(path),
        format="FFMPEG",
        mode="I",
        fps=float(fps),
        codec="libx264",
        pixelformat="yuv420p",
        quality=None,
        macro_block_size=1,
        ffmpeg_log_level="error",
        output_params=list(ENCODER),
    )
    try:
        for frame in frames:
            frame = _rgb(np.asarray(frame))
            if size is None:
                _check_size(frame.shape[1], frame.shape[0])
                size = frame.shape
            elif frame.shape != size:
                raise PosekitError(f"frame {count} is {frame.shape[:2]}, the clip {size[:2]}")
            writer.append_data(frame)
            count += 1
    finally:
        writer.close()
    if count == 0:
        path.unlink(missing_ok=True)
        raise PosekitError(f"no frames to write to {path}")
    return count


# -- a policy's episode beside the reference -----------------------------------------------


@dataclass(frozen=True, eq=False)
class EpisodeStates:
    """The MuJoCo state after each step of one episode, as the reference stores its frames.

    :param qpos: ``(T, nq)``; ``qvel`` ``(T, nv)``
    :param terminated: whether the env ended the episode (the body fell), rather than the
        reference's end or the time limit
    :param keypoints: ``(T, K, 2)`` the clean keypoints of each step, if known
    """

    qpos: np.ndarray
    qvel: np.ndarray
    terminated: bool = False
    keypoints: np.ndarray | None = field(default=None, repr=False)


def episode_states(
    make_env: Callable[[], gym.Env],
    policy: Policy,
    reference: Reference,
    seed: int,
    terminate_on_reference_end: bool = True,
) -> EpisodeStates:
    """Play one deterministic clean episode exactly as :func:`posekit.rollout.rollout` does
    (same wrapper, seed and end rule) and keep each step's ``qpos``/``qvel`` and keypoints.

    A replay for rendering a policy's side where no evaluation artifact holds the episode's
    states (the render stage reads the states an evaluation artifact stores).
    """
    from posekit.wrappers import PoseRewardWrapper

    env = PoseRewardWrapper(
        make_env(), reference, terminate_on_reference_end=terminate_on_reference_end
    )
    base = mujoco_env(env)
    qpos, qvel, keypoints = [], [], []
    obs, _ = env.reset(seed=int(seed))
    done, terminated = False, False
    while not done:
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, _ = env.step(action)
        qpos.append(base.data.qpos.copy())
        qvel.append(base.data.qvel.copy())
        keypoints.append(np.array(env.keypoints, dtype=float))
        done = terminated or truncated
    env.close()
    return EpisodeStates(
        qpos=np.array(qpos),
        qvel=np.array(qvel),
        terminated=bool(terminated),
        keypoints=np.array(keypoints),
    )


@dataclass(frozen=True)
class Clip:
    """What :func:`write_comparison` wrote: frame count, frame size, camera rate and stride."""

    frames: int
    width: int
    height: int
    fps: float
    every: int


def _end_caption(states: Reference | EpisodeStates) -> str:
    steps = len(states.qpos)
    return f"fell after {steps} steps" if states.terminated else f"ended after {steps} steps"


def write_comparison(
    path: str | os.PathLike[str],
    env_id: str,
    reference: Reference | EpisodeStates,
    policy: Reference | EpisodeStates,
    *,
    labels: tuple[str, str] = ("expert reference", "policy"),
    width: int = 320,
    height: int = 320,
    fps: float = 30.0,
    camera: CameraSpec | None = None,
    shadows: bool = True,
) -> Clip:
    """The reference beside the policy as one MP4: both re-rendered from their states at the
    camera rate nearest ``fps`` (:func:`frame_stride`), each panel ``width`` x ``height``; the
    shorter side holds its last frame, greyed, captioned ``fell after N steps`` (or ``ended
    after N steps``)."""
    every = frame_stride(env_id, fps)
    options: dict[str, Any] = {
        "width": width,
        "height": height,
        "camera": camera,
        "every": every,
        "shadows": shadows,
    }
    left = render_states(env_id, reference.qpos, reference.qvel, **options)
    right = render_states(env_id, policy.qpos, policy.qvel, **options)
    try:
        clip = side_by_side(
            left, right, labels, end_captions=(_end_caption(reference), _end_caption(policy))
        )
        rate = camera_fps(env_id, every)
        frames = write_mp4(clip, path, rate)
    finally:
        left.close()
        right.close()
    return Clip(frames=frames, width=2 * width, height=height, fps=rate, every=every)
