"""Choosing the model a training run keeps: periodic deterministic evaluations, the best
kept.

The final parameters of one PPO run are a lottery (the final model's
reference may be far shorter than an earlier one's: docs/method.md), so with a
:class:`Selection` ``train_ppo`` does what RL Baselines3 Zoo does with SB3's
``EvalCallback``: it evaluates the policy every ``Selection.every`` env steps (at the first
rollout start at or after each multiple, like checkpoints, and once more on the final model
when training ends) and keeps the best one. An evaluation is one deterministic episode from
``env.reset(seed=s)`` per evaluation seed, on a fresh env built by ``make_env`` (not the
training env), capped at ``Selection.max_steps`` steps; under VecNormalize the observations
are normalised with a frozen copy of the training statistics of that moment, exactly as
:class:`posekit.policy.NormalizedPolicy` does when the saved expert is loaded (so an
evaluation episode from seed ``s`` is the reference :func:`posekit.reference.collect_reference`
would record from seed ``s``). The criterion is the mean env return over the evaluation
episodes, highest wins, a tie keeps the earlier evaluation (only a strictly greater mean
replaces the best): that is the zoo's ``EvalCallback`` criterion, and with the locomotion
envs' healthy reward and termination on falling, a higher return means longer episodes and
more forward progress. The kept candidate holds the policy's parameters, its optimiser
state and the VecNormalize statistics of its moment; the returned model and VecNormalize
are those. Selection never disturbs training: it draws from no generator of the training
(the global generators are saved before an evaluation and put back after it, and the eval
env is its own), updates no statistics, and the parameters and learning curve of a run
with selection are those of the same run without it. Its state (the evaluation curve, the
best candidate, the next evaluation step) is part of every checkpoint; at a rollout start
where both are due the evaluation comes first and the checkpoint second, so a resumed run
neither repeats nor skips an evaluation.

"""

from __future__ import annotations

import copy
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, cast

import gymnasium as gym
import numpy as np
import pandas as pd
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecNormalize

from posekit import checkpoint
from posekit.errors import PosekitError
from posekit.policy import NormalizedPolicy, Policy

