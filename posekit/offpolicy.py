"""Off-policy training: SB3 SAC on the env's own reward, with selection and exact resume.

One env in ``DummyVecEnv`` and ``VecMonitor`` (``VecNormalize`` where asked), SB3
``SAC("MlpPolicy")`` on CPU, one torch thread, with :class:`posekit.pipeline.learning.SACConfig`'s
settings. Model selection, the learning curve, progress and checkpoints are those of the PPO
path (:mod:`posekit.training`), with what differs for an off-policy learner:

- SB3 calls the callbacks' rollout start before every ``train_freq`` env steps, so the
  selection evaluations and checkpoints fall at the first such point at or after each
  multiple of their interval (with ``train_freq=1``: exactly on it), after the last gradient
  step and before the next env step;
- a checkpoint holds what decides the rest of training besides the PPO path's pieces: the
  actor's, critics' and target critics' parameters, the three optimisers (actor, critics,
  entropy coefficient) and the log entropy coefficient, and the filled part of the replay
  buffer (observations, next observations, actions, rewards, dones, timeouts and its
  position), so a resumed run samples the same minibatches and continues exactly;
- the learning curve has one row per SB3 log dump (every 4 finished episodes), and
  progress is reported every 1,000 env steps rather than at every (one-step) rollout.
"""

from __future__ import annotations

import copy
import json
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger

from posekit import checkpoint, training
from posekit.callbacks import (
    LearningCurve,
    ProgressCallback,
    ProgressHook,
    _Checkpointer,
    _EpisodeReturns,
)
from posekit.errors import PosekitError
from posekit.selection import PolicySnapshot, Selection, Selector, _box_obs_rms
from posekit.training import TrainResult

__all__ = ["train_sac", "model_state", "set_model_state", "SACSnapshot"]

#: env steps between progress reports (a rollout is ``train_freq`` steps)
PROGRESS_EVERY = 1000
#: the replay buffer's arrays that a checkpoint keeps (their filled part)
BUFFER_ARRAYS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def _optimizers(model: BaseAlgorithm) -> dict[str, Any]:
    found = {"actor": model.actor.optimizer, "critic": model.critic.optimizer}  # type: ignore[attr-defined]
    if getattr(model, "ent_coef_optimizer", None) is not None:
        found["ent_coef"] = model.ent_coef_optimizer  # type: ignore[attr-defined]
    return found


def _log_ent_coef(model: BaseAlgorithm) -> torch.Tensor | None:
    value = getattr(model, "log_ent_coef", None)
    return None if value is None else value.detach().clone()


def _set_log_ent_coef(model: BaseAlgorithm, value: torch.Tensor | None) -> None:
    if value is not None:
        with torch.no_grad():
            model.log_ent_coef.copy_(value)  # type: ignore[attr-defined]


class SACSnapshot(PolicySnapshot):
    """A SAC candidate: its parameters (actor, critics, targets), its optimisers' states and
    its entropy coefficient (``optimizer`` holds them by name)."""

    @classmethod
    def take(cls, model: BaseAlgorithm, timesteps: int) -> PolicySnapshot:
        vecnormalize = model.get_vec_normalize_env()
        state = {k: copy.deepcopy(o.state_dict()) for k, o in _optimizers(model).items()}
        state["log_ent_coef"] = _log_ent_coef(model)
        return cls(
            int(timesteps),
            copy.deepcopy(model.policy.state_dict()),
            state,
            None if vecnormalize is None else copy.deepcopy(_box_obs_rms(vecnormalize)),
            None if vecnormalize is None else copy.deepcopy(vecnormalize.ret_rms),
        )

    def apply(self, model: BaseAlgorithm) -> None:
        model.policy.load_state_dict(self.policy)
        for name, optimizer in _optimizers(model).items():
            optimizer.load_state_dict(self.optimizer[name])
        _set_log_ent_coef(model, self.optimizer["log_ent_coef"])
        vecnormalize = model.get_vec_normalize_env()
        if vecnormalize is not None and self.obs_rms is not None:
            assert self.ret_rms is not None
            vecnormalize.obs_rms = copy.deepcopy(self.obs_rms)  # type: ignore[arg-type]
            vecnormalize.ret_rms = copy.deepcopy(self.ret_rms)


