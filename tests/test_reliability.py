"""Reliability without Prefect: determinism, damaged artifacts, failed writes, config fuzzing."""

from __future__ import annotations

import errno

import numpy as np
import pandas as pd
import pytest
import torch
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3 import PPO

from posekit.config import StudyConfig, load_profile
from posekit.errors import ConfigError
from posekit.plan import build_plan, decide
from posekit.stages import execute
from posekit.store import ArtifactStore
from posekit.verify import VOLATILE_COLUMNS


def run_all(store: ArtifactStore, cfg: StudyConfig) -> list:
    nodes = build_plan(cfg)
    for d in decide(nodes, store):
        if d.status == "run" and d.node.stage != "report":
            execute(d.node.spec(), store)
    return nodes


@pytest.fixture(scope="module")
def two_stores(tmp_path_factory):
    cfg = load_profile("smoke")
    a = ArtifactStore(tmp_path_factory.mktemp("a"))
    b = ArtifactStore(tmp_path_factory.mktemp("b"))
    return run_all(a, cfg), a, b, run_all(b, cfg)


def test_the_same_config_gives_identical_results_in_two_empty_stores(two_stores):
    nodes, a, b, _ = two_stores
    compared = 0
    for node in nodes:
        if node.stage == "report":
            continue
        files = a.manifest(node.stage, node.key).files
        for name, record in files.items():
            if name == "learning_curve.parquet":  # its wall-clock columns differ run to run
                table = name.removesuffix(".parquet")
                ca, cb = (store.read_table(node.stage, node.key, table) for store in (a, b))
                volatile = [c for c in VOLATILE_COLUMNS if c in ca.columns]
                pd.testing.assert_frame_equal(ca.drop(columns=volatile), cb.drop(columns=volatile))
                compared += 1
            elif name.endswith(".parquet"):  # references, sweeps, evaluations, alignments
                other = b.manifest(node.stage, node.key).files[name]["sha256"]
                assert record["sha256"] == other, (node.stage, node.cell, name)
                compared += 1
        if "model.zip" in files:  # PPO with the same seed on CPU: identical parameters
            pa = PPO.load(a.local_path(node.stage, node.key, "model.zip"), device="cpu")
            pb = PPO.load(b.local_path(node.stage, node.key, "model.zip"), device="cpu")
            for (na, ta), (nb, tb) in zip(
                pa.policy.state_dict().items(), pb.policy.state_dict().items()
            ):
                assert na == nb and torch.equal(ta, tb), (node.cell, na)
    assert compared > 40


def test_corrupted_reward_streams_are_reproducible(two_stores):
    from posekit.alignment import matched_rewards
    from posekit.corruption import parse
    from posekit.stages import load_reference, load_rollout

    nodes, a, b, _ = two_stores
    align = next(n for n in nodes if n.stage == "align" and "dropout-zero" in n.cell)
    streams = []
    for store in (a, b):
        ref = load_reference(store, align.inputs["reference"].key)
        played = load_rollout(store, align.inputs["evaluation"].key)
        streams.append(matched_rewards(played, ref, parse("dropout-zero p=0.3"), 0)[1])
    np.testing.assert_array_equal(*streams)


def test_a_damaged_artifact_is_found_and_recomputed(two_stores):
    nodes, a, _, _ = two_stores
    sweep = next(n for n in nodes if n.stage == "sweep")
    path = a.local_path("sweep", sweep.key, "sweep.parquet")
    original = path.read_bytes()
    path.write_bytes(original[: len(original) // 2])  # truncated after it was written
    decisions = {d.node.key: d for d in decide(nodes, a, verify=True)}
    d = decisions[sweep.key]
    assert d.status == "run" and d.reasons[0].startswith("damaged: sweep.parquet at ")
    assert sweep.key in d.reasons[0]
    assert decide(nodes, a)[0].status == "cached"  # without verify, only presence counts
    execute(sweep.spec(), a)
    assert a.verify("sweep", sweep.key) == [] and path.read_bytes() == original


def test_a_failed_write_leaves_no_artifact_that_reads_as_complete(tmp_path, monkeypatch):
    store = ArtifactStore(tmp_path)
    calls = []

    def disk_full(local, remote):
        calls.append(remote)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return original(local, remote)

    original = store._put_file
    monkeypatch.setattr(store, "_put_file", disk_full)
    with pytest.raises(OSError, match="No space left"):
        with store.writer("demo", "k") as w:
            w.write_table("a", pd.DataFrame({"x": [1]}))
            w.write_table("b", pd.DataFrame({"x": [2]}))
            w.commit(cell="c")
    assert not store.exists("demo", "k")
    assert not list(tmp_path.glob("**/*.tmp-*"))


BASE = yaml.safe_load(load_profile("smoke").to_yaml())
values = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-5, 10**7),
    st.floats(allow_nan=True),
    st.text(max_size=20),
    st.lists(st.integers(-2, 3), max_size=4),
    st.sampled_from(["clean", "dropout-zero p=0.3", "Walker2d-v5", "bias-arms b=1", "nan"]),
)
paths = st.sampled_from(
    [
        ("name",),
        ("envs",),
        ("seeds",),
        ("reference", "length"),
        ("reward", "alpha"),
        ("groups", 0, "budget"),
        ("groups", 0, "conditions"),
        ("groups", 0, "conditions", 0),
        ("groups", 0, "seeds"),
        ("sweep", "rates"),
        ("sweep", "rules"),
        ("evaluation", "seeds"),
        ("experts", "Hopper-v5", "budget"),
        ("experts", "Hopper-v5", "path"),
        ("ppo", "n_steps"),
        ("training", "retries"),
        ("unknown",),
    ]
)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(paths, values), min_size=1, max_size=3))
def test_fuzzed_configs_validate_or_raise_the_projects_error(edits):
    data = yaml.safe_load(yaml.safe_dump(BASE))
    for path, value in edits:
        target = data
        for part in path[:-1]:
            if isinstance(target, list):
                if not target or not isinstance(part, int):
                    break
                target = target[0]
            elif isinstance(target, dict):
                target = target.setdefault(part, {})
            else:
                break
        else:
            if isinstance(target, dict):
                target[path[-1]] = value
            elif isinstance(target, list) and target:
                target[0] = value
    try:
        cfg = StudyConfig.from_dict(data)
    except ConfigError:
        return
    assert StudyConfig.from_dict(yaml.safe_load(cfg.to_yaml())) == cfg
