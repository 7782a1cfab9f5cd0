"""Reliability without Prefect: damaged artifacts, failed writes, config fuzzing. (That two runs
of one config give identical results is tests/orchestration/test_study_flow.py's: it compares
the smoke study computed by `posekit run` with the one computed in this process.)"""

from __future__ import annotations

import errno
from pathlib import Path

import pandas as pd
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from posekit.errors import ConfigError
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.decide import decide
from posekit.pipeline.execute import execute
from posekit.pipeline.loading import load_profile
from posekit.pipeline.store import ArtifactStore


def test_a_damaged_artifact_is_found_and_recomputed(smoke_study, smoke_copy):
    nodes, a = smoke_study.nodes, smoke_copy
    sweep = next(n for n in nodes if n.stage == "sweep")
    path = Path(a.path("sweep", sweep.key, "sweep.parquet"))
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
