"""SB3 model zips and VecNormalize statistics, read without unpickling anything.

An SB3 zip keeps its tensors in ``policy.pth`` (read with ``weights_only=True``) and its
settings in a JSON ``data`` entry whose non-JSON values are base64 pickles. :func:`load_model`
supplies every pickled value instead of unpickling it (SB3's ``custom_objects``): spaces from
the env, the policy class and its keyword arguments from the readable fields SB3 writes beside
each pickle, schedules as constants, buffers as nothing. A value it cannot supply is refused
with one line naming the file, the entry and what it holds. VecNormalize statistics are read
through an unpickler that admits numpy's reconstructors and nothing else that runs
(:func:`read_statistics`).

Every model posekit loads, a user's file or one from the store, is read this way.
"""

from __future__ import annotations

import json
import math
import pickle
import zipfile
import zlib
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from posekit.errors import PosekitError
from posekit.keypoints import keypoint_spec
from posekit.policy import NormalizedPolicy, Policy
from posekit.validation import check_net_arch

__all__ = [
    "ALGORITHMS",
    "check_expert_files",
    "check_sb3_zip",
    "check_vecnormalize",
    "load_expert",
    "load_model",
    "read_statistics",
    "sb3_custom_objects",
    "zip_algo",
]

#: the SB3 algorithms posekit loads, by the name an expert's ``algo`` gives them
ALGORITHMS = ("ppo", "sac")

#: bounds on what an SB3 zip may hold, checked before any entry is read: the file, the
#: entries (SB3 writes five or six), an entry's uncompressed size and the JSON ``data``'s (a
#: Humanoid-v5 SAC zip is under 10 MB, its ``data`` under 100 kB)
MAX_ZIP_BYTES = 2 * 2**30
MAX_ZIP_ENTRIES = 64
MAX_UNPACKED_BYTES = 2 * 2**30
MAX_DATA_BYTES = 16 * 2**20
#: the torch files SB3 writes into a PPO or SAC zip (SB3's loader reads every ``.pth`` entry)
_TORCH_ENTRIES = frozenset(
    {
        "policy.pth",
        "pytorch_variables.pth",
        "policy.optimizer.pth",
        "actor.optimizer.pth",
        "critic.optimizer.pth",
        "ent_coef_optimizer.pth",
    }
)
#: the largest VecNormalize file read (SB3's for Humanoid-v5 takes a few kB)
MAX_STATISTICS_BYTES = 16 * 2**20


def check_sb3_zip(path: Path) -> None:
    """Raise unless ``path`` is a zip within the bounds above that holds SB3's ``data`` and
    ``policy.pth``, no torch file SB3 does not write, each entry stored or deflated, none
    encrypted."""
    where = f"expert {str(path)!r}"
    if not Path(path).is_file():
        raise PosekitError(f"{where} does not exist")
    if Path(path).stat().st_size > MAX_ZIP_BYTES:
        raise PosekitError(f"{where} is larger than {MAX_ZIP_BYTES:,} bytes")
    try:
        with zipfile.ZipFile(path) as z:
            entries = z.infolist()
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise PosekitError(f"{where} is not an SB3 zip (not a zip file: {exc})") from None
    missing = {"data", "policy.pth"} - {e.filename for e in entries}
    if missing:
        raise PosekitError(f"{where} is not an SB3 zip (no {', '.join(sorted(missing))})")
    if len(entries) > MAX_ZIP_ENTRIES:
        raise PosekitError(f"{where} holds {len(entries):,} entries; an SB3 zip holds a few")
    unpacked = sum(entry.file_size for entry in entries)
    if unpacked > MAX_UNPACKED_BYTES:
        raise PosekitError(
            f"{where} unpacks to {unpacked:,} bytes, more than {MAX_UNPACKED_BYTES:,}"
        )
    for entry in entries:
        name = repr(entry.filename[:80])
        if entry.filename.endswith(".pth") and entry.filename not in _TORCH_ENTRIES:
            raise PosekitError(f"{where}: its {name} is a torch file SB3 never writes")
        if entry.flag_bits & 0x1 or entry.compress_type not in (
            zipfile.ZIP_STORED,
            zipfile.ZIP_DEFLATED,
        ):
            raise PosekitError(
                f"{where}: its {name} is encrypted or packed in a way SB3 never writes"
            )


