"""Study configs: profiles load, bad configs are rejected with the field's path."""

from __future__ import annotations

import pytest
import yaml

from posekit.errors import ConfigError
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.loading import load_config, load_profile, profile_names

BASE = yaml.safe_load(load_profile("smoke").to_yaml())


def bad(**changes):
    data = yaml.safe_load(yaml.safe_dump(BASE))
    for path, value in changes.items():
        target = data
        *parents, last = path.split("__")
        for p in parents:
            target = target[int(p)] if p.isdigit() else target[p]
        target[last] = value
    with pytest.raises(ConfigError) as info:
        StudyConfig.from_dict(data)
    return str(info.value)


def test_profiles_ship_and_round_trip_through_yaml():
    assert set(profile_names()) >= {"smoke", "quick", "paper"}
    for name in profile_names():
        cfg = load_profile(name)
        assert StudyConfig.from_dict(yaml.safe_load(cfg.to_yaml())) == cfg


def test_paper_profile_is_the_spec_grid():
    cfg = load_profile("paper")
    assert cfg.envs == ["Walker2d-v5", "Hopper-v5", "Humanoid-v5"]
    by_group: dict[str, set] = {}
    for cell in cfg.cells():
        by_group.setdefault(cell.group, set()).add((cell.env, cell.condition.text(), cell.seed))
    # the reference grid (3 envs x 9 conditions x 3 seeds), 7 more seeds of the 3 conditions
    # the training claims compare, and the rescaled control on Walker2d-v5 (10 seeds)
    assert len(by_group["main"]) == 3 * 9 * 3 + 3 * 3 * 7 + 10
    assert {c for _, c, _ in by_group["arms"]} == {"bias-arms b=0.05", "bias-arms b=0.1"}
    assert {(e, c) for e, c, _ in by_group["followup"]} == {
        ("Walker2d-v5", "clean"),
        ("Walker2d-v5", "dropout-zero p=0.3"),
        ("Walker2d-v5", "dropout-masked p=0.3"),
        ("Walker2d-v5", "dropout-rescaled p=0.3"),
    }
    assert {g.name: g.budget for g in cfg.groups} == {
        "main": 200_000,
        "arms": 200_000,
        "followup": 500_000,
        "expert1": 200_000,
        "expert2": 200_000,
    }


@pytest.mark.parametrize(
    "changes, expected",
    [
        ({"envs": ["Walker3d-v5"]}, "envs: unknown env 'Walker3d-v5'; known envs are"),
        ({"seeds": [0, 0]}, "seeds: duplicate seeds"),
        ({"groups__0__conditions": ["dropout-zero p=1.5"]}, "dropout p must be in [0, 1]"),
        ({"groups__0__conditions": ["jitter sigma=-1"]}, "jitter sigma must be >= 0"),
        ({"groups__0__condition_seeds": {"jitter sigma=9": [0]}}, "not one of the group's"),
        ({"groups__0__condition_seeds": {"clean": [1, 1]}}, "distinct seeds >= 0"),
        ({"groups__0__condition_envs": {"clean": ["Ant-v5"]}}, "is not one of"),
        ({"groups__0__condition_envs": {"wobble x=1": ["Hopper-v5"]}}, "unknown corruption"),
        ({"groups__0__condition_envs": {"jitter sigma=9": ["Hopper-v5"]}}, "not one of the"),
        ({"groups__0__condition_envs": {"clean": []}}, "condition_envs 'clean': distinct envs"),
        ({"groups__0__condition_seeds": {"wobble x=1": [0]}}, "condition_seeds 'wobble x=1'"),
        (
            {"groups__0__condition_seeds": {"clean": [1], "  clean": [2]}},
            "condition_seeds names 'clean' twice",
        ),
        ({"groups__0__expert_seed": 0}, "is the training seed of the Hopper-v5 expert"),
        ({"groups__0__conditions": ["wobble x=1"]}, "unknown corruption 'wobble'"),
        ({"groups__0__conditions": ["clean", "clean"]}, "duplicate conditions"),
        ({"groups__0__conditions": ["bias-arms b=0.1"]}, "unknown keypoint group 'arms'"),
        ({"groups__0__budget": -5}, "groups.0.budget"),
        ({"reference__length": 0}, "reference.length"),
        ({"sweep__rules": ["smear"]}, "unknown rule 'smear'"),
        ({"evaluation__seeds": [0]}, "evaluation.seeds [0] are also training seeds"),
        ({"experts__Hopper-v5__path": "/nope/expert.zip"}, "is not a file"),
        ({"bogus": 1}, "bogus: Extra inputs are not permitted"),
        ({"seedz": [0]}, "seedz: Extra inputs are not permitted; did you mean 'seeds'?"),
        (
            {"groups__0__budgte": 5},
            "groups.0.budgte: Extra inputs are not permitted; did you mean 'budget'?",
        ),
        (
            {"reference__lenght": 5},
            "reference.lenght: Extra inputs are not permitted; did you mean 'length'?",
        ),
        (
            {"experts__Hopper-v5__budgett": 5},
            "experts.Hopper-v5.budgett: Extra inputs are not permitted; did you mean 'budget'?",
        ),
        (
            {"groups__0__conditions": ["clean", "wobble x=1"]},
            "groups.0.conditions.1: unknown corruption 'wobble'",
        ),
        (
            {"groups__0__conditions": ["jitter sigma=-1"]},
            "groups.0.conditions.0: jitter sigma must be >= 0",
        ),
        ({"reward__weights": {"Hopper-v5": {"toe": 2.0}}}, "'toe'"),
        ({"reward__weights": {"Hopper-v5": {"foot": -1.0}}}, "reward.weights.Hopper-v5.foot"),
        ({"evaluation__seeds": []}, "evaluation.seeds"),
        ({"experts__Hopper-v5__budget": -1}, "experts.Hopper-v5.budget"),
        ({"groups__0__envs": ["Humanoid-v5"]}, "Humanoid-v5"),
    ],
)
def test_bad_config_names_the_field(changes, expected):
    assert expected in bad(**changes)


