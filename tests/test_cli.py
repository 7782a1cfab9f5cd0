"""The CLI: help on every command, clean errors, plan/config/ls/show/gc without Prefect."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from posekit.errors import PosekitError
from posekit.flows.cli import build_parser, main
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.loading import load_profile
from posekit.pipeline.plan import build_plan
from posekit.pipeline.store import ArtifactStore
from tests.studies import copy_store, files_of

COMMANDS = [
    "run",
    "plan",
    "status",
    "config",
    "show",
    "ls",
    "verify",
    "gc",
    "sweep",
    "ui",
    "report",
]


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    assert len(capsys.readouterr().out) > 100


def test_bad_input_exits_2_with_the_field_and_no_traceback(tmp_path):
    config = tmp_path / "bad.yaml"
    data = yaml.safe_load(load_profile("smoke").to_yaml())
    data["groups"][0]["conditions"] = ["dropout-zero p=2"]
    config.write_text(yaml.safe_dump(data))
    command = [sys.executable, "-m", "posekit.flows.cli", "run", str(config)]
    command += ["--store", str(tmp_path / "s")]
    out = subprocess.run(command, capture_output=True, text=True)
    assert out.returncode == 2
    assert "groups.0.conditions" in out.stderr and "dropout p must be in [0, 1]" in out.stderr
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "s").exists() or not any((tmp_path / "s").iterdir())


def test_config_prints_an_editable_profile(capsys):
    assert main(["config", "--profile", "smoke"]) == 0
    assert StudyConfig.from_dict(yaml.safe_load(capsys.readouterr().out)) == load_profile("smoke")


def test_plan_json_and_ls_show_gc_on_a_partly_filled_store(smoke_study, tmp_path, capsys):
    store_dir = tmp_path / "store"
    nodes = build_plan(load_profile("smoke"))
    expert = nodes[0]
    # a store that holds a real (tiny) expert alone: the smoke study's, copied
    store = copy_store(smoke_study.store, store_dir, only=[(expert.stage, expert.key)])
    assert main(["plan", "--profile", "smoke", "--store", str(store_dir), "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert [d["key"] for d in plan] == [n.key for n in nodes]
    status = {(d["stage"], d["cell"]): d["status"] for d in plan}
    assert status[("expert", expert.cell)] == "cached"
    assert sum(s == "run" for s in status.values()) == len(nodes) - 1

    assert main(["ls", "--store", str(store_dir)]) == 0
    assert expert.key in capsys.readouterr().out
    assert main(["show", expert.key[:8], "--store", str(store_dir), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["cell"] == expert.cell
    # without --json: the folder and its files first (model.zip is what `sweep` takes)
    assert main(["show", expert.key[:8], "--store", str(store_dir)]) == 0
    shown = capsys.readouterr().out
    folder = store_dir.resolve() / "expert" / expert.key
    assert f"folder: {folder}\n" in shown
    manifest = store.manifest("expert", expert.key)
    assert manifest is not None and all(f"  {name} " in shown for name in manifest.files)
    assert "model.zip" in shown and (folder / "model.zip").is_file()

    # an artifact no config reaches is listed by gc --dry-run and removed by gc
    with store.writer("expert", "orphan") as w:
        w.file("x").write_bytes(b"1")
        w.commit(cell="orphan")
    assert main(["gc", "--profile", "smoke", "--store", str(store_dir), "--dry-run"]) == 0
    assert "would remove expert/orphan" in capsys.readouterr().out
    assert store.exists("expert", "orphan")
    assert main(["gc", "--profile", "smoke", "--store", str(store_dir)]) == 0
    assert not store.exists("expert", "orphan") and store.exists("expert", expert.key)


def test_gc_without_configs_refuses(capsys):
    assert main(["gc"]) == 2
    assert "needs the configs to keep" in capsys.readouterr().err


def test_parser_lists_every_command():
    text = build_parser().format_help()
    assert all(c in text for c in COMMANDS)


def _committed(store, stage, key, content: bytes, **fields):
    with store.writer(stage, key) as w:
        w.file("x.bin").write_bytes(content)
        w.commit(cell="c", inputs={}, code_version="v", libraries={}, params={}, **fields)


def test_verify_counts_what_it_checked_and_compares_against_another_store(tmp_path, capsys):
    mine, other = ArtifactStore(tmp_path / "a"), ArtifactStore(tmp_path / "b")
    _committed(mine, "train", "k1", b"same")
    _committed(other, "train", "k1", b"same")
    _committed(mine, "train", "k2", b"mine")
    _committed(other, "train", "k2", b"theirs")  # same provenance, other content
    _committed(mine, "evaluate", "k3", b"only here")
    assert main(["verify", "--store", mine.url]) == 0
    assert f"checked 3 artifact(s) in {mine.url}: 0 damaged" in capsys.readouterr().out

    assert main(["verify", "--store", mine.url, "--against", other.url]) == 1
    out = capsys.readouterr().out
    assert "DIFFERS train/k2 (c): content differs in x.bin" in out
    assert "train/k1" not in out
    assert f"compared 2 artifact(s) that both {mine.url} and {other.url} hold: 1 finding" in out

    _committed(other, "train", "k2", b"mine")  # the same again: nothing to report
    assert main(["verify", "--store", mine.url, "--against", other.url]) == 0
    assert "hold: 0 finding(s)" in capsys.readouterr().out


@pytest.mark.parametrize(
    "against, message",
    [("MISSING", "there is no store at"), ("SELF", "is the store being verified")],
)
def test_verify_against_a_bad_store_exits_2(tmp_path, capsys, against, message):
    _committed(ArtifactStore(tmp_path / "a"), "train", "k", b"1")
    url = {"MISSING": str(tmp_path / "nope"), "SELF": str(tmp_path / "a")}[against]
    assert main(["verify", "--store", str(tmp_path / "a"), "--against", url]) == 2
    assert message in capsys.readouterr().err


def test_sweep_help_shows_defaults_and_allowed_values(capsys):
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "dropout rules, of zero, hold, masked, rescaled (default: zero masked hold)" in text
    assert "dropout rates, each in [0, 1] (default: 0.1 0.2 0.3 0.5 0.7)" in text
    assert "> 0 (default 5.0)" in text and "corruption seeds 0..N-1, N >= 1 (default 5)" in text


@pytest.mark.parametrize(
    "args, message",
    [
        (["--alpha", "0"], "--alpha must be a finite number > 0, got 0.0"),
        (["--alpha", "nan"], "--alpha must be a finite number > 0"),
        (["--episodes", "0"], "--episodes must be >= 1, got 0"),
        (["--seeds", "0"], "--seeds must be >= 1, got 0"),
        (["--rates", "0.2", "1.5"], "bad arguments:\n  --rates: rate 1.5 is outside [0, 1]"),
        (["--env", "Walker3d-v5"], "--env: unknown env 'Walker3d-v5'"),
        (["--reference", "NOWHERE"], "has no keypoints.parquet or frames.parquet"),
    ],
)
def test_sweep_rejects_bad_arguments_before_any_work(tmp_path, capsys, args, message):
    args = [str(tmp_path) if a == "NOWHERE" else a for a in args]
    base = ["sweep", "--env", "Hopper-v5", "--expert", str(tmp_path / "missing.zip")]
    if "--env" in args:
        base = base[:1] + base[3:]
    assert main(base + args + ["--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert message in err and "study config" not in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_sweep_rejects_an_unknown_rule_with_the_allowed_ones(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["sweep", "--env", "Hopper-v5", "--expert", "x.zip", "--rules", "smear"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "--rules: invalid choice: 'smear'" in err and "'zero', 'hold', 'masked'" in err


def test_sweep_warns_when_the_expert_falls_before_the_reference_length(tmp_path, capsys):
    import gymnasium as gym
    from stable_baselines3 import PPO

    PPO("MlpPolicy", gym.make("Hopper-v5"), n_steps=64, batch_size=64, seed=0, device="cpu").save(
        tmp_path / "untrained.zip"
    )  # falls within a few dozen frames
    code = main(
        [
            "sweep",
            "--env",
            "Hopper-v5",
            "--expert",
            str(tmp_path / "untrained.zip"),
            "--episodes",
            "1",
            "--rules",
            "zero",
            "--rates",
            "0.5",
            "--seeds",
            "1",
            "--reference-length",
            "1000",
            "--out",
            str(tmp_path / "out"),
        ]
    )
    assert code == 0
    captured = capsys.readouterr()
    frames = int(captured.out.split("reference: ")[1].split()[0])
    assert frames < 1000
    assert (
        f"warning: the reference is shorter than asked: the expert fell after {frames} of "
        "the 1000 frames asked"
    ) in captured.err


def test_sweep_reads_a_reference_artifacts_folder(tmp_path, capsys):
    """``--reference FOLDER``: the tables the reference stage writes, read back as the
    reference the sweep scores against (no expert rollout for a reference)."""
    import gymnasium as gym
    import numpy
    import pandas as pd
    from stable_baselines3 import PPO

    from posekit.pipeline.stages.reference import FRAMES, KEYPOINTS
    from posekit.policy import ActionReplay
    from posekit.reference import collect_reference

    PPO("MlpPolicy", gym.make("Hopper-v5"), n_steps=64, batch_size=64, seed=0, device="cpu").save(
        tmp_path / "untrained.zip"
    )
    ref = collect_reference(gym.make("Hopper-v5"), ActionReplay(numpy.zeros((12, 3))), 0, 12)
    folder = tmp_path / "reference"
    folder.mkdir()
    ref.keypoint_table().to_parquet(folder / KEYPOINTS.file, index=False)
    ref.frame_table().to_parquet(folder / FRAMES.file, index=False)
    args = ["sweep", "--env", "Hopper-v5", "--expert", str(tmp_path / "untrained.zip")]
    args += ["--reference", str(folder), "--episodes", "1", "--rules", "zero"]
    args += ["--rates", "0.5", "--seeds", "1", "--out", str(tmp_path / "out")]
    assert main(args) == 0
    assert f"reference: {ref.length} frames" in capsys.readouterr().out
    written = pd.read_parquet(tmp_path / "out" / "reference_keypoints.parquet")
    pd.testing.assert_frame_equal(written, ref.keypoint_table())


class _FakeState:
    """What `posekit run` reads of the flow's final state."""

    class state_details:  # noqa: N801 - Prefect's attribute name
        flow_run_id = "00000000-0000-0000-0000-000000000000"

    message = ""

    def is_completed(self):
        return True

    def result(self):
        return "/somewhere/report.md"


