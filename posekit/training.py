"""Training with Stable-Baselines3: the loop every learner shares, and PPO (experts and
pose-reward cells).

One ``DummyVecEnv`` in ``VecMonitor`` (and ``VecNormalize`` for observation normalisation
where asked, and reward normalisation with the algorithm's own discount, as RL Baselines3
Zoo does), the algorithm's ``MlpPolicy`` on CPU, one torch thread (:func:`train`, with an
:class:`Algorithm`: :data:`PPO_ALGORITHM` here, SAC's in :mod:`posekit.offpolicy`). Its
learning curve and progress come from the callbacks of :mod:`posekit.callbacks`, the choice
of the model kept from :mod:`posekit.selection`.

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
evaluation, bit for bit on the same machine and library versions; tested with SIGKILL)."""

from __future__ import annotations

import copy
import inspect
import json
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import pandas as pd
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import KVWriter, Logger, make_output_format
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecMonitor, VecNormalize

from posekit import checkpoint
from posekit.callbacks import (
    LearningCurve,
    ProgressCallback,
    ProgressHook,
    _Checkpointer,
    _EpisodeReturns,
)
from posekit.errors import PosekitError
from posekit.selection import PolicySnapshot, Selection, Selector

if TYPE_CHECKING:
    from posekit.pipeline.params import SelectionParams

__all__ = [
    "Algorithm",
    "PPO_ALGORITHM",
    "selection_of",
    "TrainResult",
    "train",
    "train_ppo",
    "training_summary",
    "make_vec_env",
    "latest_checkpoint",
]

log = logging.getLogger(__name__)


@dataclass
class TrainResult:
    """A trained model and what its training recorded.

    :param model: the trained model
    :param vecnormalize: its VecNormalize (frozen: ``training = False``), or None
    :param resumed_from: the step the run resumed from (0 if it started fresh)
    :param learning_curve: one row per SB3 log dump (a PPO iteration; see the module
        docstring)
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


@dataclass(frozen=True)
class Algorithm:
    """What :func:`train` needs of one SB3 algorithm.

    :param name: its name in messages (``"PPO"``)
    :param build: ``build(venv, seed, hyperparameters)``, the model (``"MlpPolicy"``, CPU)
    :param gamma: the discount it trains with, from its hyperparameters (``VecNormalize``
        scales rewards by the running std of returns discounted with it)
    :param model_state: everything of the model a checkpoint holds
        (:func:`posekit.checkpoint.model_state` for PPO)
    :param set_model_state: puts a model built the same way back in such a state
    :param snapshot: a selection candidate of it
    :param progress: the progress callback
    :param identity: entries of a checkpoint's identity besides the run's arguments
    """

    name: str
    build: Callable[[VecEnv, int, dict[str, Any]], BaseAlgorithm]
    gamma: Callable[[dict[str, Any]], float]
    model_state: Callable[[BaseAlgorithm], dict[str, Any]]
    set_model_state: Callable[[BaseAlgorithm, dict[str, Any]], None]
    snapshot: type[PolicySnapshot] = PolicySnapshot
    progress: type[ProgressCallback] = ProgressCallback
    identity: dict[str, Any] = field(default_factory=dict)


def _build_ppo(venv: VecEnv, seed: int, hyperparameters: dict[str, Any]) -> BaseAlgorithm:
    return PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **hyperparameters)


#: SB3 PPO, the method's learner for experts and cells
PPO_ALGORITHM = Algorithm(
    "PPO", _build_ppo, ppo_gamma, checkpoint.model_state, checkpoint.set_model_state
)


def train_ppo(
    make_env: Callable[[], gym.Env],
    total_timesteps: int,
    seed: int,
    hyperparameters: dict[str, Any],
    **options: Any,
) -> TrainResult:
    """Train SB3 PPO (``MlpPolicy``) for ``total_timesteps`` env steps, resuming exactly from
    the newest checkpoint in ``checkpoint_dir`` if there is one: :func:`train` with
    :data:`PPO_ALGORITHM` (its keyword arguments in ``options``)."""
    options.setdefault("label", "ppo")
    return train(PPO_ALGORITHM, make_env, total_timesteps, seed, hyperparameters, **options)


def train(
    algorithm: Algorithm,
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
    label: str = "train",
    torch_threads: int = 1,
    callbacks: list[BaseCallback] | None = None,
    on_progress: ProgressHook | None = None,
    tensorboard_log: str | None = None,
    tb_log_name: str | None = None,
    selection: Selection | None = None,
) -> TrainResult:
    """Train ``algorithm`` for ``total_timesteps`` env steps, resuming exactly from
    the newest checkpoint in ``checkpoint_dir`` if there is one (see the module docstring).

    :param make_env: builds one env (the pose-reward wrapper for a cell, the plain env for an
        expert); it must build the same env every time for a resume to be exact
    :param hyperparameters: the algorithm's keyword arguments (PPO's n_steps, batch_size,
        ..., policy_kwargs)
    :param normalize: wrap in ``VecNormalize`` (observations; rewards too if ``norm_reward``,
        scaled by the running std of returns discounted with the algorithm's ``gamma``)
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
    :raises PosekitError: if training diverges, if a checkpoint is of another run, or if TensorBoard
        logs are asked for without tensorboard installed
    """
    torch.set_num_threads(torch_threads)
    identity = {
        **algorithm.identity,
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

    venv = make_vec_env(make_env, normalize, norm_reward, algorithm.gamma(hyperparameters))
    model = algorithm.build(venv, seed, hyperparameters)
    curve = LearningCurve()
    outputs: list[KVWriter] = [curve]
    if tb_dir is not None:
        outputs.append(make_output_format("tensorboard", tb_dir))
    logger = Logger(folder=tb_dir, output_formats=outputs)
    model.set_logger(logger)
    returns = _EpisodeReturns(model._stats_window_size)
    progress = algorithm.progress(log_every, label, total_timesteps, on_progress)

    def capture() -> dict[str, Any]:
        return {
            "identity": identity,
            "model": algorithm.model_state(model),
            "venv": checkpoint.vec_env_state(model.get_env()),
            "logger": {
                "values": copy.deepcopy(dict(logger.name_to_value)),
                "counts": dict(logger.name_to_count),
                "excluded": copy.deepcopy(dict(logger.name_to_excluded)),
            },
            "learning_curve": curve.get_state(),
            "episode_returns": returns.get_state(),
            "progress": progress.get_state(),
            "checkpointer": {"next_due": checkpointer.next_due} if checkpointer else None,
            "selection": selector.get_state() if selector is not None else None,
            "tensorboard_dir": tb_dir,
            # last, so that nothing above can draw from a generator after it is read
            "rng": checkpoint.global_rng_state(),
        }

    selector = (
        None
        if selection is None
        else Selector(selection, make_env, label, snapshot=algorithm.snapshot)
    )
    checkpointer = None
    if checkpoint_dir is not None and checkpoint_every > 0:
        checkpointer = _Checkpointer(
            Path(checkpoint_dir), checkpoint_every, checkpoint_keep, capture
        )

    resumed_from = 0
    if saved is not None:
        algorithm.set_model_state(model, saved["model"])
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
                f"{algorithm.name} diverged at step {model.num_timesteps}: the policy's "
                f"outputs are not finite (ValueError: {first})"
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
        result.final = algorithm.snapshot.take(model, steps)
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


def selection_of(params: SelectionParams | None) -> Selection | None:
    """The :class:`Selection` of an expert node's selection parameters (None: none)."""
    if params is None:
        return None
    return Selection(every=params.every, seeds=tuple(params.seeds), max_steps=params.max_steps)
