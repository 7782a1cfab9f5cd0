"""MediaPipe Pose's 33 landmarks and the one table that maps them to posekit's body sets.

A keypoint's pixel is a fixed weighted mean of landmark pixels (:data:`LANDMARK_TABLE`), and
its confidence the smallest visibility among the landmarks it uses (a midpoint is only as
good as its worse end). Every body of every body set (:mod:`posekit.keypoints`) has exactly
one row, and the weights of a row sum to 1 (``tests/test_detector.py`` checks both).

What a keypoint is decides the table: posekit's keypoints are MuJoCo body *frame origins*
(``data.xpos``), root-relative, in world x-z. Those origins are not where a person's joints
are in every model, so each row names the landmarks whose anatomical point is nearest the
body's origin in the model at rest:

**Humanoid-v5.** The limb bodies start at their proximal joint: an upper arm's origin is the
shoulder, a lower arm's the elbow, a thigh's the hip, a shin's the knee (2 cm below the joint
anchor) and a foot's the ankle end of the shin (0.45 m below the knee, 10 cm below the centre
of the rendered foot sphere). So shoulder -> upper arm, elbow -> lower arm, hip -> thigh,
knee -> shin, ankle -> foot, each on its own side. The body set has no hands (Humanoid-v5's
hands are spheres on the lower arms, not bodies), so the wrists are unused. The trunk bodies
lie on the segment from the shoulder midpoint S (z 1.46 at rest, with the root at 1.40) to the
hip midpoint H (z 0.935): torso at 11 % of the way from S to H, lwaist at 61 %, pelvis at
92 %, so ``torso = 0.89 S + 0.11 H``, ``lwaist = 0.39 S + 0.61 H``, ``pelvis = 0.08 S +
0.92 H`` (each of S and H the mean of its left and right landmark). With these weights the
table itself adds no offset at the rest pose: a bias measured through it is the estimator's.

**Walker2d-v5 and Hopper-v5.** The torso body's origin is the centre of the torso capsule,
halfway between the hip joint (its bottom) and its top, where a person's shoulders would be:
``torso`` = the mean of both shoulders and both hips. ``thigh`` starts at the hip joint: the
hip. ``leg``'s origin is the centre of the shin capsule, halfway between knee and ankle joint:
the mean of knee and ankle. ``foot``'s origin lies ahead of the ankle on the foot (0.2 m in
Walker2d, 0.13 m in Hopper, 0.1 m under the foot's axis): the mean of ankle and foot index
(toe), the landmark pair nearest it in both models (10-12 cm off at rest; the heel lies behind
the ankle, away from it). Walker2d's ``thigh, leg, foot`` are its right leg and the
``_left`` twins its left. Hopper's one leg is mapped to the **right** landmarks: the camera
stands on -y and the bodies move towards +x (to the image's right), which is how a person
shows their right side to the camera (Humanoid-v5's right limbs are the ones on -y, nearer
the camera), so the estimator, when it reads the figure as facing its direction of travel,
labels the visible leg right.

Left-right swaps are looked for in :data:`SWAP_PAIRS` (right body, left body).

Example:
    >>> LANDMARK_NAMES[11], LANDMARK_NAMES[24], len(LANDMARK_NAMES)
    ('left_shoulder', 'right_hip', 33)
    >>> dict(LANDMARK_TABLE["Hopper-v5"]["leg"])
    {'right_knee': 0.5, 'right_ankle': 0.5}
    >>> landmark_weights("Hopper-v5").shape
    (4, 33)
"""

from __future__ import annotations

from functools import cache

import numpy as np

from posekit.corruption.swap import PAIRS
from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec

__all__ = [
    "LANDMARK_NAMES",
    "LANDMARK_TABLE",
    "SWAP_PAIRS",
    "landmark_index",
    "landmark_weights",
    "landmark_table",
    "keypoint_pixels",
]

#: MediaPipe Pose's landmarks in its output order (``mediapipe.solutions.pose.PoseLandmark``,
#: lower-cased); left and right are the person's, not the image's
LANDMARK_NAMES: tuple[str, ...] = (
    "nose",
    "left_eye_inner",
    "left_eye",
    "left_eye_outer",
    "right_eye_inner",
    "right_eye",
    "right_eye_outer",
    "left_ear",
    "right_ear",
    "mouth_left",
    "mouth_right",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_pinky",
    "right_pinky",
    "left_index",
    "right_index",
    "left_thumb",
    "right_thumb",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
    "left_heel",
    "right_heel",
    "left_foot_index",
    "right_foot_index",
)

#: a keypoint's recipe: (landmark, weight) pairs, weights summing to 1
Recipe = tuple[tuple[str, float], ...]


