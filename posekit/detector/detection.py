"""Render states, run the estimator on each frame, and match its landmarks to the true keypoints.

:func:`detect` renders every ``every``-th state of each episode through the side camera
(:class:`posekit.render.StateRenderer`), runs :class:`~posekit.detector.estimator.PoseEstimator`
on it (one estimator per episode, reset between episodes, so tracking never carries over) and
keeps tables only, never images (:class:`Detections`): rendering is deterministic, so a frame
can be drawn again from its state. :func:`match` turns those tables into the per-frame error
track: landmarks to keypoint pixels through the declared table
(:mod:`posekit.detector.landmarks`), pixels to root-relative x-z metres on the body's plane
(:mod:`posekit.detector.geometry`), minus the true keypoints of the rendered state.

The truth is the rendered state's body centres (``mj_forward`` of the stored ``qpos``, as
:attr:`posekit.render.Frame.xpos`), not the keypoints a reference stored, which gymnasium reads
one physics substep earlier (see :mod:`posekit.render`).

**Left-right swaps.** For each pair of :attr:`~posekit.envs.EnvProfile.pairs` (right
body R, left body L) and each frame with a pose, the labelled assignment's error
``|R_hat - R| + |L_hat - L|`` is compared with the swapped one's ``|L_hat - R| + |R_hat - L|``,
on the x-z positions taken relative to each pair's midpoint (``R - (R + L) / 2``, and the
estimates relative to theirs): a displacement that both limbs share (the estimated root's
error moves every keypoint; a foot pair sits 0.2-0.4 m off) is not a confusion of left and
right, and without the centring it would decide the comparison whenever it exceeds the pair's
separation. Centred, the test is: swapped iff ``(L_hat - R_hat) . (L - R) < 0``. A pair is
compared only where the true R and L, and the estimated ones, are each at least
``swap_min_separation`` apart: a side view puts both hips, both shoulders and feet side by side
nearly on top of each other, where the labels cannot be told apart, and an estimate that puts
both limbs on one spot has collapsed them rather than swapped them.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Protocol

import gymnasium as gym
import numpy as np
import pandas as pd

from posekit.detector.estimator import MODES, PoseEstimator
from posekit.detector.geometry import backproject, body_plane, true_keypoints
from posekit.detector.landmarks import LANDMARK_NAMES, keypoint_pixels
from posekit.envs import env_profile
from posekit.errors import PosekitError
from posekit.keypoints import XZ, keypoint_spec
from posekit.policy import ActionReplay, Policy
from posekit.reference import Reference, collect_reference
from posekit.render import CameraInfo, CameraSpec, StateRenderer

__all__ = [
    "States",
    "Detections",
    "detect",
    "match",
    "camera_of",
    "torso_pitch",
    "segment_partners",
    "collect_episodes",
    "random_episodes",
]


class States(Protocol):
    """An episode's MuJoCo states: :class:`posekit.reference.Reference` and
    :class:`posekit.render.EpisodeStates` both are."""

    @property
    def qpos(self) -> np.ndarray: ...

    @property
    def qvel(self) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class Detections:
    """What the estimator found on the rendered frames of some episodes; tables only.

    :param frames: one row per rendered frame: ``episode``, ``frame`` (the state's index in its
        episode), ``step`` (the rendered frame's index in its episode), ``found`` (a pose),
        ``render_seconds``, ``detect_seconds``, ``pitch`` (:func:`torso_pitch`, degrees),
        ``root_x``, ``root_y``, ``root_z`` (the root body's world position) and the camera
        (``cam_x``..``cam_z``, ``cam_r00``..``cam_r22``, ``fx``, ``fy``, ``cx``, ``cy``,
        ``width``, ``height``, ``fovy``, ``near``, ``far``; :func:`camera_of` rebuilds it)
    :param landmarks: 33 rows per frame with a pose: ``episode``, ``frame``, ``landmark``,
        ``col``, ``row``, ``visibility``
    :param truth: one row per frame and keypoint: ``episode``, ``frame``, ``keypoint``, ``x``,
        ``z`` (posekit's keypoint), ``col``, ``row`` (its true pixel), ``segment`` (the 3-D
        distance to its segment partner, :func:`segment_partners`)
    """

    env_id: str
    mode: str
    frames: pd.DataFrame
    landmarks: pd.DataFrame
    truth: pd.DataFrame

    @property
    def detection_rate(self) -> float:
        """The share of rendered frames in which the estimator found a pose."""
        return float(self.frames["found"].mean())


_ROTATION = [f"cam_r{i}{j}" for i in range(3) for j in range(3)]


def camera_of(row: pd.Series | dict) -> CameraInfo:
    """The camera of one row of :attr:`Detections.frames`."""
    get = row.__getitem__
    intrinsics = np.array(
        [[get("fx"), 0.0, get("cx")], [0.0, get("fy"), get("cy")], [0.0, 0.0, 1.0]], dtype=float
    )
    return CameraInfo(
        width=int(get("width")),
        height=int(get("height")),
        fovy=float(get("fovy")),
        position=np.array([get("cam_x"), get("cam_y"), get("cam_z")], dtype=float),
        rotation=np.array([get(c) for c in _ROTATION], dtype=float).reshape(3, 3),
        intrinsics=intrinsics,
        near=float(get("near")),
        far=float(get("far")),
    )


def _camera_columns(camera: CameraInfo) -> dict[str, float]:
    k = camera.intrinsics
    columns = {
        "cam_x": float(camera.position[0]),
        "cam_y": float(camera.position[1]),
        "cam_z": float(camera.position[2]),
    }
    columns.update({c: float(v) for c, v in zip(_ROTATION, camera.rotation.ravel())})
    columns.update(
        {
            "fx": float(k[0, 0]),
            "fy": float(k[1, 1]),
            "cx": float(k[0, 2]),
            "cy": float(k[1, 2]),
            "width": camera.width,
            "height": camera.height,
            "fovy": camera.fovy,
            "near": camera.near,
            "far": camera.far,
        }
    )
    return columns


def torso_pitch(xmat: np.ndarray) -> float:
    """The root body's pitch in degrees from its world rotation ``xmat`` (9 or 3 x 3): the lean
    of its z axis from vertical in the x-z plane, positive towards +x (forward),
    ``atan2(R[0, 2], R[2, 2])``. For Walker2d-v5 and Hopper-v5 that is minus the ``rooty``
    joint angle; for Humanoid-v5 it is the torso's forward lean whatever its heading.

    Example:
        >>> c, s = np.cos(0.3), np.sin(0.3)
        >>> round(torso_pitch(np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])), 6)  # 0.3 rad
        17.188734
    """
    r = np.asarray(xmat, dtype=float).reshape(3, 3)
    return float(np.degrees(np.arctan2(r[0, 2], r[2, 2])))


def segment_partners(env_id: str, parents: dict[str, str | None]) -> dict[str, str]:
    """Each keypoint body's segment partner in the body set: its first child in the set (in
    the set's order), the segment it starts, or, for a body without one, its parent in the set,
    the segment it ends.

    :param parents: every body's parent body in the model (``None`` for the world)

    Example:
        >>> tree = {"torso": None, "thigh": "torso", "leg": "thigh", "foot": "leg"}
        >>> segment_partners("Hopper-v5", tree)
        {'torso': 'thigh', 'thigh': 'leg', 'leg': 'foot', 'foot': 'leg'}
    """
    names = keypoint_spec(env_id).names

    def parent_in_set(body: str) -> str | None:
        up = parents.get(body)
        while up is not None and up not in names:
            up = parents.get(up)
        return up

    parent = {name: parent_in_set(name) for name in names}
    partners: dict[str, str] = {}
    for name in names:
        children = [n for n in names if parent[n] == name]
        partner = children[0] if children else parent[name]
        if partner is None:
            raise PosekitError(f"{name} of {env_id} has no other body of its set near it")
        partners[name] = partner
    return partners


def detect(
    env_id: str,
    episodes: Iterable[States],
    *,
    mode: str = "tracking",
    width: int = 480,
    height: int = 480,
    camera: CameraSpec | None = None,
    every: int = 1,
    shadows: bool = True,
    min_detection_confidence: float = 0.5,
    min_tracking_confidence: float = 0.5,
    on_frame: Callable[[int], None] | None = None,
) -> Detections:
    """Render each episode's states ``0, every, 2 every, ...`` and run the estimator on them.

    :param episodes: each with ``qpos`` ``(T, nq)`` and ``qvel`` ``(T, nv)``
    :param mode: the estimator's mode (:data:`~posekit.detector.estimator.MODES`); tracking
        restarts at each episode
    :param width: and ``height``, ``camera``, ``shadows``: the renderer's
        (:class:`posekit.render.StateRenderer`)
    :param on_frame: called with the number of frames done after each frame (progress)
    :raises PosekitError: for an unknown mode, bad sizes or states, or MediaPipe missing
    """
    if mode not in MODES:
        raise PosekitError(f"unknown estimator mode {mode!r}; known modes are {MODES}")
    if every < 1:
        raise PosekitError(f"every must be >= 1, got {every}")
    spec = keypoint_spec(env_id)
    frames: list[dict[str, object]] = []
    marks: list[pd.DataFrame] = []
    truth: list[pd.DataFrame] = []
    estimator = PoseEstimator(
        mode,
        min_detection_confidence=min_detection_confidence,
        min_tracking_confidence=min_tracking_confidence,
    )
    renderer = StateRenderer(env_id, width=width, height=height, camera=camera, shadows=shadows)
    try:
        model = renderer.model
        names = renderer.body_names
        parents = {
            names[i]: (names[model.body_parentid[i]] if i else None) for i in range(model.nbody)
        }
        partners = segment_partners(env_id, parents)
        ids = np.array([names.index(n) for n in spec.names])
        partner_ids = np.array([names.index(partners[n]) for n in spec.names])
        root = ids[0]
        for episode, states in enumerate(episodes):
            qpos = np.asarray(states.qpos, dtype=float)
            qvel = np.asarray(states.qvel, dtype=float)
            if qpos.ndim != 2 or len(qpos) == 0 or qvel.shape[0] != len(qpos):
                raise PosekitError(
                    f"episode {episode}: qpos (T, nq) and qvel (T, nv) with one T >= 1, got "
                    f"{qpos.shape} and {qvel.shape}"
                )
            if episode:
                estimator.reset()
            for step, t in enumerate(range(0, len(qpos), every)):
                start = time.perf_counter()
                frame = renderer.render(qpos[t], qvel[t], index=t)
                rendered = time.perf_counter()
                pose = estimator(frame.image)
                detected = time.perf_counter()
                xmat = renderer.data.xmat[root]
                frames.append(
                    {
                        "episode": episode,
                        "frame": t,
                        "step": step,
                        "found": pose is not None,
                        "render_seconds": rendered - start,
                        "detect_seconds": detected - rendered,
                        "pitch": torso_pitch(xmat),
                        "root_x": float(frame.xpos[root, 0]),
                        "root_y": float(frame.xpos[root, 1]),
                        "root_z": float(frame.xpos[root, 2]),
                        **_camera_columns(frame.camera),
                    }
                )
                keypoints = true_keypoints(frame.xpos, names, env_id)
                pixels = frame.body_pixels(spec.names)
                segment = np.linalg.norm(frame.xpos[ids] - frame.xpos[partner_ids], axis=1)
                truth.append(
                    pd.DataFrame(
                        {
                            "episode": episode,
                            "frame": t,
                            "keypoint": list(spec.names),
                            "x": keypoints[:, 0],
                            "z": keypoints[:, 1],
                            "col": pixels[:, 0],
                            "row": pixels[:, 1],
                            "segment": segment,
                        }
                    )
                )
                if pose is not None:
                    marks.append(
                        pd.DataFrame(
                            {
                                "episode": episode,
                                "frame": t,
                                "landmark": list(LANDMARK_NAMES),
                                "col": pose.pixels[:, 0],
                                "row": pose.pixels[:, 1],
                                "visibility": pose.visibility,
                            }
                        )
                    )
                if on_frame is not None:
                    on_frame(len(frames))
    finally:
        renderer.close()
        estimator.close()
    if not frames:
        raise PosekitError("no states to detect on: every episode was empty")
    landmark_columns = ["episode", "frame", "landmark", "col", "row", "visibility"]
    return Detections(
        env_id=env_id,
        mode=mode,
        frames=pd.DataFrame(frames),
        landmarks=(
            pd.concat(marks, ignore_index=True) if marks else pd.DataFrame(columns=landmark_columns)
        ),
        truth=pd.concat(truth, ignore_index=True),
    )


def match(
    detections: Detections,
    *,
    plane: str = "side",
    visibility_threshold: float = 0.5,
    swap_min_separation: float = 0.05,
) -> pd.DataFrame:
    """The per-frame error track: one row per rendered frame and keypoint.

    Columns: ``episode``, ``frame``, ``step`` (as in :attr:`Detections.frames`), ``keypoint``,
    ``x``, ``z`` (the truth), ``x_hat``, ``z_hat`` (the estimate, root-relative x-z metres),
    ``dx``, ``dz`` (estimate minus truth), ``error`` (their Euclidean norm), ``dx_world``,
    ``dz_world`` (the back-projected keypoint's error in world x-z, before the estimated root
    is subtracted: for the root, the root's own error), ``confidence``
    (the smallest visibility among the keypoint's landmarks), ``found`` (the frame has a pose),
    ``visible`` (found and confidence >= ``visibility_threshold``), ``pair`` (the keypoint's
    left-right pair, ``"right / left"``, or ``""``), ``swapped`` (that pair is swapped in this
    frame), ``compared`` (the pair could be compared: a pose,
    and both the true bodies and their estimates ``swap_min_separation`` metres or more
    apart), ``pitch`` and
    ``segment``. Frames without a pose have NaN estimates, errors and confidences.

    The root keypoint's estimate is (0, 0) by definition (every estimate is relative to the
    estimated root), so its error is 0 wherever a pose was found.
    """
    if not 0.0 <= visibility_threshold <= 1.0:
        raise PosekitError(f"visibility_threshold must be in [0, 1], got {visibility_threshold}")
    if swap_min_separation < 0:
        raise PosekitError(f"swap_min_separation must be >= 0, got {swap_min_separation}")
    env_id = detections.env_id
    names = keypoint_spec(env_id).names
    k = len(names)
    index = {name: i for i, name in enumerate(names)}
    pairs = [(index[r], index[left]) for r, left in env_profile(env_id).pairs]
    pair_of = np.array([""] * k, dtype=object)
    for right_body, left_body in env_profile(env_id).pairs:
        label = f"{right_body} / {left_body}"
        pair_of[index[right_body]] = pair_of[index[left_body]] = label
    frames = detections.frames.reset_index(drop=True)
    n = len(frames)
    key = frames[["episode", "frame"]].assign(_row=np.arange(n))
    true_xz = detections.truth.merge(key, on=["episode", "frame"], how="inner")
    true_xz = true_xz.assign(_k=true_xz["keypoint"].map(index))
    repeated = key[["episode", "frame"]].duplicated().any()
    if len(true_xz) != n * k or true_xz["_k"].isna().any() or repeated:
        raise PosekitError(
            f"the truth table must have one row per frame and keypoint of {env_id} "
            f"({n} frames x {k} keypoints), got {len(true_xz)} matching rows"
        )
    true_xz = true_xz.sort_values(["_row", "_k"], kind="stable")
    truth_arr = true_xz[["x", "z"]].to_numpy(dtype=float).reshape(n, k, 2)
    segment = true_xz["segment"].to_numpy(dtype=float).reshape(n, k)

    estimate = np.full((n, k, 2), np.nan)
    world_error = np.full((n, k, 2), np.nan)
    confidence = np.full((n, k), np.nan)
    xz = list(XZ)
    marks = {at: group for at, group in detections.landmarks.groupby(["episode", "frame"])}
    landmark_order = {name: i for i, name in enumerate(LANDMARK_NAMES)}
    for i, row in enumerate(frames.to_dict("records")):
        group = marks.get((row["episode"], row["frame"]))
        if group is None:
            continue
        group = group.iloc[np.argsort(group["landmark"].map(landmark_order).to_numpy())]
        pixels, conf = keypoint_pixels(
            group[["col", "row"]].to_numpy(dtype=float),
            group["visibility"].to_numpy(dtype=float),
            env_id,
        )
        root = np.array([row["root_x"], row["root_y"], row["root_z"]], dtype=float)
        camera = camera_of(row)
        world = backproject(pixels, camera, *body_plane(camera, root, plane))[:, xz]
        estimate[i] = world - world[0]
        world_error[i] = world - (truth_arr[i] + root[xz])
        confidence[i] = conf

    delta = estimate - truth_arr
    found = np.repeat(frames["found"].to_numpy(dtype=bool)[:, None], k, axis=1)
    swapped = np.zeros((n, k), dtype=bool)
    compared = np.zeros((n, k), dtype=bool)
    for r, left in pairs:
        # positions relative to the pair's midpoint: a displacement both limbs share (the
        # root's error, the plane) is not a left-right confusion
        true_half = 0.5 * (truth_arr[:, r] - truth_arr[:, left])
        est_half = 0.5 * (estimate[:, r] - estimate[:, left])
        kept = 2 * np.linalg.norm(est_half - true_half, axis=1)
        crossed = 2 * np.linalg.norm(est_half + true_half, axis=1)
        with np.errstate(invalid="ignore"):
            ok = (
                found[:, r]
                & (2 * np.linalg.norm(true_half, axis=1) >= swap_min_separation)
                & (2 * np.linalg.norm(est_half, axis=1) >= swap_min_separation)
            )
        flip = ok & (crossed < kept)
        for j in (r, left):
            compared[:, j] = ok
            swapped[:, j] = flip
    with np.errstate(invalid="ignore"):
        visible = found & (confidence >= visibility_threshold)

    def per_frame(column: str) -> np.ndarray:
        return np.repeat(frames[column].to_numpy(), k)

    return pd.DataFrame(
        {
            "episode": per_frame("episode"),
            "frame": per_frame("frame"),
            "step": per_frame("step"),
            "keypoint": np.tile(np.array(names, dtype=object), n),
            "x": truth_arr[:, :, 0].ravel(),
            "z": truth_arr[:, :, 1].ravel(),
            "x_hat": estimate[:, :, 0].ravel(),
            "z_hat": estimate[:, :, 1].ravel(),
            "dx": delta[:, :, 0].ravel(),
            "dz": delta[:, :, 1].ravel(),
            "error": np.linalg.norm(delta, axis=2).ravel(),
            "dx_world": world_error[:, :, 0].ravel(),
            "dz_world": world_error[:, :, 1].ravel(),
            "confidence": confidence.ravel(),
            "found": found.ravel(),
            "visible": visible.ravel(),
            "pair": np.tile(pair_of, n),
            "swapped": swapped.ravel(),
            "compared": compared.ravel(),
            "pitch": per_frame("pitch"),
            "segment": segment.ravel(),
        }
    )


def collect_episodes(
    env_id: str,
    frames: int,
    policy_for: Callable[[int], Policy],
    *,
    every: int = 1,
    seed: int = 0,
) -> list[Reference]:
    """Deterministic episodes (:func:`posekit.reference.collect_reference`) from seeds
    ``seed, seed + 1, ...``, episode ``i`` played by ``policy_for(i)``, until they hold
    ``frames`` rendered frames at stride ``every`` (the last one cut to fit)."""
    if frames < 1 or every < 1:
        raise PosekitError(f"frames and every must be >= 1, got {frames} and {every}")
    env = gym.make(env_id)
    episodes: list[Reference] = []
    left = frames
    try:
        while left > 0:
            length = left * every - (every - 1)
            reference = collect_reference(
                env, policy_for(len(episodes)), seed=seed + len(episodes), length=length
            )
            episodes.append(reference)
            left -= -(-reference.length // every)
    finally:
        env.close()
    return episodes


def random_episodes(
    env_id: str,
    frames: int,
    *,
    every: int = 1,
    seed: int = 0,
    scale: float = 0.3,
) -> list[Reference]:
    """:func:`collect_episodes` of uniform random actions, ``scale`` times the action bounds,
    drawn from ``numpy.random.default_rng(seed)``. The bodies fall within a second or two
    (Humanoid-v5 within about 25 steps): states of falling, not walking, bodies; an expert's
    rollout gives walking ones."""
    if not scale > 0:
        raise PosekitError(f"scale must be > 0, got {scale}")
    env = gym.make(env_id)
    space = env.action_space
    env.close()
    assert isinstance(space, gym.spaces.Box)
    rng = np.random.default_rng(seed)
    steps = frames * every

    def policy_for(episode: int) -> Policy:
        low, high = scale * space.low, scale * space.high
        return ActionReplay(rng.uniform(low, high, (steps, *space.shape)))

    return collect_episodes(env_id, frames, policy_for, every=every, seed=seed)
