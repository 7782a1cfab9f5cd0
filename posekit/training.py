"""PPO training with Stable-Baselines3 (SPEC section 6): experts and pose-reward cells.

One ``DummyVecEnv`` in ``VecMonitor`` (and ``VecNormalize`` for observation normalisation
where asked), SB3 ``PPO("MlpPolicy")`` on CPU, one torch thread.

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
"""

from __future__ import annotations

import copy
import json
import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import KVWriter, Logger, make_output_format
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize

from posekit import checkpoint
from posekit.errors import PosekitError

__all__ = [
    "TrainResult",
    "train_ppo",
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

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, Any], step: int = 0):
        values = {k: _plain(v) for k, v in key_values.items() if _is_scalar(v)}
        train = {k: v for k, v in values.items() if k.startswith("train/")}
        if train and self.pending is not None:  # the previous iteration's update
            self.pending.update(train)
        if "time/total_timesteps" in values:  # a rollout's dump (SB3's dump_logs)
            if self.pending is not None:
                self.rows.append(self.pending)
            rollout = {k: v for k, v in values.items()
                       if not k.startswith("train/") and k != "time/iterations"}  # fmt: skip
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
        return {"sums": None if self.sums is None else self.sums.copy(),
                "done": {k: list(v) for k, v in self.done.items()}}  # fmt: skip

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
            returns = [ep["r"] for ep in self.model.ep_info_buffer]
            mean = f"{np.mean(returns):.1f}" if returns else "n/a"
            log.info(
                "%s: %d/%d steps (%.0f%%), %.0f steps/s, mean episode return %s",
                self.label, self.num_timesteps, self.total,
                100 * self.num_timesteps / self.total, self._rate(), mean,
            )  # fmt: skip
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


@dataclass
class TrainResult:
    """A trained model and what its training recorded.

    :param model: the PPO model
    :param vecnormalize: its VecNormalize (frozen: ``training = False``), or None
    :param resumed_from: the step the run resumed from (0 if it started fresh)
    :param learning_curve: one row per PPO iteration (see the module docstring)
    :param resumed_checkpoint: the checkpoint file it resumed from, or None
    """

    model: PPO
    vecnormalize: VecNormalize | None
    resumed_from: int
    learning_curve: pd.DataFrame = field(default_factory=pd.DataFrame)
    resumed_checkpoint: Path | None = None


def latest_checkpoint(folder: Path) -> tuple[int, Path] | None:
    """The (steps, path) of the newest checkpoint in ``folder``, if any."""
    return checkpoint.latest(folder)


