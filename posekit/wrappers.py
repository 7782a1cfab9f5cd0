"""The pose-reward wrapper: the env's reward becomes ``exp(-alpha E_t)``.

In the reference setting the policy's observation is never touched: only the keypoints that
feed the reward pass through the corruption. Beyond it (each option off by default):

- ``phase``: the reference index follows the policy within a window (:mod:`posekit.phase`);
- ``camera_hz``: the keypoints are captured at a camera rate and held in between, and the
  corruption applies once per camera frame (:mod:`posekit.framerate`);
- ``hybrid``: ``w_pose * pose_reward + w_task * env_reward / scale``;
- ``observe="keypoints"``: the observation gets the root-relative keypoints ``(K * 2)`` and
  their visibility ``(K)`` appended; ``channel`` says whether the corruption reaches the
  reward, the observation or both (one stream of corrupted keypoints for both). A keypoint
  the corruption masked out is observed as (0, 0) with visibility 0; the reset observation
  carries the reset state's clean keypoints.
 ``info`` carries the env's own reward, the clean and the corrupted
pose reward (so training logs all three); keypoint arrays stay out of ``info`` (SB3 copies it
at every step) and are read from the wrapper instead (:attr:`PoseRewardWrapper.keypoints`).

Example:
    >>> import gymnasium as gym
    >>> from posekit.policy import ActionReplay
    >>> from posekit.reference import collect_reference
    >>> import numpy as np
    >>> ref = collect_reference(gym.make("Hopper-v5"), ActionReplay(np.zeros((4, 3))), 0, 4)
    >>> env = PoseRewardWrapper(gym.make("Hopper-v5"), ref)
    >>> _ = env.reset(seed=0)
    >>> _, reward, _, truncated, info = env.step(np.zeros(3))
    >>> float(reward), sorted(info)[:3]
    (1.0, ['env_reward', 'pose_error', 'pose_error_clean'])
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple, SupportsFloat

import gymnasium as gym
import numpy as np

from posekit.corruption import Clean, Corruption, Observed
from posekit.corruption.base import error_scale
from posekit.errors import PosekitError
from posekit.framerate import camera_frame
from posekit.keypoints import KeypointExtractor, mujoco_env
from posekit.phase import PhaseTracker, PhaseWindow
from posekit.reference import Reference
from posekit.reward import DEFAULT_ALPHA, squared_distances, step_error

__all__ = ["PoseRewardWrapper", "Hybrid", "episode_rng", "observed_features", "observed_space"]


class Hybrid(NamedTuple):
    """``reward = w_pose * pose_reward + w_task * env_reward / scale``."""

    w_pose: float
    w_task: float
    scale: float

    def __call__(self, pose: float, env_reward: float) -> float:
        return self.w_pose * pose + self.w_task * env_reward / self.scale


def observed_space(space: gym.spaces.Box, num_keypoints: int) -> gym.spaces.Box:
    """The observation space of ``observe="keypoints"``: ``space``'s features, then each
    keypoint's coordinates and visibility (:func:`observed_features`)."""
    return gym.spaces.Box(-np.inf, np.inf, (space.shape[0] + 3 * num_keypoints,), np.float64)


def observed_features(observed: Observed) -> np.ndarray:
    """The keypoints a policy observes, ``(K * 2 + K,)``: coordinates (zero where the
    visibility is zero) and the visibility (ones when the corruption gives none)."""
    keypoints, confidence = observed.keypoints[0], observed.confidence
    if confidence is None:
        return np.concatenate([keypoints.ravel(), np.ones(keypoints.shape[0])])
    c = confidence[0]
    return np.concatenate([np.where(c[:, None] > 0, keypoints, 0.0).ravel(), c])


def episode_rng(seed: int, episode: int) -> np.random.Generator:
    """The corruption generator of one episode: seeded by (cell seed, episode index).

    It is ``np.random.default_rng([seed, episode])``. For the usual values (both in
    ``[0, 2**32)``) it is built from the uint32 words that ``SeedSequence`` makes of that list
    anyway, which skips the list coercion (this runs at every reset).
    """
    if 0 <= seed < 2**32 and 0 <= episode < 2**32:
        words = np.array([seed, episode], dtype=np.uint32)
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence(words)))
    return np.random.default_rng([seed, episode])


def check_weights(weights: Any, num_keypoints: int) -> np.ndarray:
    w = np.ones(num_keypoints) if weights is None else np.asarray(weights, dtype=float)
    if w.shape != (num_keypoints,) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise PosekitError(
            f"weights must be {num_keypoints} finite non-negative numbers, got {weights!r}"
        )
    return w


class PoseRewardWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replace the env reward with the (optionally corrupted) pose reward against a reference.

    :param env: a MuJoCo env whose id has a keypoint body set
    :param reference: the reference trajectory; step ``t`` is scored against frame
        ``min(t, T - 1)``
    :param corruption: what the reward's keypoints go through (clean by default)
    :param alpha: reward sharpness in ``exp(-alpha * E)``
    :param weights: per-keypoint weights ``w_k`` (ones by default)
    :param seed: the cell seed; episode ``i``'s corruption draws come from ``(seed, i)``
    :param terminate_on_reference_end: truncate the episode once ``T`` steps have been taken
    :param phase: a phase window for the reference index (``None``: fixed index)
    :param camera_hz: the camera rate the keypoints are captured at (``None``: every step)
    :param hybrid: add the env's reward (``None``: the pose reward alone)
    :param observe: ``plain``, or ``keypoints`` appended to the observation
    :param channel: what ``corruption`` reaches: ``reward``, ``observation`` or ``both``
    """

    def __init__(
        self,
        env: gym.Env,
        reference: Reference,
        corruption: Corruption | None = None,
        alpha: float = DEFAULT_ALPHA,
        weights: Any = None,
        seed: int = 0,
        terminate_on_reference_end: bool = True,
        phase: PhaseWindow | None = None,
        camera_hz: float | None = None,
        hybrid: Hybrid | None = None,
        observe: Literal["plain", "keypoints"] = "plain",
        channel: Literal["reward", "observation", "both"] = "reward",
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            corruption=corruption,
            alpha=alpha,
            weights=weights,
            seed=seed,
            terminate_on_reference_end=terminate_on_reference_end,
            phase=phase,
            camera_hz=camera_hz,
            hybrid=hybrid,
            observe=observe,
            channel=channel,
        )
        gym.Wrapper.__init__(self, env)
        self.extract = KeypointExtractor(env)
        if reference.env_id != self.extract.spec.env_id:
            raise PosekitError(
                f"reference is for {reference.env_id} but the env is {self.extract.spec.env_id}"
            )
        self.reference = reference
        self.corruption = corruption if corruption is not None else Clean()
        self.corruption.check(self.extract.spec)
        self.alpha = float(alpha)
        self.weights = check_weights(weights, self.extract.spec.num_keypoints)
        self.seed = int(seed)
        self.terminate_on_reference_end = terminate_on_reference_end
        self.episode = -1
        self.t = 0
        #: clean keypoints of the last scored state, ``(K, 2)``
        self.keypoints: np.ndarray | None = None
        #: what the reward saw for it
        self.observed: Observed | None = None
        # per-step hot path: resolved once (``xpos`` again at every reset)
        self._base = mujoco_env(env)
        self._xpos = self._base.data.xpos
        self._targets = reference.keypoints
        self._last = reference.length - 1
        self._w = None if np.all(self.weights == 1.0) else self.weights
        self._scale = error_scale(self.corruption, self.weights, self.extract.spec.num_keypoints)
        if channel != "reward" and observe != "keypoints":
            raise PosekitError(f"channel {channel!r} needs observe='keypoints'")
        if camera_hz is not None and not camera_hz > 0:
            raise PosekitError(f"camera_hz must be > 0, got {camera_hz}")
        self.phase, self.camera_hz, self.hybrid = phase, camera_hz, hybrid
        self.observe, self.channel = observe, channel
        #: the reference setting takes the fast path of :meth:`step`
        self._plain = (phase, camera_hz, hybrid, observe, channel) == (
            None,
            None,
            None,
            "plain",
            "reward",
        )
        self._dt = float(self._base.dt)
        self._trackers = (
            None
            if phase is None
            else (
                PhaseTracker(self._targets, phase, self._w),
                PhaseTracker(self._targets, phase, self._w),
            )
        )
        self._frame = -1
        #: the keypoints the camera captured last (held between camera frames)
        self._captured: np.ndarray | None = None
        if observe == "keypoints":
            space = env.observation_space
            if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
                raise PosekitError("observe='keypoints' needs a flat Box observation")
            self.observation_space = observed_space(space, self.extract.spec.num_keypoints)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.episode += 1
        self.t = 0
        self._xpos = self._base.data.xpos
        self.keypoints = self.extract.from_xpos(self._xpos)
        self._corrupt = self.corruption.start(
            self.extract.spec, episode_rng(self.seed, self.episode), self.keypoints
        )
        self._frame, self._captured, self.observed = -1, None, None
        if self._trackers is not None:
            for tracker in self._trackers:
                tracker.reset()
        if self.observe == "keypoints":
            obs = self._observation(obs, Observed(self.keypoints[None], None))
        return obs, info

    def _observation(self, obs: Any, observed: Observed) -> np.ndarray:
        return np.concatenate([np.asarray(obs, dtype=np.float64), observed_features(observed)])

    def get_state(self) -> dict[str, Any]:
        """The wrapper's own state, copied: episode index, step index, the last keypoints and
        what the reward saw of them, and the corruption episode's generators and memory.

        Not the env's (that is :func:`posekit.checkpoint.env_state`'s). :meth:`set_state` on a
        wrapper built the same way continues exactly as this one would.
        """
        observed = self.observed
        return {
            "episode": self.episode,
            "t": self.t,
            "keypoints": None if self.keypoints is None else self.keypoints.copy(),
            "observed": None
            if observed is None
            else (
                np.array(observed.keypoints),
                None if observed.confidence is None else np.array(observed.confidence),
            ),
            "corruption": self._corrupt.get_state() if self.episode >= 0 else None,
            "frame": self._frame,
            "captured": None if self._captured is None else self._captured.copy(),
            "phase": None if self._trackers is None else [(k.j, k.t) for k in self._trackers],
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Continue from a state :meth:`get_state` returned (after the env's own is restored)."""
        self.episode, self.t = int(state["episode"]), int(state["t"])
        keypoints, observed = state["keypoints"], state["observed"]
        self.keypoints = None if keypoints is None else np.array(keypoints, dtype=float)
        self.observed = None if observed is None else Observed(*observed)
        self._xpos = self._base.data.xpos
        if self.episode >= 0:
            initial = (
                self.keypoints if self.keypoints is not None else self.extract.from_xpos(self._xpos)
            )
            # a fresh episode of the same corruption, then its generators and memory set back
            self._corrupt = self.corruption.start(
                self.extract.spec, episode_rng(self.seed, self.episode), initial
            )
            self._corrupt.set_state(state["corruption"])
        self._frame = int(state["frame"])
        captured = state["captured"]
        self._captured = None if captured is None else np.array(captured, dtype=float)
        phase = state["phase"]
        if (phase is None) != (self._trackers is None):
            raise PosekitError(
                "this wrapper state was written by a wrapper "
                f"{'without' if phase is None else 'with'} a phase-aligned index; build the "
                "wrapper with the options of the one that wrote it"
            )
        if self._trackers is not None:
            for tracker, (j, t) in zip(self._trackers, phase, strict=True):
                tracker.j, tracker.t = int(j), int(t)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        if not self._plain:
            return self._step_beyond(action)
        # The hot path of training. It gives exactly the numbers of ``pose_error`` and
        # ``pose_reward`` (see reward.step_error), with as few numpy calls as it can.
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        t, last = self.t, self._last
        target = self._targets[t if t < last else last]
        keypoints = self.extract.from_xpos(self._xpos)
        chunk = keypoints[None]
        self.keypoints = keypoints
        self.observed = observed = self._corrupt(Observed(chunk, None))
        seen, confidence = observed
        weights = self._w
        sq = squared_distances(keypoints, target)
        clean_error = step_error(sq, weights)
        if seen is not chunk:  # the corruption moved keypoints
            error = step_error(
                squared_distances(seen[0], target),
                weights,
                None if confidence is None else confidence[0],
            )
        elif confidence is not None:  # same keypoints, weighted by visibility or confidence
            error = step_error(sq, weights, confidence[0])
        else:  # nothing changed (clean)
            error = clean_error
        if self._scale != 1.0:
            error *= self._scale
        self.t = t = t + 1
        if t > last and self.terminate_on_reference_end:
            truncated = True
        alpha = self.alpha
        reward = float(np.exp(-alpha * error))
        info["env_reward"] = float(env_reward)
        info["pose_reward"] = reward
        info["pose_reward_clean"] = (
            reward if error == clean_error else float(np.exp(-alpha * clean_error))
        )
        info["pose_error"] = error
        info["pose_error_clean"] = clean_error
        return obs, reward, terminated, truncated, info

    def _step_beyond(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """:meth:`step` with a phase index, a camera rate, a hybrid reward or observed
        keypoints (the reference setting's numbers come from the fast path instead)."""
        obs, env_reward, terminated, truncated, info = self.env.step(action)
        t = self.t
        keypoints = self.extract.from_xpos(self._xpos)
        self.keypoints = keypoints
        frame = camera_frame(t, self._dt, self.camera_hz)
        if frame != self._frame or self._captured is None:  # the camera captures this step
            self._frame, self._captured = frame, keypoints
            self.observed = self._corrupt(Observed(keypoints[None], None))
        captured, observed = self._captured, self.observed
        assert observed is not None
        held = Observed(captured[None], None)
        seen = observed if self.channel != "observation" else held
        confidence = None if seen.confidence is None else seen.confidence[0]
        if self._trackers is None:
            target = self._targets[min(t, self._last)]
            clean_error = step_error(squared_distances(keypoints, target), self._w)
            error = step_error(squared_distances(seen.keypoints[0], target), self._w, confidence)
        else:
            _, clean_error = self._trackers[0].step(keypoints)
            _, error = self._trackers[1].step(seen.keypoints[0], confidence)
        if self._scale != 1.0:
            error *= self._scale
        self.t = t = t + 1
        if t > self._last and self.terminate_on_reference_end:
            truncated = True
        pose = float(np.exp(-self.alpha * error))
        reward = pose if self.hybrid is None else self.hybrid(pose, float(env_reward))
        info["env_reward"] = float(env_reward)
        info["pose_reward"] = pose
        info["pose_reward_clean"] = float(np.exp(-self.alpha * clean_error))
        info["pose_error"] = error
        info["pose_error_clean"] = clean_error
        if self.observe == "keypoints":
            obs = self._observation(obs, observed if self.channel != "reward" else held)
        return obs, reward, terminated, truncated, info
