"""The study's stages: what each node of the DAG computes, and the code version of each.

A stage function takes the node's parameters, its resolved inputs (artifact keys by role)
and the store, and writes one artifact. It knows nothing of Prefect: ``tasks/`` wraps each
in a Prefect task. A stage's code version is the sha256 of its own function's source and of
the source files of the posekit modules it declares, so editing a posekit function
invalidates exactly the stages whose modules contain it.
"""

from __future__ import annotations

import hashlib
import importlib
import inspect
import shutil
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd

import posekit
from posekit import corruption as corruption_pkg
from posekit import (
    evaluation,
    policy,
    reference,
    rollout,
    wrappers,
)
from posekit.errors import PosekitError
from posekit.store import ArtifactStore, ArtifactWriter, drop_partial_checkpoints

__all__ = ["Stage", "STAGES", "load_reference", "load_policy", "load_rollout"]


class _Deferred:
    """A module imported on first use: ``training.train_ppo`` imports ``posekit.training``.

    Planning a study and answering cached nodes need each stage's code version, which is
    read from source files, not torch, scipy or matplotlib: the modules that import them are
    imported (thread-safely, by importlib) only when a stage computes.
    """

    def __init__(self, name: str) -> None:
        self._name = name

    def __getattr__(self, attr: str) -> Any:
        return getattr(importlib.import_module(self._name), attr)


training = _Deferred("posekit.training")  # torch, stable-baselines3
alignment = _Deferred("posekit.alignment")  # scipy
report = _Deferred("posekit.report")  # matplotlib

StageFn = Callable[[dict[str, Any], dict[str, str], ArtifactStore, ArtifactWriter], dict[str, Any]]

_CORRUPTION = tuple(f"posekit.corruption.{m}"
                    for m in ("base", "jitter", "dropout", "burst", "bias", "confidence", "text"))


@dataclass(frozen=True)
class Stage:
    """A kind of node: its function and the posekit modules whose source is its code version.

    :param modules: dotted names of posekit modules (``posekit.training``)
    """

    name: str
    run: StageFn
    modules: tuple[str, ...] = field(default=())

    @cached_property
    def code_version(self) -> str:
        digest = hashlib.sha256(inspect.getsource(self.run).encode())
        for name in sorted(self.modules):
            digest.update(name.encode())
            digest.update(_source(name).encode())
        return digest.hexdigest()[:16]


def _source(module: str) -> str:
    """The source file of posekit module ``module``, read without importing it."""
    root = Path(posekit.__file__).parent
    path = root.joinpath(*module.split(".")[1:]).with_suffix(".py")
    return path.read_text(encoding="utf-8")


def _make_env(env_id: str) -> gym.Env:
    return gym.make(env_id)


# -- loaders ---------------------------------------------------------------------------
def load_reference(store: ArtifactStore, key: str) -> reference.Reference:
    manifest = store.manifest("reference", key)
    if manifest is None:
        raise PosekitError(f"reference {key} is not in {store.url}")
    return reference.Reference.from_tables(
        manifest.params["env"],
        manifest.params["seed"],
        store.read_table("reference", key, "keypoints"),
        store.read_table("reference", key, "frames"),
    )


def load_policy(store: ArtifactStore, stage: str, key: str) -> policy.Policy:
    """An expert's or a cell's policy, with frozen VecNormalize statistics if it has them."""
    import pickle

    from stable_baselines3 import PPO

    manifest = store.manifest(stage, key)
    if manifest is None:
        raise PosekitError(f"{stage} {key} is not in {store.url}")
    model = PPO.load(str(store.local_path(stage, key, "model.zip")), device="cpu")
    if "vecnormalize.pkl" in manifest.files:
        # a VecNormalize pickle from the store the user named (see docs/security)
        with open(store.local_path(stage, key, "vecnormalize.pkl"), "rb") as f:
            stats = pickle.load(f)  # noqa: S301
        return policy.NormalizedPolicy.from_vecnormalize(model, stats)
    return model


def load_rollout(store: ArtifactStore, key: str) -> rollout.Rollout:
    manifest = store.manifest("evaluate", key)
    if manifest is None:
        raise PosekitError(f"evaluation {key} is not in {store.url}")
    initial = store.read_table("evaluate", key, "initial")
    return rollout.Rollout.from_tables(
        manifest.params["env"],
        manifest.params["eval_seeds"],
        store.read_table("evaluate", key, "keypoints"),
        store.read_table("evaluate", key, "steps"),
        initial[["x", "z"]].to_numpy(),
    )


