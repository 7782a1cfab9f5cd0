"""Exact resume: a run killed with SIGKILL and resumed ends bit-identical to one never killed.

Each case trains on a real MuJoCo env, once uninterrupted and once as a chain of processes
that are each killed with SIGKILL at a chosen point and then restarted on the same checkpoint
folder: early (before the first checkpoint), mid-episode, while a checkpoint is being saved,
and right after a checkpoint; the last process runs to the end. The final parameters and
optimiser state, the learning curve (but its wall-clock columns) and a deterministic
evaluation rollout must be equal bit for bit.

A run with model selection (an evaluation every 128 steps, the best model kept) is killed
during the save right after an evaluation and right after a checkpoint: it keeps the same
model, statistics and evaluation curve, and its final model is the uninterrupted run's.

The processes are forks of a forkserver that has imported torch, SB3 and MuJoCo once (a fresh
interpreter per process would spend about 2 s importing them).
"""

from __future__ import annotations

import json
import multiprocessing
import os
import pickle
import signal
import zlib
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from posekit import checkpoint
from posekit.callbacks import WALL_CLOCK_COLUMNS
from posekit.corruption import parse
from posekit.corruption.base import FAMILIES
from posekit.errors import PosekitError
from posekit.keypoints import KeypointSpec, keypoint_spec, known_envs
from posekit.policy import ActionReplay
from posekit.reference import collect_reference
from posekit.selection import Selection
from posekit.training import train_ppo
from posekit.wrappers import PoseRewardWrapper

BUDGET = 384  # six rollouts of 64 steps
EVERY = 64  # a checkpoint at every rollout start after the first
HYPER: dict[str, Any] = {"n_steps": 64, "batch_size": 32, "n_epochs": 2}
CONDITION = "jitter sigma=0.02 + dropout-hold p=0.3 + burst-hold p=0.3 length=5"
#: (how the process dies, at which step); the last process of a chain runs to the end
CHAIN = [
    ("step", 10),  # early: before the first checkpoint, so the next run starts afresh
    ("step", 150),  # mid-episode, mid-rollout: back to the checkpoint at 128
    ("saving", 256),  # during the save at 256: its temporary file is left, 192 is resumed
    ("saved", 320),  # right after the checkpoint at 320 is on disk
]
CASES: dict[str, dict[str, Any]] = {
    "expert": {"env": "Hopper-v5", "normalize": False, "pose": False},
    "cell": {"env": "Hopper-v5", "normalize": False, "pose": True},
    "humanoid": {"env": "Humanoid-v5", "normalize": True, "pose": False},
}
#: with model selection: evaluations at 128, 256 and (the final model) 384, the best at 256
#: with this seed; each process is killed where selection's state matters: during the save
#: at 256 (after the evaluation at 256, which the next process must make again, from 192)
#: and right after the checkpoint at 320 (the last process gets the kept model from it)
SELECTION_CASE: dict[str, Any] = {
    "env": "Hopper-v5",
    "normalize": True,
    "pose": False,
    "seed": 3,
    "selection": Selection(every=128, seeds=(101, 102), max_steps=50),
}
SELECTION_CHAIN = [("saving", 256), ("saved", 320)]
ALL_CASES = {**CASES, "selection": SELECTION_CASE}


def action_dim(env_id: str) -> int:
    shape = gym.make(env_id).action_space.shape
    assert shape is not None
    return shape[0]


def latest(folder: Path) -> tuple[int, Path]:
    """The newest checkpoint in ``folder``: its step and file (there must be one)."""
    found = checkpoint.latest(folder)
    assert found is not None, f"no checkpoint in {folder}"
    return found


def make_env_fn(case: str):
    spec = ALL_CASES[case]
    if not spec["pose"]:
        return lambda: gym.make(spec["env"])
    # a reference of zero actions; the cell's episodes are cut at its end (40 steps)
    dim = action_dim(spec["env"])
    ref = collect_reference(gym.make(spec["env"]), ActionReplay(np.zeros((40, dim))), 0, 40)
    condition = parse(CONDITION)
    return lambda: PoseRewardWrapper(gym.make(spec["env"]), ref, condition, seed=7)


