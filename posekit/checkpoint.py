"""Exact training checkpoints: the files, and the state of everything that decides a run.

A checkpoint is one file, ``checkpoint_{steps:012d}.pt`` (``torch.save`` of a dict), written
to a temporary name in the same folder, flushed to disk and renamed into place
(:func:`save`): a process killed while saving leaves at most a ``.tmp`` file, never a file
under a checkpoint's name that is not whole. :func:`drop_partial` removes those leftovers.

What it holds is assembled by :mod:`posekit.training` from the pieces here:

- :func:`env_state` / :func:`set_env_state`: one gymnasium env through its wrapper chain:
  MuJoCo's whole ``MjData`` (state and every derived quantity, copied back in place with
  ``mj_copyData`` so views into it such as the pose-reward wrapper's ``xpos`` stay valid),
  the env's ``np_random``, its spaces' generators, ``TimeLimit``'s step count, the order and
  passive-checker flags, and the state of any wrapper with ``get_state()``/``set_state()``
  (the pose-reward wrapper: episode and step index, last keypoints, the corruption episode's
  generators and hold memory);
- :func:`vec_env_state` / :func:`set_vec_env_state`: ``DummyVecEnv`` (its buffers and pending
  seeds), ``VecMonitor`` (running episode returns and lengths) and ``VecNormalize`` (running
  statistics and discounted returns), and every sub-env;
- :func:`model_state` / :func:`set_model_state`: SB3 PPO's parameters, optimiser state and
  loop state (``num_timesteps``, last observation and episode starts, the episode-info
  buffers, the schedules' progress, the update count);
- :func:`global_rng_state` / :func:`set_global_rng_state`: torch's, numpy's and Python's
  global generators.

A checkpoint is read without running anything it names: through torch's ``weights_only``
loader, which admits numpy's arrays, dtypes and scalars and SB3's ``RunningMeanStd`` besides
torch's own types (:func:`load`), and MuJoCo's state through an unpickler that admits
``MjData`` and nothing else. A file that names anything more is refused.
"""

from __future__ import annotations

import copy
import io
import logging
import os
import pickle
import random
import re
import zlib
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym
import numpy as np
import torch

from posekit.errors import PosekitError

if TYPE_CHECKING:
    from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

__all__ = [
    "FORMAT",
    "checkpoint_path",
    "save",
    "load",
    "latest",
    "load_latest",
    "drop_partial",
    "env_state",
    "set_env_state",
    "vec_env_state",
    "set_vec_env_state",
    "loop_state",
    "set_loop_state",
    "model_state",
    "set_model_state",
    "global_rng_state",
    "set_global_rng_state",
]

log = logging.getLogger(__name__)

#: version of the checkpoint contents; a file of another version is not resumed from
FORMAT = 2

_NAME = re.compile(r"^checkpoint_(\d+)\.pt$")
_TEMP = re.compile(r"^\.checkpoint_\d+\.pt\.tmp")
# what SB3's CheckpointCallback writes (docs/architecture.md); never resumable by this code
_LEGACY = re.compile(r"^ppo_(vecnormalize_)?\d+_steps\.(zip|pkl)$")


# -- files -----------------------------------------------------------------------------
def checkpoint_path(folder: Path, steps: int) -> Path:
    """Where the checkpoint taken at ``steps`` env steps lives in ``folder``."""
    return Path(folder) / f"checkpoint_{int(steps):012d}.pt"


