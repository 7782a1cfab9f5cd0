"""The CLI: help on every command, clean errors, plan/config/ls/show/gc without Prefect."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from posekit.config import StudyConfig, load_profile
from posekit.flows.cli import build_parser, main
from posekit.plan import build_plan
from posekit.stages import execute
from posekit.store import ArtifactStore

COMMANDS = ["run", "plan", "config", "show", "ls", "verify", "gc", "sweep", "ui", "report"]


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


def test_plan_json_and_ls_show_gc_on_a_partly_filled_store(tmp_path, capsys):
    store_dir = tmp_path / "store"
    nodes = build_plan(load_profile("smoke"))
    store = ArtifactStore(store_dir)
    expert = nodes[0]
    execute(expert.spec(), store)  # a real (tiny) expert: 2048 PPO steps
    assert main(["plan", "--profile", "smoke", "--store", str(store_dir), "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert [d["key"] for d in plan] == [n.key for n in nodes]
    status = {(d["stage"], d["cell"]): d["status"] for d in plan}
    assert status[("expert", expert.cell)] == "cached"
    assert sum(s == "run" for s in status.values()) == len(nodes) - 1

    assert main(["ls", "--store", str(store_dir)]) == 0
    assert expert.key in capsys.readouterr().out
    assert main(["show", expert.key[:8], "--store", str(store_dir)]) == 0
    assert json.loads(capsys.readouterr().out)["cell"] == expert.cell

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