def _trunk(shoulders: float) -> Recipe:
    """A point on the shoulder-midpoint-to-hip-midpoint segment, ``shoulders`` of the way
    from the hips (1 = the shoulder midpoint)."""
    s, h = shoulders / 2, (1 - shoulders) / 2
    return (("left_shoulder", s), ("right_shoulder", s), ("left_hip", h), ("right_hip", h))


def _one(name: str) -> Recipe:
    return ((name, 1.0),)


def _mean(*names: str) -> Recipe:
    return tuple((name, 1.0 / len(names)) for name in names)


def _leg(body: str, side: str) -> dict[str, Recipe]:
    """Walker2d's and Hopper's leg on ``side``: thigh, leg and foot named ``thigh{body}``..."""
    return {
        f"thigh{body}": _one(f"{side}_hip"),
        f"leg{body}": _mean(f"{side}_knee", f"{side}_ankle"),
        f"foot{body}": _mean(f"{side}_ankle", f"{side}_foot_index"),
    }


#: env id -> keypoint body -> its recipe; the module docstring says why each row is what it is
LANDMARK_TABLE: dict[str, dict[str, Recipe]] = {
    "Walker2d-v5": {
        "torso": _trunk(0.5),
        **_leg("", "right"),
        **_leg("_left", "left"),
    },
    "Hopper-v5": {
        "torso": _trunk(0.5),
        **_leg("", "right"),
    },
    "Humanoid-v5": {
        "torso": _trunk(0.89),
        "lwaist": _trunk(0.39),
        "pelvis": _trunk(0.08),
        "right_thigh": _one("right_hip"),
        "right_shin": _one("right_knee"),
        "right_foot": _one("right_ankle"),
        "left_thigh": _one("left_hip"),
        "left_shin": _one("left_knee"),
        "left_foot": _one("left_ankle"),
        "right_upper_arm": _one("right_shoulder"),
        "right_lower_arm": _one("right_elbow"),
        "left_upper_arm": _one("left_shoulder"),
        "left_lower_arm": _one("left_elbow"),
    },
}

#: env id -> (right body, left body) pairs whose labels the estimator may swap: the envs'
#: left/right pairs, one table with the ``swap`` corruption's
SWAP_PAIRS: dict[str, tuple[tuple[str, str], ...]] = PAIRS


def landmark_index(name: str) -> int:
    """The position of landmark ``name`` in MediaPipe's output."""
    try:
        return LANDMARK_NAMES.index(name)
    except ValueError:
        raise PosekitError(
            f"unknown landmark {name!r}; MediaPipe Pose's are {', '.join(LANDMARK_NAMES)}"
        ) from None


def landmark_table(env_id: str) -> dict[str, Recipe]:
    """The rows of :data:`LANDMARK_TABLE` for ``env_id``, in its body set's order."""
    spec = keypoint_spec(env_id)
    table = LANDMARK_TABLE.get(env_id)
    if table is None or set(table) != set(spec.names):
        raise PosekitError(f"no landmark table covering the body set of {env_id}")
    return {name: table[name] for name in spec.names}


@cache
def landmark_weights(env_id: str) -> np.ndarray:
    """``(K, 33)``: row ``k`` the weights of keypoint ``k``'s landmarks (body set order);
    read-only (it is computed once per env)."""
    rows = list(landmark_table(env_id).values())
    weights = np.zeros((len(rows), len(LANDMARK_NAMES)))
    for k, recipe in enumerate(rows):
        for name, weight in recipe:
            weights[k, landmark_index(name)] += weight
    weights.flags.writeable = False
    return weights


def keypoint_pixels(
    pixels: np.ndarray, visibility: np.ndarray, env_id: str
) -> tuple[np.ndarray, np.ndarray]:
    """Keypoint pixels ``(K, 2)`` and confidences ``(K,)`` from one pose's landmark pixels
    ``(33, 2)`` and visibilities ``(33,)``: the table's weighted means, and the smallest
    visibility among the landmarks each keypoint uses.

    Example:
        >>> pixels = np.zeros((33, 2)); pixels[25] = [10.0, 20.0]; pixels[27] = [20.0, 40.0]
        >>> px, conf = keypoint_pixels(pixels, np.linspace(0, 1, 33), "Walker2d-v5")
        >>> px[5].tolist(), round(float(conf[5]), 4)  # leg_left = mean of left knee, ankle
        ([15.0, 30.0], 0.7812)
    """
    pixels = np.asarray(pixels, dtype=float)
    visibility = np.asarray(visibility, dtype=float)
    n = len(LANDMARK_NAMES)
    if pixels.shape != (n, 2) or visibility.shape != (n,):
        raise PosekitError(
            f"a pose has {n} landmarks: pixels (33, 2) and visibility (33,), got "
            f"{pixels.shape} and {visibility.shape}"
        )
    weights = landmark_weights(env_id)
    used = np.where(weights > 0, visibility[None, :], np.inf)
    return weights @ pixels, used.min(axis=1)