def save(folder: Path, steps: int, state: dict[str, Any], keep: int = 0) -> Path:
    """Write ``state`` as the checkpoint at ``steps``, atomically; returns its path.

    :param keep: if > 0, then remove all but the newest ``keep`` checkpoints afterwards
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    final = checkpoint_path(folder, steps)
    temp = folder / f".{final.name}.tmp{os.getpid()}"
    with open(temp, "wb") as f:
        torch.save({"format": FORMAT, "steps": int(steps), **state}, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(temp, final)
    if keep > 0:
        for _, old in sorted(_checkpoints(folder))[:-keep]:
            old.unlink(missing_ok=True)
    return final


def _numeric_globals() -> list[Any]:
    """What a checkpoint may construct besides torch's own types: numpy's arrays, dtypes and
    scalars (the env and loop state hold them) and SB3's running statistics (VecNormalize's),
    each rebuilt from its fields without running its code."""
    from numpy._core import multiarray
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    dtypes = [
        c for c in vars(np.dtypes).values() if isinstance(c, type) and issubclass(c, np.dtype)
    ]
    return [
        np.ndarray,
        np.dtype,
        *dtypes,
        multiarray._reconstruct,
        multiarray.scalar,
        RunningMeanStd,
    ]


def load(path: Path) -> dict[str, Any]:
    """Read a checkpoint through torch's ``weights_only`` loader; a file that names anything
    :func:`_numeric_globals` does not admit is refused with a :class:`PosekitError`."""
    try:
        with torch.serialization.safe_globals(_numeric_globals()):
            state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        named = re.search(r"GLOBAL (\S+)|but got <class '([^']+)'>", str(exc))
        what = next(filter(None, named.groups())) if named else "what torch's safe loader refuses"
        raise PosekitError(f"{path}: it names {what}, which a checkpoint never holds") from exc
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise PosekitError(f"{path} is not a posekit checkpoint of format {FORMAT}")
    return state


def _checkpoints(folder: Path) -> list[tuple[int, Path]]:
    if not Path(folder).is_dir():
        return []
    return [(int(m.group(1)), p) for p in Path(folder).iterdir() if (m := _NAME.match(p.name))]


def latest(folder: Path) -> tuple[int, Path] | None:
    """The (steps, path) of the newest checkpoint in ``folder``, if any."""
    found = _checkpoints(folder)
    return max(found) if found else None


def load_latest(folder: Path) -> tuple[Path, dict[str, Any]] | None:
    """The newest checkpoint in ``folder`` that reads back, as (path, state); None if none.

    Files are renamed into place only once whole, so a newest file that does not read is
    damaged some other way (a full disk, a copy cut short): it is removed with a warning and
    the next older one is tried.
    """
    for _, path in sorted(_checkpoints(folder), reverse=True):
        try:
            return path, load(path)
        except Exception as exc:  # noqa: BLE001 - any unreadable file is skipped the same way
            log.warning("removing checkpoint %s, which does not read back: %s", path, exc)
            path.unlink(missing_ok=True)
    return None


def drop_partial(folder: Path) -> list[Path]:
    """Remove what a killed run can leave in a checkpoint folder; returns what it removed.

    That is the temporary file of a save cut short (``.checkpoint_*.pt.tmp*``), and the SB3
    zips and VecNormalize pickles of SB3's ``CheckpointCallback`` (``ppo_*_steps.zip``,
    ``ppo_vecnormalize_*_steps.pkl``; docs/architecture.md), which this code never resumes
    from. Complete checkpoints are kept (they are whole by construction, see :func:`save`).
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    for path in sorted(folder.iterdir()):
        if _TEMP.match(path.name) or _LEGACY.match(path.name):
            log.warning("removing a partial or outdated checkpoint file: %s", path)
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


# -- generators --------------------------------------------------------------------------
def _rng_state(rng: np.random.Generator | None) -> Mapping[str, Any] | None:
    return None if rng is None else rng.bit_generator.state


def _set_rng_state(rng: np.random.Generator, state: Mapping[str, Any]) -> None:
    rng.bit_generator.state = state


def _space_state(space: gym.Space) -> Mapping[str, Any] | None:
    return _rng_state(getattr(space, "_np_random", None))


def _set_space_state(space: gym.Space, state: Mapping[str, Any] | None) -> None:
    if state is None:
        # gymnasium types it a Generator, but None is an unseeded space's (seeded on first use)
        space._np_random = None  # type: ignore[assignment]
    else:
        _set_rng_state(space.np_random, state)


def global_rng_state() -> dict[str, Any]:
    """torch's, numpy's and Python's global generators (SB3 draws actions and minibatches
    from torch's and numpy's)."""
    numpy_state = np.random.get_state()  # noqa: NPY002 - the legacy global one SB3 uses
    return {"torch": torch.get_rng_state(), "numpy": numpy_state, "python": random.getstate()}


def set_global_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    random.setstate(state["python"])


# -- one gymnasium env -------------------------------------------------------------------
# plain attributes of gymnasium's own wrappers that change as an env runs
_WRAPPER_FIELDS: dict[type, tuple[str, ...]] = {
    gym.wrappers.TimeLimit: ("_elapsed_steps",),
    gym.wrappers.OrderEnforcing: ("_has_reset",),
    gym.wrappers.PassiveEnvChecker: (
        "checked_reset",
        "checked_step",
        "checked_render",
        "close_called",
        "checked_data_reuse",
        "_previous_data",
    ),
}


def _layers(env: gym.Env) -> list[gym.Env]:
    layers = [env]
    while isinstance(layers[-1], gym.Wrapper):
        layers.append(layers[-1].env)
    return layers


def _layer_state(layer: gym.Env) -> dict[str, Any]:
    fields = _WRAPPER_FIELDS.get(type(layer))
    if fields is not None:
        return {name: copy.deepcopy(getattr(layer, name)) for name in fields}
    if isinstance(layer, gym.Wrapper):
        if callable(getattr(type(layer), "get_state", None)):
            # a wrapper of posekit's (PoseRewardWrapper): its own get_state, checked just above
            return layer.get_state()  # type: ignore[attr-defined]
        raise PosekitError(
            f"cannot checkpoint wrapper {type(layer).__name__} exactly: give it get_state() "
            "and set_state()"
        )
    return _base_state(layer)