@pytest.fixture
def fake_flow(monkeypatch):
    """`posekit run` wired to a stand-in for the study flow: the arguments it would pass."""
    import posekit.flows.server as server
    import posekit.flows.study as study_module

    for name in (
        "PREFECT_SERVER_ANALYTICS_ENABLED",
        "OMP_NUM_THREADS",
        "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS",
    ):
        monkeypatch.setenv(name, os.environ.get(name, "1"))
    monkeypatch.setenv("PREFECT_API_URL", "http://127.0.0.1:9/api")  # never contacted
    calls = []

    def study(**kwargs):
        calls.append(kwargs)
        return _FakeState()

    monkeypatch.setattr(study_module, "study", study)
    monkeypatch.setattr(server, "wait_for_task_runs", lambda run_id, expected: [])
    return calls


def test_run_without_config_says_which_profile_and_passes_absolute_paths(
    tmp_path, monkeypatch, capsys, fake_flow
):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "--store", "rel/store", "--tensorboard", "tb"]) == 0
    captured = capsys.readouterr()
    assert "posekit run: no CONFIG or --profile given: using the 'smoke' profile" in captured.err
    assert f"study smoke: profile smoke, store {tmp_path / 'rel' / 'store'}" in captured.out
    (call,) = fake_flow
    assert call["profile"] == "smoke" and call["config_path"] is None
    assert call["store_url"] == str(tmp_path / "rel" / "store")  # recorded as absolute
    assert call["tensorboard"] == str(tmp_path / "tb") and (tmp_path / "tb").is_dir()
    assert main(["run", "--profile", "smoke", "--store", "memory://runs"]) == 0
    assert fake_flow[-1]["store_url"] == "memory://runs" and fake_flow[-1]["tensorboard"] is None
    assert "no CONFIG" not in capsys.readouterr().err