# -- stage functions ---------------------------------------------------------------------
def run_expert(params, inputs, store, out):
    """Train a default-reward PPO expert, or import a user's SB3 zip."""
    env_id = params["env"]
    if params["source"] == "file":
        shutil.copyfile(params["path"], out.file("model.zip"))
        if params.get("vecnormalize"):
            shutil.copyfile(params["vecnormalize"], out.file("vecnormalize.pkl"))
        return {"source": "file", "budget": None}
    result = training.train_ppo(
        lambda: _make_env(env_id),
        params["budget"],
        params["seed"],
        _sb3_kwargs(params["ppo"]),
        normalize=params["normalize"],
        norm_reward=params["norm_reward"],
        checkpoint_dir=store.checkpoint_dir("expert", out.key),
        checkpoint_every=params["checkpoint_every"],
        log_every=params["log_every"],
        label=f"expert {env_id}",
    )
    result.model.save(out.file("model.zip"))
    if result.vecnormalize is not None:
        result.vecnormalize.save(str(out.file("vecnormalize.pkl")))
    return {"source": "trained", "budget": params["budget"], "resumed_from": result.resumed_from,
            "num_timesteps": int(result.model.num_timesteps)}  # fmt: skip


def run_reference(params, inputs, store, out):
    """Roll the expert out deterministically and record the reference frames."""
    expert = load_policy(store, "expert", inputs["expert"])
    ref = reference.collect_reference(
        _make_env(params["env"]), expert, params["seed"], params["length"]
    )
    out.write_table("keypoints", ref.keypoint_table())
    out.write_table("frames", ref.frame_table())
    return {"length": ref.length, "requested_length": params["length"],
            "env_return": ref.env_return, "terminated": ref.terminated}  # fmt: skip


def run_train(params, inputs, store, out):
    """Train PPO on the (corrupted) pose reward of one cell."""
    ref = load_reference(store, inputs["reference"])
    condition = corruption_pkg.parse(params["condition"])

    def make_env() -> gym.Env:
        return wrappers.PoseRewardWrapper(
            _make_env(params["env"]), ref, condition, alpha=params["alpha"],
            weights=params["weights"], seed=params["seed"],
            terminate_on_reference_end=params["terminate_on_reference_end"],
        )  # fmt: skip

    result = training.train_ppo(
        make_env,
        params["budget"],
        params["seed"],
        _sb3_kwargs(params["ppo"]),
        checkpoint_dir=store.checkpoint_dir("train", out.key),
        checkpoint_every=params["checkpoint_every"],
        log_every=params["log_every"],
        label=params["label"],
    )
    params_ok = all(np.isfinite(p.detach().numpy()).all() for p in result.model.policy.parameters())
    if not params_ok:
        raise PosekitError(f"training of {params['label']} diverged: NaN in policy parameters")
    result.model.save(out.file("model.zip"))
    return {"resumed_from": result.resumed_from, "num_timesteps": int(result.model.num_timesteps)}


def run_evaluate(params, inputs, store, out):
    """Deterministic clean episodes of a policy; per-episode metrics and per-step keypoints."""
    ref = load_reference(store, inputs["reference"])
    stage = "expert" if "expert" in inputs else "train"
    pol = load_policy(store, stage, inputs[stage])
    env_id = params["env"]
    played = rollout.rollout(
        lambda: _make_env(env_id), pol, ref, params["eval_seeds"],
        params["terminate_on_reference_end"],
    )  # fmt: skip
    metrics = evaluation.episode_metrics(played, ref, params["alpha"], params["weights"])
    out.write_table("episodes", metrics)
    out.write_table("keypoints", played.to_table())
    out.write_table("steps", played.step_table())
    k = played.initial.shape[1]
    initial = pd.DataFrame(
        {"episode": np.repeat(np.arange(played.num_episodes), k),
         "x": played.initial[:, :, 0].ravel(), "z": played.initial[:, :, 1].ravel()}
    )  # fmt: skip
    out.write_table("initial", initial)
    return {m: float(metrics[m].mean()) for m in evaluation.METRICS}


