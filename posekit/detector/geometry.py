"""Back-projection: from a pixel and the camera that drew it to root-relative x-z metres.

:func:`posekit.render.project` maps a world point ``X`` to a pixel: ``X_cam = R (X - c)``,
``(col, row) = (K X_cam)[:2] / (K X_cam)[2]`` (OpenCV convention, pixel centres at integers).
Its inverse is a ray, not a point: pixel ``(u, v)`` is seen along ``d = R^T K^-1 [u, v, 1]``
from the camera centre ``c``. A monocular estimator gives no depth, so posekit puts every
landmark on one plane, the body's sagittal plane, and intersects the ray with it:
``X = c + s d`` with ``s = n . (p - c) / (n . d)`` for the plane through ``p`` with normal
``n`` (no point where the ray is parallel to the plane or meets it behind the camera).

**The plane** (:data:`PLANES`): ``"side"``, the default and posekit's choice for all three
envs, is ``y = y_root``, the vertical plane through the root body (``torso``) parallel to the
world x-z plane of the keypoints. For Walker2d-v5 and Hopper-v5 every body lies in it (they
have no y freedom), so back-projection is exact up to the pixel's own error. For Humanoid-v5
it is also the better of the two candidates: its bodies stay within a few tenths of a metre
of ``y_root`` (hips and shoulders at +-0.1 and +-0.17, hands further) while spanning 1.4 m in
height, and the side camera looks 10 degrees down. A point off the plane by ``dy`` lands
``dy * (d_x, d_z) / d_y`` away from its x-z position; the ``"facing"`` plane (through the root,
normal to the camera's viewing axis) tilts 10 degrees from vertical instead, so a foot 1.3 m
below the root is ``1.3 sin 10 = 0.23`` m off it before any sideways offset, and its error
grows with height below the root rather than with the (smaller) sideways spread. Measured on
rendered Humanoid-v5 states, the true body centres' pixels back-projected on each plane are
off their keypoints by the amounts docs/detector.md lists. The ``y_root`` plane uses one piece
of the simulator's truth, the root's depth; a real rig would take it from the tracking
camera's known distance.

**Keypoints** are posekit's (:mod:`posekit.keypoints`): body centres minus the root's, x and z
columns. The estimate of one frame's keypoints is the back-projected keypoint pixels minus the
back-projected *estimated* root, so an error in the root's estimate moves every keypoint, as
it would for a real estimator's keypoints; the root's own estimate is (0, 0) by definition.

Example:
    >>> from posekit.render import CameraInfo, project
    >>> cam = CameraInfo(64, 48, 45.0, np.array([0.0, -3.0, 1.0]),
    ...                  np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]),
    ...                  np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]]), 0.01, 100.0)
    >>> point, normal = body_plane(cam, np.array([0.2, 0.0, 1.0]))
    >>> world = np.array([[0.5, 0.0, 1.4], [0.2, 0.0, 1.0]])
    >>> np.round(backproject(project(world, cam), cam, point, normal), 12).tolist()
    [[0.5, 0.0, 1.4], [0.2, 0.0, 1.0]]
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from posekit.errors import PosekitError
from posekit.keypoints import XZ, keypoint_spec
from posekit.render import CameraInfo

__all__ = [
    "PLANES",
    "pixel_rays",
    "body_plane",
    "backproject",
    "backproject_keypoints",
    "true_keypoints",
]

#: the planes landmarks can be put on: ``side`` (``y = y_root``, posekit's choice) and
#: ``facing`` (through the root, normal to the camera's viewing axis)
PLANES = ("side", "facing")


def pixel_rays(pixels: np.ndarray, camera: CameraInfo) -> np.ndarray:
    """World directions ``(..., 3)`` (not normalised) of the rays through pixels ``(..., 2)``;
    every ray starts at ``camera.position``."""
    pixels = np.asarray(pixels, dtype=float)
    if pixels.shape[-1] != 2:
        raise PosekitError(f"pixels must be (..., 2) (col, row), got {pixels.shape}")
    homogeneous = np.concatenate([pixels, np.ones((*pixels.shape[:-1], 1))], axis=-1)
    in_camera = homogeneous @ np.linalg.inv(camera.intrinsics).T
    return in_camera @ camera.rotation  # R^T d for each row d


def body_plane(
    camera: CameraInfo, root: np.ndarray, plane: str = "side"
) -> tuple[np.ndarray, np.ndarray]:
    """The plane landmarks are put on, as (a point on it, its unit normal).

    :param root: ``(3,)`` the root body's world position in the frame
    :param plane: one of :data:`PLANES`
    """
    root = np.asarray(root, dtype=float)
    if root.shape != (3,):
        raise PosekitError(f"root must be a (3,) world point, got {root.shape}")
    if plane == "side":
        return root, np.array([0.0, 1.0, 0.0])
    if plane == "facing":
        forward = np.asarray(camera.rotation[2], dtype=float)
        return root, forward / np.linalg.norm(forward)
    raise PosekitError(f"unknown plane {plane!r}; known planes are {', '.join(PLANES)}")


def backproject(
    pixels: np.ndarray, camera: CameraInfo, point: np.ndarray, normal: np.ndarray
) -> np.ndarray:
    """World points ``(..., 3)`` where the rays through ``pixels`` ``(..., 2)`` meet the plane
    through ``point`` with ``normal``; NaN where a ray is parallel to the plane, meets it
    behind the camera, or the pixel is NaN."""
    rays = pixel_rays(pixels, camera)
    normal = np.asarray(normal, dtype=float)
    along = rays @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (normal @ (np.asarray(point, dtype=float) - camera.position)) / along
    ok = np.isfinite(s) & (s > 0) & (np.abs(along) > 1e-12)
    world = camera.position + np.where(ok, s, np.nan)[..., None] * rays
    return world


def backproject_keypoints(
    pixels: np.ndarray,
    camera: CameraInfo,
    root: np.ndarray,
    plane: str = "side",
    root_index: int = 0,
) -> np.ndarray:
    """Root-relative x-z keypoints ``(K, 2)`` (metres) from keypoint pixels ``(K, 2)``.

    The pixels are back-projected on the plane (:func:`body_plane` through the true ``root``
    world position) and the back-projected keypoint ``root_index`` (the estimated root) is
    subtracted, keeping the x and z columns as :mod:`posekit.keypoints` does.
    """
    point, normal = body_plane(camera, root, plane)
    world = backproject(pixels, camera, point, normal)
    if world.ndim != 2:
        raise PosekitError(f"keypoint pixels must be (K, 2), got {np.shape(pixels)}")
    return (world - world[root_index])[:, list(XZ)]


def true_keypoints(xpos: np.ndarray, body_names: Sequence[str], env_id: str) -> np.ndarray:
    """posekit's keypoints ``(K, 2)`` of a rendered state: its body centres ``xpos``
    ``(nbody, 3)`` (:attr:`posekit.render.Frame.xpos`) minus the root's, x and z columns,
    exactly as :meth:`posekit.keypoints.KeypointExtractor.from_xpos`."""
    spec = keypoint_spec(env_id)
    missing = [n for n in spec.names if n not in body_names]
    if missing:
        raise PosekitError(f"bodies {', '.join(missing)} are not among the frame's bodies")
    ids = [list(body_names).index(n) for n in spec.names]
    points = np.asarray(xpos, dtype=float)[ids]
    return (points - points[0])[:, list(XZ)]