def _read_entry(path: Path, name: str, limit: int) -> bytes:
    """Entry ``name`` of the zip at ``path``, read to at most ``limit`` bytes."""
    where = f"expert {str(path)!r}"
    try:
        with zipfile.ZipFile(path) as z:
            if z.getinfo(name).file_size > limit:
                raise PosekitError(f"{where}: its {name!r} is larger than {limit:,} bytes")
            with z.open(name) as f:
                return f.read(limit)
    except (zipfile.BadZipFile, zlib.error, OSError, EOFError, KeyError) as exc:
        raise PosekitError(f"{where}: its {name!r} cannot be read ({exc})"[:400]) from None


def zip_observation_shape(path: Path) -> tuple[int, ...] | None:
    """The observation shape an SB3 zip records in its JSON ``data`` (no unpickling).

    :raise PosekitError: the zip's ``data`` cannot be read as a JSON object
    """
    space = _zip_data(path).get("observation_space")
    shape = space.get("_shape") if isinstance(space, dict) else None
    return tuple(shape) if isinstance(shape, list) else None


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
        named = f"{module}.{name}"
        shown = named if named.isprintable() and len(named) <= 80 else repr(named[:80])
        raise pickle.UnpicklingError(f"it names {shown}, which statistics never need")


def read_statistics(path: Path) -> Any:
    """VecNormalize statistics as plain records (``obs_rms.mean`` ...), read through the
    restricted :class:`_StatisticsUnpickler`, from a file of at most
    :data:`MAX_STATISTICS_BYTES`."""
    if Path(path).stat().st_size > MAX_STATISTICS_BYTES:
        raise ValueError(f"it is larger than {MAX_STATISTICS_BYTES:,} bytes")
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
        "use_sde",
        "n_critics",
    }
)
#: the most critics a user's SAC zip may ask for (SB3's default is 2)
MAX_CRITICS = 16


def _zip_data(path: Path) -> dict[str, Any]:
    blob = _read_entry(path, "data", MAX_DATA_BYTES)
    try:
        data = json.loads(blob)
    except RecursionError:
        raise PosekitError(f"expert {str(path)!r}: its 'data' nests too deeply") from None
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
            _check_zip_kwarg(path, key, value)
            kwargs[key] = value
        else:
            raise PosekitError(
                f"expert {str(path)!r}: policy_kwargs.{key} is {str(value)[:80]!r}, which posekit "
                "does not load"
            )
    return kwargs


def _check_zip_kwarg(path: Path, key: str, value: Any) -> None:
    """Raise unless ``policy_kwargs.{key}`` of a zip is one posekit loads within its bounds:
    ``net_arch`` within a config's (a head of no layer allowed, and SB3's older
    ``[{pi: ..., vf: ...}]`` form), ``n_critics`` at most :data:`MAX_CRITICS`."""
    where = f"expert {str(path)!r}: policy_kwargs.{key}"
    if key not in _POLICY_KWARGS:
        raise PosekitError(f"{where} is {str(value)[:80]!r}, which posekit does not load")
    if key == "net_arch":
        if isinstance(value, list) and len(value) == 1 and isinstance(value[0], dict):
            value = value[0]  # SB3 1.x's form, which SB3 2.x still unwraps
        try:
            check_net_arch("policy_kwargs.net_arch", value, ("pi", "vf", "qf"), least=0)
        except ValueError as exc:
            raise PosekitError(f"expert {str(path)!r}: {exc}") from None
    if key == "n_critics" and not (
        isinstance(value, int) and not isinstance(value, bool) and 0 < value <= MAX_CRITICS
    ):
        raise PosekitError(f"{where} is {str(value)[:40]!r}; posekit loads 1 to {MAX_CRITICS}")