def model_state(model: Any) -> dict[str, Any]:
    """SAC's parameters, optimisers, entropy coefficient, loop state and replay buffer."""
    buffer = model.replay_buffer
    filled = buffer.buffer_size if buffer.full else buffer.pos
    return {
        "policy": copy.deepcopy(model.policy.state_dict()),
        "optimizers": {k: copy.deepcopy(o.state_dict()) for k, o in _optimizers(model).items()},
        "log_ent_coef": _log_ent_coef(model),
        "num_timesteps": model.num_timesteps,
        "total_timesteps": model._total_timesteps,
        "episode_num": model._episode_num,
        "n_updates": model._n_updates,
        "current_progress_remaining": model._current_progress_remaining,
        "last_obs": copy.deepcopy(model._last_obs),
        "last_episode_starts": copy.deepcopy(model._last_episode_starts),
        "last_original_obs": copy.deepcopy(model._last_original_obs),
        "ep_info_buffer": None if model.ep_info_buffer is None else list(model.ep_info_buffer),
        "ep_success_buffer": (
            None if model.ep_success_buffer is None else list(model.ep_success_buffer)
        ),
        "action_space": checkpoint._space_state(model.action_space),
        "observation_space": checkpoint._space_state(model.observation_space),
        # the filled part of each array as a tensor sharing its memory: torch.save writes a
        # tensor's bytes as they are (a numpy array would be pickled through copies several
        # times its size); taken and saved in one step, with nothing run in between
        "buffer": {
            "pos": int(buffer.pos),
            "full": bool(buffer.full),
            **{name: torch.from_numpy(getattr(buffer, name)[:filled]) for name in BUFFER_ARRAYS},
        },
    }


def set_model_state(model: Any, state: dict[str, Any]) -> None:
    """Put a SAC built with the same arguments back in a state :func:`model_state` returned."""
    model.policy.load_state_dict(state["policy"])
    for name, optimizer in _optimizers(model).items():
        optimizer.load_state_dict(state["optimizers"][name])
    _set_log_ent_coef(model, state["log_ent_coef"])
    model.num_timesteps = state["num_timesteps"]
    model._total_timesteps = state["total_timesteps"]
    model._episode_num = state["episode_num"]
    model._n_updates = state["n_updates"]
    model._current_progress_remaining = state["current_progress_remaining"]
    model._last_obs = copy.deepcopy(state["last_obs"])
    model._last_episode_starts = copy.deepcopy(state["last_episode_starts"])
    model._last_original_obs = copy.deepcopy(state["last_original_obs"])
    window = model._stats_window_size
    infos, successes = state["ep_info_buffer"], state["ep_success_buffer"]
    model.ep_info_buffer = None if infos is None else deque(copy.deepcopy(infos), maxlen=window)
    model.ep_success_buffer = (
        None if successes is None else deque(copy.deepcopy(successes), maxlen=window)
    )
    checkpoint._set_space_state(model.action_space, state["action_space"])
    checkpoint._set_space_state(model.observation_space, state["observation_space"])
    buffer, saved = model.replay_buffer, state["buffer"]
    for name in BUFFER_ARRAYS:
        values = saved[name]  # a tensor; a numpy array in a checkpoint written before
        values = values.numpy() if isinstance(values, torch.Tensor) else values
        getattr(buffer, name)[: len(values)] = values
    buffer.pos, buffer.full = int(saved["pos"]), bool(saved["full"])