def test_run_rejects_a_tensorboard_folder_it_cannot_create(tmp_path, capsys, fake_flow):
    (tmp_path / "file").write_text("")
    code = main(["run", "--store", str(tmp_path / "s"), "--tensorboard", str(tmp_path / "file")])
    assert code == 2 and "--tensorboard" in capsys.readouterr().err and not fake_flow


def test_a_bad_argument_is_not_called_a_study_config():
    from pydantic import ValidationError

    from posekit.pipeline.config import SweepConfig
    from posekit.validation import format_validation_error

    with pytest.raises(ValidationError) as info:
        SweepConfig(rates=[2.0])
    text = format_validation_error(
        info.value, "sweep", heading="bad arguments:", names={"rates": "--rates"}
    )
    assert text == "bad arguments:\n  --rates: rate 2.0 is outside [0, 1]"


def test_the_task_runs_a_run_records_leave_out_what_a_failure_stops():
    """`posekit run` waits for the server to hold every task run before it prints the count:
    a failed node's descendants never start, so they must not be waited for (a fixed count
    waited out the whole timeout after every study with a failed cell)."""
    from types import SimpleNamespace as Run

    from prefect.states import Completed, Crashed, Failed

    from posekit.flows.server import expected_task_runs

    nodes = build_plan(load_profile("smoke"))
    by_name = {n.name: n for n in nodes}
    everything = len(nodes)  # the flow itself publishes: no task run of its own
    assert expected_task_runs(nodes, []) == everything
    cell = "Hopper-v5 | clean | seed 0 | main"
    assert {f"evaluate {cell}", f"align {cell}"} <= set(by_name)
    # a failed cell stops its evaluate and align (the report runs anyway)
    assert expected_task_runs(nodes, [Run(name=f"train {cell}", state=Failed())]) == everything - 2
    assert expected_task_runs(nodes, [Run(name=f"train {cell}", state=Crashed())]) == everything - 2
    assert expected_task_runs(nodes, [Run(name=f"train {cell}", state=Completed())]) == everything
    # a runner that records the stopped evaluate as failed has it counted
    stopped = [
        Run(name=f"train {cell}", state=Failed()),
        Run(name=f"evaluate {cell}", state=Failed()),
    ]
    assert expected_task_runs(nodes, stopped) == everything - 1
    # a failed expert stops everything of its env but the report: reference, expert
    # evaluation, sweep and each cell's train, evaluate and align
    hopper = [n for n in nodes if "Hopper-v5" in n.name and n.stage != "expert"]
    cells = sum(n.stage == "train" for n in hopper)
    assert len(hopper) == 3 + 3 * cells
    failed = [Run(name="expert Hopper-v5", state=Failed())]
    assert expected_task_runs(nodes, failed) == everything - len(hopper)


