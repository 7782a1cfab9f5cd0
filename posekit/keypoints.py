"""Root-relative x-z keypoints from MuJoCo body centres (docs/method.md).

For each step the keypoints are the centres of a named body set, taken from ``data.xpos``,
minus the root body (the first in the set), keeping the x (horizontal) and z (height)
columns: ``p[t, k] = (x[t, k] - x[t, root])[[0, 2]]``, an array of shape ``(K, 2)``.

Example:
    >>> import gymnasium as gym
    >>> env = gym.make("Hopper-v5")
    >>> _ = env.reset(seed=0)
    >>> extractor = KeypointExtractor(env)
    >>> extractor.spec.names
    ('torso', 'thigh', 'leg', 'foot')
    >>> extractor(env).shape
    (4, 2)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from typing import TYPE_CHECKING, cast

import gymnasium as gym
import numpy as np

from posekit.envs import ENVS, env_profile
from posekit.errors import PosekitError

if TYPE_CHECKING:
    from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
    from mujoco import MjData

__all__ = ["KeypointSpec", "KeypointExtractor", "keypoint_spec", "known_envs", "mujoco_env", "XZ"]

#: Columns of ``data.xpos`` kept as keypoint coordinates: x (horizontal) and z (height).
XZ = (0, 2)


@dataclass(frozen=True)
class KeypointSpec:
    """The body set of one environment: names in order (root first) and named groups.

    :param env_id: gymnasium id, e.g. ``"Walker2d-v5"``
    :param names: body names; the first is the root that every keypoint is relative to
    :param groups: named subsets of ``names`` (``feet``, ``arms``) used by bias corruptions
    """

    env_id: str
    names: tuple[str, ...]
    groups: dict[str, tuple[str, ...]] = field(default_factory=dict)

    @property
    def num_keypoints(self) -> int:
        return len(self.names)

    @property
    def root(self) -> str:
        return self.names[0]

    def index(self, name: str) -> int:
        """Position of body ``name`` in the keypoint array."""
        if name not in self.names:
            raise PosekitError(
                f"unknown body {name!r} for {self.env_id}; its keypoint bodies are "
                f"{', '.join(self.names)}"
            )
        return self.names.index(name)

    def group_indices(self, group: str) -> tuple[int, ...]:
        """Keypoint indices of a named group such as ``feet`` or ``arms``."""
        if group not in self.groups:
            raise PosekitError(
                f"unknown keypoint group {group!r} for {self.env_id}; it has "
                f"{', '.join(sorted(self.groups)) or 'no groups'}"
            )
        return tuple(self.index(name) for name in self.groups[group])


def known_envs() -> tuple[str, ...]:
    """The ids of the registered envs (:mod:`posekit.envs`)."""
    return tuple(ENVS)


@cache
def keypoint_spec(env_id: str) -> KeypointSpec:
    """The keypoint body set of ``env_id``, from its profile (:mod:`posekit.envs`)."""
    profile = env_profile(env_id)
    return KeypointSpec(profile.env_id, profile.bodies, dict(profile.groups))


def mujoco_env(env: gym.Env) -> MujocoEnv:
    """``env.unwrapped``, typed as the gymnasium MuJoCo env it is (``model``, ``data``, ``dt``).

    Only a cast: nothing is checked at run time (gymnasium types ``unwrapped`` as a plain
    ``Env``, whose attributes do not include the simulation's).
    """
    return cast("MujocoEnv", env.unwrapped)


class KeypointExtractor:
    """Reads the keypoints of a live MuJoCo env, with body names resolved once.

    :param env: a gymnasium MuJoCo env (wrapped or not); its state is reached through
        ``env.unwrapped`` because gymnasium 1.x wrappers no longer forward ``data``
    :param spec: the body set; by default the one registered for the env's id
    """

    def __init__(self, env: gym.Env, spec: KeypointSpec | None = None) -> None:
        base = mujoco_env(env)
        if spec is None:
            env_id = base.spec.id if base.spec is not None else type(base).__name__
            spec = keypoint_spec(env_id)
        self.spec = spec
        model = base.model
        available = [model.body(i).name for i in range(model.nbody)]
        missing = [name for name in spec.names if name not in available]
        if missing:
            raise PosekitError(
                f"bodies {', '.join(missing)} are not in the model of {spec.env_id}; "
                f"it has bodies {', '.join(available)}"
            )
        self._ids = np.array([model.body(name).id for name in spec.names])
        # flat positions in the (nbody, 3) ``xpos`` array of each keypoint's x and z, and of
        # the root's x and z repeated for every keypoint (a same-shape subtraction is much
        # cheaper than a broadcast one for arrays this small)
        self._flat = self._ids[:, None] * 3 + np.array(XZ)
        self._root_flat = np.broadcast_to(self._flat[0], self._flat.shape).copy()

    def __call__(self, env: gym.Env) -> np.ndarray:
        """Root-relative x-z keypoints of the env's current state, shape ``(K, 2)``."""
        return self.read(mujoco_env(env).data)

    def read(self, data: MjData) -> np.ndarray:
        """Keypoints from a MuJoCo ``MjData`` directly."""
        return self.from_xpos(data.xpos)

    def from_xpos(self, xpos: np.ndarray) -> np.ndarray:
        """Keypoints from a model's body centres ``xpos`` ``(nbody, 3)``.

        The wrapper's per-step hot path: it keeps ``data.xpos``, a view of the MuJoCo buffer
        that every step updates in place, and reads it here.
        """
        return xpos.take(self._flat) - xpos.take(self._root_flat)
