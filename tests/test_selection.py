"""Model selection in train_ppo: periodic deterministic evaluations, the best model kept.

Tiny Hopper runs (rollouts of 64 steps, an evaluation every 128 steps on two seeds, episodes
cut at 50 steps). Each training seed below was chosen so that the best evaluation is neither
the first nor the final one on this machine's library versions (constraints.txt); the tests
say so if that ever stops holding. The SIGKILL-and-resume case is in tests/test_resume.py
(``test_a_run_with_model_selection_killed_and_resumed_is_bit_identical``).
"""

from __future__ import annotations

import copy
import logging
import pickle
from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch
from stable_baselines3 import PPO

from posekit import checkpoint
from posekit.callbacks import WALL_CLOCK_COLUMNS
from posekit.errors import PosekitError
from posekit.policy import NormalizedPolicy
from posekit.reference import collect_reference
from posekit.selection import PolicySnapshot, Selection, evaluate_episodes
from posekit.training import train_ppo

torch.set_num_threads(1)

HYPER: dict[str, Any] = {"n_steps": 64, "batch_size": 32, "n_epochs": 2}
MAX_STEPS = 50
SELECTION = Selection(every=128, seeds=(101, 102), max_steps=MAX_STEPS)
BUDGET = 512  # evaluations at 128, 256, 384 and (the final model) 512
NORMALIZED_SEED = 3  # with VecNormalize: the best is at 256 steps
PLAIN_SEED = 1  # without: the best is at 128, 256 and 384 do worse, 512 better again


def make_env() -> gym.Env:
    return gym.make("Hopper-v5")


def same_tensors(a: dict, b: dict) -> bool:
    """State dicts (nested, as an optimiser's) equal bit for bit."""
    if isinstance(a, dict):
        return (
            isinstance(b, dict)
            and a.keys() == b.keys()
            and all(same_tensors(a[k], b[k]) for k in a)
        )
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(same_tensors(u, v) for u, v in zip(a, b))
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return a == b


def same_rms(a, b) -> bool:
    return np.array_equal(a.mean, b.mean) and np.array_equal(a.var, b.var) and a.count == b.count


def without_wall_clock(curve: pd.DataFrame) -> pd.DataFrame:
    return curve.drop(columns=list(WALL_CLOCK_COLUMNS))


def ckpt_venv(state: dict, kind: str) -> dict:
    return next(layer for layer in state["venv"] if layer["type"] == kind)


@pytest.fixture(scope="module")
def normalized(tmp_path_factory):
    """The same VecNormalize run with and without selection, both checkpointing at every
    evaluation (so each checkpoint holds the moment of an evaluation), all kept."""
    root = tmp_path_factory.mktemp("normalized")
    kwargs: dict[str, Any] = {"normalize": True, "checkpoint_every": 128, "checkpoint_keep": 0}
    with_ = train_ppo(
        make_env,
        BUDGET,
        NORMALIZED_SEED,
        HYPER,
        selection=SELECTION,
        checkpoint_dir=root / "with",
        **kwargs,
    )
    without = train_ppo(
        make_env, BUDGET, NORMALIZED_SEED, HYPER, checkpoint_dir=root / "without", **kwargs
    )
    return with_, without, root


def test_the_evaluation_curve_and_the_kept_row(normalized, tmp_path):
    result, without, _ = normalized
    curve, episodes = result.selection, result.selection_episodes
    assert list(curve.columns) == [
        "timesteps",
        "mean_return",
        "std_return",
        "mean_length",
        "min_length",
        "n_terminated",
        "selected",
    ]
    assert list(curve["timesteps"]) == [128, 256, 384, 512]
    assert list(episodes.columns) == [
        "timesteps",
        "eval_seed",
        "env_return",
        "length",
        "terminated",
    ]
    assert list(episodes["eval_seed"]) == [101, 102] * 4
    by_step = episodes.groupby("timesteps")
    np.testing.assert_array_equal(by_step["env_return"].mean().to_numpy(), curve["mean_return"])
    np.testing.assert_array_equal(by_step["length"].min().to_numpy(), curve["min_length"])
    assert (curve["mean_length"] <= 50).all()
    # the highest mean return, the first of equals
    best = int(curve["timesteps"][int(np.argmax(curve["mean_return"].to_numpy()))])
    assert result.selected_timesteps == best
    assert curve["selected"].tolist() == (curve["timesteps"] == best).tolist()
    assert 128 < best < BUDGET, f"seed {NORMALIZED_SEED} no longer makes a middle model best"
    assert without.selection is None and without.selected_timesteps is None
    assert without.final is None and without.selection_episodes is None
    for name, table in (("curve", curve), ("episodes", episodes)):  # as the stage stores them
        table.to_parquet(tmp_path / f"{name}.parquet", index=False)
        pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / f"{name}.parquet"), table)


