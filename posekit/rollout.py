"""Deterministic clean rollouts of a policy, kept per step for evaluation and alignment.

A rollout plays ``policy`` with ``deterministic=True`` from each evaluation seed in the clean
pose-reward env (so episodes end where the reference ends) and records, for every visited
step, the clean keypoints of the scored state. Evaluation and alignment
(docs/method.md) both read the same recorded states.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Literal

import gymnasium as gym
import numpy as np
import pandas as pd

from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec, mujoco_env
from posekit.policy import Policy
from posekit.reference import Reference
from posekit.wrappers import PoseRewardWrapper

__all__ = ["Rollout", "rollout"]


@dataclass(frozen=True, eq=False)
class Rollout:
    """Per-step states of several episodes, concatenated.

    :param keypoints: ``(N, K, 2)`` clean keypoints of each scored state
    :param initial: ``(E, K, 2)`` keypoints of each episode's reset state
    :param episode: ``(N,)`` episode index (0-based, in seed order)
    :param step: ``(N,)`` step index within its episode
    :param env_reward: ``(N,)`` the env's own reward
    :param seeds: the reset seed of each episode
    :param qpos: ``(N, nq)`` MuJoCo positions of each scored state (for rendering), if kept
    :param qvel: ``(N, nv)`` velocities, likewise
    :param terminated: ``(E,)`` whether the env ended each episode (the body fell), if kept
    """

    env_id: str
    keypoints: np.ndarray
    initial: np.ndarray
    episode: np.ndarray
    step: np.ndarray
    env_reward: np.ndarray
    seeds: tuple[int, ...]
    qpos: np.ndarray | None = None
    qvel: np.ndarray | None = None
    terminated: np.ndarray | None = None

    @property
    def num_episodes(self) -> int:
        return len(self.seeds)

    def episodes(self) -> Iterator[slice]:
        """Slices of each episode's steps, in episode order."""
        bounds = np.searchsorted(self.episode, np.arange(self.num_episodes + 1))
        for start, stop in zip(bounds[:-1], bounds[1:]):
            yield slice(int(start), int(stop))

    def targets(self, reference: Reference) -> np.ndarray:
        """Reference keypoints each step is scored against, ``(N, K, 2)``."""
        return reference.keypoints[np.minimum(self.step, reference.length - 1)]

    def to_table(self) -> pd.DataFrame:
        """Long table: episode, step, keypoint, x, z (one row per step and keypoint)."""
        names = keypoint_spec(self.env_id).names
        n, k = self.keypoints.shape[:2]
        return pd.DataFrame(
            {
                "episode": np.repeat(self.episode, k),
                "step": np.repeat(self.step, k),
                "keypoint": np.tile(np.array(names, dtype=object), n),
                "x": self.keypoints[:, :, 0].ravel(),
                "z": self.keypoints[:, :, 1].ravel(),
            }
        )

    def step_table(self) -> pd.DataFrame:
        """One row per step: episode, step, env_reward."""
        return pd.DataFrame(
            {"episode": self.episode, "step": self.step, "env_reward": self.env_reward}
        )

    def state_table(self) -> pd.DataFrame:
        """One row per step: episode, step, ``qpos_0..``, ``qvel_0..`` (as the reference's
        frames store them), and whether the step ended its episode by termination."""
        if self.qpos is None or self.qvel is None or self.terminated is None:
            raise PosekitError("this rollout kept no MuJoCo states")
        table = {"episode": self.episode, "step": self.step}
        table |= {f"qpos_{i}": self.qpos[:, i] for i in range(self.qpos.shape[1])}
        table |= {f"qvel_{i}": self.qvel[:, i] for i in range(self.qvel.shape[1])}
        last = np.r_[self.episode[1:] != self.episode[:-1], True]
        table["terminated"] = last & self.terminated[self.episode]
        return pd.DataFrame(table)

    @classmethod
    def from_tables(
        cls,
        env_id: str,
        seeds: Sequence[int],
        keypoints: pd.DataFrame,
        steps: pd.DataFrame,
        initial: np.ndarray,
    ) -> Rollout:
        k = keypoint_spec(env_id).num_keypoints
        return cls(
            env_id=env_id,
            keypoints=keypoints[["x", "z"]].to_numpy(dtype=float).reshape(-1, k, 2),
            initial=np.asarray(initial, dtype=float).reshape(-1, k, 2),
            episode=steps["episode"].to_numpy(dtype=np.int64),
            step=steps["step"].to_numpy(dtype=np.int64),
            env_reward=steps["env_reward"].to_numpy(dtype=float),
            seeds=tuple(int(s) for s in seeds),
        )


def rollout(
    make_env: Callable[[], gym.Env],
    policy: Policy,
    reference: Reference,
    seeds: Sequence[int],
    terminate_on_reference_end: bool = True,
    observe: Literal["plain", "keypoints"] = "plain",
) -> Rollout:
    """Play one deterministic episode per seed and record every scored state.

    :param observe: what the policy was trained to observe (``keypoints``: with the clean
        keypoints appended, see :class:`posekit.wrappers.PoseRewardWrapper`)
    """
    if not seeds:
        raise PosekitError("a rollout needs at least one evaluation seed")
    env = PoseRewardWrapper(
        make_env(),
        reference,
        terminate_on_reference_end=terminate_on_reference_end,
        observe=observe,
    )
    data = mujoco_env(env).data
    kp, init, ep, st, rew, qpos, qvel, ended = [], [], [], [], [], [], [], []
    for i, seed in enumerate(seeds):
        obs, _ = env.reset(seed=int(seed))
        init.append(env.keypoints)
        done, t, terminated = False, 0, False
        while not done:
            action, _ = policy.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            kp.append(env.keypoints)
            qpos.append(data.qpos.copy())
            qvel.append(data.qvel.copy())
            ep.append(i)
            st.append(t)
            rew.append(info["env_reward"])
            t += 1
            done = terminated or truncated
        ended.append(bool(terminated))
    env.close()
    return Rollout(
        env_id=reference.env_id,
        keypoints=np.array(kp),
        initial=np.array(init),
        episode=np.array(ep, dtype=np.int64),
        step=np.array(st, dtype=np.int64),
        env_reward=np.array(rew, dtype=float),
        seeds=tuple(int(s) for s in seeds),
        qpos=np.array(qpos),
        qvel=np.array(qvel),
        terminated=np.array(ended, dtype=bool),
    )
