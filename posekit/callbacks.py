"""The SB3 callbacks and logger output of posekit's training: learning curve, progress and
checkpoints.

SB3's own logger records it: :class:`LearningCurve` is an SB3 logger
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
"""

from __future__ import annotations

import copy
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import KVWriter

from posekit import checkpoint

__all__ = ["ProgressHook", "WALL_CLOCK_COLUMNS", "LearningCurve", "ProgressCallback"]

log = logging.getLogger(__name__)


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

    def get_state(self) -> dict[str, Any]:
        """What a checkpoint keeps of it (nothing: it derives its schedule from the step)."""
        return {}

    def set_state(self, state: dict[str, Any]) -> None:
        """Put back what :meth:`get_state` returned."""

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


#: ``on_progress(steps_done, budget, steps_per_s)``, called at the end of every rollout
ProgressHook = Callable[[int, int, float], None]