def test_selection_does_not_disturb_training(normalized):
    """The final parameters, optimiser state, VecNormalize statistics, learning curve and every
    checkpoint's training state are those of the same run without selection."""
    result, without, root = normalized
    final = result.final
    assert final is not None and final.timesteps == BUDGET
    assert same_tensors(final.policy, without.model.policy.state_dict())
    assert same_tensors(final.optimizer, without.model.policy.optimizer.state_dict())
    assert same_rms(final.obs_rms, without.vecnormalize.obs_rms)
    pd.testing.assert_frame_equal(
        without_wall_clock(result.learning_curve),
        without_wall_clock(without.learning_curve),
        check_exact=True,
    )
    for steps in (128, 256, 384):
        a = checkpoint.load(checkpoint.checkpoint_path(root / "with", steps))
        b = checkpoint.load(checkpoint.checkpoint_path(root / "without", steps))
        assert same_tensors(a["model"]["policy"], b["model"]["policy"]), steps
        assert same_tensors(a["rng"], b["rng"]), steps  # nothing drew from a generator
        assert same_rms(
            ckpt_venv(a, "VecNormalize")["obs_rms"], ckpt_venv(b, "VecNormalize")["obs_rms"]
        ), steps
        assert b["selection"] is None
        assert a["selection"]["next_due"] == steps + 128  # evaluated, then checkpointed
        assert [r["timesteps"] for r in a["selection"]["rows"]] == list(range(128, steps + 1, 128))


def test_each_row_is_the_evaluation_of_its_moment(normalized):
    """Re-evaluating the policy and statistics each checkpoint (taken right after the
    evaluation at the same rollout start) holds gives that row's episodes exactly."""
    result, _, root = normalized
    model = PPO("MlpPolicy", make_env(), seed=0, device="cpu", **HYPER)
    episodes = result.selection_episodes
    for steps in (128, 256, 384, 512):
        if steps < BUDGET:
            state = checkpoint.load(checkpoint.checkpoint_path(root / "with", steps))
            model.policy.load_state_dict(state["model"]["policy"])
            rms = ckpt_venv(state, "VecNormalize")["obs_rms"]
        else:
            model.policy.load_state_dict(result.final.policy)
            rms = result.final.obs_rms
        got = pd.DataFrame(
            evaluate_episodes(
                NormalizedPolicy(model, rms), make_env, SELECTION.seeds, SELECTION.max_steps
            )
        )
        want = episodes[episodes["timesteps"] == steps].drop(columns="timesteps")
        pd.testing.assert_frame_equal(got, want.reset_index(drop=True), check_exact=True)


def test_the_returned_model_and_statistics_are_the_selected_ones(normalized, tmp_path):
    """Saved and loaded as the reference stage loads an expert, the returned model replays
    the selected row's episodes; its statistics are those of the selected moment."""
    result, _, root = normalized
    steps = result.selected_timesteps
    state = checkpoint.load(checkpoint.checkpoint_path(root / "with", steps))
    assert same_tensors(result.model.policy.state_dict(), state["model"]["policy"])
    assert same_tensors(result.model.policy.optimizer.state_dict(), state["model"]["optimizer"])
    saved_rms = ckpt_venv(state, "VecNormalize")
    assert same_rms(result.vecnormalize.obs_rms, saved_rms["obs_rms"])
    assert same_rms(result.vecnormalize.ret_rms, saved_rms["ret_rms"])
    assert not np.array_equal(result.vecnormalize.obs_rms.mean, result.final.obs_rms.mean)
    assert result.vecnormalize.obs_rms.count < result.final.obs_rms.count
    assert result.vecnormalize.training is False

    result.model.save(tmp_path / "model.zip")
    result.vecnormalize.save(str(tmp_path / "vecnormalize.pkl"))
    with open(tmp_path / "vecnormalize.pkl", "rb") as f:
        stats = pickle.load(f)  # noqa: S301 - written just above
    expert = NormalizedPolicy.from_vecnormalize(
        PPO.load(tmp_path / "model.zip", device="cpu"), stats
    )
    row = result.selection_episodes.query("timesteps == @steps")
    for seed, env_return, length in zip(row["eval_seed"], row["env_return"], row["length"]):
        ref = collect_reference(make_env(), expert, int(seed), MAX_STEPS)
        assert (ref.env_return, ref.length) == (env_return, length), seed