def _rekey(store: ArtifactStore) -> dict[str, str]:
    """Move every artifact of the local ``store`` to another key, as a posekit with another
    code-version scheme would have keyed it; the report manifests' inputs follow."""
    root, moved = Path(store.root), {}
    for stage in store.stages():
        for key in store.keys(stage):
            moved[key] = key[::-1]
            shutil.move(root / stage / key, root / stage / moved[key])
    for manifest_file in root.glob("*/*/manifest.json"):
        data = json.loads(manifest_file.read_text())
        data["key"] = moved[data["key"]]
        data["inputs"] = {role: moved[key] for role, key in data.get("inputs", {}).items()}
        manifest_file.write_text(json.dumps(data))
    return moved


def test_report_rebuild_reads_the_artifacts_an_older_report_read(smoke_study, tmp_path, capsys):
    cfg, store, _, node = smoke_study
    old = copy_store(store, tmp_path / "old")
    moved = _rekey(old)
    before = files_of(old)
    out = tmp_path / "out"
    args = ["report", "--profile", "smoke", "--store", str(old.root), "--out", str(out)]
    assert main(args) == 2  # no report under this posekit's key: nothing to copy
    assert "`--rebuild` from an older report" in capsys.readouterr().err

    assert main([*args, "--rebuild"]) == 0
    source = moved[node.key]
    assert f"rebuilt from {source}" in capsys.readouterr().out
    assert files_of(old) == before  # nothing computed, nothing written to the store
    original = store.manifest("report", node.key)
    assert original is not None
    # the same report code on the same artifacts: the same tables, byte for byte
    for name in (n for n in original.files if n.endswith(".csv")):
        assert (out / name).read_bytes() == store.read_bytes("report", node.key, name), name
    assert {p.name for p in out.glob("*.png")} == {n for n in original.files if n.endswith(".png")}
    markdown = (out / "report.md").read_text()
    assert markdown.startswith("**This report was rebuilt by posekit") and source in markdown
    assert f"--rebuild {source}" in markdown  # the command that rebuilds it
    assert (out / "report.html").exists()

    # a named key, and --only, as for a copied report
    only = tmp_path / "only"
    assert main([*args[:-1], str(only), "--rebuild", source[:8], "--only", ".md"]) == 0
    assert [p.name for p in only.iterdir()] == ["report.md"]


