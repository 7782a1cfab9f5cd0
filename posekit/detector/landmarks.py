"""MediaPipe Pose's 33 landmarks, and how posekit's keypoints are made of them.

A keypoint's pixel is a fixed weighted mean of landmark pixels (its env's recipes,
:attr:`posekit.envs.EnvProfile.landmarks`; :func:`landmark_table`), and
its confidence the smallest visibility among the landmarks it uses (a midpoint is only as
good as its worse end). Every body of every body set (:mod:`posekit.keypoints`) has exactly
one row, and the weights of a row sum to 1 (``tests/test_detector.py`` checks both).

What a keypoint is decides the recipes: posekit's keypoints are MuJoCo body *frame origins*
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

Left-right swaps are looked for in the env's pairs (right body, left body;
:attr:`posekit.envs.EnvProfile.pairs`, the ``swap`` corruption's too).

Example:
    >>> LANDMARK_NAMES[11], LANDMARK_NAMES[24], len(LANDMARK_NAMES)
    ('left_shoulder', 'right_hip', 33)
    >>> dict(landmark_table("Hopper-v5")["leg"])
    {'right_knee': 0.5, 'right_ankle': 0.5}
    >>> landmark_weights("Hopper-v5").shape
    (4, 33)
"""

from __future__ import annotations

from functools import cache

import numpy as np

from posekit.envs import Recipe, env_profile
from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec

__all__ = [
    "LANDMARK_NAMES",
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


def landmark_index(name: str) -> int:
    """The position of landmark ``name`` in MediaPipe's output."""
    try:
        return LANDMARK_NAMES.index(name)
    except ValueError:
        raise PosekitError(
            f"unknown landmark {name!r}; MediaPipe Pose's are {', '.join(LANDMARK_NAMES)}"
        ) from None


def landmark_table(env_id: str) -> dict[str, Recipe]:
    """``env_id``'s landmark recipe of each keypoint body, in its body set's order."""
    spec = keypoint_spec(env_id)
    table = env_profile(env_id).landmarks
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