def test_without_vecnormalize_the_kept_model_replays_its_row(tmp_path, caplog):
    caplog.set_level(logging.INFO, logger="posekit")
    budget = 384
    result = train_ppo(make_env, budget, PLAIN_SEED, HYPER, selection=SELECTION, label="expert x")
    without = train_ppo(make_env, budget, PLAIN_SEED, HYPER)
    curve, final, episodes = result.selection, result.final, result.selection_episodes
    assert curve is not None and final is not None and episodes is not None
    assert list(curve["timesteps"]) == [128, 256, 384]
    assert result.selected_timesteps == 128, f"seed {PLAIN_SEED}: the best is no longer first"
    assert curve["selected"].tolist() == [True, False, False]
    assert result.vecnormalize is None and final.obs_rms is None
    assert same_tensors(final.policy, without.model.policy.state_dict())
    pd.testing.assert_frame_equal(
        without_wall_clock(result.learning_curve), without_wall_clock(without.learning_curve)
    )
    assert not same_tensors(result.model.policy.state_dict(), final.policy)

    result.model.save(tmp_path / "model.zip")
    expert = PPO.load(tmp_path / "model.zip", device="cpu")
    row = episodes.query("timesteps == 128")
    for seed, env_return, length in zip(row["eval_seed"], row["env_return"], row["length"]):
        ref = collect_reference(make_env(), expert, int(seed), MAX_STEPS)
        assert (ref.env_return, ref.length) == (env_return, length), seed

    lines = [r.getMessage() for r in caplog.records if "evaluation at" in r.getMessage()]
    assert len(lines) == 3
    assert lines[0].startswith("expert x: evaluation at 128 steps: mean return ")
    assert lines[0].endswith("(best so far)")
    assert lines[1].endswith(f"(best: {curve['mean_return'][0]:.1f} at 128 steps)")


def test_a_tie_keeps_the_earlier_evaluation(monkeypatch):
    """Scripted evaluations 1, 3, 3, 2: the first 3 is kept (a later equal does not replace)."""
    script, seen = iter([1.0, 3.0, 3.0, 2.0]), []

    def scripted(policy, make_env, seeds, max_steps=None):
        seen.append(copy.deepcopy(policy.policy.state_dict()))
        value = next(script)
        return [
            {"eval_seed": s, "env_return": value, "length": 5, "terminated": True} for s in seeds
        ]

    from posekit import selection as selection_module

    monkeypatch.setattr(selection_module, "evaluate_episodes", scripted)
    selection = Selection(every=64, seeds=(7, 8))
    result = train_ppo(make_env, 256, 0, HYPER, selection=selection)
    curve, final = result.selection, result.final
    assert curve is not None and final is not None
    assert list(curve["timesteps"]) == [64, 128, 192, 256]
    assert result.selected_timesteps == 128
    assert curve["selected"].tolist() == [False, True, False, False]
    assert same_tensors(result.model.policy.state_dict(), seen[1])
    assert same_tensors(final.policy, seen[3])
    assert not same_tensors(seen[1], seen[2])  # the tie was between different models
    assert (curve["n_terminated"] == 2).all()


def test_selection_settings_are_checked():
    seeds: Any = [3, 4]  # a list, as a config gives it, becomes a tuple
    assert Selection(10, seeds).seeds == (3, 4)
    bad_settings: list[dict[str, Any]] = [
        {"every": 0, "seeds": (1,)},
        {"every": 5, "seeds": ()},
        {"every": 5, "seeds": (1, 1)},
        {"every": 5, "seeds": (1,), "max_steps": 0},
        {"every": 5, "seeds": (1,), "criterion": "length"},
    ]
    for bad in bad_settings:
        with pytest.raises(PosekitError):
            Selection(**bad)


def test_a_checkpoint_without_selection_is_not_resumed_with_it(tmp_path):
    train_ppo(make_env, 128, 0, HYPER, checkpoint_dir=tmp_path, checkpoint_every=64)
    with pytest.raises(PosekitError, match="is of another run"):
        train_ppo(
            make_env,
            128,
            0,
            HYPER,
            checkpoint_dir=tmp_path,
            checkpoint_every=64,
            selection=SELECTION,
        )


def test_a_snapshot_round_trips_through_its_state():
    model = PPO("MlpPolicy", make_env(), seed=0, device="cpu", **HYPER)
    snap = PolicySnapshot.take(model, 64)
    back = PolicySnapshot.from_state(pickle.loads(pickle.dumps(snap.get_state())))
    assert back.timesteps == 64 and same_tensors(back.policy, snap.policy)
    assert same_tensors(back.optimizer, snap.optimizer) and back.obs_rms is None
