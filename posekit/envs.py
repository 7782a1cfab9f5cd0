"""The envs posekit knows, one :class:`EnvProfile` each, registered in one place.

A profile holds everything posekit needs per env: the keypoint bodies (the root first) and
their named groups, the left/right pairs the ``swap`` corruption and the pose estimator's
swap detection use, the side camera renders are made with, and the pose estimator's landmark
recipe for each body. :mod:`posekit.keypoints`, :mod:`posekit.render`,
:mod:`posekit.corruption.swap` and :mod:`posekit.detector.landmarks` read their tables from
here, so adding an env is one :func:`register_env` call, assigned to a module-level name of
this module (``SWIMMER = register_env(EnvProfile(...))``): a node's code version covers the
entries of the envs it runs and no other, so a new or edited env re-keys only its own nodes
and the reports (docs/architecture.md).

Example:
    >>> env_profile("Hopper-v5").bodies
    ('torso', 'thigh', 'leg', 'foot')
    >>> env_profile("Walker2d-v5").pairs[0]
    ('thigh', 'thigh_left')
    >>> entry_name("Hopper-v5")
    'HOPPER'
    >>> env_profile("Ant-v5")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    posekit.errors.PosekitError: no profile for env 'Ant-v5'; known envs are Walker2d-v5, ...
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from posekit.errors import PosekitError

__all__ = [
    "ENVS",
    "CameraSpec",
    "EnvProfile",
    "Recipe",
    "entry_name",
    "env_profile",
    "register_env",
]


@dataclass(frozen=True)
class CameraSpec:
    """A side camera that tracks a body.

    :param distance: metres from the lookat point to the camera
    :param elevation: degrees; negative looks down on the lookat point from above
    :param azimuth: degrees about the vertical axis; 90 puts the camera on -y looking along +y
        (world x to the right, z up: the keypoints' x-z plane)
    :param height: the lookat point's fixed height (world z) in metres; ``None`` follows the
        tracked point's height too
    :param lookat_offset: added to the lookat point (world frame, metres), after ``height``
    :param body: the tracked body (its ``subtree_com``, as ``mjCAMERA_TRACKING``); ``None``
        is the env's root keypoint body (``torso`` in all three envs)
    """

    distance: float
    elevation: float = -10.0
    azimuth: float = 90.0
    height: float | None = None
    lookat_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    body: str | None = None

    def __post_init__(self) -> None:
        if not self.distance > 0:
            raise PosekitError(f"camera distance must be > 0, got {self.distance}")
        if not -90 < self.elevation < 90:
            raise PosekitError(f"camera elevation must be in (-90, 90), got {self.elevation}")
        if len(self.lookat_offset) != 3:
            raise PosekitError(f"lookat_offset must be 3 numbers, got {self.lookat_offset!r}")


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


@dataclass(frozen=True)
class EnvProfile:
    """What posekit knows of one env.

    :param env_id: gymnasium id, e.g. ``"Walker2d-v5"``
    :param bodies: keypoint bodies; the first is the root every keypoint is relative to
    :param groups: named subsets of ``bodies`` (``feet``, ``arms``) the bias corruptions use
    :param pairs: (right, left) body pairs an estimator may swap (empty: none)
    :param camera: the side camera renders are made with
    :param landmarks: each body's pose-estimator recipe (MediaPipe landmark names and
        weights summing to 1)

    :raise PosekitError: a group, pair or recipe names a body the env does not have, a body
        has no recipe, or a recipe's weights do not sum to 1
    """

    env_id: str
    bodies: tuple[str, ...]
    groups: dict[str, tuple[str, ...]]
    pairs: tuple[tuple[str, str], ...]
    camera: CameraSpec
    landmarks: dict[str, Recipe] = field(default_factory=dict)

    def __post_init__(self) -> None:
        named = [b for group in self.groups.values() for b in group]
        named += [b for pair in self.pairs for b in pair]
        unknown = sorted(set(named) - set(self.bodies))
        if unknown:
            raise PosekitError(f"{self.env_id}: groups or pairs name bodies it lacks: {unknown}")
        if set(self.landmarks) != set(self.bodies):
            raise PosekitError(
                f"{self.env_id}: landmark recipes for {sorted(self.landmarks)}, but its bodies "
                f"are {sorted(self.bodies)}"
            )
        for body, recipe in self.landmarks.items():
            if not math.isclose(sum(w for _, w in recipe), 1.0):
                raise PosekitError(f"{self.env_id}: the weights of {body}'s recipe do not sum to 1")


#: every env posekit knows, by id, in registration order
ENVS: dict[str, EnvProfile] = {}


def register_env(profile: EnvProfile) -> EnvProfile:
    """Add ``profile`` to :data:`ENVS`; an env is registered once."""
    if profile.env_id in ENVS:
        raise PosekitError(f"env {profile.env_id!r} is registered twice")
    ENVS[profile.env_id] = profile
    return profile


def entry_name(env_id: str) -> str:
    """The module-level name of this module that holds ``env_id``'s registered profile.

    :raise PosekitError: ``env_id`` is not registered, or not as a name of this module
    """
    profile = env_profile(env_id)
    for name, value in globals().items():
        if value is profile:
            return name
    raise PosekitError(
        f"env {env_id!r} is registered, but not as a module-level name of posekit.envs "
        "(NAME = register_env(EnvProfile(...))), so no code version could cover it"
    )


def env_profile(env_id: str) -> EnvProfile:
    """The registered profile of ``env_id``."""
    try:
        return ENVS[env_id]
    except KeyError:
        raise PosekitError(
            f"no profile for env {env_id!r}; known envs are {', '.join(ENVS)}"
        ) from None


#: the side camera of all three envs: the whole body, standing or fallen, in a square frame
#: at fovy 45
_SIDE = CameraSpec(distance=3.0, elevation=-10.0, height=0.85)
_HUMANOID_ARMS = ("right_upper_arm", "right_lower_arm", "left_upper_arm", "left_lower_arm")

WALKER2D = register_env(
    EnvProfile(
        "Walker2d-v5",
        bodies=("torso", "thigh", "leg", "foot", "thigh_left", "leg_left", "foot_left"),
        groups={"feet": ("foot", "foot_left")},
        pairs=(("thigh", "thigh_left"), ("leg", "leg_left"), ("foot", "foot_left")),
        camera=_SIDE,
        landmarks={"torso": _trunk(0.5), **_leg("", "right"), **_leg("_left", "left")},
    )
)
HOPPER = register_env(
    EnvProfile(
        "Hopper-v5",
        bodies=("torso", "thigh", "leg", "foot"),
        groups={"feet": ("foot",)},
        pairs=(),
        camera=_SIDE,
        landmarks={"torso": _trunk(0.5), **_leg("", "right")},
    )
)
HUMANOID = register_env(
    EnvProfile(
        "Humanoid-v5",
        bodies=(
            "torso",
            "lwaist",
            "pelvis",
            "right_thigh",
            "right_shin",
            "right_foot",
            "left_thigh",
            "left_shin",
            "left_foot",
            *_HUMANOID_ARMS,
        ),
        groups={"feet": ("right_foot", "left_foot"), "arms": _HUMANOID_ARMS},
        pairs=(
            ("right_thigh", "left_thigh"),
            ("right_shin", "left_shin"),
            ("right_foot", "left_foot"),
            ("right_upper_arm", "left_upper_arm"),
            ("right_lower_arm", "left_lower_arm"),
        ),
        camera=_SIDE,
        landmarks={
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
    )
)