def _base_state(env: gym.Env) -> dict[str, Any]:
    data = getattr(env, "data", None)
    try:
        import mujoco
    except ImportError:  # pragma: no cover - mujoco is a dependency
        mujoco = None
    if mujoco is None or not isinstance(data, mujoco.MjData):
        raise PosekitError(
            f"cannot checkpoint {type(env).__name__} exactly: only MuJoCo envs are supported"
        )
    return {
        # all of MjData, derived quantities included (Humanoid's step reads the centre of
        # mass that the previous step computed); the pickle holds the model too, hence zlib
        "mjdata": zlib.compress(pickle.dumps(data), 1),
        # solver diagnostics, which MjData's pickle leaves out (they never feed the physics)
        "diagnostics": {
            name: np.array(getattr(data, name))
            for name in ("solver_niter", "solver_nnz", "solver_fwdinv")
        },
        "np_random": _rng_state(env._np_random),
        "np_random_seed": getattr(env, "_np_random_seed", None),
        "action_space": _space_state(env.action_space),
        "observation_space": _space_state(env.observation_space),
    }


class _MjDataUnpickler(pickle.Unpickler):
    """Reads the pickle of one ``MjData`` and refuses any other global."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) == ("mujoco._structs", "MjData"):
            return super().find_class(module, name)
        raise PosekitError(
            f"a checkpoint's MuJoCo state names {module}.{name}, where it holds MjData only"
        )


def _set_base_state(env: gym.Env, state: dict[str, Any]) -> None:
    import mujoco

    base = cast("MujocoEnv", env)  # _base_state checked that it is one
    saved = _MjDataUnpickler(io.BytesIO(zlib.decompress(state["mjdata"]))).load()
    mujoco.mj_copyData(base.data, base.model, saved)
    for name, value in state["diagnostics"].items():
        getattr(base.data, name)[...] = value
    if state["np_random"] is None:
        env._np_random = None
    else:
        _set_rng_state(env.np_random, state["np_random"])
    env._np_random_seed = state["np_random_seed"]
    _set_space_state(env.action_space, state["action_space"])
    _set_space_state(env.observation_space, state["observation_space"])


def env_state(env: gym.Env) -> list[dict[str, Any]]:
    """The state of ``env`` and of every wrapper around it, outermost first, copied."""
    return [_layer_state(layer) for layer in _layers(env)]


def set_env_state(env: gym.Env, state: list[dict[str, Any]]) -> None:
    """Put an env built the same way back in a state :func:`env_state` returned."""
    layers = _layers(env)
    if len(layers) != len(state):
        raise PosekitError(
            f"the checkpoint's env has {len(state)} layers but this one has {len(layers)}"
        )
    _set_base_state(layers[-1], state[-1])  # the physics first: wrappers may read it
    for layer, saved in zip(reversed(layers[:-1]), reversed(state[:-1]), strict=True):
        fields = _WRAPPER_FIELDS.get(type(layer))
        if fields is not None:
            for name in fields:
                setattr(layer, name, copy.deepcopy(saved[name]))
        else:
            layer.set_state(saved)


# -- SB3 vector envs ---------------------------------------------------------------------
def vec_env_state(venv: Any) -> list[dict[str, Any]]:
    """The state of an SB3 ``VecNormalize`` / ``VecMonitor`` / ``DummyVecEnv`` stack, copied.

    Wall-clock fields (``VecMonitor.t_start``) are left out: they decide nothing.
    """
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    layers: list[dict[str, Any]] = []
    while True:
        if isinstance(venv, VecNormalize):
            layers.append(
                {
                    "type": "VecNormalize",
                    "obs_rms": copy.deepcopy(venv.obs_rms),
                    "ret_rms": copy.deepcopy(venv.ret_rms),
                    "returns": venv.returns.copy(),
                    "old_obs": copy.deepcopy(venv.old_obs),
                    "old_reward": copy.deepcopy(venv.old_reward),
                    "training": venv.training,
                }
            )
        elif isinstance(venv, VecMonitor):
            layers.append(
                {
                    "type": "VecMonitor",
                    "episode_returns": venv.episode_returns.copy(),
                    "episode_lengths": venv.episode_lengths.copy(),
                    "episode_count": venv.episode_count,
                }
            )
        elif isinstance(venv, DummyVecEnv):
            layers.append(
                {
                    "type": "DummyVecEnv",
                    "buf_obs": copy.deepcopy(venv.buf_obs),
                    "buf_dones": venv.buf_dones.copy(),
                    "buf_rews": venv.buf_rews.copy(),
                    "buf_infos": copy.deepcopy(venv.buf_infos),
                    "reset_infos": copy.deepcopy(venv.reset_infos),
                    "seeds": list(venv._seeds),
                    "options": copy.deepcopy(venv._options),
                    "envs": [env_state(env) for env in venv.envs],
                }
            )
            return layers
        else:
            raise PosekitError(f"cannot checkpoint vector env {type(venv).__name__} exactly")
        venv = venv.venv


def set_vec_env_state(venv: Any, state: list[dict[str, Any]]) -> None:
    """Put a vector env stack built the same way back in a state :func:`vec_env_state`
    returned."""
    for saved in state:
        if type(venv).__name__ != saved["type"]:
            raise PosekitError(
                f"the checkpoint's vector env has {saved['type']} where this one has "
                f"{type(venv).__name__}"
            )
        if saved["type"] == "VecNormalize":
            venv.obs_rms = copy.deepcopy(saved["obs_rms"])
            venv.ret_rms = copy.deepcopy(saved["ret_rms"])
            venv.returns = saved["returns"].copy()
            venv.old_obs = copy.deepcopy(saved["old_obs"])
            venv.old_reward = copy.deepcopy(saved["old_reward"])
            venv.training = saved["training"]
        elif saved["type"] == "VecMonitor":
            venv.episode_returns = saved["episode_returns"].copy()
            venv.episode_lengths = saved["episode_lengths"].copy()
            venv.episode_count = saved["episode_count"]
        else:
            if len(venv.envs) != len(saved["envs"]):
                raise PosekitError("the checkpoint has a different number of envs")
            for key, value in saved["buf_obs"].items():
                venv.buf_obs[key][...] = value
            venv.buf_dones[...] = saved["buf_dones"]
            venv.buf_rews[...] = saved["buf_rews"]
            venv.buf_infos = copy.deepcopy(saved["buf_infos"])
            venv.reset_infos = copy.deepcopy(saved["reset_infos"])
            venv._seeds = list(saved["seeds"])
            venv._options = copy.deepcopy(saved["options"])
            for env, env_saved in zip(venv.envs, saved["envs"], strict=True):
                set_env_state(env, env_saved)
            return
        venv = venv.venv


# -- the SB3 model -------------------------------------------------------------------------
def loop_state(model: Any) -> dict[str, Any]:
    """SB3's loop state of any algorithm, copied: the step and episode counts, the schedules'
    progress, the last observation and episode starts, the episode-info buffers and the
    spaces' generators."""
    return {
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
        "stats_window_size": model._stats_window_size,
        "action_space": _space_state(model.action_space),
        "observation_space": _space_state(model.observation_space),
    }


