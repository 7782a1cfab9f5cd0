"""PPO training with Stable-Baselines3 (SPEC section 6): experts and pose-reward cells.

One ``DummyVecEnv`` in ``VecMonitor`` (and ``VecNormalize`` for observation normalisation
where asked). Training saves SB3 checkpoints every ``checkpoint_every`` steps through SB3's
own ``CheckpointCallback``; a run that finds a checkpoint in its folder resumes from the
latest one instead of from zero. Resuming continues the same schedule of PPO updates from
the saved parameters and optimiser state; it is not bit-identical to an uninterrupted run
(the env's internal state at the cut is not saved).
"""

from __future__ import annotations

import logging
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize

from posekit.errors import PosekitError

__all__ = ["TrainResult", "train_ppo", "latest_checkpoint", "ProgressCallback"]

log = logging.getLogger(__name__)

_CHECKPOINT = re.compile(r"ppo_(\d+)_steps\.zip$")


class ProgressCallback(BaseCallback):
    """Logs steps done, steps per second and the mean episode return every ``every`` steps.

    :param every: log interval in env steps
    :param label: prefix of each line (the cell's name)
    :param total: the training budget, for a percentage
    """

    def __init__(self, every: int, label: str, total: int) -> None:
        super().__init__()
        self.every, self.label, self.total = max(1, every), label, total
        self._next = every
        self._t0 = time.perf_counter()
        self._start = 0

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()
        self._start = self.num_timesteps
        self._next = self.num_timesteps + self.every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.every
            rate = (self.num_timesteps - self._start) / max(time.perf_counter() - self._t0, 1e-9)
            returns = [ep["r"] for ep in self.model.ep_info_buffer]
            mean = f"{np.mean(returns):.1f}" if returns else "n/a"
            log.info(
                "%s: %d/%d steps (%.0f%%), %.0f steps/s, mean episode return %s",
                self.label, self.num_timesteps, self.total,
                100 * self.num_timesteps / self.total, rate, mean,
            )  # fmt: skip
        return True


@dataclass
class TrainResult:
    """A trained model, its VecNormalize (or None), and the step it resumed from (0 if fresh)."""

    model: PPO
    vecnormalize: VecNormalize | None
    resumed_from: int


def latest_checkpoint(folder: Path) -> tuple[int, Path] | None:
    """The (steps, path) of the newest ``ppo_{steps}_steps.zip`` in ``folder``, if any."""
    if not folder.is_dir():
        return None
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _CHECKPOINT.search(p.name))]
    return max(found) if found else None


def make_vec_env(make_env: Callable[[], gym.Env], normalize: bool, norm_reward: bool) -> VecEnv:
    venv: VecEnv = VecMonitor(DummyVecEnv([make_env]))
    if normalize:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=norm_reward)
    return venv


def train_ppo(
    make_env: Callable[[], gym.Env],
    total_timesteps: int,
    seed: int,
    hyperparameters: dict[str, Any],
    *,
    normalize: bool = False,
    norm_reward: bool = False,
    checkpoint_dir: Path | None = None,
    checkpoint_every: int = 0,
    log_every: int = 10_000,
    label: str = "ppo",
    torch_threads: int = 1,
    callbacks: list[BaseCallback] | None = None,
) -> TrainResult:
    """Train SB3 PPO (``MlpPolicy``) for ``total_timesteps`` env steps.

    :param make_env: builds one env (the pose-reward wrapper for a cell, the plain env for an
        expert)
    :param hyperparameters: PPO keyword arguments (n_steps, batch_size, ..., policy_kwargs)
    :param normalize: wrap in ``VecNormalize`` (observations; rewards too if ``norm_reward``)
    :param checkpoint_dir: where checkpoints go; a checkpoint found here is resumed from
    :param checkpoint_every: checkpoint interval in env steps (0: no checkpoints)
    :param torch_threads: torch intra-op threads; 1 per worker process (more slows PPO on
        a loaded machine by an order of magnitude)
    """
    torch.set_num_threads(torch_threads)
    venv = make_vec_env(make_env, normalize, norm_reward)
    found = latest_checkpoint(checkpoint_dir) if checkpoint_dir is not None else None
    resumed_from = 0
    if found is not None:
        steps, path = found
        stats = path.with_name(f"ppo_vecnormalize_{steps}_steps.pkl")
        if normalize and stats.exists():
            venv = VecNormalize.load(str(stats), venv.venv if isinstance(venv, VecNormalize)
                                     else venv)  # fmt: skip
        model = PPO.load(str(path), env=venv, device="cpu")
        resumed_from = model.num_timesteps
        log.info("%s: resuming from checkpoint at %d steps", label, resumed_from)
    else:
        model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **hyperparameters)
    chain: list[BaseCallback] = [ProgressCallback(log_every, label, total_timesteps)]
    if checkpoint_dir is not None and checkpoint_every > 0:
        chain.append(
            CheckpointCallback(
                save_freq=checkpoint_every, save_path=str(checkpoint_dir), name_prefix="ppo",
                save_vecnormalize=normalize,
            )
        )  # fmt: skip
    chain.extend(callbacks or [])
    remaining = max(0, total_timesteps - model.num_timesteps)
    if remaining > 0:
        try:
            model.learn(remaining, callback=CallbackList(chain), reset_num_timesteps=found is None)
        except ValueError as exc:  # torch refuses a Normal whose mean became NaN or inf
            if "invalid values" not in str(exc):
                raise
            first = str(exc).splitlines()[0]
            raise PosekitError(
                f"PPO diverged at step {model.num_timesteps}: the policy's outputs are not "
                f"finite (ValueError: {first})"
            ) from None
    vecnormalize = model.get_vec_normalize_env()
    if vecnormalize is not None:
        vecnormalize.training = False
    return TrainResult(model, vecnormalize, resumed_from)