__all__ = ["Selection", "Selector", "PolicySnapshot", "evaluate_episodes"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Selection:
    """Model selection during training (see the module docstring).

    :param every: env steps between evaluations: one at the first rollout start at or after
        every multiple of ``every`` (rounded up to whole rollouts, like checkpoints), and one
        on the final model when training ends
    :param seeds: one deterministic episode from ``env.reset(seed=s)`` per seed, on an env of
        its own built by ``make_env``; keep them apart from the seed the reference is recorded
        from, or the selection is tuned on the very episode it is then judged by
    :param max_steps: cap of an evaluation episode's length (the reference length, say);
        None: the env's own ``TimeLimit``
    :param criterion: ``"return"``: the mean env return over the evaluation episodes; the
        highest wins and a tie keeps the earlier evaluation (only a strictly greater mean
        replaces the best). RL Baselines3 Zoo's ``EvalCallback`` practice; for these
        locomotion envs (healthy reward, termination on falling) a higher return means a
        policy that stays up longer and goes further
    """

    every: int
    seeds: tuple[int, ...]
    max_steps: int | None = None
    criterion: Literal["return"] = "return"

    def __post_init__(self) -> None:
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        if int(self.every) <= 0:
            raise PosekitError(f"selection.every must be > 0, got {self.every}")
        if not self.seeds:
            raise PosekitError("selection needs at least one evaluation seed")
        if len(set(self.seeds)) != len(self.seeds):
            raise PosekitError(f"selection seeds repeat: {list(self.seeds)}")
        if self.max_steps is not None and int(self.max_steps) <= 0:
            raise PosekitError(f"selection.max_steps must be > 0, got {self.max_steps}")
        if self.criterion != "return":
            raise PosekitError(f"unknown selection criterion {self.criterion!r} (use 'return')")

    def identity(self) -> dict[str, Any]:
        """What a checkpoint records of it (a checkpoint of other settings is not resumed)."""
        return {
            "every": int(self.every),
            "seeds": list(self.seeds),
            "max_steps": None if self.max_steps is None else int(self.max_steps),
            "criterion": self.criterion,
        }


def _box_obs_rms(vecnormalize: VecNormalize) -> RunningMeanStd:
    """``vecnormalize.obs_rms``: one ``RunningMeanStd``, as posekit's envs observe a ``Box``.

    Only a cast: SB3 types the attribute by its dict-observation branch.
    """
    return cast(RunningMeanStd, vecnormalize.obs_rms)


@dataclass
class PolicySnapshot:
    """A policy at one moment of training: what model selection keeps of a candidate.

    :param timesteps: env steps trained when it was taken
    :param policy: ``model.policy.state_dict()``, copied
    :param optimizer: the optimiser's state dict, copied (so a saved zip is of one moment)
    :param obs_rms: VecNormalize's observation statistics, copied (None without VecNormalize)
    :param ret_rms: VecNormalize's return statistics, copied (None without VecNormalize)
    """

    timesteps: int
    policy: dict[str, torch.Tensor]
    optimizer: dict[str, Any]
    obs_rms: RunningMeanStd | None = None
    ret_rms: RunningMeanStd | None = None

    @classmethod
    def take(cls, model: BaseAlgorithm, timesteps: int) -> PolicySnapshot:
        vecnormalize = model.get_vec_normalize_env()
        return cls(
            int(timesteps),
            copy.deepcopy(model.policy.state_dict()),
            copy.deepcopy(model.policy.optimizer.state_dict()),
            None if vecnormalize is None else copy.deepcopy(_box_obs_rms(vecnormalize)),
            None if vecnormalize is None else copy.deepcopy(vecnormalize.ret_rms),
        )

    def apply(self, model: BaseAlgorithm) -> None:
        """Put these parameters, optimiser state and statistics into ``model`` (and its
        VecNormalize)."""
        model.policy.load_state_dict(self.policy)
        model.policy.optimizer.load_state_dict(self.optimizer)
        vecnormalize = model.get_vec_normalize_env()
        if vecnormalize is not None and self.obs_rms is not None:
            assert self.ret_rms is not None  # taken together with obs_rms
            # SB3 types obs_rms by its dict-observation branch (its __init__ assigns this kind
            # under an ignore too)
            vecnormalize.obs_rms = copy.deepcopy(self.obs_rms)  # type: ignore[arg-type]
            vecnormalize.ret_rms = copy.deepcopy(self.ret_rms)

    def get_state(self) -> dict[str, Any]:
        return {
            "timesteps": self.timesteps,
            "policy": copy.deepcopy(self.policy),
            "optimizer": copy.deepcopy(self.optimizer),
            "obs_rms": copy.deepcopy(self.obs_rms),
            "ret_rms": copy.deepcopy(self.ret_rms),
        }

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> PolicySnapshot:
        return cls(**copy.deepcopy(state))


def evaluate_episodes(
    policy: Policy,
    make_env: Callable[[], gym.Env],
    seeds: tuple[int, ...] | list[int],
    max_steps: int | None = None,
) -> list[dict[str, Any]]:
    """One deterministic episode per seed from ``env.reset(seed=s)`` on one env built by
    ``make_env`` (closed afterwards), each cut at ``max_steps`` steps if given.

    The episode is the one :func:`posekit.reference.collect_reference` records (the same
    actions, cast to float64 before ``step``, and the same sum of rewards).

    :param policy: anything with ``predict(obs, deterministic=True)``; a policy trained under
        VecNormalize needs :class:`posekit.policy.NormalizedPolicy`
    :return: one dict per episode: ``eval_seed``, ``env_return``, ``length``, ``terminated``
    """
    env = make_env()
    episodes = []
    try:
        for seed in seeds:
            obs, _ = env.reset(seed=int(seed))
            rewards: list[np.float64] = []
            terminated = False
            while max_steps is None or len(rewards) < max_steps:
                action, _ = policy.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, _ = env.step(np.asarray(action, dtype=float))
                rewards.append(np.float64(reward))
                if terminated or truncated:
                    break
            episodes.append(
                {
                    "eval_seed": int(seed),
                    "env_return": float(np.sum(np.array(rewards, dtype=np.float64))),
                    "length": len(rewards),
                    "terminated": bool(terminated),
                }
            )
    finally:
        env.close()
    return episodes


class Selector(BaseCallback):
    """Evaluates at the first rollout start at or after every multiple of ``every`` steps and
    keeps the best candidate (runs before the checkpointer, whose checkpoint then holds this
    evaluation)."""

    def __init__(
        self,
        selection: Selection,
        make_env: Callable[[], gym.Env],
        label: str,
        snapshot: type[PolicySnapshot] | None = None,
    ) -> None:
        super().__init__()
        self.selection, self.make_env, self.label = selection, make_env, label
        #: how a candidate is kept (the learner's optimisers differ)
        self.snapshot = PolicySnapshot if snapshot is None else snapshot
        self.next_due = selection.every
        self.rows: list[dict[str, Any]] = []
        self.episodes: list[dict[str, Any]] = []
        self.best: PolicySnapshot | None = None
        self.best_return = -math.inf

    def _on_rollout_start(self) -> None:
        steps = self.num_timesteps
        if steps < self.next_due:
            return
        self.next_due = (steps // self.selection.every + 1) * self.selection.every
        self.evaluate(self.model, steps)

    def _on_step(self) -> bool:
        return True

    def evaluate(self, model: BaseAlgorithm, steps: int) -> None:
        """Evaluate ``model`` as it is now, at ``steps`` env steps; keep it if it is the best."""
        vecnormalize = model.get_vec_normalize_env()
        policy: Policy = model
        if vecnormalize is not None:  # a frozen copy: the evaluation updates no statistics
            policy = NormalizedPolicy(
                model,
                copy.deepcopy(vecnormalize.obs_rms),
                vecnormalize.clip_obs,
                vecnormalize.epsilon,
            )
        generators, mode = checkpoint.global_rng_state(), model.policy.training
        try:
            episodes = evaluate_episodes(
                policy, self.make_env, self.selection.seeds, self.selection.max_steps
            )
        finally:  # whatever make_env or the env may draw, training's generators go on as before
            checkpoint.set_global_rng_state(generators)
            model.policy.set_training_mode(mode)
        returns = [e["env_return"] for e in episodes]
        lengths = [e["length"] for e in episodes]
        mean = float(np.mean(returns))
        row = {
            "timesteps": int(steps),
            "mean_return": mean,
            "std_return": float(np.std(returns)),
            "mean_length": float(np.mean(lengths)),
            "min_length": int(min(lengths)),
            "n_terminated": int(sum(e["terminated"] for e in episodes)),
        }
        self.rows.append(row)
        self.episodes.extend({"timesteps": int(steps), **e} for e in episodes)
        best = self.best is None or mean > self.best_return  # (a NaN mean counts as -inf)
        if best:
            self.best = self.snapshot.take(model, steps)
            self.best_return = -math.inf if math.isnan(mean) else mean
        assert self.best is not None
        note = (
            "best so far"
            if best
            else (f"best: {self.best_return:.1f} at {self.best.timesteps} steps")
        )
        log.info(
            "%s: evaluation at %d steps: mean return %.1f, mean length %.0f (%s)",
            self.label,
            steps,
            mean,
            row["mean_length"],
            note,
        )

    def tables(self) -> tuple[pd.DataFrame, pd.DataFrame]:
        """The evaluation curve (``selected`` marks the kept row) and its episodes."""
        columns = [
            "timesteps",
            "mean_return",
            "std_return",
            "mean_length",
            "min_length",
            "n_terminated",
        ]
        curve = pd.DataFrame(self.rows, columns=columns)
        kept = -1 if self.best is None else self.best.timesteps
        curve["selected"] = curve["timesteps"] == kept
        episodes = pd.DataFrame(
            self.episodes, columns=["timesteps", "eval_seed", "env_return", "length", "terminated"]
        )
        return curve, episodes

    def get_state(self) -> dict[str, Any]:
        return {
            "next_due": self.next_due,
            "rows": copy.deepcopy(self.rows),
            "episodes": copy.deepcopy(self.episodes),
            "best_return": self.best_return,
            "best": None if self.best is None else self.best.get_state(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self.next_due = state["next_due"]
        self.rows, self.episodes = copy.deepcopy(state["rows"]), copy.deepcopy(state["episodes"])
        self.best_return = state["best_return"]
        self.best = None if state["best"] is None else self.snapshot.from_state(state["best"])