def set_loop_state(model: Any, state: dict[str, Any]) -> None:
    """Put back the loop state :func:`loop_state` returned (in ``state``)."""
    model.num_timesteps = state["num_timesteps"]
    model._total_timesteps = state["total_timesteps"]
    model._episode_num = state["episode_num"]
    model._n_updates = state["n_updates"]
    model._current_progress_remaining = state["current_progress_remaining"]
    model._last_obs = copy.deepcopy(state["last_obs"])
    model._last_episode_starts = copy.deepcopy(state["last_episode_starts"])
    model._last_original_obs = copy.deepcopy(state["last_original_obs"])
    window = state["stats_window_size"]
    model.ep_info_buffer = (
        None
        if state["ep_info_buffer"] is None
        else deque(copy.deepcopy(state["ep_info_buffer"]), maxlen=window)
    )
    model.ep_success_buffer = (
        None
        if state["ep_success_buffer"] is None
        else deque(copy.deepcopy(state["ep_success_buffer"]), maxlen=window)
    )
    _set_space_state(model.action_space, state["action_space"])
    _set_space_state(model.observation_space, state["observation_space"])


def model_state(model: Any) -> dict[str, Any]:
    """PPO's parameters, optimiser state and loop state, copied (take it between rollouts:
    the rollout buffer is not part of it)."""
    return {
        "policy": copy.deepcopy(model.policy.state_dict()),
        "optimizer": copy.deepcopy(model.policy.optimizer.state_dict()),
        **loop_state(model),
    }


def set_model_state(model: Any, state: dict[str, Any]) -> None:
    """Put a PPO built with the same arguments back in a state :func:`model_state` returned
    (then ``learn(budget - num_timesteps, reset_num_timesteps=False)`` goes on from it)."""
    model.policy.load_state_dict(state["policy"])
    model.policy.optimizer.load_state_dict(state["optimizer"])
    set_loop_state(model, state)