def _constant(readable: dict[str, Any]) -> float:
    """A constant schedule's value from SB3's readable ``value_schedule`` (0.0 otherwise:
    schedules only matter for training, which a loaded expert is not)."""
    import re

    found = re.search(r"ConstantSchedule\(val=([-+0-9.eE]+)\)", str(readable.get("value_schedule")))
    try:
        return float(found.group(1)) if found else 0.0
    except ValueError:  # not a number after all: as unused as any other schedule
        return 0.0


#: the policy class each algorithm's zip may name: (its module, the class posekit supplies)
_POLICIES = {
    "ppo": ("stable_baselines3.common.policies", "ActorCriticPolicy"),
    "sac": ("stable_baselines3.sac.policies", "SACPolicy"),
}


def zip_algo(path: Path) -> Literal["ppo", "sac"]:
    """The algorithm, of :data:`ALGORITHMS`, whose policy class an SB3 zip's ``data`` names.

    :raise PosekitError: the file is not an SB3 zip, or names another policy class
    """
    check_sb3_zip(path)
    policy = _zip_data(path).get("policy_class")
    module = policy.get("__module__") if isinstance(policy, dict) else None
    if module == _POLICIES["ppo"][0]:
        return "ppo"
    if module == _POLICIES["sac"][0]:
        return "sac"
    known = "; ".join(f"{a.upper()} from {m}" for a, (m, _) in _POLICIES.items())
    raise PosekitError(
        f"expert {str(path)!r}: its policy_class is from {str(module)[:80]!r}; posekit loads "
        f"policies of {known}"
    )


def _policy_class(algo: str) -> Any:
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.sac.policies import SACPolicy

    return {"ppo": ActorCriticPolicy, "sac": SACPolicy}[algo]


def _supplied(path: Path, algo: str) -> dict[str, Any]:
    """What stands in for each pickled entry of the zip's ``data``: a kind
    (``"space"``, ``"policy"``, ``"buffer"``, ``"train_freq"``, ``"nothing"``) or a value
    read from SB3's readable fields; imports neither torch nor stable-baselines3 unless the
    policy's keyword arguments name a torch class.

    :raise PosekitError: an entry posekit cannot supply (one line: the file, the entry and
        what it holds)
    """
    if algo not in _POLICIES:
        raise PosekitError(f"posekit loads {', '.join(ALGORITHMS)} zips, not {algo!r}")
    supplied: dict[str, Any] = {}
    data = _zip_data(path)
    for key in ("observation_space", "action_space"):
        value = data.get(key)
        if not (isinstance(value, dict) and isinstance(value.get("_shape"), list)):
            raise PosekitError(f"expert {str(path)!r}: its {key} is not a space as SB3 saves one")
    plain = data.get("policy_kwargs")  # SB3 writes them as JSON when they are JSON
    if isinstance(plain, dict) and ":serialized:" not in plain:
        for key, value in plain.items():
            _check_zip_kwarg(path, key, value)
    for key, value in data.items():
        if not (isinstance(value, dict) and ":serialized:" in value):
            continue
        kind = str(value.get(":type:"))[:80]
        if key in ("observation_space", "action_space"):
            supplied[key] = ("space", value.get("_shape"))
        elif key == "policy_class":
            module = _POLICIES[algo][0]
            if value.get("__module__") != module:
                raise PosekitError(
                    f"expert {str(path)!r}: its policy_class is from "
                    f"{str(value.get('__module__'))[:80]!r}; posekit loads {algo.upper()} "
                    f"policies from {module}"
                )
            supplied[key] = ("policy",)
        elif key == "policy_kwargs":
            supplied[key] = ("value", _policy_kwargs(path, value))
        elif key in ("clip_range", "clip_range_vf", "learning_rate"):
            supplied[key] = ("value", _constant(value))
        elif key == "lr_schedule" or key.startswith("_last_"):
            supplied[key] = ("value", None)  # the schedule is rebuilt from learning_rate
        elif key in ("ep_info_buffer", "ep_success_buffer"):
            supplied[key] = ("value", None)
        elif key == ("rollout_buffer_class" if algo == "ppo" else "replay_buffer_class"):
            supplied[key] = ("buffer",)
        elif key in ("rollout_buffer_kwargs", "replay_buffer_kwargs"):
            supplied[key] = ("value", {})
        elif key == "train_freq" and algo == "sac":
            supplied[key] = ("train_freq",)
        else:
            raise PosekitError(
                f"expert {str(path)!r}: its data holds a pickled {key!r} ({kind}), which posekit "
                "does not unpickle"
            )
    return supplied


