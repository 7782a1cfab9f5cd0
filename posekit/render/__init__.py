"""Offscreen MuJoCo rendering of stored states, side-by-side clips and MP4 files.

Nothing here stores frames: a clip is re-rendered, deterministically, from the MuJoCo state
(``qpos``, ``qvel``) of each frame, which the reference artifact already keeps per frame
(:meth:`posekit.reference.Reference.frame_table`). The same renderer serves a later pose
estimator: every rendered :class:`Frame` carries the camera that drew it
(:class:`CameraInfo`: resolution, fovy, position, orientation, intrinsics ``K`` and the
3x4 projection matrix) and the body centres of the drawn state, and :func:`project` maps world
points to pixels.

The parts: :mod:`~posekit.render.gl` (the OpenGL backend), :mod:`~posekit.render.camera`
(the side camera and projection), :mod:`~posekit.render.frames` (rendering states) and
:mod:`~posekit.render.clips` (side-by-side clips and MP4 files).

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

from posekit.envs import CameraSpec
from posekit.render.camera import CameraInfo, default_camera, project
from posekit.render.clips import (
    ENCODER,
    Clip,
    EpisodeStates,
    episode_states,
    side_by_side,
    write_comparison,
    write_mp4,
)
from posekit.render.frames import (
    SHADOW_SIZE,
    Frame,
    StateRenderer,
    camera_fps,
    env_dt,
    frame_stride,
    render_frames,
    render_states,
)
from posekit.render.gl import (
    AUTO_BACKENDS,
    GL_BACKENDS,
    choose_gl_backend,
    gl_backend,
    probe_gl_backend,
)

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