def test_report_only_that_matches_nothing_is_refused_and_hints_name_the_store(
    smoke_study, tmp_path, capsys
):
    _, store, _, _ = smoke_study
    out = tmp_path / "new" / "out"
    args = ["report", "--profile", "smoke", "--store", str(store.root), "--out", str(out)]
    for rebuild in ([], ["--rebuild"]):
        assert main([*args, *rebuild, "--only", ".pdf"]) == 2
        err = capsys.readouterr().err
        assert "--only .pdf: no file of the report ends so (its files end .csv, .html" in err
        assert not (tmp_path / "new").exists()
    assert main([*args, "--only", ".md"]) == 0
    assert ": 1 file copied to" in capsys.readouterr().out
    # a study with no report: the command that computes it, into this store
    assert main(["report", "--profile", "quick", *args[3:]]) == 2
    assert f"run `posekit run --profile quick --store {store.root}` first" in (
        capsys.readouterr().err
    )


def test_report_rebuild_refuses_what_is_not_this_studys_report(smoke_study, tmp_path, capsys):
    from posekit.report.rebuild import source_inputs

    cfg, store, nodes, node = smoke_study
    out = tmp_path / "out"
    base = ["report", "--profile", "smoke", "--store", str(store.root), "--out", str(out)]
    train = next(n for n in nodes if n.stage == "train")
    assert main([*base, "--rebuild", train.key]) == 2
    assert f"'{train.key}' is not a report node" in capsys.readouterr().err
    assert main([*base, "--rebuild", "configs/study.yaml"]) == 2  # a config after --rebuild
    assert "put the study config before --rebuild" in capsys.readouterr().err
    assert main(["report", "--profile", "quick", *base[3:], "--rebuild"]) == 2
    assert "has no report of study 'quick'" in capsys.readouterr().err
    source = store.manifest("report", node.key)
    assert source is not None
    params = node.params
    assert source_inputs(params, source) == dict(sorted(source.inputs.items()))
    with pytest.raises(PosekitError, match="is of study 'smoke', not 'other'"):
        source_inputs(params.model_copy(update={"study": "other"}), source)
    fewer = params.model_copy(update={"cells": params.cells[1:]})
    with pytest.raises(PosekitError, match=r"0 missing \(none\), 3 more \(align/"):
        source_inputs(fewer, source)
    # the same roles with another budget or episode count: another grid, named
    first = params.cells[0]
    longer = [first.model_copy(update={"budget": first.budget * 2}), *params.cells[1:]]
    with pytest.raises(
        PosekitError,
        match=rf"another grid: {re.escape(first.label)}: budget {first.budget} there, "
        rf"{first.budget * 2} here",
    ):
        source_inputs(params.model_copy(update={"cells": longer}), source)
    more = params.model_copy(update={"eval_episodes": params.eval_episodes + 1})
    with pytest.raises(PosekitError, match=r"eval_episodes \d+ there, \d+ here"):
        source_inputs(more, source)
    assert not out.exists()  # refused before writing anything
    # a KEY that names nothing, an empty one, and an --out that cannot be written
    assert main([*base, "--rebuild", "0123abcd0123"]) == 2
    assert "no report node with key '0123abcd0123'" in capsys.readouterr().err
    assert main([*base, "--rebuild="]) == 2
    assert "--rebuild= needs a KEY" in capsys.readouterr().err
    blocked = tmp_path / "file"
    blocked.write_text("")
    assert main([*base[:-1], str(blocked / "out"), "--rebuild"]) == 2
    assert "cannot write there" in capsys.readouterr().err


