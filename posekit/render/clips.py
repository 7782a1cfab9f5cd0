"""Side-by-side clips of a policy's episode beside the expert's reference, written as MP4."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from posekit.envs import CameraSpec
from posekit.errors import PosekitError
from posekit.keypoints import mujoco_env
from posekit.policy import Policy
from posekit.reference import Reference
from posekit.render.frames import _check_size, camera_fps, frame_stride, render_states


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
