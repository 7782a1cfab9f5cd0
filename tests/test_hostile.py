"""Hostile and unlucky input: every probe here is refused with one clear message (exit 2 at
the command line), before any work starts, and never runs or reads what it should not."""

from __future__ import annotations

import copy
import subprocess
import sys
import textwrap

import pytest
import yaml

from posekit.config import MAX_CONFIG_BYTES, StudyConfig, load_config, load_profile
from posekit.errors import ConfigError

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
    ],
)
def test_values_that_cannot_run_are_refused(change, message):
    assert message in _refused(change)


def test_every_profile_is_within_the_bounds():
    from posekit.config import profile_names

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