def test_report_rebuild_names_where_the_report_code_failed(
    smoke_study, tmp_path, capsys, monkeypatch
):
    """A build that fails on what an older store holds says where, and leaves no empty --out
    behind; an error of another kind is posekit's bug and keeps its traceback."""
    from posekit import report

    _, store, _, _ = smoke_study
    out = tmp_path / "new" / "out"
    args = ["report", "--profile", "smoke", "--store", str(store.root), "--out", str(out)]

    def lacks_a_column(*_, **__):
        raise KeyError("detector")

    monkeypatch.setattr(report, "build_report", lacks_a_column)
    assert main([*args, "--rebuild"]) == 2
    err = capsys.readouterr().err
    assert "could not read the artifacts report" in err
    assert "KeyError: 'detector' (in test_cli.py:" in err and "lacks_a_column)" in err
    assert not (tmp_path / "new").exists()

    def crashes(*_, **__):
        raise RuntimeError("a bug")

    monkeypatch.setattr(report, "build_report", crashes)
    with pytest.raises(RuntimeError, match="a bug"):
        main([*args, "--rebuild"])
    assert not (tmp_path / "new").exists()
    # a folder that was there before stays, empty or not
    (tmp_path / "empty").mkdir()
    with pytest.raises(RuntimeError, match="a bug"):
        main([*args[:-1], str(tmp_path / "empty"), "--rebuild"])
    assert (tmp_path / "empty").is_dir()


def test_report_rebuild_compares_clips_as_a_set():
    from posekit.pipeline.params import ReportParams
    from posekit.report.rebuild import _grid_differences

    params = ReportParams(
        study="s", experts=[], cells=[], reference_length=9, eval_episodes=2, clips=["a", "b"]
    )
    assert _grid_differences(params, params.model_dump(mode="json") | {"clips": ["b", "a"]}) == []
    assert _grid_differences(params, params.model_dump(mode="json") | {"clips": ["a"]}) == [
        "clips ['a'] there, ['a', 'b'] here"
    ]
    # a field an older posekit did not record is not compared; clips default to none
    recorded = params.model_dump(mode="json")
    del recorded["eval_episodes"], recorded["clips"]
    assert _grid_differences(params, recorded) == ["clips [] there, ['a', 'b'] here"]


def test_report_rebuild_takes_the_newest_report_that_matches(smoke_copy, smoke_study):
    from posekit.report.rebuild import newest_report

    node = smoke_study.nodes[-1]
    root = Path(smoke_copy.root) / "report"
    # a newer report of the same study, made for other budgets: not a source for this config
    key = "f" * len(node.key)
    shutil.copytree(root / node.key, root / key)
    newer = root / key / "manifest.json"
    data = json.loads(newer.read_text())
    data["key"], data["created"] = key, "9999-01-01T00:00:00+00:00"
    data["params"]["reference_length"] += 1
    newer.write_text(json.dumps(data))
    assert newest_report(smoke_copy, node.params).key == node.key
    # the newer one matches once this config's reference is as long
    longer = node.params.model_copy(update={"reference_length": node.params.reference_length + 1})
    assert newest_report(smoke_copy, longer).key == key
    # none matches: each one's reason, newest first
    other = node.params.model_copy(update={"eval_episodes": node.params.eval_episodes + 1})
    with pytest.raises(PosekitError, match="none of the 2 reports") as refused:
        newest_report(smoke_copy, other)
    original = smoke_copy.manifest("report", node.key)
    assert original is not None
    reasons = [line.strip() for line in str(refused.value).splitlines()[1:]]
    assert len(reasons) == 2
    assert reasons[0].startswith("9999-01-01T00:00:00+00:00: report ffff")
    assert reasons[1].startswith(f"{original.data['created']}: report {node.key}")