def train_sac(
    make_env: Callable[[], gym.Env],
    total_timesteps: int,
    seed: int,
    hyperparameters: dict[str, Any],
    *,
    normalize: bool = False,
    norm_reward: bool = False,
    checkpoint_dir: Path | None = None,
    checkpoint_every: int = 0,
    checkpoint_keep: int = 2,
    log_every: int = 10_000,
    label: str = "sac",
    torch_threads: int = 1,
    on_progress: ProgressHook | None = None,
    selection: Selection | None = None,
) -> TrainResult:
    """Train SB3 SAC (``MlpPolicy``) for ``total_timesteps`` env steps, resuming exactly from
    the newest checkpoint in ``checkpoint_dir`` if there is one (see the module docstring).

    The parameters are those of :func:`posekit.training.train_ppo`, with SAC's keyword
    arguments in ``hyperparameters`` (:meth:`posekit.pipeline.learning.SACConfig.sb3_kwargs`).

    :raises PosekitError: if a checkpoint is of another run
    """
    torch.set_num_threads(torch_threads)
    identity = {
        "algo": "sac",
        "budget": int(total_timesteps),
        "seed": int(seed),
        "normalize": bool(normalize),
        "norm_reward": bool(norm_reward),
        "hyperparameters": json.dumps(hyperparameters, sort_keys=True),
    }
    if selection is not None:
        identity["selection"] = selection.identity()
    found = checkpoint.load_latest(checkpoint_dir) if checkpoint_dir is not None else None
    saved_path, saved = found if found is not None else (None, None)
    if saved is not None and saved["identity"] != identity:
        raise PosekitError(
            f"{label}: checkpoint {saved_path} is of another run ({saved['identity']}); this run "
            f"is {identity}. Remove {checkpoint_dir} to start over"
        )
    venv = training.make_vec_env(make_env, normalize, norm_reward, hyperparameters["gamma"])
    model = SAC("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **hyperparameters)
    curve = LearningCurve()
    logger = Logger(folder=None, output_formats=[curve])
    model.set_logger(logger)
    returns = _EpisodeReturns(model._stats_window_size)
    progress = _Progress(log_every, label, total_timesteps, on_progress)
    selector = (
        None if selection is None else Selector(selection, make_env, label, snapshot=SACSnapshot)
    )

    def capture() -> dict[str, Any]:
        return {
            "identity": identity,
            "model": model_state(model),
            "venv": checkpoint.vec_env_state(model.get_env()),
            "logger": {
                "values": copy.deepcopy(dict(logger.name_to_value)),
                "counts": dict(logger.name_to_count),
                "excluded": copy.deepcopy(dict(logger.name_to_excluded)),
            },
            "learning_curve": curve.get_state(),
            "episode_returns": returns.get_state(),
            "checkpointer": {"next_due": checkpointer.next_due} if checkpointer else None,
            "selection": selector.get_state() if selector is not None else None,
            "progress": progress.get_state(),
            "rng": checkpoint.global_rng_state(),
        }

    checkpointer = None
    if checkpoint_dir is not None and checkpoint_every > 0:
        checkpointer = _Checkpointer(
            Path(checkpoint_dir), checkpoint_every, checkpoint_keep, capture
        )
    resumed_from = 0
    if saved is not None:
        set_model_state(model, saved["model"])
        checkpoint.set_vec_env_state(model.get_env(), saved["venv"])
        logger.name_to_value.update(saved["logger"]["values"])
        logger.name_to_count.update(saved["logger"]["counts"])
        logger.name_to_excluded.update(saved["logger"]["excluded"])
        curve.set_state(saved["learning_curve"])
        returns.set_state(saved["episode_returns"])
        progress.set_state(saved["progress"])
        if checkpointer is not None and saved["checkpointer"] is not None:
            checkpointer.next_due = saved["checkpointer"]["next_due"]
        if selector is not None:
            selector.set_state(saved["selection"])
        checkpoint.set_global_rng_state(saved["rng"])
        resumed_from = model.num_timesteps
        training.log.info(
            "%s: resuming exactly from %s at %d steps", label, saved_path, resumed_from
        )
    chain: list[BaseCallback] = [returns, progress]
    if selector is not None:
        chain.append(selector)
    if checkpointer is not None:
        chain.append(checkpointer)
    remaining = total_timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=CallbackList(chain), reset_num_timesteps=saved is None)
    logger.dump(step=model.num_timesteps)
    curve.finish()
    logger.close()
    result = training.TrainResult(
        model, model.get_vec_normalize_env(), resumed_from, curve.table(), saved_path
    )
    if selector is not None:
        steps = int(model.num_timesteps)
        if not selector.rows or selector.rows[-1]["timesteps"] != steps:
            selector.evaluate(model, steps)  # the final model
        assert selector.best is not None
        result.final = selector.snapshot.take(model, steps)
        selector.best.apply(model)
        result.selection, result.selection_episodes = selector.tables()
        result.selected_timesteps = selector.best.timesteps
        training.log.info(
            "%s: kept the model of %d steps (mean return %.1f over %d evaluation episodes)",
            label,
            selector.best.timesteps,
            selector.best_return,
            len(selector.selection.seeds),
        )
    if result.vecnormalize is not None:
        result.vecnormalize.training = False
    return result


class _Progress(ProgressCallback):
    """The PPO path's progress callback, reporting every :data:`PROGRESS_EVERY` env steps."""

    def __init__(
        self, every: int, label: str, total: int, on_progress: ProgressHook | None
    ) -> None:
        super().__init__(every, label, total, on_progress)
        self.next_report = PROGRESS_EVERY

    def _on_rollout_end(self) -> None:
        if self.num_timesteps >= self.next_report:
            self.next_report = (self.num_timesteps // PROGRESS_EVERY + 1) * PROGRESS_EVERY
            super()._on_rollout_end()

    def get_state(self) -> dict[str, Any]:
        return {"next_report": self.next_report}

    def set_state(self, state: dict[str, Any]) -> None:
        self.next_report = int(state["next_report"])