def make_vec_env(make_env: Callable[[], gym.Env], normalize: bool, norm_reward: bool) -> VecEnv:
    venv: VecEnv = VecMonitor(DummyVecEnv([make_env]))
    if normalize:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=norm_reward)
    return venv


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
) -> TrainResult:
    """Train SB3 PPO (``MlpPolicy``) for ``total_timesteps`` env steps, resuming exactly from
    the newest checkpoint in ``checkpoint_dir`` if there is one (see the module docstring).

    :param make_env: builds one env (the pose-reward wrapper for a cell, the plain env for an
        expert); it must build the same env every time for a resume to be exact
    :param hyperparameters: PPO keyword arguments (n_steps, batch_size, ..., policy_kwargs)
    :param normalize: wrap in ``VecNormalize`` (observations; rewards too if ``norm_reward``)
    :param checkpoint_dir: where checkpoints go; the newest one found here is resumed from
    :param checkpoint_every: checkpoint interval in env steps, rounded up to whole rollouts
        (0: no checkpoints)
    :param checkpoint_keep: how many of the newest checkpoints to keep (0: all)
    :param log_every: interval of the progress log lines, in env steps
    :param torch_threads: torch intra-op threads; 1 per worker process (more slows PPO on
        a loaded machine by an order of magnitude)
    :param callbacks: more SB3 callbacks, called after posekit's own
    :param on_progress: called as ``on_progress(steps_done, budget, steps_per_s)`` at the end
        of every rollout, and once as a resumed run starts (``steps_done`` = the checkpoint's
        steps, ``steps_per_s`` = 0.0); the rate is this process's since its training started
    :param tensorboard_log: a folder for SB3's TensorBoard logs (needs ``tensorboard``); the
        run goes to ``{tensorboard_log}/{tb_log_name}_{N}``, the same folder after a resume
    :param tb_log_name: the TensorBoard run's name (default: ``label``)
    :raises PosekitError: if PPO diverges, if a checkpoint is of another run, or if TensorBoard
        logs are asked for without tensorboard installed
    """
    torch.set_num_threads(torch_threads)
    identity = {"budget": int(total_timesteps), "seed": int(seed), "normalize": bool(normalize),
                "norm_reward": bool(norm_reward), "hyperparameters": json.dumps(
                    hyperparameters, sort_keys=True, default=_describe)}  # fmt: skip
    found = checkpoint.load_latest(checkpoint_dir) if checkpoint_dir is not None else None
    saved = found[1] if found is not None else None
    if saved is not None and saved["identity"] != identity:
        raise PosekitError(
            f"{label}: checkpoint {found[0]} is of another run ({saved['identity']}); this run "
            f"is {identity}. Remove {checkpoint_dir} to start over"
        )
    tb_dir = None
    if tensorboard_log is not None:
        tb_dir = _tensorboard_dir(tensorboard_log, tb_log_name or label)
        if saved is not None and saved.get("tensorboard_dir"):
            tb_dir = saved["tensorboard_dir"]  # the same TensorBoard run goes on

    venv = make_vec_env(make_env, normalize, norm_reward)
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **hyperparameters)
    curve = LearningCurve()
    outputs: list[KVWriter] = [curve]
    if tb_dir is not None:
        outputs.append(make_output_format("tensorboard", tb_dir))  # type: ignore[arg-type]
    logger = Logger(folder=tb_dir, output_formats=outputs)  # type: ignore[arg-type]
    model.set_logger(logger)
    returns = _EpisodeReturns(model._stats_window_size)
    progress = ProgressCallback(log_every, label, total_timesteps, on_progress)

    def capture() -> dict[str, Any]:
        return {
            "identity": identity,
            "model": checkpoint.model_state(model),
            "venv": checkpoint.vec_env_state(model.get_env()),
            "logger": {"values": copy.deepcopy(dict(logger.name_to_value)),
                       "counts": dict(logger.name_to_count),
                       "excluded": copy.deepcopy(dict(logger.name_to_excluded))},
            "learning_curve": curve.get_state(),
            "episode_returns": returns.get_state(),
            "checkpointer": {"next_due": checkpointer.next_due} if checkpointer else None,
            "tensorboard_dir": tb_dir,
            # last, so that nothing above can draw from a generator after it is read
            "rng": checkpoint.global_rng_state(),
        }  # fmt: skip

    checkpointer = None
    if checkpoint_dir is not None and checkpoint_every > 0:
        checkpointer = _Checkpointer(Path(checkpoint_dir), checkpoint_every, checkpoint_keep,
                                     capture)  # fmt: skip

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
        checkpoint.set_global_rng_state(saved["rng"])
        resumed_from = model.num_timesteps
        log.info("%s: resuming exactly from %s at %d steps", label, found[0], resumed_from)

    chain: list[BaseCallback] = [returns, progress]
    if checkpointer is not None:
        chain.append(checkpointer)
    chain.extend(callbacks or [])
    remaining = total_timesteps - model.num_timesteps
    if remaining > 0:
        try:
            model.learn(remaining, callback=CallbackList(chain),
                        reset_num_timesteps=saved is None)  # fmt: skip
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
    vecnormalize = model.get_vec_normalize_env()
    if vecnormalize is not None:
        vecnormalize.training = False
    return TrainResult(model, vecnormalize, resumed_from, curve.table(),
                       found[0] if found is not None else None)  # fmt: skip