class _Kill(BaseCallback):
    """SIGKILLs its own process at a chosen point (runs after posekit's checkpointer)."""

    def __init__(self, how: str, at: int, folder: Path) -> None:
        super().__init__()
        self.how, self.at, self.folder = how, at, folder

    def _on_step(self) -> bool:
        if self.how == "step" and self.num_timesteps == self.at:
            os.kill(os.getpid(), signal.SIGKILL)
        return True

    def _on_rollout_start(self) -> None:
        if self.how == "saved" and self.num_timesteps == self.at:
            assert checkpoint.checkpoint_path(self.folder, self.at).is_file()
            os.kill(os.getpid(), signal.SIGKILL)


def run(case: str, folder: str, out: str, kill: tuple[str, int] | None) -> None:
    """One training process: resume from ``folder`` if it holds a checkpoint, train, save."""
    folder_path, out_path = Path(folder), Path(out)
    checkpoint.drop_partial(folder_path)  # what posekit.pipeline.execute.execute does before a node
    callbacks: list[BaseCallback] = []
    if kill is not None:
        how, at = kill
        callbacks.append(_Kill(how, at, folder_path))
        if how == "saving":  # die once the temporary file is written, before its rename
            real = os.replace

            def replace(src, dst):
                if Path(dst).name == checkpoint.checkpoint_path(folder_path, at).name:
                    os.kill(os.getpid(), signal.SIGKILL)
                real(src, dst)

            checkpoint.os.replace = replace  # type: ignore[assignment]  # (os itself: this process is about to die anyway)
    progress: list[tuple[int, int]] = []
    make_env = make_env_fn(case)
    spec = ALL_CASES[case]
    result = train_ppo(
        make_env,
        BUDGET,
        spec.get("seed", 5),
        HYPER,
        normalize=spec["normalize"],
        checkpoint_dir=folder_path,
        checkpoint_every=EVERY,
        label=case,
        callbacks=callbacks,
        on_progress=lambda done, budget, rate: progress.append((done, budget)),
        selection=spec.get("selection"),
    )
    out_path.mkdir(parents=True, exist_ok=True)
    model = result.model
    params = {"policy": model.policy.state_dict(), "optimizer": model.policy.optimizer.state_dict()}
    torch.save(params, out_path / "params.pt")
    result.learning_curve.to_parquet(out_path / "curve.parquet")
    if result.final is not None:  # model selection: its tables and the final model too
        assert result.selection is not None and result.selection_episodes is not None
        result.selection.to_parquet(out_path / "selection.parquet")
        result.selection_episodes.to_parquet(out_path / "selection_episodes.parquet")
        torch.save(result.final.get_state(), out_path / "final.pt")
    # a deterministic evaluation: 60 steps from a fixed reset, actions and rewards
    env, actions, rewards = make_env(), [], []
    obs, _ = env.reset(seed=1234)
    for _ in range(60):
        seen = result.vecnormalize.normalize_obs(obs) if result.vecnormalize else obs
        action, _ = model.predict(seen, deterministic=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        actions.append(action)
        rewards.append(reward)
        if terminated or truncated:
            break
    obs_rms = result.vecnormalize.obs_rms if result.vecnormalize else None
    assert not isinstance(obs_rms, dict)  # a Box observation space: one RunningMeanStd
    stats = obs_rms.mean if obs_rms is not None else np.zeros(1)
    np.savez(
        out_path / "eval.npz", actions=np.array(actions), rewards=np.array(rewards), obs_mean=stats
    )
    (out_path / "result.json").write_text(
        json.dumps(
            {
                "resumed_from": result.resumed_from,
                "num_timesteps": int(model.num_timesteps),
                "resumed_checkpoint": None
                if result.resumed_checkpoint is None
                else result.resumed_checkpoint.name,
                "progress": progress,
                "selected_timesteps": result.selected_timesteps,
            }
        )
    )


@pytest.fixture(scope="module")
def ctx():
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(
        [
            "torch",
            "stable_baselines3",
            "mujoco",
            "gymnasium",
            "pandas",
            "posekit.training",
            "posekit.wrappers",
        ]
    )
    return context


def start(ctx, *args):
    proc = ctx.Process(target=run, args=args)
    proc.start()
    return proc


def read(out: Path) -> dict:
    params = torch.load(out / "params.pt", weights_only=False)
    found = {
        "params": params,
        "curve": pd.read_parquet(out / "curve.parquet"),
        "eval": dict(np.load(out / "eval.npz")),
        "result": json.loads((out / "result.json").read_text()),
    }
    if (out / "final.pt").is_file():
        found["final"] = torch.load(out / "final.pt", weights_only=False)
        for name in ("selection", "selection_episodes"):
            found[name] = pd.read_parquet(out / f"{name}.parquet")
    return found


def assert_same(a, b, where: str = "") -> None:
    """Equal bit for bit: tensors by ``torch.equal``, containers element by element."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), where
        for key in a:
            assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list | tuple):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (u, v) in enumerate(zip(a, b)):
            assert_same(u, v, f"{where}[{i}]")
    elif isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and torch.equal(a, b), f"{where} differs"
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray) and np.array_equal(a, b), f"{where} differs"
    elif hasattr(a, "__dict__") and not isinstance(a, type):  # a RunningMeanStd, say
        assert type(a) is type(b), where
        assert_same(vars(a), vars(b), where)
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def elapsed_steps(state: dict) -> int:
    """TimeLimit's step count of the (only) env in a checkpoint."""
    dummy = next(layer for layer in state["venv"] if layer["type"] == "DummyVecEnv")
    return next(layer["_elapsed_steps"] for layer in dummy["envs"][0] if "_elapsed_steps" in layer)


@pytest.mark.slow
@pytest.mark.parametrize("case", list(CASES))
def test_a_run_killed_and_resumed_is_bit_identical(tmp_path, ctx, case):
    reference = start(ctx, case, str(tmp_path / "ref-ckpt"), str(tmp_path / "ref"), None)
    folder = tmp_path / "ckpt"
    newest = []
    for kill in CHAIN:
        proc = start(ctx, case, str(folder), str(tmp_path / "killed"), kill)
        proc.join(120)
        assert proc.exitcode == -signal.SIGKILL, f"{kill}: exit code {proc.exitcode}"
        found = checkpoint.latest(folder)
        newest.append(None if found is None else found[0])
        if kill[0] == "step" and kill[1] == 150:
            assert found and elapsed_steps(checkpoint.load(found[1])) > 0, "not mid-episode"
        if kill[0] == "saving":
            assert any(
                p.name.startswith(".checkpoint_000000000256.pt.tmp") for p in folder.iterdir()
            ), "no temporary file left by the kill"
    assert newest == [None, 128, 192, 320]
    last = start(ctx, case, str(folder), str(tmp_path / "resumed"), None)
    last.join(120)
    reference.join(120)
    assert last.exitcode == 0 and reference.exitcode == 0
    ref, resumed = read(tmp_path / "ref"), read(tmp_path / "resumed")

    assert resumed["result"]["resumed_from"] == 320
    assert resumed["result"]["resumed_checkpoint"] == "checkpoint_000000000320.pt"
    assert ref["result"]["resumed_from"] == 0 and ref["result"]["resumed_checkpoint"] is None
    assert ref["result"]["num_timesteps"] == resumed["result"]["num_timesteps"] == BUDGET
    assert resumed["result"]["progress"] == [[320, BUDGET], [384, BUDGET]]  # resumed, end
    assert [s for s, _ in ref["result"]["progress"]] == list(range(64, BUDGET + 1, 64))
    assert_same(ref["params"], resumed["params"], "params")  # policy and optimiser state
    wall = list(WALL_CLOCK_COLUMNS)
    pd.testing.assert_frame_equal(
        ref["curve"].drop(columns=wall), resumed["curve"].drop(columns=wall), check_exact=True
    )
    for name in ("actions", "rewards", "obs_mean"):
        assert np.array_equal(ref["eval"][name], resumed["eval"][name]), name
    assert len(ref["eval"]["actions"]) > 5

    curve = ref["curve"]
    assert list(curve["timesteps"]) == list(range(64, BUDGET + 1, 64))
    assert curve["train/approx_kl"].notna().all()  # the last update's losses are there too
    pose = curve["rollout/ep_pose_clean_return_mean"]
    if CASES[case]["pose"]:
        assert pose.notna().all()
        assert (curve["rollout/ep_trained_return_mean"] <= pose + 1e-9).all()  # corrupted
    else:
        assert pose.isna().all()
        np.testing.assert_allclose(
            curve["rollout/ep_trained_return_mean"], curve["rollout/ep_rew_mean"], rtol=1e-6
        )
    assert not any(p.name.startswith(".") for p in folder.iterdir())
    assert len(list(folder.glob("checkpoint_*.pt"))) <= 2  # checkpoint_keep


@pytest.mark.slow
def test_a_run_with_model_selection_killed_and_resumed_is_bit_identical(tmp_path, ctx):
    case = "selection"
    reference = start(ctx, case, str(tmp_path / "ref-ckpt"), str(tmp_path / "ref"), None)
    folder = tmp_path / "ckpt"
    for kill in SELECTION_CHAIN:
        proc = start(ctx, case, str(folder), str(tmp_path / "killed"), kill)
        proc.join(120)
        assert proc.exitcode == -signal.SIGKILL, f"{kill}: exit code {proc.exitcode}"
        if kill[0] == "saving":  # killed after the evaluation at 256, before its checkpoint
            assert latest(folder)[0] == 192
            rows = checkpoint.load(latest(folder)[1])["selection"]["rows"]
            assert [r["timesteps"] for r in rows] == [128]
    saved = checkpoint.load(latest(folder)[1])["selection"]
    assert [r["timesteps"] for r in saved["rows"]] == [128, 256]
    assert saved["best"]["timesteps"] == 256, "seed 3 no longer makes 256 the best"
    last = start(ctx, case, str(folder), str(tmp_path / "resumed"), None)
    last.join(120)
    reference.join(120)
    assert last.exitcode == 0 and reference.exitcode == 0
    ref, resumed = read(tmp_path / "ref"), read(tmp_path / "resumed")
    assert resumed["result"]["resumed_from"] == 320 and ref["result"]["resumed_from"] == 0
    assert ref["result"]["selected_timesteps"] == resumed["result"]["selected_timesteps"] == 256
    assert_same(ref["params"], resumed["params"], "params")  # the selected model
    assert_same(ref["final"], resumed["final"], "final")  # and the final one
    for name in ("selection", "selection_episodes"):  # neither repeated nor skipped
        pd.testing.assert_frame_equal(ref[name], resumed[name], check_exact=True)
    assert list(ref["selection"]["timesteps"]) == [128, 256, 384]
    assert ref["selection"]["selected"].tolist() == [False, True, False]
    for name in ("actions", "rewards", "obs_mean"):  # with the selected statistics
        assert np.array_equal(ref["eval"][name], resumed["eval"][name]), name
    assert not np.array_equal(ref["eval"]["obs_mean"], ref["final"]["obs_rms"].mean)
    wall = list(WALL_CLOCK_COLUMNS)
    pd.testing.assert_frame_equal(
        ref["curve"].drop(columns=wall), resumed["curve"].drop(columns=wall), check_exact=True
    )


# -- the state pieces, without training ---------------------------------------------------
def _applies(text: str, spec: KeypointSpec) -> bool:
    try:
        parse(text).check(spec)
    except PosekitError:
        return False
    return True


#: every registered family's examples that start unbound (the detector families resume as
#: their bound forms, tests/test_detector_stage.py), clean, masked dropout at a rate where its
#: draws matter (its example is p=1.0), and one composition
STARTABLE = [
    "clean",
    *(text for _, cls in sorted(FAMILIES.items()) if not cls.binds_to for text in cls.examples),
    "dropout-masked p=0.3",
    "jitter sigma=0.05 + dropout-hold p=0.3 + burst-zero p=0.2 length=4.0 + confidence sigma=0.1",
]


@pytest.mark.parametrize("text", STARTABLE)
def test_a_corruption_episode_continues_exactly_from_its_state(text):
    spec = next(spec for spec in map(keypoint_spec, known_envs()) if _applies(text, spec))
    clean = np.random.default_rng(0).normal(size=(300, spec.num_keypoints, 2))
    corruption = parse(text)
    episode = corruption.start(spec, np.random.default_rng([3, 4]), clean[0])
    for t in range(37):  # part way into a DrawBuffer block
        episode.corrupt(clean[t])
    state = pickle.loads(pickle.dumps(episode.get_state()))
    expected = [episode.corrupt(clean[t]) for t in range(37, 300)]
    # an episode started with another generator and other keypoints, then set to the state
    other = corruption.start(spec, np.random.default_rng(99), clean[5] + 1.0)
    other.set_state(state)
    got = [other.corrupt(clean[t]) for t in range(37, 300)]
    for e, g in zip(expected, got):
        assert np.array_equal(e.keypoints, g.keypoints)
        assert (e.confidence is None) == (g.confidence is None)
        if e.confidence is not None and g.confidence is not None:
            assert np.array_equal(e.confidence, g.confidence)


@pytest.mark.parametrize("env_id", known_envs())
def test_an_env_continues_exactly_from_its_state(env_id):
    """MuJoCo state with its derived quantities, np_random, TimeLimit and the pose wrapper."""
    dim = action_dim(env_id)
    ref = collect_reference(gym.make(env_id), ActionReplay(np.zeros((30, dim))), 0, 30)

    def make():
        return PoseRewardWrapper(gym.make(env_id), ref, parse(CONDITION), seed=3)

    actions = np.random.default_rng(1).uniform(-0.4, 0.4, (120, dim))
    env = make()
    env.reset(seed=0)
    for a in actions[:17]:
        env.step(a)
    state = pickle.loads(pickle.dumps(checkpoint.env_state(env)))

    def play(env):
        out = []
        for a in actions[17:]:
            obs, reward, terminated, truncated, info = env.step(a)
            out.append((obs, reward, terminated, truncated, info, env.keypoints.copy()))
            if terminated or truncated:  # the next episode draws its noise from np_random
                out.append(env.reset())
        return out

    expected = play(env)
    fresh = make()
    fresh.reset(seed=42)
    fresh.step(actions[0])
    checkpoint.set_env_state(fresh, state)
    got = play(fresh)
    assert len(got) == len(expected) and any(len(x) == 2 for x in expected)  # a reset or more
    for e, g in zip(expected, got):
        for u, v in zip(e, g):
            if isinstance(u, dict):
                assert u.keys() == v.keys() and all(np.array_equal(u[k], v[k]) for k in u)
            else:
                assert np.array_equal(u, v)


def test_mjdata_in_a_checkpoint_is_small():
    env = gym.make("Humanoid-v5")
    env.reset(seed=0)
    state = checkpoint.env_state(env)
    assert len(state[-1]["mjdata"]) < 200_000
    assert pickle.loads(zlib.decompress(state[-1]["mjdata"])).qpos.shape == (24,)


def test_drop_partial_removes_leftovers_and_keeps_checkpoints(tmp_path):
    whole = checkpoint.save(tmp_path, 64, {"x": 1})
    (tmp_path / ".checkpoint_000000000128.pt.tmp123").write_bytes(b"half")
    (tmp_path / "ppo_512_steps.zip").write_bytes(b"PK")
    (tmp_path / "ppo_vecnormalize_512_steps.pkl").write_bytes(b"")
    removed = checkpoint.drop_partial(tmp_path)
    assert sorted(p.name for p in removed) == [
        ".checkpoint_000000000128.pt.tmp123",
        "ppo_512_steps.zip",
        "ppo_vecnormalize_512_steps.pkl",
    ]
    assert [p.name for p in tmp_path.iterdir()] == [whole.name]
    assert checkpoint.latest(tmp_path) == (64, whole)
    assert checkpoint.load(whole)["x"] == 1
    assert checkpoint.drop_partial(tmp_path / "absent") == []


def test_an_unreadable_newest_checkpoint_falls_back_to_the_one_before(tmp_path):
    older = checkpoint.save(tmp_path, 64, {"x": 1})
    checkpoint.checkpoint_path(tmp_path, 128).write_bytes(b"not a checkpoint")
    found = checkpoint.load_latest(tmp_path)
    assert found is not None
    path, state = found
    assert path == older and state["x"] == 1
    assert checkpoint.latest(tmp_path) == (64, older)


def test_reward_normalisation_resumes_exactly_too(tmp_path):
    """VecNormalize with rewards (its discounted returns are state too), resumed in-process."""
    make = make_env_fn("expert")
    kwargs: dict[str, Any] = {"normalize": True, "norm_reward": True}
    whole = train_ppo(
        make,
        256,
        2,
        HYPER,
        checkpoint_dir=tmp_path / "a",
        checkpoint_every=64,
        checkpoint_keep=0,
        **kwargs,
    )
    (tmp_path / "b").mkdir()
    cut = checkpoint.checkpoint_path(tmp_path / "a", 128)
    cut.rename(tmp_path / "b" / cut.name)
    resumed = train_ppo(make, 256, 2, HYPER, checkpoint_dir=tmp_path / "b", **kwargs)
    assert resumed.resumed_from == 128
    assert_same(whole.model.policy.state_dict(), resumed.model.policy.state_dict())
    assert whole.vecnormalize is not None and resumed.vecnormalize is not None
    assert np.array_equal(whole.vecnormalize.ret_rms.var, resumed.vecnormalize.ret_rms.var)
    # the returns that scale the rewards are discounted with PPO's gamma (SB3's default here)
    assert whole.vecnormalize.gamma == resumed.vecnormalize.gamma == 0.99
    wall = list(WALL_CLOCK_COLUMNS)
    pd.testing.assert_frame_equal(
        whole.learning_curve.drop(columns=wall), resumed.learning_curve.drop(columns=wall)
    )


def test_reward_normalisation_discounts_with_ppos_gamma():
    """As RL Baselines3 Zoo does: VecNormalize's return discount is the algorithm's gamma
    (VecNormalize's own default, 0.99, would scale Humanoid's rewards for a gamma of 0.95)."""
    make = make_env_fn("expert")
    result = train_ppo(make, 64, 0, HYPER | {"gamma": 0.95}, normalize=True, norm_reward=True)
    assert result.vecnormalize is not None and result.vecnormalize.gamma == 0.95
    assert isinstance(result.model, PPO) and result.model.gamma == 0.95


def test_a_checkpoint_of_another_run_is_refused(tmp_path):
    make = make_env_fn("expert")
    train_ppo(make, 128, 0, HYPER, checkpoint_dir=tmp_path, checkpoint_every=64)
    with pytest.raises(PosekitError, match="is of another run"):
        train_ppo(make, 128, 1, HYPER, checkpoint_dir=tmp_path, checkpoint_every=64)


def test_progress_hook_and_learning_curve_of_a_fresh_run(tmp_path):
    calls = []
    result = train_ppo(
        make_env_fn("cell"), 192, 0, HYPER, on_progress=lambda *args: calls.append(args)
    )
    assert [(s, b) for s, b, _ in calls] == [(64, 192), (128, 192), (192, 192)]
    assert all(rate > 0 for *_, rate in calls)
    curve = result.learning_curve
    assert result.resumed_from == 0 and result.resumed_checkpoint is None
    assert list(curve["iteration"]) == [1, 2, 3] and list(curve["timesteps"]) == [64, 128, 192]
    for column in (
        "rollout/ep_env_return_mean",
        "rollout/ep_pose_clean_return_mean",
        "rollout/ep_trained_return_mean",
        "rollout/ep_len_mean",
        "time/fps",
        "train/policy_gradient_loss",
        "train/value_loss",
        "train/entropy_loss",
        "train/approx_kl",
        "train/clip_fraction",
        "train/loss",
    ):
        assert column in curve.columns, column
    assert list(curve["train/n_updates"]) == [2, 4, 6]  # each row's own update
    curve.to_parquet(tmp_path / "curve.parquet")
    pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "curve.parquet"), curve)


def test_tensorboard_logs(tmp_path):
    try:
        import torch.utils.tensorboard  # noqa: F401
    except ImportError:
        from posekit.errors import PosekitError

        with pytest.raises(PosekitError, match="pip install tensorboard"):
            train_ppo(make_env_fn("expert"), 64, 0, HYPER, tensorboard_log=str(tmp_path))
        return
    logs, folder = tmp_path / "tb", tmp_path / "ckpt"
    kwargs = {
        "tensorboard_log": str(logs),
        "tb_log_name": "expert Hopper-v5",
        "checkpoint_dir": folder,
        "checkpoint_every": 64,
        "checkpoint_keep": 0,
    }
    train_ppo(make_env_fn("expert"), 192, 0, HYPER, **kwargs)
    assert [p.name for p in logs.iterdir()] == ["expert Hopper-v5_1"]
    checkpoint.checkpoint_path(folder, 128).unlink()  # as if killed before the one at 128
    assert train_ppo(make_env_fn("expert"), 192, 0, HYPER, **kwargs).resumed_from == 64
    assert [p.name for p in logs.iterdir()] == ["expert Hopper-v5_1"]  # the same run goes on
    assert len(list((logs / "expert Hopper-v5_1").glob("events.out.tfevents.*"))) == 2