def sb3_custom_objects(
    path: Path, env: gym.Env, algo: str = "ppo", observation_space: gym.Space | None = None
) -> dict[str, Any]:
    """Every pickled entry of an SB3 ``algo`` zip's ``data``, supplied instead of unpickled:
    the spaces from ``env`` (their shapes checked), the policy class and its keyword arguments
    from SB3's readable fields, schedules as constants, buffers and the last observations as
    nothing (a loaded model acts; it is not trained further).

    :raise PosekitError: an entry posekit cannot supply this way (one line: the file, the
        entry and what it holds)
    """
    from stable_baselines3.common.buffers import ReplayBuffer, RolloutBuffer
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit

    custom: dict[str, Any] = {}
    for key, (kind, *value) in _supplied(path, algo).items():
        if kind == "space":
            space = getattr(env, key)
            if key == "observation_space" and observation_space is not None:
                space = observation_space
            if value[0] != list(space.shape):
                raise PosekitError(
                    f"expert {str(path)!r}: its {key} has shape {value[0]}, but the "
                    f"env's is {list(space.shape)}"
                )
            custom[key] = space
        elif kind == "policy":
            custom[key] = _policy_class(algo)
        elif kind == "buffer":
            custom[key] = RolloutBuffer if algo == "ppo" else ReplayBuffer
        elif kind == "train_freq":
            custom[key] = TrainFreq(1, TrainFrequencyUnit.STEP)  # used only to train
        else:
            custom[key] = value[0]
    if algo == "sac":
        custom["buffer_size"] = 1  # the replay buffer a loaded model would allocate
    return custom


def load_model(
    path: Path, env: gym.Env, algo: str = "ppo", observation_space: gym.Space | None = None
) -> Any:
    """The SB3 ``algo`` model in the zip at ``path``, for ``env``'s spaces, nothing in it
    unpickled (:func:`sb3_custom_objects`; SB3 reads the tensors with ``weights_only=True``);
    ``observation_space`` stands for the env's where the policy observed more (a cell that
    observes keypoints).

    :raise PosekitError: the file is not such a zip, or holds what posekit does not unpickle
    """
    import stable_baselines3

    check_sb3_zip(path)
    custom = sb3_custom_objects(path, env, algo, observation_space)
    algorithm = getattr(stable_baselines3, algo.upper())
    try:
        return algorithm.load(str(path), device="cpu", custom_objects=custom)
    except PosekitError:
        raise
    except Exception as exc:  # noqa: BLE001 - SB3 and torch parsing a file posekit checked
        # as far as it can without them: whatever they raise is about the file
        if isinstance(exc, pickle.UnpicklingError):  # torch names ways to load it anyway
            first = "its weights are not what torch's weights-only reader loads (nothing ran)"
        else:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        message = f"expert {str(path)!r} cannot be loaded as SB3 {algo.upper()}: {first}"
        raise PosekitError(message[:400]) from None


def check_expert_files(
    path: Path, env_id: str, vecnormalize: Path | None = None, algo: str = "ppo"
) -> None:
    """Raise unless ``path`` is an SB3 ``algo`` zip for ``env_id``'s observations whose
    pickled entries posekit can supply and whose weights load into the network it
    describes, and ``vecnormalize`` (if given) holds statistics of that shape (the model is
    loaded, as :func:`load_model` does, and dropped)."""
    check_sb3_zip(path)
    _supplied(path, algo)
    keypoint_spec(env_id)
    expected = _observation_shape(env_id)
    shape = zip_observation_shape(path)
    if shape is not None and shape != expected:
        raise PosekitError(
            f"expert {str(path)!r} observes shape {list(shape)}, but {env_id} observes {expected}"
        )
    load_model(path, gym.make(env_id), algo)
    if vecnormalize is not None:
        _statistics(vecnormalize, env_id)


