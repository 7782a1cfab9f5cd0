"""Experts from a user's SB3 zip, the standalone sweep, and exact resume of a killed node."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from posekit import checkpoint
from posekit.errors import ConfigError
from posekit.flows.cli import main
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.execute import execute
from posekit.pipeline.loading import load_profile
from posekit.pipeline.params import ExpertParams
from posekit.pipeline.plan import build_plan
from posekit.pipeline.stages import load_reference
from posekit.pipeline.store import ArtifactStore


@pytest.fixture(scope="module")
def user_expert(tmp_path_factory):
    """A tiny PPO expert saved the way a user would: zip plus VecNormalize statistics."""
    folder = tmp_path_factory.mktemp("user-expert")
    venv = VecNormalize(DummyVecEnv([lambda: gym.make("Hopper-v5")]), norm_reward=False)
    model = PPO("MlpPolicy", venv, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.set_logger(Logger(None, []))  # SB3's default logger makes a folder in the temp dir
    model.learn(256)
    model.save(folder / "expert.zip")
    venv.save(str(folder / "vecnormalize.pkl"))
    walker = VecNormalize(DummyVecEnv([lambda: gym.make("Walker2d-v5")]))
    walker.save(str(folder / "walker_vecnormalize.pkl"))
    (folder / "not_sb3.zip").write_bytes(b"PK\x05\x06" + b"\x00" * 18)  # an empty zip
    return folder


def study_with_expert(tmp_path, expert: dict) -> StudyConfig:
    data = yaml.safe_load(load_profile("smoke").to_yaml())
    data["envs"] = ["Hopper-v5"]
    data["experts"] = {"Hopper-v5": expert}
    data["reference"]["length"] = 25
    return StudyConfig.from_dict(data)


@pytest.mark.parametrize("with_stats", [False, True])
def test_a_users_zip_replaces_expert_training(tmp_path, user_expert, with_stats):
    expert = {"path": str(user_expert / "expert.zip")}
    if with_stats:
        expert["vecnormalize"] = str(user_expert / "vecnormalize.pkl")
    nodes = build_plan(study_with_expert(tmp_path, expert))
    expert_node, ref_node = nodes[0], nodes[1]
    params = expert_node.params
    assert isinstance(params, ExpertParams) and params.source == "file" and params.budget is None
    store = ArtifactStore(tmp_path / "store")
    summary = execute(expert_node.spec(), store)
    assert summary == {"source": "file", "budget": None}
    manifest = store.manifest("expert", expert_node.key)
    assert manifest is not None
    files = set(manifest.files)
    assert files == ({"model.zip", "vecnormalize.pkl"} if with_stats else {"model.zip"})
    execute(ref_node.spec(), store)
    ref = load_reference(store, ref_node.key)

    # the reference is exactly what the user's model does (on normalised obs if stats given)
    model = PPO.load(user_expert / "expert.zip", device="cpu")
    venv = DummyVecEnv([lambda: gym.make("Hopper-v5")])
    stats = VecNormalize.load(str(user_expert / "vecnormalize.pkl"), venv)
    env = gym.make("Hopper-v5")
    obs, _ = env.reset(seed=0)
    for t in range(3):
        seen = stats.normalize_obs(obs) if with_stats else obs
        action, _ = model.predict(seen, deterministic=True)
        np.testing.assert_allclose(ref.actions[t], action, rtol=1e-6)
        obs, *_ = env.step(action)


@pytest.mark.parametrize(
    "expert, message",
    [
        ({"path": "/nope/expert.zip"}, "is not a file"),
        ({"path": "NOT_SB3"}, "is not an SB3 zip"),
        ({"path": "ZIP", "vecnormalize": "WALKER"}, "observations of shape (17,), but Hopper-v5"),
    ],
)
def test_bad_expert_files_are_rejected_before_anything_runs(tmp_path, user_expert, expert, message):
    names = {"NOT_SB3": "not_sb3.zip", "ZIP": "expert.zip", "WALKER": "walker_vecnormalize.pkl"}
    expert = {k: str(user_expert / names[v]) if v in names else v for k, v in expert.items()}
    with pytest.raises(ConfigError) as info:
        study_with_expert(tmp_path, expert)
    assert message in str(info.value) and "experts" in str(info.value)


def test_posekit_sweep_audits_an_expert_without_training(tmp_path, user_expert, capsys):
    out = tmp_path / "audit"
    code = main(
        [
            "sweep",
            "--env",
            "Hopper-v5",
            "--expert",
            str(user_expert / "expert.zip"),
            "--vecnormalize",
            str(user_expert / "vecnormalize.pkl"),
            "--out",
            str(out),
            "--episodes",
            "2",
            "--reference-length",
            "50",
            "--rates",
            "0.1",
            "0.5",
            "--seeds",
            "3",
        ]
    )
    assert code == 0
    table = pd.read_parquet(out / "sweep.parquet")
    assert set(zip(table.rule, table.p, table.seed)) == {
        (r, p, s) for r in ("zero", "masked", "hold") for p in (0.1, 0.5) for s in range(3)
    }
    assert len(table) == 18 and (out / "sweep.png").stat().st_size > 1000
    assert "Spearman" in capsys.readouterr().out


def test_sweep_rejects_bad_arguments_cleanly(tmp_path, user_expert, capsys):
    assert main(["sweep", "--env", "Hopper-v5", "--expert", str(tmp_path / "x.zip")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert (
        main(
            [
                "sweep",
                "--env",
                "Hopper-v5",
                "--expert",
                str(user_expert / "expert.zip"),
                "--rates",
                "1.5",
            ]
        )
        == 2
    )
    assert "rate 1.5 is outside [0, 1]" in capsys.readouterr().err


KILLABLE = """
import sys
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.plan import build_plan
from posekit.pipeline.execute import execute
from posekit.pipeline.store import ArtifactStore
import json
cfg = StudyConfig.from_dict(json.loads(sys.argv[1]))
store = ArtifactStore(sys.argv[2])
nodes = {(n.stage, n.cell): n for n in build_plan(cfg)}
train = next(n for n in build_plan(cfg) if n.stage == "train")
for n in build_plan(cfg):
    if n.stage in ("expert", "reference") and not store.exists(n.stage, n.key):
        execute(n.spec(), store)
