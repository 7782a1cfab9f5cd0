"""A condition is parsed once, into one typed object that nodes carry and the report reads."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from posekit.condition import Condition, parse_condition, parse_pattern
from posekit.corruption import compose
from posekit.corruption.dropout import Dropout
from posekit.corruption.jitter import Jitter
from posekit.errors import PosekitError
from posekit.pipeline.config import PPOConfig
from posekit.pipeline.params import AlignParams, TrainParams
from posekit.report.formatting import level, setting


def _train(condition) -> TrainParams:
    return TrainParams(
        env="Hopper-v5", condition=condition, seed=0, budget=1000, alpha=2.0, ppo=PPOConfig()
    )


def test_a_node_carries_the_condition_as_an_object_and_hashes_its_canonical_text():
    params = _train("observation:  jitter sigma=0.05 +   dropout-masked p=0.3")
    assert params.condition == Condition(
        compose(Jitter(0.05), Dropout(0.3, "masked")), "observation"
    )
    text = "observation: jitter sigma=0.05 + dropout-masked p=0.3"
    assert params.model_dump(mode="json")["condition"] == text
    assert params.families() == {Jitter, Dropout}
    # built from the object or from any spelling of it: the same parameters, the same JSON
    again = _train(params.condition)
    assert again == params and again.model_dump_json() == params.model_dump_json()
    assert TrainParams.model_validate(json.loads(params.model_dump_json())) == params


def test_a_bad_condition_is_refused_where_the_node_is_made():
    with pytest.raises(ValidationError, match="unknown corruption 'jiter'"):
        _train("jiter sigma=0.05")
    with pytest.raises(ValidationError, match="unknown channel 'obs'"):
        AlignParams.model_validate(
            {"env": "Hopper-v5", "condition": "obs: jitter sigma=0.1", "seed": 0, "alpha": 2.0}
        )


def test_the_report_reads_families_and_numbers_from_the_parsed_condition():
    parsed = parse_condition("observation: burst-masked p=0.3 length=10")
    assert parsed.family == "observation: burst-masked"
    assert parsed.fields == (("p", 0.3), ("length", 10.0))
    c = parse_condition
    assert c("jitter sigma=0.05 + dropout-masked p=0.3").family == "jitter + dropout-masked"
    assert c("clean").family == "clean" and c("observation: clean").family == "clean"
    assert level(c("burst-masked p=0.3 length=10")) == (0.3, 10.0)
    assert level(c("clean")) == ()
    texts = ["clean", "dropout-zero p=0.3", "dropout-masked p=0.3"]
    assert setting([c(t) for t in texts]) == " at p = 0.3"
    assert setting([c("dropout-zero p=0.3"), c("dropout-zero p=0.1")]) == ""


def test_a_pattern_is_a_condition_or_a_family_of_them():
    family = parse_pattern("bias-arms")  # a family name stands for each of its levels
    assert (family.text, family.condition) == ("bias-arms", None)
    assert family.matches(parse_condition("bias-arms b=0.1"))
    assert not family.matches(parse_condition("bias-feet b=0.1"))
    on_channel = parse_pattern("observation:  dropout-masked")
    assert on_channel.text == "observation: dropout-masked"
    assert on_channel.matches(parse_condition("observation: dropout-masked p=0.3"))
    assert not on_channel.matches(parse_condition("dropout-masked p=0.3"))
    exact = parse_pattern("reward: dropout-zero p=0.3")
    assert exact.text == "dropout-zero p=0.3" and exact.condition is not None
    assert exact.matches(parse_condition("dropout-zero p=0.3"))
    assert not exact.matches(parse_condition("dropout-zero p=0.5"))
    assert parse_pattern("clean").matches(parse_condition("clean"))
    with pytest.raises(PosekitError, match="neither a condition nor a family"):
        parse_pattern("dropout-zero q=0.3")


def test_a_pattern_holds_its_channel_and_families_as_parsed():
    both = parse_pattern("both: swap p=0.1 length=2")
    assert (both.channel, both.families) == ("both", ("swap",))
    assert both.condition == parse_condition("both: swap p=0.1 length=2")
    family = parse_pattern("jitter + dropout-masked")
    assert (family.channel, family.families, family.condition) == (
        "reward",
        ("jitter", "dropout-masked"),
        None,
    )
    assert parse_pattern("clean").families == ()
    # a family's bare variant is named as the family writes it: by its bare name
    replay = parse_pattern("detector-replay-masked")
    assert (replay.text, replay.families, replay.condition) == (
        "detector-replay",
        ("detector-replay",),
        None,
    )
    assert replay.matches(parse_condition("detector-replay block=10"))
    assert parse_pattern("detector-fitted-masked") == parse_pattern("detector-fitted")
