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
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from posekit import checkpoint, training
from posekit.callbacks import ProgressCallback, ProgressHook
from posekit.selection import PolicySnapshot, _box_obs_rms
from posekit.training import TrainResult

__all__ = ["SAC_ALGORITHM", "train_sac", "model_state", "set_model_state", "SACSnapshot"]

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
        **checkpoint.loop_state(model),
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
    checkpoint.set_loop_state(model, state)
    buffer, saved = model.replay_buffer, state["buffer"]
    for name in BUFFER_ARRAYS:
        values = saved[name]  # a tensor; a numpy array in a checkpoint written before
        values = values.numpy() if isinstance(values, torch.Tensor) else values
        getattr(buffer, name)[: len(values)] = values
    buffer.pos, buffer.full = int(saved["pos"]), bool(saved["full"])


def _build_sac(venv: VecEnv, seed: int, hyperparameters: dict[str, Any]) -> BaseAlgorithm:
    return SAC("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **hyperparameters)


def _sac_gamma(hyperparameters: dict[str, Any]) -> float:
    return float(hyperparameters["gamma"])


def train_sac(
    make_env: Callable[[], gym.Env],
    total_timesteps: int,
    seed: int,
    hyperparameters: dict[str, Any],
    **options: Any,
) -> TrainResult:
    """Train SB3 SAC (``MlpPolicy``) for ``total_timesteps`` env steps, resuming exactly from
    the newest checkpoint in ``checkpoint_dir`` if there is one (see the module docstring):
    :func:`posekit.training.train` with :data:`SAC_ALGORITHM`, SAC's keyword arguments in
    ``hyperparameters`` (:meth:`posekit.pipeline.learning.SACConfig.sb3_kwargs`; ``gamma``
    among them) and the training loop's in ``options``.

    :raises PosekitError: if training diverges, if a checkpoint is of another run, or if
        TensorBoard logs are asked for without tensorboard installed
    """
    options.setdefault("label", "sac")
    return training.train(
        SAC_ALGORITHM, make_env, total_timesteps, seed, hyperparameters, **options
    )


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


#: SB3 SAC for experts, its checkpoints holding the replay buffer
SAC_ALGORITHM = training.Algorithm(
    "SAC",
    _build_sac,
    _sac_gamma,
    model_state,
    set_model_state,
    snapshot=SACSnapshot,
    progress=_Progress,
    identity={"algo": "sac"},
)
