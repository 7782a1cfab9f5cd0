"""SAC experts (posekit.offpolicy): exact resume with the replay buffer, selection, the stage."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from posekit.callbacks import WALL_CLOCK_COLUMNS
from posekit.offpolicy import train_sac
from posekit.pipeline.config import SACConfig
from posekit.selection import Selection
from tests.studies import tiny_study

TINY = SACConfig(
    learning_starts=100, buffer_size=1000, batch_size=32, net_arch=[16, 16]
).sb3_kwargs()


def _train(checkpoint_dir=None, budget=600, selection=True):
    return train_sac(
        lambda: gym.make("Hopper-v5"),
        budget,
        seed=3,
        hyperparameters=TINY,
        checkpoint_dir=checkpoint_dir,
        checkpoint_every=300 if checkpoint_dir is not None else 0,
        log_every=10**9,
        selection=Selection(every=200, seeds=(20_000, 20_001), max_steps=50) if selection else None,
    )


def _same_parameters(a, b):
    sa, sb = a.model.policy.state_dict(), b.model.policy.state_dict()
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


@pytest.mark.slow
def test_a_resumed_run_equals_an_uninterrupted_one(tmp_path):
    straight = _train()
    first = _train(tmp_path)  # checkpoints at 300 steps on its way to 600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint_000000000300.pt"]
    resumed = _train(tmp_path)  # starts from the 300-step checkpoint
    assert resumed.resumed_from == 300 and first.resumed_from == 0
    for run in (first, resumed):
        assert _same_parameters(straight, run)
        assert run.model.replay_buffer.pos == straight.model.replay_buffer.pos
        assert np.array_equal(
            run.model.replay_buffer.observations, straight.model.replay_buffer.observations
        )
        assert run.selection is not None and straight.selection is not None
        assert run.selection.equals(straight.selection)
        assert run.selected_timesteps == straight.selected_timesteps
        curve = run.learning_curve.drop(columns=list(WALL_CLOCK_COLUMNS))
        reference = straight.learning_curve.drop(columns=list(WALL_CLOCK_COLUMNS))
        assert curve.equals(reference)
    # the kept model is the best evaluation's, not the final one
    kept = straight.selection[straight.selection["selected"]]
    assert len(kept) == 1
    assert kept["mean_return"].iloc[0] == straight.selection["mean_return"].max()
    assert list(straight.selection["timesteps"]) == [200, 400, 600]


def test_a_checkpoint_holds_the_replay_buffer_as_tensors_on_its_own_memory(tmp_path):
    """The buffer's filled part goes into the checkpoint as tensors that share the replay
    buffer's memory (torch.save writes their bytes as they are: no copy, where a numpy array
    would be pickled through several), and reads back into a fresh SAC, as a checkpoint
    written with numpy arrays still does."""
    from stable_baselines3 import SAC

    from posekit import checkpoint, offpolicy

    def model():
        sac = SAC("MlpPolicy", gym.make("Hopper-v5"), seed=0, device="cpu", **TINY)
        sac.learn(150)
        return sac

    trained = model()
    buffer = trained.replay_buffer
    state = offpolicy.model_state(trained)
    for name in offpolicy.BUFFER_ARRAYS:
        saved = state["buffer"][name]
        assert isinstance(saved, torch.Tensor) and len(saved) == buffer.pos == 150
        assert np.shares_memory(saved.numpy(), getattr(buffer, name))
    path = checkpoint.save(tmp_path, 150, {"model": state})
    for form in ("tensor", "numpy"):
        read = checkpoint.load(path)["model"]
        if form == "numpy":  # as checkpoints were written before
            held = read["buffer"]
            read["buffer"] = {k: v.numpy() if torch.is_tensor(v) else v for k, v in held.items()}
        fresh = model()
        fresh.replay_buffer.observations[...] = 0.0
        offpolicy.set_model_state(fresh, read)
        assert fresh.replay_buffer.pos == 150
        for name in offpolicy.BUFFER_ARRAYS:
            assert np.array_equal(getattr(fresh.replay_buffer, name), getattr(buffer, name))


@pytest.mark.slow
def test_a_checkpoint_of_another_run_is_refused(tmp_path):
    from posekit.errors import PosekitError

    _train(tmp_path, selection=False)
    with pytest.raises(PosekitError, match="is of another run"):
        _train(tmp_path, budget=900, selection=False)


SAC_STUDY = tiny_study(
    name="sac",
    experts={
        "Hopper-v5": {
            "algo": "sac",
            "budget": 300,
            "sac": {
                "learning_starts": 100,
                "buffer_size": 1000,
                "batch_size": 32,
                "net_arch": [16],
            },
            "selection": {"evaluations": 2},
        }
    },
)


@pytest.mark.slow
def test_a_sac_expert_through_the_study(tmp_path):
    """A SAC expert is trained, selected, stored, loaded as SAC for its reference, and its
    cells train PPO on that reference, as for a PPO expert."""
    from stable_baselines3 import SAC

    from posekit.pipeline.config import StudyConfig
    from posekit.pipeline.stages import load_policy
    from tests.studies import compute_study

    study = compute_study(StudyConfig.from_dict(SAC_STUDY), tmp_path / "store")
    (expert,) = study.of("expert")
    manifest = study.store.manifest("expert", expert.key)
    assert manifest is not None
    assert manifest.params["algo"] == "sac" and manifest.params["ppo"] is None
    assert manifest.params["sac"]["net_arch"] == [16]
    assert manifest.summary["n_evaluations"] == 2  # at 150 steps and at the end (300)
    assert isinstance(load_policy(study.store, "expert", expert.key), SAC)
    (reference,) = study.of("reference")
    ref_manifest = study.store.manifest("reference", reference.key)
    assert ref_manifest is not None and ref_manifest.summary["length"] >= 1
    assert study.store.manifest("report", study.report.key) is not None
    # a PPO expert of the same study has another key, and no algo in its parameters
    ppo = StudyConfig.from_dict({**SAC_STUDY, "experts": {}})
    from posekit.pipeline.plan import build_plan

    (ppo_expert,) = [n for n in build_plan(ppo) if n.stage == "expert"]
    assert "algo" not in ppo_expert.params.model_dump(mode="json")
