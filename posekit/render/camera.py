"""The side camera a clip is drawn with, and the projection of world points to pixels.

A side camera tracks the env's root body like MuJoCo's ``mjCAMERA_TRACKING``
(its lookat is the body's ``subtree_com``), at azimuth 90 (the camera stands on -y and looks
along +y, so world x runs left to right and z bottom to top: the keypoints' x-z plane), at a
fixed distance and elevation chosen per env (:func:`default_camera`). By default the lookat
height is held fixed per env so the floor stays put in the image and a fallen body stays in
view; ``CameraSpec(height=None)`` follows the tracked point's height as well.

For a world point ``X`` and a frame's ``camera``:
``x = camera.projection @ [X, 1]``, pixel ``(col, row) = x[:2] / x[2]``, in the OpenCV
convention (the centre of ``image[r, c]`` is at ``(c, r)``; columns grow rightwards, rows
downwards). ``projection = K @ [R | -R @ position]`` with ``R``'s rows the camera's right,
down and forward axes in world coordinates. :func:`project` does this for ``(..., 3)`` arrays.
Project ``frame.xpos`` (body centres of the rendered state, recomputed by ``mj_forward``),
not the stored keypoints: gymnasium's MuJoCo envs read ``data.xpos`` after ``mj_step``, which
holds the positions of the last substep's start, one substep (2-3 ms) behind the stored
``qpos`` that is rendered.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from posekit.envs import CameraSpec, env_profile
from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec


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
