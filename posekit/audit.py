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
    "sb3_custom_objects",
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
    """Stands in for any stable-baselines3 or gymnasium class while reading VecNormalize
    statistics: a record of the attributes the pickle gives it, nothing run."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, dict):
            self.__dict__.update(state)


#: what a VecNormalize pickle may name besides stable-baselines3's and gymnasium's classes
#: (which become :class:`_Statistics` records): numpy's array, dtype, scalar and generator
#: reconstructors, and plain containers. Anything else (``os.system``, ``builtins.eval``...)
#: is refused before it is looked up.
_NUMERIC = frozenset(
    {
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
        ("numpy.core.multiarray", "_reconstruct"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "scalar"),
        ("numpy._core.multiarray", "scalar"),
        ("numpy.random._pickle", "__generator_ctor"),
        ("numpy.random._pickle", "__bit_generator_ctor"),
        ("numpy.random._pickle", "__randomstate_ctor"),
        ("numpy.random._generator", "Generator"),
        ("numpy.random._pcg64", "PCG64"),
        ("numpy.random._pcg64", "PCG64DXSM"),
        ("numpy.random._mt19937", "MT19937"),
        ("numpy.random._philox", "Philox"),
        ("numpy.random._sfc64", "SFC64"),
        ("numpy.random.bit_generator", "SeedSequence"),
        ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence"),
        ("collections", "OrderedDict"),
        ("collections", "deque"),
    }
)


class _StatisticsUnpickler(pickle.Unpickler):
    """Reads a VecNormalize pickle without running anything but numpy's reconstructors:
    stable-baselines3's and gymnasium's classes become :class:`_Statistics` records, and any
    other global is refused (:data:`_NUMERIC`)."""

    def find_class(self, module: str, name: str) -> Any:
        if module.split(".")[0] in ("stable_baselines3", "gymnasium"):
            return _Statistics
        if (module, name) in _NUMERIC:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"it names {module}.{name}, which statistics never need")


def read_statistics(path: Path) -> Any:
    """VecNormalize statistics as plain records (``obs_rms.mean`` ...), read through the
    restricted :class:`_StatisticsUnpickler`."""
    with open(path, "rb") as f:
        return _StatisticsUnpickler(f).load()  # noqa: S301 - restricted to numeric classes


#: the activations and optimisers a user's PPO zip may name (by SB3's readable type string)
_ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "SiLU", "GELU")
#: the policy_kwargs a user's PPO zip may give, besides those two
_POLICY_KWARGS = frozenset(
    {
        "net_arch",
        "log_std_init",
        "ortho_init",
        "squash_output",
        "full_std",
        "use_expln",
        "share_features_extractor",
        "normalize_images",
        "optimizer_kwargs",
    }
)


def _zip_data(path: Path) -> dict[str, Any]:
    with zipfile.ZipFile(path) as z:
        try:
            data = json.loads(z.read("data"))
        except ValueError as exc:
            raise PosekitError(f"expert {str(path)!r}: its 'data' is not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise PosekitError(f"expert {str(path)!r}: its 'data' is not a JSON object")
    return data


def _policy_kwargs(path: Path, readable: dict[str, Any]) -> dict[str, Any]:
    """``policy_kwargs`` rebuilt from the readable fields SB3 writes beside their pickle."""
    import re

    import torch

    kwargs: dict[str, Any] = {}
    for key, value in readable.items():
        if key in (":type:", ":serialized:"):
            continue
        if key == "activation_fn":
            found = re.fullmatch(r"<class 'torch\.nn\.modules\.activation\.(\w+)'>", str(value))
            if found is None or found.group(1) not in _ACTIVATIONS:
                raise PosekitError(
                    f"expert {str(path)!r}: policy_kwargs.activation_fn is {str(value)[:80]!r}; "
                    f"posekit loads {', '.join(_ACTIVATIONS)}"
                )
            kwargs[key] = getattr(torch.nn, found.group(1))
        elif key == "optimizer_class":
            if str(value) != "<class 'torch.optim.adam.Adam'>":
                raise PosekitError(
                    f"expert {str(path)!r}: policy_kwargs.optimizer_class is "
                    f"{str(value)[:80]!r}; posekit loads Adam"
                )
            kwargs[key] = torch.optim.Adam
        elif key in _POLICY_KWARGS and not isinstance(value, str):
            kwargs[key] = value
        else:
            raise PosekitError(
                f"expert {str(path)!r}: policy_kwargs.{key} is {str(value)[:80]!r}, which posekit "
                "does not load"
            )
    return kwargs


def _constant(readable: dict[str, Any]) -> float:
    """A constant schedule's value from SB3's readable ``value_schedule`` (0.0 otherwise:
    schedules only matter for training, which a loaded expert is not)."""
    import re

    found = re.search(r"ConstantSchedule\(val=([-+0-9.eE]+)\)", str(readable.get("value_schedule")))
    return float(found.group(1)) if found else 0.0


def sb3_custom_objects(path: Path, env: gym.Env) -> dict[str, Any]:
    """Every pickled entry of a PPO zip's ``data``, supplied instead of unpickled: the spaces
    from ``env`` (their shapes checked), the policy class and its keyword arguments from SB3's
    readable fields, schedules as constants, buffers and the last observations as nothing.

    :raise PosekitError: an entry posekit cannot supply this way (one line: the file, the
        entry and what it holds)
    """
    from stable_baselines3.common.buffers import RolloutBuffer
    from stable_baselines3.common.policies import ActorCriticPolicy

    custom: dict[str, Any] = {}
    for key, value in _zip_data(path).items():
        if not (isinstance(value, dict) and ":serialized:" in value):
            continue
        kind = str(value.get(":type:"))[:80]
        if key in ("observation_space", "action_space"):
            space = getattr(env, key)
            if value.get("_shape") != list(space.shape):
                raise PosekitError(
                    f"expert {str(path)!r}: its {key} has shape {value.get('_shape')}, but the "
                    f"env's is {list(space.shape)}"
                )
            custom[key] = space
        elif key == "policy_class":
            if value.get("__module__") != "stable_baselines3.common.policies":
                raise PosekitError(
                    f"expert {str(path)!r}: its policy_class is from "
                    f"{str(value.get('__module__'))[:80]!r}; posekit loads SB3's MlpPolicy"
                )
            custom[key] = ActorCriticPolicy
        elif key == "policy_kwargs":
            custom[key] = _policy_kwargs(path, value)
        elif key in ("clip_range", "clip_range_vf", "learning_rate"):
            custom[key] = _constant(value)
        elif key == "lr_schedule":
            custom[key] = None  # rebuilt from learning_rate on load
        elif key == "rollout_buffer_class":
            custom[key] = RolloutBuffer
        elif key == "rollout_buffer_kwargs":
            custom[key] = {}
        elif key.startswith("_last_") or key in ("ep_info_buffer", "ep_success_buffer"):
            custom[key] = None
        else:
            raise PosekitError(
                f"expert {str(path)!r}: its data holds a pickled {key!r} ({kind}), which posekit "
                "does not unpickle"
            )
    return custom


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
    """A user's SB3 PPO zip as a policy, nothing in it unpickled: its pickled entries are
    supplied (:func:`sb3_custom_objects`), its tensors read with ``weights_only=True`` (SB3's
    own loader), and VecNormalize statistics through :func:`read_statistics`."""
    from stable_baselines3 import PPO

    check_sb3_zip(path)
    keypoint_spec(env_id)
    env = gym.make(env_id)
    try:
        model = PPO.load(str(path), device="cpu", custom_objects=sb3_custom_objects(path, env))
    except PosekitError:
        raise
    except (ValueError, RuntimeError, KeyError, TypeError) as exc:
        raise PosekitError(f"expert {str(path)!r} cannot be loaded as SB3 PPO: {exc}") from None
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
    try:
        stats = read_statistics(vecnormalize)
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError) as exc:
        message = f"{str(vecnormalize)!r} is not VecNormalize statistics: {exc}"
        raise PosekitError(message) from None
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