def _observation_shape(env_id: str) -> tuple[int, ...]:
    """The shape of ``env_id``'s observations (every env posekit knows has a ``Box`` space)."""
    shape = gym.make(env_id).observation_space.shape
    if shape is None:
        raise PosekitError(f"{env_id}'s observation space has no shape")
    return shape


def check_vecnormalize(stats: Any, env_id: str) -> None:
    """Raise unless ``stats`` is VecNormalize statistics for ``env_id``'s observations: an
    ``obs_rms`` whose ``mean`` and ``var`` are finite real arrays of the observation's shape
    (``var`` at least 0), and a positive finite ``clip_obs`` and ``epsilon``."""
    shape = _observation_shape(env_id)
    rms = getattr(stats, "obs_rms", None)
    if rms is None or not hasattr(rms, "mean"):
        raise PosekitError("the VecNormalize file holds no observation statistics (obs_rms)")
    for name in ("mean", "var"):
        value = getattr(rms, name, None)
        if not isinstance(value, np.ndarray) or value.dtype.kind not in "iuf":
            raise PosekitError(f"the VecNormalize file's obs_rms.{name} is not an array of numbers")
        if tuple(value.shape) != shape:
            raise PosekitError(
                f"VecNormalize statistics are for observations of shape {tuple(value.shape)}, "
                f"but {env_id} observes {shape}"
            )
        if not np.isfinite(value).all() or (name == "var" and (value < 0).any()):
            raise PosekitError(f"the VecNormalize file's obs_rms.{name} is not finite and valid")
    for name in ("clip_obs", "epsilon"):  # clip_obs may be inf (no clipping)
        value = getattr(stats, name, None)
        real = math.nan
        if isinstance(value, int | float | np.floating) and not isinstance(value, bool):
            try:
                real = float(value)
            except OverflowError:  # an integer past any float
                pass
        if math.isnan(real) or real <= 0 or (name == "epsilon" and math.isinf(real)):
            try:
                shown = repr(str(value)[:40])
            except ValueError:  # an integer of more digits than Python prints
                shown = "an integer past any float"
            raise PosekitError(f"the VecNormalize file's {name} is {shown}, not a positive number")


def _statistics(path: Path, env_id: str) -> Any:
    if not Path(path).is_file():
        raise PosekitError(f"VecNormalize statistics {str(path)!r} do not exist")
    try:
        stats = read_statistics(path)
    except (
        pickle.UnpicklingError,
        EOFError,
        AttributeError,
        ImportError,
        ValueError,
        TypeError,
        IndexError,
        KeyError,
        MemoryError,
        RecursionError,
        OSError,
        ArithmeticError,
    ) as exc:
        why = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:300]
        raise PosekitError(f"{str(path)!r} is not VecNormalize statistics: {why}") from None
    check_vecnormalize(stats, env_id)
    return stats


def load_expert(
    path: Path,
    env_id: str,
    vecnormalize: Path | None = None,
    algo: str = "ppo",
    observation_space: gym.spaces.Box | None = None,
) -> Policy:
    """An SB3 ``algo`` zip for ``env_id`` as a policy, with its VecNormalize statistics if
    given, nothing in either unpickled (:func:`load_model`, :func:`read_statistics`);
    ``observation_space`` is what the policy observes if not ``env_id``'s observation.

    :raise PosekitError: either file is not what it should be, or is for other observations
    """
    keypoint_spec(env_id)
    model = load_model(path, gym.make(env_id), algo, observation_space)
    expected = _observation_shape(env_id) if observation_space is None else observation_space.shape
    if model.observation_space.shape != expected:
        raise PosekitError(
            f"expert {str(path)!r} observes shape {model.observation_space.shape}, "
            f"but {env_id} observes {expected}"
        )
    if vecnormalize is None:
        return model
    if observation_space is not None:  # posekit's cells, the only such policies, never have any
        raise PosekitError(f"expert {str(path)!r}: statistics for what it observes beside {env_id}")
    return NormalizedPolicy.from_vecnormalize(model, _statistics(vecnormalize, env_id))
