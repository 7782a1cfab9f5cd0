"""Reference trajectories: an expert rolled out once, deterministically (docs/method.md).

Frame ``t`` is the state after the expert's ``t``-th action (0-based), the same state the
pose reward scores at step ``t``. Replaying the stored actions from ``reset(seed=seed)``
reproduces the frames exactly.

Example:
    >>> import gymnasium as gym
    >>> from posekit.policy import ActionReplay
    >>> import numpy as np
    >>> env = gym.make("Hopper-v5")
    >>> ref = collect_reference(env, ActionReplay(np.zeros((5, 3))), seed=0, length=5)
    >>> ref.length, ref.keypoints.shape
    (5, (5, 4, 2))
    >>> again = Reference.from_tables(ref.env_id, ref.seed, ref.keypoint_table(), ref.frame_table())
    >>> bool(np.array_equal(again.keypoints, ref.keypoints))
    True
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pandas as pd

from posekit.errors import PosekitError
from posekit.keypoints import KeypointExtractor, keypoint_spec, mujoco_env
from posekit.policy import Policy

__all__ = ["Reference", "collect_reference"]


@dataclass(frozen=True, eq=False)
class Reference:
    """A recorded reference trajectory of ``T`` frames.

    :param keypoints: ``(T, K, 2)`` root-relative x-z keypoints
    :param actions: ``(T, A)`` the expert's actions
    :param qpos: ``(T, nq)`` and ``qvel`` ``(T, nv)``: the MuJoCo state of each frame
    :param env_reward: ``(T,)`` the env's own reward at each step
    :param terminated: whether the expert's episode terminated (fell) before ``length``
    """

    env_id: str
    seed: int
    keypoints: np.ndarray
    actions: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    env_reward: np.ndarray
    terminated: bool = False

    def __post_init__(self) -> None:
        if len(self.keypoints) == 0:
            raise PosekitError(f"reference for {self.env_id} has no frames")

    @property
    def length(self) -> int:
        return len(self.keypoints)

    @property
    def env_return(self) -> float:
        return float(np.sum(self.env_reward))

    def keypoint_table(self) -> pd.DataFrame:
        """Long table: one row per (frame, keypoint) with columns frame, keypoint, x, z."""
        names = keypoint_spec(self.env_id).names
        t, k = self.keypoints.shape[:2]
        return pd.DataFrame(
            {
                "frame": np.repeat(np.arange(t), k),
                "keypoint": np.tile(np.array(names, dtype=object), t),
                "x": self.keypoints[:, :, 0].ravel(),
                "z": self.keypoints[:, :, 1].ravel(),
            }
        )

    def frame_table(self) -> pd.DataFrame:
        """One row per frame: env_reward, terminated, action_i, qpos_i, qvel_i."""
        columns: dict[str, np.ndarray] = {
            "frame": np.arange(self.length),
            "env_reward": self.env_reward,
            "terminated": np.arange(self.length) == self.length - 1
            if self.terminated
            else np.zeros(self.length, dtype=bool),
        }
        for prefix, array in (("action", self.actions), ("qpos", self.qpos), ("qvel", self.qvel)):
            for i in range(array.shape[1]):
                columns[f"{prefix}_{i}"] = array[:, i]
        return pd.DataFrame(columns)

    @classmethod
    def from_tables(
        cls, env_id: str, seed: int, keypoints: pd.DataFrame, frames: pd.DataFrame
    ) -> Reference:
        """Rebuild a reference from :meth:`keypoint_table` and :meth:`frame_table` output."""
        names = keypoint_spec(env_id).names
        kp = keypoints.sort_values(["frame"], kind="stable")
        order = {name: i for i, name in enumerate(names)}
        kp = kp.assign(_k=kp["keypoint"].map(order)).sort_values(["frame", "_k"], kind="stable")
        t = int(frames["frame"].max()) + 1
        arr = kp[["x", "z"]].to_numpy(dtype=float).reshape(t, len(names), 2)

        def block(prefix: str) -> np.ndarray:
            cols = sorted(
                (c for c in frames.columns if c.startswith(prefix + "_")),
                key=lambda c: int(c.rsplit("_", 1)[1]),
            )
            return frames[cols].to_numpy(dtype=float)

        return cls(
            env_id=env_id,
            seed=seed,
            keypoints=arr,
            actions=block("action"),
            qpos=block("qpos"),
            qvel=block("qvel"),
            env_reward=frames["env_reward"].to_numpy(dtype=float),
            terminated=bool(frames["terminated"].any()),
        )


def collect_reference(env: gym.Env, policy: Policy, seed: int, length: int = 1000) -> Reference:
    """Roll ``policy`` out deterministically from ``env.reset(seed=seed)``.

    Stops after ``length`` steps or when the env terminates or truncates, whichever is first.
    """
    if length < 1:
        raise PosekitError(f"reference length must be >= 1, got {length}")
    extract = KeypointExtractor(env)
    base = mujoco_env(env)
    obs, _ = env.reset(seed=seed)
    frames: dict[str, list[np.ndarray | np.float64]] = {
        k: [] for k in ("kp", "a", "qpos", "qvel", "r")
    }
    terminated = False
    for _ in range(length):
        action, _ = policy.predict(obs, deterministic=True)
        action = np.asarray(action, dtype=float)
        obs, reward, terminated, truncated, _ = env.step(action)
        frames["kp"].append(extract(env))
        frames["a"].append(action)
        frames["qpos"].append(base.data.qpos.copy())
        frames["qvel"].append(base.data.qvel.copy())
        frames["r"].append(np.float64(reward))
        if terminated or truncated:
            break
    return Reference(
        env_id=extract.spec.env_id,
        seed=seed,
        keypoints=np.array(frames["kp"]),
        actions=np.array(frames["a"]),
        qpos=np.array(frames["qpos"]),
        qvel=np.array(frames["qvel"]),
        env_reward=np.array(frames["r"]),
        terminated=bool(terminated),
    )
