"""Hostile and unlucky input: every probe here is refused with one clear message (exit 2 at
the command line), before any work starts, and never runs or reads what it should not."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

from posekit.errors import ConfigError, PosekitError
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.loading import MAX_CONFIG_BYTES, load_config, load_profile

BASE = yaml.safe_load(load_profile("smoke").to_yaml())


def _refused(change) -> str:
    data = copy.deepcopy(BASE)
    change(data)
    with pytest.raises(ConfigError) as info:
        StudyConfig.from_dict(data)
    return str(info.value)


# -- study configs: values that pass their types but cannot run ----------------------------
@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            lambda d: d["reward"].update(alpha=float("inf")),
            "reward.alpha: Input should be a finite",
        ),
        (
            lambda d: d["reward"].update(alpha=float("nan")),
            "reward.alpha: Input should be a finite",
        ),
        (lambda d: d.update(seeds=[2**70]), "seeds must be in [0, 2**32 - 1]"),
        (lambda d: d["evaluation"].update(seeds=[2**32]), "evaluation.seeds: seeds must be in"),
        (lambda d: d["groups"][0].update(budget=True), "groups.0.budget: a number is meant"),
        (lambda d: d["evaluation"].update(seeds=[True]), "evaluation.seeds.0: a number is meant"),
        (lambda d: d["groups"][0].update(budget=1e15), "above the bound 1,000,000,000"),
        (lambda d: d["ppo"].update(n_steps=10**12), "ppo.n_steps: 1,000,000,000,000 is above"),
        (lambda d: d["ppo"].update(n_epochs=10**6), "ppo.n_epochs: 1000000 is above 1000"),
        (
            lambda d: d["ppo"]["policy_kwargs"].update(net_arch=[10**9]),
            "layer widths are integers in 1..4096",
        ),
        (
            lambda d: d["ppo"]["policy_kwargs"].update(net_arch={"pi": [64], "vf": [1.5]}),
            "net_arch.vf: layer widths are integers",
        ),
        (lambda d: d["ppo"]["policy_kwargs"].update(net_arch=[64] * 9), "1 to 8 layer widths"),
        (
            lambda d: d["training"].update(retries=10**6),
            "training.retries: Input should be less than or equal to 10",
        ),
        (
            lambda d: d["videos"].update(width=2**20),
            "videos.width: Input should be less than or equal to 4096",
        ),
        (
            lambda d: d.setdefault("detector", {}).update(height=10**5),
            "detector.height: Input should be less than or equal to 4096",
        ),
    ],
)
def test_values_that_cannot_run_are_refused(change, message):
    assert message in _refused(change)


def test_every_profile_is_within_the_bounds():
    from posekit.pipeline.loading import profile_names

    for name in profile_names():
        load_profile(name)


def test_yaml_aliases_are_refused_before_they_expand(tmp_path):
    # the start of a "billion laughs" (each level nine aliases of the one before; nine levels
    # would expand to 387 million widths): refused at the first alias, whatever the depth
    levels = ["a0: &a0 [64]"] + [
        f"a{i}: &a{i} [{', '.join(['*a' + str(i - 1)] * 9)}]" for i in range(1, 3)
    ]
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("\n".join(levels) + "\nname: bomb\n")
    with pytest.raises(ConfigError, match="aliases .* are not allowed"):
        load_config(bomb)


def test_a_config_file_above_the_size_bound_is_refused_unread(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_text("# " + "x" * MAX_CONFIG_BYTES + "\n")
    with pytest.raises(ConfigError, match="a study config is at most 1,000,000"):
        load_config(big)


def test_the_cli_says_one_line_and_exits_2_for_a_bomb(tmp_path):
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("a: &a [1, 2]\nb: [*a, *a]\n")
    out = subprocess.run(
        [sys.executable, "-m", "posekit.flows.cli", "plan", str(bomb), "--store", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr and "aliases" in out.stderr
    assert len(out.stderr.strip().splitlines()) <= 3, out.stderr


def test_a_pickled_payload_is_not_run_by_reading_a_config(tmp_path):
    # YAML's python tags are refused by the safe loader (nothing is constructed)
    marker = tmp_path / "ran"
    evil = tmp_path / "evil.yaml"
    evil.write_text(
        textwrap.dedent(f"""
            name: !!python/object/apply:os.system ["touch {marker}"]
            envs: [Hopper-v5]
            seeds: [0]
        """)
    )
    with pytest.raises(ConfigError):
        load_config(evil)
    assert not marker.exists()


# -- posekit score: bounded work on any input ---------------------------------------------
def _score(tmp_path, track, capsys) -> tuple[int, str]:
    from posekit.flows.cli import main

    reference = tmp_path / "reference.csv"
    reference.write_text("frame,keypoint,x,y\n0,a,0,0\n1,a,0,0\n")
    code = main(["score", str(track), str(reference), "--out", str(tmp_path / "out")])
    return code, capsys.readouterr().err


def test_score_refuses_a_file_above_its_size_bound_unread(tmp_path, capsys, monkeypatch):
    from posekit.score import tracks

    monkeypatch.setattr(tracks, "MAX_TRACK_BYTES", 1000)
    track = tmp_path / "big.csv"
    track.write_text("frame,keypoint,x,y\n" * 200)
    code, err = _score(tmp_path, track, capsys)
    assert code == 2 and "a track file is at most 1,000 bytes" in err


def test_score_refuses_more_rows_than_its_bound(tmp_path, capsys, monkeypatch):
    from posekit.score import tracks

    monkeypatch.setattr(tracks, "MAX_ROWS", 50)
    track = tmp_path / "long.csv"
    track.write_text("frame,keypoint,x,y\n" + "".join(f"{i},a,0,0\n" for i in range(100)))
    code, err = _score(tmp_path, track, capsys)
    assert code == 2 and "more than 50 rows" in err


def test_score_keeps_each_problem_line_short(tmp_path, capsys):
    # one keypoint repeated in one frame 5,000 times: one problem listing every row
    track = tmp_path / "dup.csv"
    track.write_text("frame,keypoint,x,y\n" + "0,a,0,0\n" * 5000)
    code, err = _score(tmp_path, track, capsys)
    assert code == 2 and "appears more than once" in err
    assert max(len(line) for line in err.splitlines()) <= 310


def test_score_refuses_deep_json_with_a_message(tmp_path, capsys):
    track = tmp_path / "deep.json"
    track.write_text("[" * 100_000 + "]" * 100_000)
    code, err = _score(tmp_path, track, capsys)
    assert code == 2 and "nested too deeply" in err and "Traceback" not in err


def test_score_refuses_a_track_that_would_lay_out_more_slots_than_its_bound(tmp_path, capsys):
    # a few rows of many keypoint names, far apart: a dense layout would take gigabytes
    rows = "".join(f"{i * 100},k{i},0,0\n" for i in range(3000))
    track = tmp_path / "sparse.csv"
    track.write_text("frame,keypoint,x,y\n" + rows)
    code, err = _score(tmp_path, track, capsys)
    assert code == 2 and "keypoint slots; a track holds at most 8,000,000" in err


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_score_refuses_a_column_named_twice_with_one_line(tmp_path, capsys, suffix):
    import pandas as pd

    table = pd.DataFrame([[0, "a", 0.0, 0.0, 1.0]], columns=["frame", "keypoint", "x", "y", "x"])
    track = tmp_path / f"twice{suffix}"
    if suffix == ".csv":
        table.to_csv(track, index=False)  # pandas reads the second x as x.1: a valid track
        track.write_text(track.read_text().replace("x.1", "x"))
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        pq.write_table(
            pa.Table.from_arrays(
                [pa.array(table.iloc[:, i]) for i in range(5)], names=list(table.columns)
            ),
            track,
        )
    code, err = _score(tmp_path, track, capsys)
    assert code == 2 and "Traceback" not in err and len(err.strip().splitlines()) == 1, err


def test_a_study_config_nested_too_deeply_is_refused_with_one_line(tmp_path, capsys):
    from posekit.flows.cli import main

    for name, text in (
        ("list", "[" * 200_000 + "]" * 200_000),
        ("map", "{a: " * 50_000 + "1" + "}" * 50_000),
    ):
        deep = tmp_path / f"{name}.yaml"
        deep.write_text(text)
        assert main(["plan", str(deep), "--store", str(tmp_path / "store")]) == 2
        err = capsys.readouterr().err
        assert err == f"posekit plan: {deep}: nested too deeply to be a study config\n"


def test_a_score_config_nested_too_deeply_is_refused_with_one_line(tmp_path, capsys):
    from posekit.flows.cli import main

    config = tmp_path / "deep.yaml"
    config.write_text("[" * 200_000 + "]" * 200_000)
    track = tmp_path / "track.csv"
    track.write_text("frame,keypoint,x,y\n0,a,0,0\n1,a,0,0\n")
    args = ["score", str(track), str(track), "--config", str(config), "--out", str(tmp_path / "o")]
    assert main(args) == 2
    assert "nested too deeply to be a score config" in capsys.readouterr().err


def test_a_score_config_with_aliases_is_refused_before_they_expand(tmp_path, capsys):
    from posekit.flows.cli import main

    config = tmp_path / "bomb.yaml"
    levels = ["a0: &a0 [x]"] + [
        f"a{i}: &a{i} [{', '.join(['*a' + str(i - 1)] * 9)}]" for i in range(1, 9)
    ]
    config.write_text("\n".join(levels) + "\nmap: {}\n")
    track = tmp_path / "track.csv"
    track.write_text("frame,keypoint,x,y\n0,a,0,0\n1,a,0,0\n")
    args = ["score", str(track), str(track), "--config", str(config), "--out", str(tmp_path / "o")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "aliases (*name) are not allowed" in err and len(err.strip().splitlines()) == 1


def test_a_score_config_above_the_size_bound_is_refused_unread(tmp_path, capsys):
    from posekit.flows.cli import main
    from posekit.score.config import MAX_SCORE_CONFIG_BYTES

    config = tmp_path / "big.yaml"
    config.write_text("# " + "x" * MAX_SCORE_CONFIG_BYTES + "\n")
    track = tmp_path / "track.csv"
    track.write_text("frame,keypoint,x,y\n0,a,0,0\n1,a,0,0\n")
    args = ["score", str(track), str(track), "--config", str(config), "--out", str(tmp_path / "o")]
    assert main(args) == 2
    assert "a score config is at most 1,000,000" in capsys.readouterr().err


def test_a_key_given_twice_is_refused_in_a_study_config(tmp_path):
    # yaml.safe_load keeps the second value without a word: a study would run other seeds
    # than the file shows first
    config = tmp_path / "twice.yaml"
    config.write_text("name: twice\nenvs: [Walker2d-v5]\nseeds: [0, 1]\nseeds: [2]\n")
    with pytest.raises(ConfigError, match=r"key 'seeds' is given twice \(line 4, column 1\)"):
        load_config(config)


def test_a_key_given_twice_is_refused_in_a_nested_mapping_and_in_a_score_config(tmp_path):
    from posekit.score.config import load_score_config

    config = tmp_path / "twice.yaml"
    config.write_text(
        "name: t\nenvs: [Walker2d-v5]\nseeds: [0]\nppo:\n  n_steps: 8\n  n_steps: 16\n"
    )
    with pytest.raises(ConfigError, match="key 'n_steps' is given twice"):
        load_config(config)
    score = tmp_path / "score.json"  # JSON is read as YAML: the same rule
    score.write_text('{"map": {"a": "b", "a": "c"}}')
    with pytest.raises(PosekitError, match="key 'a' is given twice"):
        load_score_config(score)


def test_score_replaces_a_symlink_in_out_and_never_writes_through_it(tmp_path, capsys):
    from posekit.flows.cli import main

    track = tmp_path / "track.csv"
    track.write_text("frame,keypoint,x,y\n0,a,0,0\n1,a,0,1\n")
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("not yours")
    (out / "per_frame.csv").symlink_to(victim)
    assert main(["score", str(track), str(track), "--out", str(out)]) == 0
    assert victim.read_text() == "not yours"
    written = out / "per_frame.csv"
    assert not written.is_symlink() and written.read_text().startswith("frame")
    assert sorted(p.name for p in out.iterdir()) == [
        "per_frame.csv",
        "per_frame.parquet",
        "per_keypoint.csv",
        "per_keypoint.parquet",
        "score.png",
    ]


def test_an_output_name_that_is_a_folder_in_out_is_refused_before_any_file_is_replaced(
    tmp_path,
):
    from posekit.flows.commands_common import written_into

    (tmp_path / "a.csv").write_text("old")
    (tmp_path / "b.csv").mkdir()
    with pytest.raises(PosekitError, match=r"b.csv is a folder there; nothing was written"):
        with written_into(tmp_path) as stage:
            for name in ("a.csv", "b.csv"):
                (stage / name).write_text("new")
    assert (tmp_path / "a.csv").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "b.csv"]


def test_a_command_that_fails_while_writing_leaves_nothing_of_it_in_out(tmp_path):
    from posekit.flows.commands_common import written_into

    (tmp_path / "kept.csv").write_text("old")
    with pytest.raises(RuntimeError), written_into(tmp_path) as stage:
        (stage / "kept.csv").write_text("half")
        raise RuntimeError("the figure failed")
    assert [p.name for p in tmp_path.iterdir()] == ["kept.csv"]
    assert (tmp_path / "kept.csv").read_text() == "old"


def test_what_a_killed_command_left_in_out_is_removed_by_the_next_and_nothing_else(tmp_path):
    """A SIGKILL mid-write leaves the command's folder in ``--out``; the next command there
    removes it, and keeps a live process's folder, a symlink and a user's own folder."""
    import socket

    from posekit.flows.commands_common import written_into

    killed = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    gone = int(killed.stdout)  # a pid whose process has ended
    host = socket.gethostname()
    left = tmp_path / f".posekit-{host}-{gone}-abc"
    alive = tmp_path / f".posekit-{host}-{os.getpid()}-def"
    elsewhere = tmp_path / f".posekit-otherhost-{gone}-ghi"
    for folder in (left, alive, elsewhere, tmp_path / ".posekit-mine"):
        folder.mkdir()
        (folder / "half.csv").write_text("half")
    (tmp_path / "outside").mkdir()
    (tmp_path / f".posekit-{host}-{gone}-link").symlink_to(tmp_path / "outside")
    with written_into(tmp_path) as stage:
        assert stage.name.startswith(f".posekit-{host}-{os.getpid()}-")
        (stage / "new.csv").write_text("new")
    assert not left.exists() and alive.exists() and elsewhere.exists()
    assert (tmp_path / ".posekit-mine" / "half.csv").exists()
    assert (tmp_path / f".posekit-{host}-{gone}-link").is_symlink()
    # a host whose name starts with this one's: its folders are never read as this host's
    longer = tmp_path / f".posekit-{host}-12-{gone}-jkl"
    longer.mkdir()
    with written_into(tmp_path):
        pass
    assert longer.exists()
    assert (tmp_path / "new.csv").read_text() == "new"


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs a FIFO")
def test_a_config_that_is_a_fifo_is_refused_without_blocking(tmp_path):
    from posekit.score.config import load_score_config

    fifo = tmp_path / "config.yaml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="config.yaml: not a regular file"):
        load_config(fifo)
    with pytest.raises(PosekitError, match="config.yaml: not a regular file"):
        load_score_config(fifo)


def test_a_control_character_in_a_config_is_one_line_not_a_traceback(tmp_path, capsys):
    from posekit.flows.cli import main

    config = tmp_path / "nul.yaml"
    config.write_bytes(b"name: x\x00\n")
    assert main(["plan", str(config), "--store", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert "the character '\\x00' (at position 7) is not allowed" in err, err
    assert len(err.strip().splitlines()) == 1


def test_a_merge_key_without_an_alias_is_read_and_a_long_repeated_key_is_cut():
    from posekit.yamlfile import YamlRefused, parse_yaml

    assert parse_yaml("a:\n  <<: {x: 1}\n  y: 2\n", "m.yaml") == {"a": {"x": 1, "y": 2}}
    with pytest.raises(YamlRefused) as info:
        parse_yaml(f"{'k' * 300}: 1\n{'k' * 300}: 2\n", "long.yaml")
    assert len(str(info.value)) < 120 and "..." in str(info.value)


@pytest.mark.parametrize("frame", [str(2**63 + 5), "1e13"])
def test_score_refuses_frame_numbers_out_of_range(tmp_path, capsys, frame):
    track = tmp_path / "frames.csv"
    track.write_text(f"frame,keypoint,x,y\n0,a,0,0\n{frame},a,0,0\n")
    code, err = _score(tmp_path, track, capsys)
    assert code == 2 and "is not an integer frame number within" in err
    assert "-9223372036854775808" not in err


def test_score_refuses_coco_frame_numbers_out_of_range(tmp_path, capsys):
    import json

    track = tmp_path / "frames.json"
    entries = [{"frame": 0, "keypoints": [0, 0, 1]}, {"frame": 2**70, "keypoints": [0, 0, 1]}]
    track.write_text(json.dumps({"annotations": entries, "categories": [{"keypoints": ["a"]}]}))
    code, err = _score(tmp_path, track, capsys)
    assert code == 2 and "is not an integer frame number within" in err


# -- leases: a lock file that holds no lease record never blocks for good --------------------
@pytest.mark.parametrize("content", [b"", b'{"owner": "x", "exp', b"[]", b'{"expires": "soon"}'])
def test_a_lock_without_a_lease_record_is_taken_over_after_a_lease(tmp_path, content):
    import time

    import fsspec

    from posekit.pipeline.lock import LeaseLock

    path = str(tmp_path / "k.json")
    (tmp_path / "k.json").write_bytes(content)
    lock = LeaseLock(fsspec.filesystem("file"), path, lease=0.5, poll=0.05)
    start = time.monotonic()
    lock.acquire(timeout=10)
    try:
        waited = time.monotonic() - start
        assert 0.5 <= waited < 5  # not before a whole lease, and not forever
    finally:
        lock.release()
    assert not (tmp_path / "k.json").exists()


def test_creating_a_lock_never_leaves_an_empty_file(tmp_path, monkeypatch):
    # a kill between writing the record and putting it in place: the lock is not there
    import os

    import fsspec

    from posekit.pipeline.lock import LeaseLock

    path = str(tmp_path / "k.json")
    lock = LeaseLock(fsspec.filesystem("file"), path, lease=5)

    def killed(src, dst):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "link", killed)
    with pytest.raises(KeyboardInterrupt):
        lock.acquire()
    assert not os.path.exists(path)
    assert list(tmp_path.iterdir()) == []  # nor a temporary file


# -- files a user hands in are never run ----------------------------------------------------
class _Payload:
    """Unpickling this runs ``touch MARKER`` (what a hostile file would do)."""

    def __init__(self, marker) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.marker}",))


@pytest.fixture(scope="module")
def ppo_zip(tmp_path_factory):
    import gymnasium as gym
    import torch.nn as nn
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    folder = tmp_path_factory.mktemp("expert")
    kwargs = {"activation_fn": nn.ReLU, "net_arch": {"pi": [16], "vf": [16]}}
    env = gym.make("Hopper-v5")
    PPO("MlpPolicy", env, n_steps=64, batch_size=32, policy_kwargs=kwargs, seed=0).save(
        folder / "expert.zip"
    )
    VecNormalize(DummyVecEnv([lambda: gym.make("Hopper-v5")])).save(str(folder / "stats.pkl"))
    return folder


def _with_data(source, target, change) -> None:
    """A copy of the SB3 zip ``source`` whose ``data`` JSON went through ``change``."""
    import json
    import zipfile

    with zipfile.ZipFile(source) as z:
        entries = {name: z.read(name) for name in z.namelist()}
    data = json.loads(entries["data"])
    change(data)
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(target, "w") as z:
        for name, blob in entries.items():
            z.writestr(name, blob)


def _serialized(obj) -> dict:
    import base64
    import pickle

    return {
        ":type:": "<class 'object'>",
        ":serialized:": base64.b64encode(pickle.dumps(obj)).decode(),
    }


def _plan_with_file_expert(tmp_path, zipped, stats=None) -> int:
    """``posekit plan``'s exit code for the smoke config with ``zipped`` (and ``stats``) as
    its Hopper-v5 file expert."""
    from posekit.flows.cli import main

    data = copy.deepcopy(BASE)
    data["experts"] = {"Hopper-v5": {"path": str(zipped)}}
    if stats is not None:
        data["experts"]["Hopper-v5"]["vecnormalize"] = str(stats)
    config = tmp_path / "study.yaml"
    config.write_text(yaml.safe_dump(data))
    return main(["plan", str(config), "--store", str(tmp_path / "store")])


def test_a_payload_in_a_known_entry_of_a_zip_is_never_unpickled(ppo_zip, tmp_path):
    from posekit.sb3zip import load_expert

    marker = tmp_path / "ran"
    hostile = tmp_path / "hostile.zip"
    _with_data(
        ppo_zip / "expert.zip",
        hostile,
        lambda d: d["lr_schedule"].update(_serialized(_Payload(marker))),
    )
    policy = load_expert(hostile, "Hopper-v5")
    assert policy.predict(__import__("numpy").zeros(11))[0].shape == (3,)
    assert not marker.exists()


def test_a_payload_in_an_unknown_entry_of_a_zip_is_refused_with_one_line(ppo_zip, tmp_path, capsys):
    from posekit.flows.cli import main

    marker = tmp_path / "ran"
    hostile = tmp_path / "hostile.zip"
    _with_data(
        ppo_zip / "expert.zip", hostile, lambda d: d.update(extra=_serialized(_Payload(marker)))
    )
    args = ["sweep", "--env", "Hopper-v5", "--expert", str(hostile), "--out", str(tmp_path / "o")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "holds a pickled 'extra'" in err and "Traceback" not in err
    assert not marker.exists()


@pytest.mark.parametrize(
    "tables, message",
    [
        (
            {"keypoints.parquet": b"garbage", "frames.parquet": b"x"},
            "keypoints.parquet is not a table",
        ),
        ({"keypoints.parquet": b"", "frames.parquet": b""}, "keypoints.parquet is not a table"),
        ("wrong columns", "its tables are not a reference artifact's (KeyError: 'frame')"),
    ],
)
def test_sweep_refuses_a_reference_folder_that_is_not_a_reference_before_work(
    ppo_zip, tmp_path, capsys, tables, message
):
    import pandas as pd

    from posekit.flows.cli import main

    folder = tmp_path / "reference"
    folder.mkdir()
    if tables == "wrong columns":
        for name in ("keypoints.parquet", "frames.parquet"):
            pd.DataFrame({"a": [1]}).to_parquet(folder / name)
    else:
        for name, blob in tables.items():
            (folder / name).write_bytes(blob)
    out = tmp_path / "out"
    sweep = ["sweep", "--env", "Hopper-v5", "--expert", str(ppo_zip / "expert.zip")]
    assert main([*sweep, "--reference", str(folder), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and not out.exists()


def test_a_hostile_statistics_file_is_refused_by_sweep_and_by_plan(ppo_zip, tmp_path, capsys):
    import pickle

    from posekit.flows.cli import main

    marker = tmp_path / "ran"
    stats = tmp_path / "stats.pkl"
    stats.write_bytes(pickle.dumps(_Payload(marker)))
    sweep = ["sweep", "--env", "Hopper-v5", "--expert", str(ppo_zip / "expert.zip")]
    assert main([*sweep, "--vecnormalize", str(stats), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "is not VecNormalize statistics: it names posix.system" in err
    assert not marker.exists()
    assert _plan_with_file_expert(tmp_path, ppo_zip / "expert.zip", stats) == 2
    assert "is not VecNormalize statistics" in capsys.readouterr().err
    assert not marker.exists()


def _store_expert(store, key, zip_path, stats=None):
    """An expert artifact in ``store`` made of these files (its manifest's sha256 match)."""
    import shutil

    with store.writer("expert", key) as w:
        shutil.copyfile(zip_path, w.file("model.zip"))
        if stats is not None:
            shutil.copyfile(stats, w.file("vecnormalize.pkl"))
        w.commit(params={"env": "Hopper-v5", "algo": "ppo"})


def test_a_stored_model_is_loaded_without_unpickling_its_data_or_its_statistics(ppo_zip, tmp_path):
    """The store's own files go through the same reader as a user's: a payload in a known
    entry never runs; one in an unknown entry, or in the statistics, is refused in one line."""
    import pickle

    from posekit.errors import PosekitError
    from posekit.pipeline.stages import load_policy
    from posekit.pipeline.store import ArtifactStore
    from posekit.policy import NormalizedPolicy

    store = ArtifactStore(tmp_path / "store")
    marker = tmp_path / "ran"
    known, unknown = tmp_path / "known.zip", tmp_path / "unknown.zip"
    _with_data(
        ppo_zip / "expert.zip",
        known,
        lambda d: d["lr_schedule"].update(_serialized(_Payload(marker))),
    )
    _with_data(
        ppo_zip / "expert.zip", unknown, lambda d: d.update(extra=_serialized(_Payload(marker)))
    )
    stats = tmp_path / "stats.pkl"
    stats.write_bytes(pickle.dumps(_Payload(marker)))
    _store_expert(store, "known", known, ppo_zip / "stats.pkl")
    _store_expert(store, "unknown", unknown)
    _store_expert(store, "stats", ppo_zip / "expert.zip", stats)

    assert isinstance(load_policy(store, "expert", "known"), NormalizedPolicy)
    with pytest.raises(PosekitError, match="holds a pickled 'extra'"):
        load_policy(store, "expert", "unknown")
    with pytest.raises(PosekitError, match="is not VecNormalize statistics: it names posix.system"):
        load_policy(store, "expert", "stats")
    assert not marker.exists()


def test_plan_refuses_a_file_expert_whose_data_holds_an_unknown_pickle(ppo_zip, tmp_path, capsys):

    marker = tmp_path / "ran"
    hostile = tmp_path / "hostile.zip"
    _with_data(
        ppo_zip / "expert.zip", hostile, lambda d: d.update(extra=_serialized(_Payload(marker)))
    )
    assert _plan_with_file_expert(tmp_path, hostile) == 2
    err = capsys.readouterr().err
    assert "holds a pickled 'extra'" in err and "Traceback" not in err
    assert not marker.exists()


def test_real_statistics_still_load_through_the_restricted_reader(ppo_zip):
    from posekit.policy import NormalizedPolicy
    from posekit.sb3zip import load_expert

    policy = load_expert(ppo_zip / "expert.zip", "Hopper-v5", ppo_zip / "stats.pkl")
    assert isinstance(policy, NormalizedPolicy) and policy.obs_rms.mean.shape == (11,)


def _with_entries(source, target, change, compression=None) -> None:
    """A copy of the SB3 zip ``source`` whose entries (name -> bytes) went through
    ``change``, deflated if ``compression`` says so."""
    import zipfile

    with zipfile.ZipFile(source) as z:
        entries = {name: z.read(name) for name in z.namelist()}
    change(entries)
    with zipfile.ZipFile(target, "w", compression or zipfile.ZIP_STORED) as z:
        for name, blob in entries.items():
            z.writestr(name, blob)


def _torch_bytes(obj) -> bytes:
    import io

    import torch

    buffer = io.BytesIO()
    torch.save(obj, buffer)
    return buffer.getvalue()


def _pickled_payload(marker) -> bytes:
    import io

    import torch

    buffer = io.BytesIO()
    torch.save({"weights": _Payload(marker)}, buffer)
    return buffer.getvalue()


#: zips no SB3 save writes: (what is changed: the ``data`` JSON or the entries, the change,
#: what the one line says)
_MALFORMED_ZIPS = {
    "observation_space not a mapping": (
        "data",
        lambda d: d.update(observation_space=5),
        "its observation_space is not a space as SB3 saves one",
    ),
    "net_arch too wide": (
        "data",
        lambda d: d["policy_kwargs"].update(net_arch=[100_000, 100_000]),
        "layer widths are integers in 1..4096, got '100000'",
    ),
    "net_arch too wide in plain policy_kwargs": (
        "data",
        lambda d: d.update(policy_kwargs={"net_arch": [100_000, 100_000]}),
        "layer widths are integers in 1..4096, got '100000'",
    ),
    "too many critics in plain policy_kwargs": (
        "data",
        lambda d: d.update(policy_kwargs={"n_critics": 100_000}),
        "policy_kwargs.n_critics is '100000'; posekit loads 1 to 16",
    ),
    "an unknown key in plain policy_kwargs": (
        "data",
        lambda d: d.update(policy_kwargs={"features_extractor_kwargs": {}}),
        "policy_kwargs.features_extractor_kwargs is '{}', which posekit does not load",
    ),
    "net_arch not widths": (
        "data",
        lambda d: d["policy_kwargs"].update(net_arch=[["a"]]),
        "layer widths are integers in 1..4096",
    ),
    "data nested too deeply": (
        "entries",
        lambda e: e.update(data=b"[" * 100_000 + b"]" * 100_000),
        "its 'data' nests too deeply",
    ),
    "data that unpacks past its bound": (
        "entries",
        lambda e: e.update(data=b" " * (16 * 2**20 + 1)),
        "its 'data' is larger than 16,777,216 bytes",
    ),
    "weights that are not a torch file": (
        "entries",
        lambda e: e.update({"policy.pth": b"garbage"}),
        "cannot be loaded as SB3 PPO",
    ),
    "variables that are not SB3's": (
        "entries",
        lambda e: e.update({"pytorch_variables.pth": _torch_bytes([1])}),
        "cannot be loaded as SB3 PPO",
    ),
    "a torch file SB3 never writes": (
        "entries",
        lambda e: e.update({"extra.pth": _torch_bytes({})}),
        "its 'extra.pth' is a torch file SB3 never writes",
    ),
    "too many entries": (
        "entries",
        lambda e: e.update({f"extra{i}": b"" for i in range(70)}),
        "holds 76 entries; an SB3 zip holds a few",
    ),
}


@pytest.mark.parametrize("case", sorted(_MALFORMED_ZIPS) + ["a pickled payload for weights"])
def test_a_malformed_zip_is_refused_by_sweep_and_plan_with_one_line(
    ppo_zip, tmp_path, capsys, case
):
    """Zips that no SB3 save writes: each gets one line and exit 2 from ``sweep`` and from
    ``plan`` (a file expert), before any work; a payload in the weights never runs."""
    import zipfile

    from posekit.flows.cli import main

    marker = tmp_path / "ran"
    zipped = tmp_path / "expert.zip"
    if case == "a pickled payload for weights":
        payload = _pickled_payload(marker)
        _with_entries(ppo_zip / "expert.zip", zipped, lambda e: e.update({"policy.pth": payload}))
        message = "cannot be loaded as SB3 PPO: its weights are not what torch's weights-only"
    else:
        what, change, message = _MALFORMED_ZIPS[case]
        if what == "data":
            _with_data(ppo_zip / "expert.zip", zipped, change)
        else:  # deflated, so the 16 MB entry takes a few kB
            _with_entries(ppo_zip / "expert.zip", zipped, change, zipfile.ZIP_DEFLATED)
    out = tmp_path / "out"
    assert main(["sweep", "--env", "Hopper-v5", "--expert", str(zipped), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err, err
    assert not out.exists() and not marker.exists()
    assert _plan_with_file_expert(tmp_path, zipped) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert not marker.exists()


_MALFORMED_STATISTICS = {
    "mean a list": (lambda s: setattr(s.obs_rms, "mean", [0.0] * 11), "obs_rms.mean is not"),
    "mean of strings": (
        lambda s: setattr(s.obs_rms, "mean", __import__("numpy").array(["a"] * 11)),
        "obs_rms.mean is not an array of numbers",
    ),
    "var of objects": (
        lambda s: setattr(s.obs_rms, "var", __import__("numpy").array([None] * 11, dtype=object)),
        "obs_rms.var is not an array of numbers",
    ),
    "var of another shape": (
        lambda s: setattr(s.obs_rms, "var", __import__("numpy").ones(3)),
        "for observations of shape (3,)",
    ),
    "mean not finite": (
        lambda s: setattr(s.obs_rms, "mean", __import__("numpy").full(11, float("nan"))),
        "obs_rms.mean is not finite",
    ),
    "clip_obs a string": (lambda s: setattr(s, "clip_obs", "x"), "clip_obs is 'x'"),
    "epsilon not a number": (
        lambda s: setattr(s, "epsilon", float("nan")),
        "epsilon is 'nan', not a positive number",
    ),
    "clip_obs past any float": (
        lambda s: setattr(s, "clip_obs", 10**400),
        "not a positive number",
    ),
    "clip_obs of more digits than Python prints": (
        lambda s: setattr(s, "clip_obs", 10**5000),
        "clip_obs is an integer past any float, not a positive number",
    ),
}


@pytest.mark.parametrize("case", sorted(_MALFORMED_STATISTICS))
def test_malformed_statistics_are_refused_by_sweep_with_one_line(ppo_zip, tmp_path, capsys, case):
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from posekit.flows.cli import main

    change, message = _MALFORMED_STATISTICS[case]
    statistics = VecNormalize(DummyVecEnv([lambda: gym.make("Hopper-v5")]))
    change(statistics)
    statistics.save(str(tmp_path / "stats.pkl"))
    sweep = ["sweep", "--env", "Hopper-v5", "--expert", str(ppo_zip / "expert.zip")]
    out = tmp_path / "out"
    assert main([*sweep, "--vecnormalize", str(tmp_path / "stats.pkl"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err, err
    assert not out.exists()


def test_real_zips_and_statistics_sb3_allows_still_load(ppo_zip, tmp_path):
    """What SB3 itself writes stays readable: a head of no layer (a linear value head), SB3
    1.x's ``net_arch`` form, a SAC zip with its activation and critics given, and statistics
    that clip nothing (``clip_obs=inf``)."""
    import gymnasium as gym
    import numpy as np
    import torch.nn as nn
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from posekit.policy import NormalizedPolicy
    from posekit.sb3zip import check_expert_files, load_expert

    kwargs = {"activation_fn": nn.ReLU, "net_arch": {"pi": [8], "vf": []}}
    PPO("MlpPolicy", gym.make("Hopper-v5"), n_steps=64, policy_kwargs=kwargs).save(
        tmp_path / "linear_vf.zip"
    )
    older = {"net_arch": [{"pi": [8], "vf": [8]}]}  # SB3 1.x's form, which SB3 2.x unwraps
    PPO("MlpPolicy", gym.make("Hopper-v5"), n_steps=64, policy_kwargs=older).save(
        tmp_path / "older.zip"
    )
    check_expert_files(tmp_path / "older.zip", "Hopper-v5")
    sac = {"activation_fn": nn.ReLU, "net_arch": [8], "n_critics": 3}
    SAC("MlpPolicy", gym.make("Hopper-v5"), buffer_size=10, policy_kwargs=sac).save(
        tmp_path / "sac.zip"
    )
    check_expert_files(tmp_path / "sac.zip", "Hopper-v5", algo="sac")
    stats = VecNormalize(DummyVecEnv([lambda: gym.make("Hopper-v5")]), clip_obs=np.inf)
    stats.save(str(tmp_path / "unclipped.pkl"))
    check_expert_files(tmp_path / "linear_vf.zip", "Hopper-v5", tmp_path / "unclipped.pkl")
    policy = load_expert(tmp_path / "linear_vf.zip", "Hopper-v5", tmp_path / "unclipped.pkl")
    assert isinstance(policy, NormalizedPolicy) and policy.clip_obs == np.inf


def test_a_statistics_pickle_naming_a_module_with_line_breaks_gets_one_line(
    ppo_zip, tmp_path, capsys
):
    import pickle

    from posekit.flows.cli import main

    name = "x\nTraceback (most recent call last):\n" + "y" * 5000
    stats = tmp_path / "stats.pkl"
    # PROTO 4, the module and the name as short strings, STACK_GLOBAL, STOP
    stats.write_bytes(
        b"\x80\x04"
        + pickle.SHORT_BINUNICODE
        + bytes([1])
        + b"m"
        + pickle.BINUNICODE
        + len(name).to_bytes(4, "little")
        + name.encode()
        + pickle.STACK_GLOBAL
        + pickle.STOP
    )
    sweep = ["sweep", "--env", "Hopper-v5", "--expert", str(ppo_zip / "expert.zip")]
    assert main([*sweep, "--vecnormalize", str(stats), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err) < 500 and "is not VecNormalize statistics" in err


def test_a_statistics_file_past_its_bound_is_refused_unread(ppo_zip, tmp_path, capsys):
    from posekit.flows.cli import main
    from posekit.sb3zip import MAX_STATISTICS_BYTES

    stats = tmp_path / "stats.pkl"
    with open(stats, "wb") as f:
        f.truncate(MAX_STATISTICS_BYTES + 1)
    sweep = ["sweep", "--env", "Hopper-v5", "--expert", str(ppo_zip / "expert.zip")]
    assert main([*sweep, "--vecnormalize", str(stats), "--out", str(tmp_path / "o")]) == 2
    assert "is not VecNormalize statistics: it is larger than" in capsys.readouterr().err


def test_a_sac_zip_is_read_as_sac_by_sweep_and_as_a_file_expert(tmp_path, capsys):
    """The algorithm of a user's zip is the one its policy class names: a SAC zip loads as
    SAC in ``sweep`` and as a study's file expert, whose key then says so."""
    import gymnasium as gym
    from stable_baselines3 import SAC

    from posekit.flows.cli import main
    from posekit.pipeline.params import ExpertParams
    from posekit.pipeline.plan import build_plan
    from posekit.sb3zip import zip_algo

    zipped = tmp_path / "sac.zip"
    SAC("MlpPolicy", gym.make("Hopper-v5"), policy_kwargs={"net_arch": [8]}, buffer_size=10).save(
        zipped
    )
    assert zip_algo(zipped) == "sac"
    sweep = ["sweep", "--env", "Hopper-v5", "--expert", str(zipped), "--out", str(tmp_path / "o")]
    brief = ["--reference-length", "5", "--episodes", "1", "--rates", "0.1", "--seeds", "1"]
    assert main([*sweep, *brief]) == 0
    assert (tmp_path / "o" / "sweep.parquet").is_file()
    data = copy.deepcopy(BASE)
    data["experts"] = {"Hopper-v5": {"path": str(zipped)}}
    expert = build_plan(StudyConfig.from_dict(data))[0]
    assert isinstance(expert.params, ExpertParams) and expert.params.algo == "sac"


# -- nothing damaged is served --------------------------------------------------------------
def test_report_copies_nothing_when_a_file_does_not_match_its_sha256(smoke_copy, tmp_path, capsys):
    from posekit.flows.cli import main
    from posekit.pipeline.plan import build_plan

    node = build_plan(load_profile("smoke"))[-1]
    table = Path(smoke_copy.path("report", node.key, "table_sweep.csv"))
    table.write_text(table.read_text().replace("0.", "0.9", 1))  # still parses as CSV
    out = tmp_path / "out"
    args = ["report", "--profile", "smoke", "--store", str(smoke_copy.root), "--out", str(out)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "table_sweep.csv does not match the sha256" in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.parametrize(
    "change, message",
    [
        (
            lambda d: d["inputs"].update({k: "../../../outside" for k in d["inputs"]}),
            "not an artifact key",
        ),
        (lambda d: d.update(inputs=list(d["inputs"])), "are not both mappings"),
        (lambda d: d.update(params="str"), "are not both mappings"),
        (lambda d: [1], "is list, not an object"),
    ],
)
def test_rebuild_refuses_a_report_manifest_that_is_malformed_or_names_paths(
    smoke_copy, tmp_path, capsys, change, message
):
    """A source report's manifest is data from the store: its inputs must be artifact keys
    (no path can hide in one) and its params and inputs mappings, or it is no source."""
    import json

    from posekit.flows.cli import main
    from posekit.pipeline.plan import build_plan

    node = build_plan(load_profile("smoke"))[-1]
    path = Path(smoke_copy.path("report", node.key, "manifest.json"))
    data = json.loads(path.read_text())
    changed = change(data)
    path.write_text(json.dumps(data if changed is None else changed))
    out = tmp_path / "out"
    args = ["report", "--profile", "smoke", "--store", str(smoke_copy.root), "--out", str(out)]
    assert main([*args, f"--rebuild={node.key[:8]}"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert main([*args, "--rebuild"]) == 2  # the newest: none left to take, each one's reason
    assert "Traceback" not in capsys.readouterr().err
    assert not out.exists()


# -- nothing outside the store is touched ------------------------------------------------
def _planted(store_root, key, outside):
    """An artifact ``train/KEY`` that commits like any other, with a file linked outside."""
    from posekit.pipeline.store import ArtifactStore

    store = ArtifactStore(store_root)
    with store.writer("train", key) as w:
        w.file("model.zip").write_bytes(b"x")
        w.commit(cell="planted", name="planted")
    (outside / "precious.txt").write_text("keep me")
    return store


@pytest.mark.parametrize("kind", ["dotdot", "symlink"])
def test_verify_never_reads_out_of_the_store_and_calls_such_a_file_damaged(tmp_path, capsys, kind):
    """A manifest that names ``../../outside.txt`` with that file's true sha256, or a file
    that is a symlink to a file elsewhere with the same bytes: `verify` calls it damaged
    (it leads out of the store) and does not read it."""
    import hashlib
    import json

    from posekit.flows.cli import main

    outside = tmp_path / "outside"
    outside.mkdir()
    store = _planted(tmp_path / "store", "c" * 24, outside)
    folder = tmp_path / "store" / "train" / ("c" * 24)
    manifest = json.loads((folder / "manifest.json").read_text())
    secret = outside / "precious.txt"
    digest = hashlib.sha256(secret.read_bytes()).hexdigest()
    if kind == "dotdot":
        name = "../../../outside/precious.txt"
        manifest["files"][name] = {"sha256": digest, "size": secret.stat().st_size}
        (folder / "manifest.json").write_text(json.dumps(manifest))
    else:
        name = "model.zip"
        (folder / name).unlink()
        (folder / name).symlink_to(outside / "model.zip")
        (outside / "model.zip").write_bytes(b"x")
    assert store.verify("train", "c" * 24) == [name]
    assert main(["verify", "--store", str(store.root)]) == 1
    assert name in capsys.readouterr().out


def _stranger(folder, kind):
    """Make ``folder``'s artifact one whose manifest or file is not what a store writes."""
    manifest = json.loads((folder / "manifest.json").read_text())
    if kind == "nested manifest":
        (folder / "manifest.json").write_text("[" * 100_000 + "]" * 100_000)
        return "manifest.json"
    if kind in ("NUL in a name", "a name too long", "a line break in a name"):
        name = {"NUL in a name": "model\0.zip", "a name too long": "n" * 300}.get(
            kind, "x\nTraceback (most recent call last):\n" + "y" * 3000
        )
        manifest["files"][name] = {"sha256": "0" * 64, "bytes": 1}
        (folder / "manifest.json").write_text(json.dumps(manifest))
        return name
    (folder / "model.zip").unlink()
    if kind == "a FIFO":
        os.mkfifo(folder / "model.zip")
    else:  # a sparse file of 40 GiB that its manifest records: past the bound, so not read
        with open(folder / "model.zip", "wb") as f:
            f.truncate(40 * 2**30)
        manifest["files"]["model.zip"]["bytes"] = 40 * 2**30
        (folder / "manifest.json").write_text(json.dumps(manifest))
    return "model.zip"


@pytest.mark.parametrize(
    "kind",
    [
        "nested manifest",
        "NUL in a name",
        "a name too long",
        "a line break in a name",
        "a FIFO",
        "a huge file",
    ],
)
def test_verify_calls_a_strange_artifact_damaged_without_blocking_or_a_traceback(
    tmp_path, capsys, kind
):
    """A manifest nested past what JSON reads, a file name with a NUL or longer than the
    filesystem allows, a FIFO where a file should be (reading it would wait forever), a
    sparse file of 40 GiB: each is a damaged artifact, named, never a traceback or a hang."""
    from posekit.flows.cli import main
    from posekit.pipeline.store import DamagedArtifact, VerifiedStore

    store = _planted(tmp_path / "store", "c" * 24, tmp_path)
    name = _stranger(tmp_path / "store" / "train" / ("c" * 24), kind)
    assert main(["verify", "--store", str(store.root)]) == 1
    out = capsys.readouterr()
    lines = (out.err + out.out).splitlines()
    assert not any(line.startswith("Traceback") for line in lines) and "c" * 12 in out.out
    assert all(len(line) < 400 for line in lines)
    assert store.verify("train", "c" * 24) == [name]
    view = VerifiedStore(store)
    assert not view.exists("train", "c" * 24)
    if kind in ("a FIFO", "a huge file"):
        with pytest.raises(DamagedArtifact):
            view.read_bytes("train", "c" * 24, "model.zip")


def test_a_store_read_refuses_a_fifo_and_a_manifest_past_its_bound(tmp_path):
    """The store's own reads never wait on a FIFO, and never read a manifest larger than
    its bound: both are damaged, in one line."""
    from posekit.pipeline.store import MAX_MANIFEST_BYTES

    store = _planted(tmp_path / "store", "c" * 24, tmp_path)
    folder = tmp_path / "store" / "train" / ("c" * 24)
    (folder / "manifest.json").unlink()
    os.mkfifo(folder / "manifest.json")
    assert "not a regular file" in store.manifest_problem("train", "c" * 24)
    (folder / "manifest.json").unlink()
    with open(folder / "manifest.json", "wb") as f:
        f.truncate(MAX_MANIFEST_BYTES + 1)
    assert "more than" in store.manifest_problem("train", "c" * 24)


def test_a_checkpoint_folder_linked_out_of_the_store_is_refused_before_training(
    smoke_copy, tmp_path
):
    """A train node's checkpoint folder replaced by a symlink to a folder elsewhere: the node
    refuses to train (training would write there, and its clean-up delete there), and what
    is there is left as it was."""
    from posekit.errors import PosekitError
    from posekit.pipeline.execute import execute
    from posekit.pipeline.plan import build_plan

    node = next(n for n in build_plan(load_profile("smoke")) if n.stage == "train")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "ppo_1_steps.zip").write_bytes(b"the user's own file")
    folder = smoke_copy.checkpoint_dir("train", node.key)
    folder.parent.mkdir(parents=True, exist_ok=True)
    folder.symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(PosekitError, match="leads out of the store"):
        execute(node.spec(), smoke_copy, force=True)
    assert [p.name for p in elsewhere.iterdir()] == ["ppo_1_steps.zip"]


def test_a_planted_checkpoint_is_never_run_and_its_node_trains_from_the_start(smoke_copy, tmp_path):
    """A file under a checkpoint's name that names code (what whoever can write to the store
    could plant): the node's resume refuses it without running it, removes it and trains
    from the start."""
    import torch

    from posekit import checkpoint
    from posekit.errors import PosekitError
    from posekit.pipeline.execute import execute
    from posekit.pipeline.plan import build_plan

    node = next(n for n in build_plan(load_profile("smoke")) if n.stage == "train")
    folder = smoke_copy.checkpoint_dir("train", node.key)
    folder.mkdir(parents=True, exist_ok=True)
    planted = checkpoint.checkpoint_path(folder, 7)
    marker = tmp_path / "ran"
    torch.save({"format": checkpoint.FORMAT, "steps": 7, "x": _Payload(marker)}, planted)
    with pytest.raises(PosekitError, match="which a checkpoint never holds"):
        checkpoint.load(planted)
    execute(node.spec(), smoke_copy, force=True)
    assert not marker.exists() and not planted.exists()


def test_a_checkpoints_mujoco_state_that_names_code_is_refused(tmp_path):
    import pickle
    import zlib

    import gymnasium as gym

    from posekit import checkpoint
    from posekit.errors import PosekitError

    env = gym.make("Hopper-v5")
    env.reset(seed=0)
    state = checkpoint.env_state(env)
    marker = tmp_path / "ran"
    state[-1]["mjdata"] = zlib.compress(pickle.dumps(_Payload(marker)))
    with pytest.raises(PosekitError, match="names posix.system, where it holds MjData only"):
        checkpoint.set_env_state(env, state)
    assert not marker.exists()


def test_gc_unlinks_a_symlinked_artifact_folder_and_never_follows_it(tmp_path, capsys):
    import shutil

    from posekit.flows.cli import main

    outside = tmp_path / "outside"
    outside.mkdir()
    store = _planted(tmp_path / "store", "a" * 24, outside)
    folder = tmp_path / "store" / "train" / ("a" * 24)
    # the artifact's folder becomes a link to a folder elsewhere that holds the same files
    for item in folder.iterdir():
        shutil.copy(item, outside / item.name)
    shutil.rmtree(folder)
    folder.symlink_to(outside, target_is_directory=True)
    assert store.exists("train", "a" * 24)
    assert main(["gc", "--profile", "smoke", "--store", str(store.root)]) == 0
    assert not folder.exists() and not folder.is_symlink()
    assert (outside / "precious.txt").read_text() == "keep me"
    assert (outside / "manifest.json").exists()


def test_gc_unlinks_a_symlinked_file_inside_an_artifact_and_keeps_its_target(tmp_path):
    from posekit.flows.cli import main

    outside = tmp_path / "outside"
    outside.mkdir()
    store = _planted(tmp_path / "store", "b" * 24, outside)
    folder = tmp_path / "store" / "train" / ("b" * 24)
    (folder / "extra.txt").symlink_to(outside / "precious.txt")
    assert main(["gc", "--profile", "smoke", "--store", str(store.root)]) == 0
    assert not folder.exists()
    assert (outside / "precious.txt").read_text() == "keep me"


def test_a_report_never_uses_an_artifact_whose_sha256_does_not_match(smoke_copy):
    """A byte flipped in a committed sweep table (it still parses): the report names it as
    damaged, uses none of it, and does not call the study complete."""
    from posekit import report
    from posekit.pipeline.plan import build_plan

    nodes = build_plan(load_profile("smoke"))
    node = nodes[-1]
    (sweep,) = [
        n for n in nodes if n.stage == "sweep" and n.params.model_dump()["env"] == "Hopper-v5"
    ]
    path = Path(smoke_copy.path("sweep", sweep.key, "sweep.parquet"))
    import pandas as pd

    table = pd.read_parquet(path)
    table.loc[0, "spearman"] = 0.4054
    table.to_parquet(path)  # a valid table, with another number
    inputs = {role: up.key for role, up in node.inputs.items()}
    from posekit.pipeline.params import ReportParams

    assert isinstance(node.params, ReportParams)
    built = report.build_report(node.params, inputs, smoke_copy)
    md = built.markdown
    assert "damaged artifact" in md and sweep.key[:12] in md
    sweeps = built.tables["table_sweep"]
    assert "Hopper-v5" not in set(sweeps["env"])
    assert "every expert-side artifact are complete" not in md


@pytest.mark.parametrize("content", [b'{"stage": "evaluate", "files": {', b"[]", b'{"files": 3}'])
def test_a_report_names_an_input_whose_manifest_is_broken_and_goes_on(smoke_copy, content):
    """An input's manifest that is not JSON, not an object or without file records: the
    report is built, that input is named as damaged and not used, and the study is not
    called complete."""
    from posekit import report
    from posekit.pipeline.params import ReportParams
    from posekit.pipeline.plan import build_plan

    nodes = build_plan(load_profile("smoke"))
    node = nodes[-1]
    evaluate = next(n for n in nodes if n.stage == "evaluate" and " | clean | seed 0 |" in n.name)
    Path(smoke_copy.path("evaluate", evaluate.key, "manifest.json")).write_bytes(content)
    inputs = {role: up.key for role, up in node.inputs.items()}
    assert isinstance(node.params, ReportParams)
    built = report.build_report(node.params, inputs, smoke_copy)
    md = built.markdown
    assert f"damaged artifact {evaluate.key[:12]}: manifest of evaluate/{evaluate.key}" in md
    cells = built.tables["cells"].set_index("label")
    assert cells.loc[evaluate.cell, "status"] != "ok"
    assert "every expert-side artifact are complete" not in md
    report.close_figures(built)


def _evaluate_node(name_part: str):
    from posekit.pipeline.plan import build_plan

    nodes = build_plan(load_profile("smoke"))
    return next(n for n in nodes if n.stage == "evaluate" and name_part in n.name)


def test_a_stage_never_reads_an_input_whose_sha256_does_not_match(smoke_copy):
    """An evaluate node's trained model with one byte appended (the zip still opens): the
    node refuses it, naming the file, before the model is loaded; with the byte gone it
    computes."""
    from posekit.pipeline.execute import execute
    from posekit.pipeline.store import DamagedArtifact

    node = _evaluate_node(" | clean | seed 0 |")
    train = node.inputs["train"]
    model = Path(smoke_copy.path("train", train.key, "model.zip"))
    original = model.read_bytes()
    model.write_bytes(original + b"\0")
    with pytest.raises(DamagedArtifact, match="model.zip does not match the sha256"):
        execute(node.spec(), smoke_copy, force=True)
    assert "model.zip does not match" in (smoke_copy.failure("evaluate", node.key) or {})["error"]
    model.write_bytes(original)
    assert isinstance(execute(node.spec(), smoke_copy, force=True), dict)


def test_a_stage_never_follows_an_input_file_out_of_the_store(smoke_copy, tmp_path):
    """A trained model replaced by a symlink to a file outside the store, with the very
    bytes the manifest records: refused as outside the artifact, never read."""
    from posekit.pipeline.execute import execute
    from posekit.pipeline.store import DamagedArtifact

    node = _evaluate_node(" | clean | seed 1 |")
    model = Path(smoke_copy.path("train", node.inputs["train"].key, "model.zip"))
    outside = tmp_path / "elsewhere.zip"
    outside.write_bytes(model.read_bytes())
    model.unlink()
    model.symlink_to(outside)
    with pytest.raises(DamagedArtifact, match="model.zip does not match"):
        execute(node.spec(), smoke_copy, force=True)


# -- a damaged manifest is damaged, never a traceback ------------------------------------
@pytest.mark.parametrize(
    "content", [b'{"stage": "sweep", "files": {', b"[]", b"null", b'{"files": "abc"}']
)
def test_a_broken_manifest_is_listed_planned_and_recomputed(smoke_copy, capsys, content):
    from posekit.flows.cli import main
    from posekit.pipeline.decide import decide
    from posekit.pipeline.plan import build_plan

    nodes = build_plan(load_profile("smoke"))
    (sweep,) = [
        n for n in nodes if n.stage == "sweep" and n.params.model_dump()["env"] == "Hopper-v5"
    ]
    Path(smoke_copy.path("sweep", sweep.key, "manifest.json")).write_bytes(content)
    store = ["--store", str(smoke_copy.root)]
    assert main(["verify", *store]) == 1
    out = capsys.readouterr().out
    assert f"DAMAGED sweep/{sweep.key}: manifest.json" in out and "1 damaged" in out
    assert main(["ls", *store]) == 0
    assert "DAMAGED" in capsys.readouterr().out
    assert main(["status", "--profile", "smoke", *store]) == 0
    capsys.readouterr()
    decisions = {d.node.key: d for d in decide(nodes, smoke_copy)}
    assert decisions[sweep.key].status == "run"
    assert decisions[sweep.key].reasons[0].startswith("damaged: manifest.json")
    downstream = [d for d in decisions.values() if d.node.stage == "report"]
    assert downstream[0].status == "run"


def test_run_recomputes_a_node_whose_manifest_is_malformed(smoke_copy):
    from posekit.pipeline.decide import decide
    from posekit.pipeline.execute import execute
    from posekit.pipeline.plan import build_plan

    nodes = build_plan(load_profile("smoke"))
    (sweep,) = [
        n for n in nodes if n.stage == "sweep" and n.params.model_dump()["env"] == "Hopper-v5"
    ]
    Path(smoke_copy.path("sweep", sweep.key, "manifest.json")).write_bytes(b"[]")
    (decision,) = [d for d in decide(nodes, smoke_copy) if d.node is sweep]
    summary = execute(sweep.spec(), smoke_copy, force=False)
    assert decision.status == "run" and isinstance(summary, dict)
    assert smoke_copy.manifest_problem("sweep", sweep.key) is None
    assert smoke_copy.verify("sweep", sweep.key) == []


# -- one rule for --store -----------------------------------------------------------------
@pytest.mark.parametrize(
    "command", ["ls", "verify", "status", "plan", "show", "gc", "report", "run", "score"]
)
def test_a_store_that_is_a_file_exits_2_with_one_line(tmp_path, capsys, command):
    from posekit.flows.cli import main

    file = tmp_path / "store.txt"
    file.write_text("not a store")
    track = tmp_path / "track.csv"
    track.write_text("frame,keypoint,x,y\n0,a,0,0\n")
    extra = {
        "run": ["--profile", "smoke"],  # refused before a server starts or anything runs
        "score": [str(track), "--reference-artifact", "abc"],
        "status": ["--profile", "smoke"],
        "plan": ["--profile", "smoke"],
        "show": ["abc"],
        "gc": ["--profile", "smoke"],
        "report": ["--profile", "smoke", "--out", str(tmp_path / "o")],
    }.get(command, [])
    assert main([command, *extra, "--store", str(file)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is a file, not a store folder" in err[0], err


@pytest.mark.parametrize("command", ["ls", "verify", "status", "show", "gc", "report", "score"])
def test_a_missing_store_exits_2_for_the_commands_that_read_one(tmp_path, capsys, command):
    from posekit.flows.cli import main

    track = tmp_path / "track.csv"
    track.write_text("frame,keypoint,x,y\n0,a,0,0\n")
    extra = {
        "score": [str(track), "--reference-artifact", "abc"],
        "status": ["--profile", "smoke"],
        "show": ["abc"],
        "gc": ["--profile", "smoke"],
        "report": ["--profile", "smoke", "--out", str(tmp_path / "o")],
    }.get(command, [])
    assert main([command, *extra, "--store", str(tmp_path / "nowhere")]) == 2
    assert "there is no store at" in capsys.readouterr().err


def test_an_ambiguous_key_prefix_lists_stage_and_key_lines(smoke_study, capsys):
    from posekit.flows.cli import main

    assert main(["show", "", "--store", str(smoke_study.store.root)]) == 2
    err = capsys.readouterr().err
    assert "is ambiguous; it starts:" in err and "('" not in err
    import re

    listed = [line for line in err.splitlines() if re.fullmatch(r"  [a-z]+/[0-9a-f]{24}", line)]
    assert len(listed) == 20 and "more" in err.splitlines()[-1]


@pytest.mark.parametrize("size", ["12", -5, None, True, [1]])
def test_show_prints_a_file_record_whose_size_is_not_a_count(smoke_copy, capsys, size):
    from posekit.flows.cli import main
    from posekit.pipeline.plan import build_plan

    nodes = build_plan(load_profile("smoke"))
    sweep = next(n for n in nodes if n.stage == "sweep")
    path = Path(smoke_copy.path("sweep", sweep.key, "manifest.json"))
    manifest = json.loads(path.read_text())
    name = sorted(manifest["files"])[0]
    manifest["files"][name]["bytes"] = size
    path.write_text(json.dumps(manifest))
    assert main(["show", sweep.key, "--store", str(smoke_copy.root)]) == 0
    out = capsys.readouterr().out
    assert "(not a count: `posekit verify` checks the file)" in out


def test_a_coco_track_with_a_key_given_twice_is_refused(tmp_path, capsys):
    from posekit.flows.cli import main

    track = tmp_path / "track.json"
    track.write_text('{"annotations": [], "annotations": []}')
    reference = tmp_path / "ref.csv"
    reference.write_text("frame,keypoint,x,y\n0,a,0,0\n")
    assert main(["score", str(track), str(reference), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "key 'annotations' is given twice in one object" in err, err
