"""What posekit calls a policy: anything with SB3's ``predict(obs, deterministic=True)``."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

__all__ = ["Policy", "NormalizedPolicy", "ActionReplay"]


class Policy(Protocol):
    # deterministic is keyword-only: SB3's own predict has ``state`` second
    def predict(self, observation: np.ndarray, *, deterministic: bool = ...) -> tuple[Any, Any]: ...


class NormalizedPolicy:
    """A policy trained under ``VecNormalize``, acting on raw observations with frozen statistics.

    :param policy: the SB3 model
    :param obs_rms: the saved observation ``RunningMeanStd`` (``VecNormalize.obs_rms``)
    :param clip_obs: the clip the statistics were trained with
    :param epsilon: VecNormalize's epsilon
    """

    def __init__(self, policy: Policy, obs_rms: Any, clip_obs: float = 10.0, epsilon: float = 1e-8):
        self.policy, self.obs_rms, self.clip_obs, self.epsilon = policy, obs_rms, clip_obs, epsilon

    @classmethod
    def from_vecnormalize(cls, policy: Policy, vecnormalize: Any) -> NormalizedPolicy:
        return cls(policy, vecnormalize.obs_rms, vecnormalize.clip_obs, vecnormalize.epsilon)

    def predict(self, observation: np.ndarray, deterministic: bool = True) -> tuple[Any, Any]:
        obs = (observation - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon)
        obs = np.clip(obs, -self.clip_obs, self.clip_obs).astype(np.float32)
        return self.policy.predict(obs, deterministic=deterministic)


class ActionReplay:
    """Plays back a fixed action sequence, one action per call (a test double and a replay tool).

    After the sequence ends it repeats the last action.
    """

    def __init__(self, actions: np.ndarray) -> None:
        self.actions, self.t = np.asarray(actions), 0

    def predict(self, observation: np.ndarray, deterministic: bool = True) -> tuple[Any, None]:
        action = self.actions[min(self.t, len(self.actions) - 1)]
        self.t += 1
        return action, None
