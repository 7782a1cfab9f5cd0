"""Audit a pose reward before training: the dropout sweep on an expert's own rollouts.

``posekit sweep`` runs this: given an env and an expert (posekit's or a user's SB3 zip, with
optional VecNormalize statistics), it collects a reference from the expert (or takes one
given), rolls the expert out deterministically, and reports how well dropout-corrupted pose
rewards rank the expert's states like the clean reward. No PPO training: seconds to a minute.
"""

from __future__ import annotations

import json
import pickle
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import pandas as pd

from posekit.alignment import SWEEP_RATES, SWEEP_RULES, dropout_sweep
from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec
from posekit.policy import NormalizedPolicy, Policy
from posekit.reference import Reference, collect_reference
from posekit.rollout import rollout

__all__ = [
    "load_sb3_expert",
    "audit_reward",
    "check_vecnormalize",
    "check_expert_files",
    "read_statistics",
]


def check_sb3_zip(path: Path) -> None:
    if not Path(path).is_file():
        raise PosekitError(f"expert {str(path)!r} does not exist")
    if not zipfile.is_zipfile(path):
        raise PosekitError(f"expert {str(path)!r} is not an SB3 zip (not a zip file)")
    with zipfile.ZipFile(path) as z:
        missing = {"data", "policy.pth"} - set(z.namelist())
    if missing:
        raise PosekitError(f"expert {str(path)!r} is not an SB3 zip (no {', '.join(missing)})")


def _zip_observation_shape(path: Path) -> tuple[int, ...] | None:
    """The observation shape an SB3 zip records in its JSON ``data`` (no unpickling)."""
    with zipfile.ZipFile(path) as z:
        try:
            data = json.loads(z.read("data"))
        except ValueError:
            return None
    shape = data.get("observation_space", {}).get("_shape")
    return None if shape is None else tuple(shape)


class _Statistics:
    """Stands in for any stable-baselines3 class while reading VecNormalize statistics."""

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)


class _StatisticsUnpickler(pickle.Unpickler):
    """Reads a VecNormalize pickle without importing stable-baselines3 (or torch): its
    classes become :class:`_Statistics` records; numpy's arrays load as arrays."""

    def find_class(self, module: str, name: str) -> Any:
        if module.split(".")[0] == "stable_baselines3":
            return _Statistics
        return super().find_class(module, name)


def read_statistics(path: Path) -> Any:
    """VecNormalize statistics as plain records (``obs_rms.mean`` ...), for checking them.

    Still a pickle: numpy's reconstructors run, so only read files you trust.
    """
    with open(path, "rb") as f:
        return _StatisticsUnpickler(f).load()  # noqa: S301 - a file the user named


def check_expert_files(path: Path, env_id: str, vecnormalize: Path | None = None) -> None:
    """Raise unless ``path`` is an SB3 zip for ``env_id``'s observations and ``vecnormalize``
    (if given) holds statistics of that shape; imports neither torch nor stable-baselines3."""
    check_sb3_zip(path)
    keypoint_spec(env_id)
    expected = _observation_shape(env_id)
    shape = _zip_observation_shape(path)
    if shape is not None and shape != expected:
        raise PosekitError(
            f"expert {str(path)!r} observes shape {list(shape)}, but {env_id} observes {expected}"
        )
    if vecnormalize is not None:
        if not Path(vecnormalize).is_file():
            raise PosekitError(f"VecNormalize statistics {str(vecnormalize)!r} do not exist")
        try:
            stats = read_statistics(vecnormalize)
        except (pickle.UnpicklingError, EOFError, AttributeError, ImportError) as exc:
            message = f"{str(vecnormalize)!r} is not VecNormalize statistics: {exc}"
            raise PosekitError(message) from None
        check_vecnormalize(stats, env_id)


def _observation_shape(env_id: str) -> tuple[int, ...]:
    """The shape of ``env_id``'s observations (every env posekit knows has a ``Box`` space)."""
    shape = gym.make(env_id).observation_space.shape
    if shape is None:
        raise PosekitError(f"{env_id}'s observation space has no shape")
    return shape


def check_vecnormalize(stats: Any, env_id: str) -> None:
    """Raise unless ``stats`` is VecNormalize statistics for ``env_id``'s observations."""
    shape = _observation_shape(env_id)
    rms = getattr(stats, "obs_rms", None)
    if rms is None or not hasattr(rms, "mean"):
        raise PosekitError("the VecNormalize file holds no observation statistics (obs_rms)")
    if tuple(rms.mean.shape) != shape:
        raise PosekitError(
            f"VecNormalize statistics are for observations of shape {tuple(rms.mean.shape)}, "
            f"but {env_id} observes {shape}"
        )


def load_sb3_expert(path: Path, env_id: str, vecnormalize: Path | None = None) -> Policy:
    """A user's SB3 PPO zip as a policy (pickle-based: only load files you trust)."""
    from stable_baselines3 import PPO

    check_sb3_zip(path)
    keypoint_spec(env_id)
    model = PPO.load(str(path), device="cpu")
    expected = _observation_shape(env_id)
    if model.observation_space.shape != expected:
        raise PosekitError(
            f"expert {str(path)!r} observes shape {model.observation_space.shape}, "
            f"but {env_id} observes {expected}"
        )
    if vecnormalize is None:
        return model
    if not Path(vecnormalize).is_file():
        raise PosekitError(f"VecNormalize statistics {str(vecnormalize)!r} do not exist")
    with open(vecnormalize, "rb") as f:
        stats = pickle.load(f)  # noqa: S301 - a file the user named
    check_vecnormalize(stats, env_id)
    return NormalizedPolicy.from_vecnormalize(model, stats)


def audit_reward(
    env_id: str,
    expert: Policy,
    reference: Reference | None = None,
    *,
    reference_seed: int = 0,
    reference_length: int = 1000,
    eval_seeds: Sequence[int] = (10_000, 10_001, 10_002, 10_003, 10_004),
    rules: Sequence[str] = SWEEP_RULES,
    rates: Sequence[float] = SWEEP_RATES,
    seeds: Sequence[int] = (0, 1, 2, 3, 4),
    alpha: float = 5.0,
) -> tuple[Reference, pd.DataFrame]:
    """The reference used and the sweep table (one row per rule x rate x seed)."""
    if reference is None:
        reference = collect_reference(gym.make(env_id), expert, reference_seed, reference_length)
    played = rollout(lambda: gym.make(env_id), expert, reference, list(eval_seeds))
    return reference, dropout_sweep(played, reference, rules, rates, seeds, alpha)