def run_align(params, inputs, store, out):
    """Clean vs corrupted reward on the policy's own clean evaluation states."""
    ref = load_reference(store, inputs["reference"])
    played = load_rollout(store, inputs["evaluation"])
    metrics = alignment.alignment(
        played, ref, corruption_pkg.parse(params["condition"]), params["seed"],
        params["alpha"], params["weights"],
    )  # fmt: skip
    out.write_table("alignment", pd.DataFrame([metrics]))
    return metrics


def run_sweep(params, inputs, store, out):
    """The dropout sweep on the expert's own clean evaluation states."""
    ref = load_reference(store, inputs["reference"])
    played = load_rollout(store, inputs["evaluation"])
    table = alignment.dropout_sweep(
        played, ref, params["rules"], params["rates"], params["seeds"],
        params["alpha"], params["weights"],
    )  # fmt: skip
    out.write_table("sweep", table)
    return {"rows": len(table)}


def run_report(params, inputs, store, out):
    """Tables, figures, Markdown and HTML of the whole study."""
    built = report.build_report(params, inputs, store)
    for name, table in built.tables.items():
        out.write_table(name, table)
        table.to_csv(out.file(f"{name}.csv"), index=False)
    for name, figure in built.figures.items():
        figure.savefig(out.file(f"{name}.png"), dpi=120, bbox_inches="tight",
                       metadata={"Software": None})  # fmt: skip
    out.file("report.md").write_text(built.markdown)
    out.file("report.html").write_text(report.to_html(built, out.folder))
    report.close_figures(built)
    return {"tables": sorted(built.tables), "figures": sorted(built.figures)}


def _names(*modules: str) -> tuple[str, ...]:
    return tuple(f"posekit.{m}" for m in modules)


def _sb3_kwargs(ppo: dict[str, Any]) -> dict[str, Any]:
    from posekit.config import PPOConfig

    return PPOConfig(**ppo).sb3_kwargs()


STAGES: dict[str, Stage] = {
    s.name: s
    for s in (
        Stage("expert", run_expert, _names("training")),
        Stage("reference", run_reference, _names("reference", "keypoints", "policy")),
        Stage("train", run_train,
              _names("training", "wrappers", "reward", "keypoints") + _CORRUPTION),
        Stage("evaluate", run_evaluate,
              _names("rollout", "evaluation", "wrappers", "reward", "keypoints", "policy")),
        Stage("align", run_align, _names("alignment", "reward", "keypoints") + _CORRUPTION),
        Stage("sweep", run_sweep, _names("alignment", "reward", "keypoints") + _CORRUPTION),
        Stage("report", run_report, _names("report", "evaluation")),
    )
}


def is_sb3_zip(path: Path) -> bool:
    """Whether ``path`` looks like an SB3 save (a zip with ``data`` and ``policy.pth``)."""
    if not zipfile.is_zipfile(path):
        return False
    with zipfile.ZipFile(path) as z:
        return {"data", "policy.pth"} <= set(z.namelist())


@dataclass(frozen=True)
class NodeSpec:
    """Everything a worker needs to compute one node (a plan node without its upstream graph)."""

    stage: str
    cell: str
    name: str
    key: str
    code_version: str
    params: dict[str, Any]
    options: dict[str, Any]
    inputs: dict[str, str]


def execute(spec: NodeSpec, store: ArtifactStore) -> dict[str, Any]:
    """Compute one node and commit its artifact; returns the stage's summary.

    Refuses to run on a code version other than the one the node was planned with (a worker
    on different code would store results under a key that does not describe them).
    """
    stage = STAGES[spec.stage]
    if stage.code_version != spec.code_version:
        raise PosekitError(
            f"{spec.name}: planned with {spec.stage} code {spec.code_version}, but this worker "
            f"runs {stage.code_version}; run the same posekit version everywhere"
        )
    # a run killed while saving a checkpoint left it half-written: never resume from that
    drop_partial_checkpoints(store.checkpoint_dir(spec.stage, spec.key))
    with store.writer(spec.stage, spec.key) as out:
        summary = stage.run(spec.params | spec.options, spec.inputs, store, out)
        out.commit(
            cell=spec.cell,
            name=spec.name,
            params=spec.params,
            inputs=spec.inputs,
            code_version=spec.code_version,
            seed=spec.params.get("seed"),
            summary=summary,
        )
    shutil.rmtree(store.checkpoint_dir(spec.stage, spec.key), ignore_errors=True)
    return summary