def test_report_rebuild_refuses_a_report_that_read_another_configs_artifacts(
    smoke_copy, smoke_study, tmp_path, capsys
):
    """A report of the same study and grid that read a sweep made at other rates (an edited
    config, same study name) is no source: its numbers would carry this config's labels."""
    from posekit.report.rebuild import input_differences, newest_report

    node = smoke_study.nodes[-1]
    planned = {role: up.params for role, up in node.inputs.items()}
    root = Path(smoke_copy.root)
    role = sorted(r for r in node.inputs if r.startswith("sweep/"))[0]
    sweep_key = node.inputs[role].key
    # a sweep of other rates under another key, and a newer report that read it
    other_sweep = "e" * len(sweep_key)
    shutil.copytree(root / "sweep" / sweep_key, root / "sweep" / other_sweep)
    sweep_manifest = root / "sweep" / other_sweep / "manifest.json"
    data = json.loads(sweep_manifest.read_text())
    rates = data["params"]["rates"]
    data["key"], data["params"]["rates"] = other_sweep, [*rates[:-1], 0.5]
    sweep_manifest.write_text(json.dumps(data))
    key = "f" * len(node.key)
    shutil.copytree(root / "report" / node.key, root / "report" / key)
    newer = root / "report" / key / "manifest.json"
    data = json.loads(newer.read_text())
    data["key"], data["created"] = key, "9999-01-01T00:00:00+00:00"
    data["inputs"][role] = other_sweep
    newer.write_text(json.dumps(data))
    source = smoke_copy.manifest("report", key)
    assert source is not None
    assert input_differences(smoke_copy, source.inputs, planned) == [
        f"{role}: rates {[*rates[:-1], 0.5]} there, {rates} here"
    ]
    # without the input check the newer report would be taken; with it, this config's own
    assert newest_report(smoke_copy, node.params).key == key
    assert newest_report(smoke_copy, node.params, planned).key == node.key
    out = tmp_path / "out"
    args = ["report", "--profile", "smoke", "--store", str(root), "--out", str(out)]
    assert main([*args, "--rebuild"]) == 0
    assert f"rebuilt from {node.key}" in capsys.readouterr().out
    assert main([*args, "--rebuild", key[:8]]) == 2  # named: refused, with the difference
    err = capsys.readouterr().err
    assert f"report {key} read artifacts made with other parameters" in err
    assert f"{role}: rates" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "argv, message",
    [
        (["config", "--profile", "smok"], "posekit config: unknown profile 'smok'; profiles are"),
        (["plan", "HERE"], "is a folder, not a study YAML file"),
        (["plan", "smoke"], "there is no config file 'smoke'; for the packaged profile, write"),
        (
            ["plan", "--profile", "smoke", "--store", "foo://bar"],
            "--store 'foo://bar': cannot open it (ValueError: Protocol not known: foo)",
        ),
        (
            ["verify", "--store", "HERE", "--against", "foo://bar"],
            "--against 'foo://bar': cannot open it (ValueError: Protocol not known: foo)",
        ),
    ],
)
def test_a_newcomers_mistake_gets_one_line_and_exit_2(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no file named smoke here
    assert main([str(tmp_path) if a == "HERE" else a for a in argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err


def test_a_misspelled_option_is_refused_with_the_commands_own_usage(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["run", "--profile", "smoke", "--wokers", "1"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: posekit run ") and "unrecognized arguments: --wokers" in err


@pytest.mark.parametrize(
    "argv",
    [
        ["plan", "--profile", "smoke", "--store", ""],
        ["ls", "--store", "  "],
        ["verify", "--against", ""],
        ["score", "t.csv", "--reference-artifact", "ab", "--store", ""],
        ["score", "t.csv", "r.csv", "--out", ""],
        ["report", "--out", " "],
        ["sweep", "--env", "Hopper-v5", "--expert", "x.zip", "--out", ""],
        ["run", "--tensorboard", ""],
    ],
)
def test_an_empty_store_or_out_is_refused_not_read_as_the_working_folder(argv, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "is empty: give a folder" in err, err


def test_an_empty_posekit_store_variable_means_the_default_store():
    out = subprocess.run(
        [
            sys.executable,
            "-c",
            "from posekit.flows.commands_common import DEFAULT_STORE as d; print(d)",
        ],
        env={**os.environ, "POSEKIT_STORE": ""},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.stdout.strip() == "./artifacts", out.stderr


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "--profile", "smoke", "--profile", "paper"],
        ["plan", "--store", "a", "--store", "b"],
        ["plan", "--store", "./artifacts", "--store", "b"],  # even the default, given
        ["config", "--profile", "smoke", "--profile", "quick"],
        ["score", "t.csv", "r.csv", "--store", "a", "--store", "b"],
        ["score", "t.csv", "r.csv", "--out", "a", "--out", "b"],
        ["verify", "--against", "a", "--against", "b"],
        ["report", "--out", "a", "--out", "b"],
    ],
)
def test_an_option_given_twice_is_refused_not_overridden(argv, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    assert "given twice; give it once" in capsys.readouterr().err


def test_config_prints_the_default_profile_without_one(capsys):
    assert main(["config"]) == 0
    assert capsys.readouterr().out.startswith("name: smoke\n")


def test_an_out_folder_that_cannot_be_made_is_refused_by_report_sweep_and_score(
    smoke_study, tmp_path, capsys
):
    cfg, store, nodes, _ = smoke_study
    blocked = tmp_path / "file"
    blocked.write_text("")
    out = str(blocked / "out")
    assert main(["report", "--profile", "smoke", "--store", store.root, "--out", out]) == 2
    assert f"--out {out}: cannot write there" in capsys.readouterr().err

    expert = next(n for n in nodes if n.stage == "expert")
    model = str(Path(store.root) / "expert" / expert.key / "model.zip")
    assert main(["sweep", "--env", expert.params.env, "--expert", model, "--out", out]) == 2
    assert f"--out {out}: cannot write there" in capsys.readouterr().err

    rows = "frame,keypoint,x,y\n0,a,0,0\n0,b,1,0\n1,a,0,0\n1,b,1,0\n"
    (tmp_path / "track.csv").write_text(rows)
    (tmp_path / "reference.csv").write_text(rows)
    track, reference = str(tmp_path / "track.csv"), str(tmp_path / "reference.csv")
    assert main(["score", track, reference, "--out", out]) == 2
    assert f"--out {out}: cannot write there" in capsys.readouterr().err
    assert main(["score", track, reference, "--out", str(tmp_path / ("a" * 300))]) == 2
    assert "cannot write there (File name too long)" in capsys.readouterr().err
    assert main(["score", track, reference, "--out", str(tmp_path / "score")]) == 0


def test_plan_names_the_store_it_read_and_says_when_there_is_none(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the default store, ./artifacts, is not here
    assert main(["plan", "--profile", "smoke"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.endswith(
        f"cached, in {tmp_path / 'artifacts'} (no store there yet: is --store the one you meant?)"
    )
    (tmp_path / "artifacts").mkdir()
    assert main(["plan", "--profile", "smoke"]) == 0
    assert capsys.readouterr().out.strip().endswith(f"cached, in {tmp_path / 'artifacts'}")


def test_version_is_the_installed_packages(capsys):
    from importlib import metadata

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out == f"posekit {metadata.version('posekit')}\n"


def test_a_plan_line_counts_many_changed_inputs_by_stage():
    from posekit.flows.commands_study import _brief

    few = "input changed: evaluation, reference"
    assert _brief(few) == few
    many = "input changed: " + ", ".join(
        [f"align/Hopper-v5 | clean | seed {i} | main" for i in range(3)]
        + ["sweep/Hopper-v5", "train/Walker2d-v5 | clean | seed 0 | main"]
    )
    assert _brief(many) == "5 inputs changed: 3 align, 1 sweep, 1 train (`--json` names them)"
    assert _brief("parameters changed: a, b, c, d, e, f") == "parameters changed: a, b, c, d, e, f"
