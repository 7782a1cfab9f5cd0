"""PPO training with Stable-Baselines3: experts and pose-reward cells.

One ``DummyVecEnv`` in ``VecMonitor`` (and ``VecNormalize`` for observation normalisation
where asked, and reward normalisation with PPO's own discount, as RL Baselines3 Zoo does),
SB3 ``PPO("MlpPolicy")`` on CPU, one torch thread.

**Learning curve.** SB3's own logger records it: :class:`LearningCurve` is an SB3 logger
output format (a ``KVWriter``) that keeps every dump as a row, and a callback records the
mean episode returns of the env reward, of the clean pose reward and of the reward trained
on (``info['env_reward']``, ``info['pose_reward_clean']``, ``info['pose_reward']``; for an
expert the trained reward is the env reward and the pose columns are NaN) with
``logger.record``. One row per PPO iteration ``i``: the state after rollout ``i`` (``timesteps``,
the ``rollout/*`` means over the last 100 finished episodes as SB3 keeps them, ``time/*``)
and the losses, KL, clip fraction ... of the update made on that rollout (``train/*``). SB3
itself dumps update ``i``'s ``train/*`` values together with rollout ``i + 1``'s statistics;
:class:`LearningCurve` moves them back to their own iteration, and the last update's values,
which SB3 never dumps, are dumped once training ends. ``time/fps`` and ``time/time_elapsed``
are wall-clock and count from the start of the current process's training (they restart
after a resume); every other column is exact.

**Checkpoints and exact resume.** With ``checkpoint_dir`` and ``checkpoint_every``, a
checkpoint (:mod:`posekit.checkpoint`) is taken at the start of the first rollout at or after
every multiple of ``checkpoint_every`` env steps (so the interval is rounded up to whole
rollouts of ``n_steps * n_envs`` steps, and no half-filled rollout buffer is ever saved). It
holds everything that decides the rest of training: the policy and optimiser state, SB3's
loop state (``num_timesteps``, last observation and episode starts, episode-info buffers,
the schedules' progress, the update count, the logger's pending values), torch's, numpy's
and Python's global generators, every env's full MuJoCo state, ``np_random`` and wrapper
state (the pose-reward wrapper's step index, keypoints and corruption generators and hold
memory), the VecMonitor and VecNormalize statistics, and the learning-curve and progress
records. A run that finds a checkpoint in ``checkpoint_dir`` builds the same model and envs,
puts all of it back and calls ``learn(budget - num_timesteps, reset_num_timesteps=False)``:
it continues exactly as if it had never stopped (same parameters, learning curve and
evaluation, bit for bit on the same machine and library versions; tested with SIGKILL).

**Model selection.** The final parameters of one PPO run are a lottery (the final model's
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
import inspect
import json
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, cast

import gymnasium as gym
import numpy as np
import pandas as pd
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import KVWriter, Logger, make_output_format
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize

from posekit import checkpoint
from posekit.errors import PosekitError
from posekit.policy import NormalizedPolicy, Policy

if TYPE_CHECKING:
    from posekit.pipeline.params import SelectionParams
    from posekit.pipeline.store import ArtifactWriter

__all__ = [
    "TrainResult",
    "train_ppo",
    "Selection",
    "Selector",
    "PolicySnapshot",
    "selection_of",
    "training_summary",
    "write_expert",
    "make_vec_env",
    "evaluate_episodes",
    "latest_checkpoint",
    "ProgressCallback",
    "LearningCurve",
    "WALL_CLOCK_COLUMNS",
    "ProgressHook",
]

log = logging.getLogger(__name__)

#: ``on_progress(steps_done, budget, steps_per_s)``, called at the end of every rollout
ProgressHook = Callable[[int, int, float], None]

#: learning-curve columns that measure wall-clock time (the only ones a resume changes)
WALL_CLOCK_COLUMNS = ("time/fps", "time/time_elapsed")

# the mean episode returns recorded beside SB3's own, and the info keys they sum
_RETURNS = {
    "rollout/ep_env_return_mean": "env_reward",
    "rollout/ep_pose_clean_return_mean": "pose_reward_clean",
    "rollout/ep_trained_return_mean": "pose_reward",
}


class LearningCurve(KVWriter):
    """An SB3 logger output that keeps each PPO iteration as a row (see the module docstring).

    Attach it to an SB3 ``Logger`` (``Logger(None, [curve])``) and ``model.set_logger``; after
    training, call :meth:`finish` (after a last ``logger.dump``) and read :meth:`table`.
    """

    def __init__(self) -> None:
        self.rows: list[dict[str, Any]] = []
        self.pending: dict[str, Any] | None = None

    def write(
        self, key_values: dict[str, Any], key_excluded: dict[str, Any], step: int = 0
    ) -> None:
        values = {k: _plain(v) for k, v in key_values.items() if _is_scalar(v)}
        train = {k: v for k, v in values.items() if k.startswith("train/")}
        if train and self.pending is not None:  # the previous iteration's update
            self.pending.update(train)
        if "time/total_timesteps" in values:  # a rollout's dump (SB3's dump_logs)
            if self.pending is not None:
                self.rows.append(self.pending)
            rollout = {
                k: v
                for k, v in values.items()
                if not k.startswith("train/") and k != "time/iterations"
            }
            # SB3's time/iterations restarts at every learn(); this count does not
            self.pending = {"iteration": len(self.rows) + 1, "timesteps": int(step), **rollout}

    def finish(self) -> None:
        """Close the last row (call after the final dump of the last update's values)."""
        if self.pending is not None:
            self.rows.append(self.pending)
            self.pending = None

    def close(self) -> None:
        pass

    def table(self) -> pd.DataFrame:
        """The rows so far: ``iteration``, ``timesteps``, then the logged keys by name."""
        rows = self.rows + ([self.pending] if self.pending is not None else [])
        frame = pd.DataFrame(rows)
        if frame.empty:
            return pd.DataFrame(columns=["iteration", "timesteps"])
        lead = ["iteration", "timesteps"]
        return frame[lead + sorted(c for c in frame.columns if c not in lead)]

    def get_state(self) -> dict[str, Any]:
        return {"rows": copy.deepcopy(self.rows), "pending": copy.deepcopy(self.pending)}

    def set_state(self, state: dict[str, Any]) -> None:
        self.rows, self.pending = copy.deepcopy(state["rows"]), copy.deepcopy(state["pending"])


def _is_scalar(value: Any) -> bool:
    return isinstance(value, int | float | np.integer | np.floating | bool | np.bool_)


def _plain(value: Any) -> Any:
    return value.item() if isinstance(value, np.generic) else value


class _EpisodeReturns(BaseCallback):
    """Records the mean episode return of the env reward, the clean pose reward and the reward
    trained on, over the last ``window`` finished episodes (SB3's window for its own means)."""

    def __init__(self, window: int = 100) -> None:
        super().__init__()
        self.window = window
        self.sums: np.ndarray | None = None  # (n_envs, 3): running sums of the open episodes
        self.done: dict[str, deque] = {name: deque(maxlen=window) for name in _RETURNS}

    def _on_training_start(self) -> None:
        if self.sums is None:
            self.sums = np.zeros((self.training_env.num_envs, len(_RETURNS)))

    def _on_step(self) -> bool:
        assert self.sums is not None
        for i, (info, done) in enumerate(zip(self.locals["infos"], self.locals["dones"])):
            pose = "pose_reward" in info
            if pose:
                self.sums[i] += [info[key] for key in _RETURNS.values()]
            if done:
                episode = info.get("episode")
                monitored = float(episode["r"]) if episode is not None else math.nan
                if pose:
                    env_return, clean, trained = (float(x) for x in self.sums[i])
                else:  # an expert: trained on the env reward, no pose reward
                    env_return, clean, trained = monitored, math.nan, monitored
                for name, value in zip(_RETURNS, (env_return, clean, trained)):
                    self.done[name].append(value)
                self.sums[i] = 0.0
        return True

    def _on_rollout_end(self) -> None:
        for name, values in self.done.items():
            finite = [v for v in values if not math.isnan(v)]
            self.logger.record(name, float(np.mean(finite)) if finite else math.nan)

    def get_state(self) -> dict[str, Any]:
        return {
            "sums": None if self.sums is None else self.sums.copy(),
            "done": {k: list(v) for k, v in self.done.items()},
        }

    def set_state(self, state: dict[str, Any]) -> None:
        self.sums = None if state["sums"] is None else state["sums"].copy()
        self.done = {k: deque(v, maxlen=self.window) for k, v in state["done"].items()}


class ProgressCallback(BaseCallback):
    """Logs steps done, steps per second and the mean episode return every ``every`` steps,
    and calls ``on_progress(steps_done, budget, steps_per_s)`` at the end of every rollout
    (and once as a resumed run starts, with the steps it resumed from and a rate of 0.0).

    :param every: log interval in env steps
    :param label: prefix of each line (the cell's name)
    :param total: the training budget, for a percentage
    :param on_progress: the progress hook (steps per second since this process's training
        started, as SB3's ``time/fps``)
    """

    def __init__(
        self, every: int, label: str, total: int, on_progress: ProgressHook | None = None
    ) -> None:
        super().__init__()
        self.every, self.label, self.total = max(1, every), label, total
        self.on_progress = on_progress
        self._next = every
        self._t0 = time.perf_counter()
        self._start = 0

    def _on_training_start(self) -> None:
        self._t0 = time.perf_counter()
        self._start = self.num_timesteps
        self._next = (self.num_timesteps // self.every + 1) * self.every  # same after a resume
        if self.num_timesteps > 0 and self.on_progress is not None:  # a resumed run: where it is
            self.on_progress(int(self.num_timesteps), int(self.total), 0.0)

    def _rate(self) -> float:
        return (self.num_timesteps - self._start) / max(time.perf_counter() - self._t0, 1e-9)

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._next += self.every
            assert self.model.ep_info_buffer is not None  # made by SB3's _setup_learn
            returns = [ep["r"] for ep in self.model.ep_info_buffer]
            mean = f"{np.mean(returns):.1f}" if returns else "n/a"
            log.info(
                "%s: %d/%d steps (%.0f%%), %.0f steps/s, mean episode return %s",
                self.label,
                self.num_timesteps,
                self.total,
                100 * self.num_timesteps / self.total,
                self._rate(),
                mean,
            )
        return True

    def _on_rollout_end(self) -> None:
        if self.on_progress is not None:
            self.on_progress(int(self.num_timesteps), int(self.total), float(self._rate()))


class _Checkpointer(BaseCallback):
    """Saves the run's whole state at the first rollout start at or after every multiple of
    ``every`` steps (the rollout buffer has just been emptied there)."""

    def __init__(self, folder: Path, every: int, keep: int, capture: Callable[[], dict]) -> None:
        super().__init__()
        self.folder, self.every, self.keep, self.capture = folder, every, keep, capture
        self.next_due = every
        self.last: Path | None = None

    def _on_rollout_start(self) -> None:
        steps = self.num_timesteps
        if steps < self.next_due:
            return
        self.next_due = (steps // self.every + 1) * self.every  # before capture: it is state
        self.last = checkpoint.save(self.folder, steps, self.capture(), keep=self.keep)
        log.debug("checkpoint at %d steps: %s", steps, self.last)

    def _on_step(self) -> bool:
        return True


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


@dataclass
class TrainResult:
    """A trained model and what its training recorded.

    :param model: the PPO model
    :param vecnormalize: its VecNormalize (frozen: ``training = False``), or None
    :param resumed_from: the step the run resumed from (0 if it started fresh)
    :param learning_curve: one row per PPO iteration (see the module docstring)
    :param resumed_checkpoint: the checkpoint file it resumed from, or None
    :param selection: with model selection, the evaluation curve: one row per evaluation
        (``timesteps``, ``mean_return``, ``std_return`` (population std over the episodes),
        ``mean_length``, ``min_length``, ``n_terminated`` (episodes that ended by termination,
        not by the cap or the time limit), ``selected`` (True on the kept row only)); else None
    :param selection_episodes: with model selection, its episodes: one row per evaluation and
        seed (``timesteps``, ``eval_seed``, ``env_return``, ``length``, ``terminated``); else
        None
    :param selected_timesteps: with model selection, the step of the kept evaluation; else None
    :param final: with model selection, the final model's snapshot (``model`` and
        ``vecnormalize`` hold the selected one's); else None (``model`` is the final one)
    """

    model: BaseAlgorithm
    vecnormalize: VecNormalize | None
    resumed_from: int
    learning_curve: pd.DataFrame = field(default_factory=pd.DataFrame)
    resumed_checkpoint: Path | None = None
    selection: pd.DataFrame | None = None
    selection_episodes: pd.DataFrame | None = None
    selected_timesteps: int | None = None
    final: PolicySnapshot | None = None


def training_summary(result: TrainResult) -> dict[str, Any]:
    """What a training node's manifest says of how it trained (and whether it resumed)."""
    checkpoint = result.resumed_checkpoint
    return {
        "num_timesteps": int(result.model.num_timesteps),
        "resumed": result.resumed_from > 0,
        "resumed_from": result.resumed_from,
        "resumed_checkpoint": None if checkpoint is None else checkpoint.name,
    }


def selection_of(params: SelectionParams | None) -> Selection | None:
    """The :class:`Selection` of an expert node's selection parameters (None: none)."""
    if params is None:
        return None
    return Selection(every=params.every, seeds=tuple(params.seeds), max_steps=params.max_steps)


def write_expert(result: TrainResult, budget: int, out: ArtifactWriter) -> dict[str, Any]:
    """Write a trained expert's artifact (the selected model, its VecNormalize statistics,
    the learning curve and the selection tables); return the node's summary."""
    result.model.save(out.file("model.zip"))  # the selected policy, with selection
    if result.vecnormalize is not None:
        result.vecnormalize.save(str(out.file("vecnormalize.pkl")))
    out.write_table("learning_curve", result.learning_curve)
    summary = {"source": "trained", "budget": budget, **training_summary(result)}
    if result.selection is not None and result.selection_episodes is not None:
        out.write_table("selection", result.selection)
        out.write_table("selection_episodes", result.selection_episodes)
        kept = result.selection[result.selection["selected"]].iloc[0]
        summary |= {
            "selected_timesteps": result.selected_timesteps,
            "selected_mean_return": float(kept["mean_return"]),
            "selected_mean_length": float(kept["mean_length"]),
            "selected_min_length": int(kept["min_length"]),
            "final_mean_return": float(result.selection["mean_return"].iloc[-1]),
            "n_evaluations": len(result.selection),
        }
    return summary


def latest_checkpoint(folder: Path) -> tuple[int, Path] | None:
    """The (steps, path) of the newest checkpoint in ``folder``, if any."""
    return checkpoint.latest(folder)


def make_vec_env(
    make_env: Callable[[], gym.Env], normalize: bool, norm_reward: bool, gamma: float = 0.99
) -> VecEnv:
    """One env in ``DummyVecEnv`` and ``VecMonitor``, and ``VecNormalize`` if ``normalize``.

    :param gamma: the discount of the returns whose running variance scales the rewards
        (``norm_reward``): the algorithm's own, as RL Baselines3 Zoo sets it
    """
    venv: VecEnv = VecMonitor(DummyVecEnv([make_env]))
    if normalize:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=norm_reward, gamma=gamma)
    return venv


def ppo_gamma(hyperparameters: dict[str, Any]) -> float:
    """The discount PPO trains with: ``hyperparameters["gamma"]``, else SB3 PPO's default.

    Example:
        >>> ppo_gamma({"gamma": 0.95}), ppo_gamma({})
        (0.95, 0.99)
    """
    default = inspect.signature(PPO.__init__).parameters["gamma"].default
    return float(hyperparameters.get("gamma", default))


def _describe(value: Any) -> str:
    """A stable text for a hyperparameter JSON cannot write (a class such as ``nn.ReLU``, a
    schedule function): its qualified name, not a repr with a memory address."""
    name = getattr(value, "__qualname__", None)
    if name is not None:
        return f"{getattr(value, '__module__', '')}.{name}"
    return repr(value)


def _tensorboard_dir(root: str, name: str) -> str:
    try:
        from torch.utils.tensorboard import SummaryWriter  # noqa: F401
    except ImportError:
        raise PosekitError(
            "TensorBoard logs were asked for (tensorboard_log) but the tensorboard package is "
            "not installed: pip install tensorboard"
        ) from None
    from stable_baselines3.common.utils import get_latest_run_id

    return str(Path(root) / f"{name}_{get_latest_run_id(root, name) + 1}")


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
    checkpoint_keep: int = 2,
    log_every: int = 10_000,
    label: str = "ppo",
    torch_threads: int = 1,
    callbacks: list[BaseCallback] | None = None,
    on_progress: ProgressHook | None = None,
    tensorboard_log: str | None = None,
    tb_log_name: str | None = None,
    selection: Selection | None = None,
) -> TrainResult:
    """Train SB3 PPO (``MlpPolicy``) for ``total_timesteps`` env steps, resuming exactly from
    the newest checkpoint in ``checkpoint_dir`` if there is one (see the module docstring).

    :param make_env: builds one env (the pose-reward wrapper for a cell, the plain env for an
        expert); it must build the same env every time for a resume to be exact
    :param hyperparameters: PPO keyword arguments (n_steps, batch_size, ..., policy_kwargs)
    :param normalize: wrap in ``VecNormalize`` (observations; rewards too if ``norm_reward``,
        scaled by the running std of returns discounted with PPO's own ``gamma``)
    :param checkpoint_dir: where checkpoints go; the newest one found here is resumed from
    :param checkpoint_every: checkpoint interval in env steps, rounded up to whole rollouts
        (0: no checkpoints)
    :param checkpoint_keep: how many of the newest checkpoints to keep (0: all)
    :param log_every: interval of the progress log lines, in env steps
    :param torch_threads: torch intra-op threads; 1 per worker process (more threads per
        process slow PPO on a small machine: docs/performance.md)
    :param callbacks: more SB3 callbacks, called after posekit's own
    :param on_progress: called as ``on_progress(steps_done, budget, steps_per_s)`` at the end
        of every rollout, and once as a resumed run starts (``steps_done`` = the checkpoint's
        steps, ``steps_per_s`` = 0.0); the rate is this process's since its training started
    :param tensorboard_log: a folder for SB3's TensorBoard logs (needs ``tensorboard``); the
        run goes to ``{tensorboard_log}/{tb_log_name}_{N}``, the same folder after a resume
    :param tb_log_name: the TensorBoard run's name (default: ``label``)
    :param selection: evaluate periodically and return the best model instead of the final
        one (see :class:`Selection` and the module docstring): ``model`` and ``vecnormalize``
        are then the kept candidate's, ``selection``, ``selection_episodes``,
        ``selected_timesteps`` and ``final`` say what was evaluated and kept. Evaluations
        are logged, one line each
    :raises PosekitError: if PPO diverges, if a checkpoint is of another run, or if TensorBoard
        logs are asked for without tensorboard installed
    """
    torch.set_num_threads(torch_threads)
    identity = {
        "budget": int(total_timesteps),
        "seed": int(seed),
        "normalize": bool(normalize),
        "norm_reward": bool(norm_reward),
        "hyperparameters": json.dumps(hyperparameters, sort_keys=True, default=_describe),
    }
    if selection is not None:  # (absent otherwise: checkpoints taken before it still resume)
        identity["selection"] = selection.identity()
    found = checkpoint.load_latest(checkpoint_dir) if checkpoint_dir is not None else None
    saved_path, saved = found if found is not None else (None, None)
    if saved is not None and saved["identity"] != identity:
        raise PosekitError(
            f"{label}: checkpoint {saved_path} is of another run ({saved['identity']}); this run "
            f"is {identity}. Remove {checkpoint_dir} to start over"
        )
    tb_dir = None
    if tensorboard_log is not None:
        tb_dir = _tensorboard_dir(tensorboard_log, tb_log_name or label)
        if saved is not None and saved.get("tensorboard_dir"):
            tb_dir = saved["tensorboard_dir"]  # the same TensorBoard run goes on

    venv = make_vec_env(make_env, normalize, norm_reward, ppo_gamma(hyperparameters))
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **hyperparameters)
    curve = LearningCurve()
    outputs: list[KVWriter] = [curve]
    if tb_dir is not None:
        outputs.append(make_output_format("tensorboard", tb_dir))
    logger = Logger(folder=tb_dir, output_formats=outputs)
    model.set_logger(logger)
    returns = _EpisodeReturns(model._stats_window_size)
    progress = ProgressCallback(log_every, label, total_timesteps, on_progress)

    def capture() -> dict[str, Any]:
        return {
            "identity": identity,
            "model": checkpoint.model_state(model),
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
            "tensorboard_dir": tb_dir,
            # last, so that nothing above can draw from a generator after it is read
            "rng": checkpoint.global_rng_state(),
        }

    selector = None if selection is None else Selector(selection, make_env, label)
    checkpointer = None
    if checkpoint_dir is not None and checkpoint_every > 0:
        checkpointer = _Checkpointer(
            Path(checkpoint_dir), checkpoint_every, checkpoint_keep, capture
        )

    resumed_from = 0
    if saved is not None:
        checkpoint.set_model_state(model, saved["model"])
        checkpoint.set_vec_env_state(model.get_env(), saved["venv"])
        logger.name_to_value.update(saved["logger"]["values"])
        logger.name_to_count.update(saved["logger"]["counts"])
        logger.name_to_excluded.update(saved["logger"]["excluded"])
        curve.set_state(saved["learning_curve"])
        returns.set_state(saved["episode_returns"])
        if checkpointer is not None and saved["checkpointer"] is not None:
            checkpointer.next_due = saved["checkpointer"]["next_due"]
        if selector is not None:
            selector.set_state(saved["selection"])
        checkpoint.set_global_rng_state(saved["rng"])
        resumed_from = model.num_timesteps
        log.info("%s: resuming exactly from %s at %d steps", label, saved_path, resumed_from)

    chain: list[BaseCallback] = [returns, progress]
    if selector is not None:  # before the checkpointer: a checkpoint holds this evaluation
        chain.append(selector)
    if checkpointer is not None:
        chain.append(checkpointer)
    chain.extend(callbacks or [])
    remaining = total_timesteps - model.num_timesteps
    if remaining > 0:
        try:
            model.learn(remaining, callback=CallbackList(chain), reset_num_timesteps=saved is None)
        except ValueError as exc:  # torch refuses a Normal whose mean became NaN or inf
            if "invalid values" not in str(exc):
                raise
            first = str(exc).splitlines()[0]
            raise PosekitError(
                f"PPO diverged at step {model.num_timesteps}: the policy's outputs are not "
                f"finite (ValueError: {first})"
            ) from None
    # the last update's losses, which SB3 never dumps: into the learning curve only
    # (TensorBoard keeps SB3's own convention, update i's values at rollout i + 1's step)
    for key in logger.name_to_value:
        logger.name_to_excluded[key] = ("tensorboard",)
    logger.dump(step=model.num_timesteps)
    curve.finish()
    logger.close()
    result = TrainResult(
        model,
        model.get_vec_normalize_env(),
        resumed_from,
        curve.table(),
        saved_path,
    )
    if selector is not None:
        steps = int(model.num_timesteps)
        if not selector.rows or selector.rows[-1]["timesteps"] != steps:
            selector.evaluate(model, steps)  # the final model
        assert selector.best is not None
        result.final = PolicySnapshot.take(model, steps)
        selector.best.apply(model)
        result.selection, result.selection_episodes = selector.tables()
        result.selected_timesteps = selector.best.timesteps
        log.info(
            "%s: kept the model of %d steps (mean return %.1f over %d evaluation episodes)",
            label,
            selector.best.timesteps,
            selector.best_return,
            len(selector.selection.seeds),
        )
    if result.vecnormalize is not None:
        result.vecnormalize.training = False
    return result