def test_config_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(broken)
    with pytest.raises(ConfigError, match="unknown profile 'nope'; profiles are"):
        load_profile("nope")


def test_an_unknown_key_with_no_near_one_lists_the_allowed_keys():
    message = bad(reference__zzz=1)
    assert "reference.zzz: Extra inputs are not permitted; allowed here: length, seed" in message


def test_a_yaml_syntax_error_names_the_file_line_and_column(tmp_path):
    broken = tmp_path / "study.yaml"
    broken.write_text("name: tiny\nenvs: [Hopper-v5\nseeds: [0]\n")
    with pytest.raises(ConfigError) as info:
        load_config(broken)
    message = str(info.value)
    assert message.startswith(f"{broken}: not valid YAML:")
    assert "(line 2, column" in message and "<unicode string>" not in message
    assert len(message.splitlines()) == 1, message


def test_a_misspelt_key_in_a_file_names_the_file_and_the_nearest_key(tmp_path):
    data = yaml.safe_load(yaml.safe_dump(BASE))
    data["seedz"] = data.pop("seeds")
    config = tmp_path / "study.yaml"
    config.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as info:
        load_config(config)
    assert str(info.value).startswith(f"{config} is not a valid study config:")
    assert "seedz: Extra inputs are not permitted; did you mean 'seeds'?" in str(info.value)


def test_a_groups_per_condition_seeds_and_envs_are_keyed_by_the_canonical_condition():
    from posekit.pipeline.groups import CellGroup

    group = CellGroup.model_validate(
        {
            "name": "g",
            "budget": 10,
            "envs": ["Hopper-v5", "Walker2d-v5"],
            "conditions": ["clean", "dropout-zero p=0.3"],
            "condition_seeds": {"dropout-zero   p=.3": [4, 5]},
            "condition_envs": {"dropout-zero p=0.30": ["Hopper-v5"]},
        }
    )
    assert group.condition_seeds == {"dropout-zero p=0.3": [4, 5]}
    assert group.condition_envs == {"dropout-zero p=0.3": ["Hopper-v5"]}
    dropout = group.conditions[1]
    assert group.seeds_of(dropout, [0]) == [4, 5] and group.seeds_of(group.conditions[0], [0]) == [
        0
    ]
    assert group.runs(dropout, "Hopper-v5") and not group.runs(dropout, "Walker2d-v5")