print("TRAIN", train.key, flush=True)
print(json.dumps(execute(train.spec(), store)), flush=True)
"""


@pytest.mark.slow
def test_a_cell_killed_during_training_resumes_exactly_from_its_checkpoint(tmp_path):
    """The train node killed with SIGKILL the moment a checkpoint is on disk, then computed
    again by ``execute``: it resumes from that checkpoint and ends with exactly the
    parameters of the same node computed without interruption."""
    data = yaml.safe_load(load_profile("smoke").to_yaml())
    data.update(envs=["Hopper-v5"], seeds=[0])
    data["experts"] = {"Hopper-v5": {"budget": 256, "ppo": {"n_steps": 128, "n_epochs": 1}}}
    data["groups"] = [{"name": "main", "budget": 2048, "conditions": ["dropout-hold p=0.3"]}]
    data["ppo"] = {"n_steps": 128, "batch_size": 64, "n_epochs": 1}
    data["training"] = {"checkpoint_every": 256, "log_every": 1000}
    store_dir = tmp_path / "store"
    cmd = [sys.executable, "-c", KILLABLE, json.dumps(data), str(store_dir)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=os.environ.copy())
    assert proc.stdout is not None
    key = proc.stdout.readline().split()[1]
    checkpoints = store_dir / ".checkpoints" / "train" / key
    deadline = time.monotonic() + 120
    while not (checkpoints / "checkpoint_000000001024.pt").exists():
        assert proc.poll() is None and time.monotonic() < deadline, "no checkpoint at 1024"
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)  # training on, perhaps in the middle of a later save
    proc.wait()
    store = ArtifactStore(store_dir)
    assert not store.exists("train", key), "the killed cell must not read as complete"
    latest = checkpoint.latest(checkpoints)
    assert latest is not None
    steps, _ = latest
    assert 1024 <= steps < 2048

    train = next(n for n in build_plan(StudyConfig.from_dict(data)) if n.stage == "train")
    assert train.key == key
    summary = execute(train.spec(), store)
    assert summary["resumed_from"] == steps
    assert summary["num_timesteps"] == 2048
    assert store.exists("train", key) and not checkpoints.exists()

    # the same node, never interrupted, in a store of its own
    fresh = ArtifactStore(tmp_path / "fresh")
    for node in build_plan(StudyConfig.from_dict(data)):
        if node.stage in ("expert", "reference", "train"):
            execute(node.spec(), fresh)
    assert fresh.exists("train", key)
    resumed = PPO.load(store.local_path("train", key, "model.zip"), device="cpu")
    uncut = PPO.load(fresh.local_path("train", key, "model.zip"), device="cpu")
    resumed_tensors = resumed.policy.state_dict()
    for name, tensor in uncut.policy.state_dict().items():
        assert torch.equal(tensor, resumed_tensors[name]), name
