"""Which sections a report has, from the study's report config and its cells (no store:
these read only the plan), and the sentences that name them."""

from __future__ import annotations

from typing import Any

import pytest

from posekit.condition import parse_condition
from posekit.errors import ConfigError
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.loading import load_profile
from posekit.pipeline.plan import build_plan
from posekit.report.config import (
    REPORT_SECTIONS,
    MitigationTable,
    ReportConfig,
    TrajectoryFigure,
)
from posekit.report.formatting import setting, words
from posekit.report.outcomes import OUTCOMES_TEXT
from posekit.report.sections import SECTIONS, derive_sections, report_config
from posekit.report.sections.conditions import conditions_text
from posekit.report.sections.matrices import MATRICES_TEXT
from posekit.report.sections.mitigation import mitigation_heading, mitigation_text
from posekit.report.sections.trajectories import trajectory_caption, trajectory_heading

FOLLOWUP = ("clean", "dropout-zero p=0.3", "dropout-masked p=0.3")


def _params(cfg: StudyConfig):
    (node,) = [n for n in build_plan(cfg) if n.stage == "report"]
    return node.params


@pytest.fixture(scope="module")
def quick():
    return _params(load_profile("quick"))


@pytest.mark.parametrize("profile", ["quick", "paper"])
def test_the_default_config_gives_the_papers_sections(profile):
    s = derive_sections(_params(load_profile(profile)))
    assert s.envs == ("Walker2d-v5", "Hopper-v5", "Humanoid-v5")  # the sweep's panels
    assert s.mitigation is not None
    rows = tuple(c.text() for c in s.mitigation.conditions)
    assert (s.mitigation.group, s.mitigation.env, rows) == (
        "followup",
        "Walker2d-v5",
        FOLLOWUP,
    )
    assert s.excluded == ("followup",) and s.conditions
    assert s.matrix_envs == ("Walker2d-v5", "Hopper-v5", "Humanoid-v5")
    fig5, fig6 = s.trajectories
    # both feet, and a clean-trained baseline beside zero and masked
    assert (fig5.name, fig5.env, fig5.keypoints, fig5.after, fig5.reference) == (
        "fig_walker_feet",
        "Walker2d-v5",
        ("foot", "foot_left"),
        "mitigation",
        "Figure 5",
    )
    assert fig5.conditions == FOLLOWUP and fig5.groups == ("followup", "main", "arms")
    # a family stands for each of its levels the env has
    assert fig6.conditions == ("clean", "bias-arms b=0.05", "bias-arms b=0.1")
    assert (fig6.name, fig6.keypoints, fig6.groups[:2], fig6.reference) == (
        "fig_humanoid_arm",
        ("right_lower_arm",),
        ("main", "arms"),
        "Figure 6",
    )
    assert s.following("mitigation") == (fig5,) and s.following("conditions") == (fig6,)
    # the differences the claims rest on: masked vs zero and zero vs clean, per env and group
    pairs = {(p.env, p.group, p.a, p.b) for p in s.differences}
    for env in s.envs:
        assert (env, "main", "dropout-masked p=0.3", "dropout-zero p=0.3") in pairs
        assert (env, "main", "dropout-zero p=0.3", "clean") in pairs
    assert ("Walker2d-v5", "followup", "dropout-zero p=0.3", "clean") in pairs
    if profile == "quick":
        assert len(pairs) == 2 * 3 + 2
    else:  # the other Walker2d experts' groups, and the rescaled control in main and followup
        for group in ("expert1", "expert2"):
            assert ("Walker2d-v5", group, "dropout-masked p=0.3", "dropout-zero p=0.3") in pairs
        for group in ("main", "followup"):
            assert ("Walker2d-v5", group, "dropout-rescaled p=0.3", "dropout-zero p=0.3") in pairs
            assert ("Walker2d-v5", group, "dropout-masked p=0.3", "dropout-rescaled p=0.3") in pairs
        assert len(pairs) == 2 * 3 + 2 + 2 * 2 + 2 * 2


def test_a_study_without_a_mitigation_group_or_humanoid_has_neither_section():
    s = derive_sections(_params(load_profile("smoke")))
    assert s.mitigation is None
    assert s.excluded == ()  # the mitigation group would be left out of Table 4; none here
    assert [t.name for t in s.trajectories] == ["fig_walker_feet"]


def test_the_sweep_figure_covers_every_env_of_the_study():
    cfg = load_profile("smoke").model_dump(mode="json")
    hopper = StudyConfig.from_dict(cfg | {"envs": ["Hopper-v5"], "experts": {}})
    s = derive_sections(_params(hopper))
    assert s.envs == ("Hopper-v5",) and s.trajectories == () and s.mitigation is None
    assert {p.env for p in s.differences} == {"Hopper-v5"}
    assert derive_sections(_params(load_profile("smoke"))).envs == ("Hopper-v5", "Walker2d-v5")


def test_differences_pair_a_family_with_the_other_at_the_same_setting(quick):
    config = ReportConfig.model_validate(
        {
            "differences": [
                {"a": "dropout-hold", "b": "dropout-zero"},  # only p=0.3 has a zero counterpart
                {"a": "jitter sigma=0.1", "b": "clean", "metrics": ["keypoint_mse"]},
                {"a": "bias-arms", "b": "bias-feet"},  # Humanoid's arms group has no bias-feet
            ]
        }
    )
    pairs = [
        (p.env, p.group, p.a, p.b, p.metrics) for p in derive_sections(quick, config).differences
    ]
    hold = [p for p in pairs if p[2].startswith("dropout-hold")]
    assert {p[:4] for p in hold} == {
        (env, "main", "dropout-hold p=0.3", "dropout-zero p=0.3")
        for env in ("Walker2d-v5", "Hopper-v5", "Humanoid-v5")
    }
    jitter = [p for p in pairs if p[2].startswith("jitter")]
    assert len(jitter) == 3 and all(p[3:] == ("clean", ("keypoint_mse",)) for p in jitter)
    assert not [p for p in pairs if p[2].startswith("bias-arms")]
    assert derive_sections(quick, ReportConfig(differences=[])).differences == ()


def test_a_config_without_optional_sections_gives_none(quick):
    s = derive_sections(quick, ReportConfig(mitigation=None, trajectories=[]))
    assert s.mitigation is None and s.trajectories == ()
    assert s.excluded == () and s.conditions  # no mitigation group: Table 4 has every group


def test_a_section_needs_the_cells_it_shows(quick):
    # a mitigation table of a group the env is not in, a figure of a condition not trained
    config = ReportConfig(
        mitigation=MitigationTable(group="arms", env="Walker2d-v5"),
        trajectories=[
            TrajectoryFigure.model_validate(
                {
                    "name": "fig7",
                    "env": "Hopper-v5",
                    "keypoint": "foot",
                    "conditions": ["clean", "burst-masked"],
                }
            )
        ],
    )
    s = derive_sections(quick, config)
    assert s.mitigation is None and s.trajectories == ()
    assert s.excluded == ("arms",)  # still left out of Table 4, as the config says


def test_the_report_node_carries_its_config_or_the_defaults(quick):
    assert report_config(quick) == (getattr(quick, "report", None) or ReportConfig())
    given: dict[str, Any] = {"notice": "draft", "mitigation": None, "trajectories": []}

    class WithConfig:
        cells, experts, report = quick.cells, quick.experts, given

    s = derive_sections(WithConfig())  # type: ignore[arg-type]  # what it reads, no more
    assert s.notice == "draft" and s.mitigation is None and s.trajectories == ()


def test_the_study_config_checks_the_report_section():
    data = load_profile("smoke").model_dump(mode="json")
    figure = {"name": "f", "env": "Hopper-v5", "conditions": ["clean"]}
    bad = [
        ({"trajectories": [figure | {"keypoint": "hand"}]}, "unknown body 'hand'"),
        ({"trajectories": [figure | {"keypoints": ["foot", "hand"]}]}, "unknown body 'hand'"),
        ({"trajectories": [figure | {"keypoint": "foot", "conditions": ["dropout"]}]}, "family"),
        ({"mitigation": {"env": "Ant-v5"}}, "unknown env"),
        ({"mitigation": {"conditions": ["dropout-zero p=2"]}}, "dropout-zero p=2"),
        ({"trajectories": [figure | {"keypoint": "foot"}] * 2}, "distinct"),
        ({"differences": [{"a": "dropout", "b": "clean"}]}, "family"),
        ({"differences": [{"a": "clean", "b": "clean", "metrics": ["speed"]}]}, "unknown metrics"),
        ({"statistics": {"method": "bca"}}, "BCa"),
        ({"statistics": {"resamples": 10}}, "resamples"),
        ({"sweep_env": "Hopper-v5"}, "sweep_env"),  # Figure 2 has every env: no such field
    ]
    for report, message in bad:
        with pytest.raises(ConfigError, match=message):
            StudyConfig.from_dict(data | {"report": report})
    cfg = StudyConfig.from_dict(data | {"report": {"mitigation": {"conditions": ["clean"]}}})
    assert cfg.report.mitigation is not None
    assert cfg.report.mitigation.group == "followup"  # defaults fill what is not given
    one = StudyConfig.from_dict(
        data | {"report": {"trajectories": [figure | {"keypoint": "foot"}]}}
    )
    assert one.report.trajectories[0].keypoints == ["foot"]


def test_the_smoke_profile_warns_that_its_numbers_mean_nothing():
    assert "mean nothing" in (load_profile("smoke").report.notice or "")
    assert load_profile("paper").report.notice is None


def test_sentences_name_what_the_sections_show(quick):
    s = derive_sections(quick)
    assert s.mitigation is not None
    assert mitigation_heading(s.mitigation) == (
        "Walker2d-v5 mitigation at p = 0.3 (followup group)"
    )
    assert mitigation_text(s.mitigation) == (
        "Clean evaluation of Walker2d-v5 policies trained in the 'followup' group with clean, "
        "dropout-zero and dropout-masked rewards. " + OUTCOMES_TEXT
    )
    assert "distance" in MATRICES_TEXT and OUTCOMES_TEXT in MATRICES_TEXT
    fig5, fig6 = s.trajectories
    assert trajectory_heading(fig5) == "Walker2d-v5 foot trajectories (both feet)"
    assert trajectory_caption(fig6, ["bias-arms b=0.1"]) == (
        "Humanoid-v5 right lower arm keypoint: x (top) and z (bottom) relative to the torso "
        "against step in the first evaluation episode, clean vs arm-bias training, with the "
        "reference. Not drawn (no complete cell): bias-arms b=0.1."
    )
    assert trajectory_caption(fig5, []).startswith(
        "Walker2d-v5 foot and foot left keypoints (a column each)"
    )
    assert conditions_text(("a", "b")).endswith("(groups other than 'a' and 'b').")
    assert conditions_text(()).endswith("own clean states.")


def test_condition_words():
    c = parse_condition
    assert words(["a"]) == "a" and words(["a", "b", "c"]) == "a, b and c"
    texts = ["clean", "dropout-zero p=0.3", "dropout-masked p=0.3"]
    assert setting([c(t) for t in texts]) == " at p = 0.3"
    assert setting([c("dropout-zero p=0.3"), c("dropout-zero p=0.5")]) == ""


def test_a_family_on_a_channel_pairs_with_the_other_family_on_its_channel():
    # the beyond profile's observed group has "observation: dropout-zero p=0.3" and
    # "both: dropout-zero p=0.3"; a family written with a channel matches them
    beyond = _params(load_profile("beyond"))
    config = ReportConfig.model_validate(
        {
            "differences": [
                {"a": "observation: dropout-zero", "b": "both: dropout-zero"},
                {"a": "reward: dropout-zero", "b": "clean"},
            ]
        }
    )
    pairs = {(p.env, p.group, p.a, p.b) for p in derive_sections(beyond, config).differences}
    observed = {p for p in pairs if p[1] == "observed"}
    assert observed == {
        (env, "observed", "observation: dropout-zero p=0.3", "both: dropout-zero p=0.3")
        for env in ("Walker2d-v5", "Hopper-v5", "Humanoid-v5")
    }
    # "reward:" is the plain condition's channel: it pairs the reward-channel cells only
    assert {p[2] for p in pairs if p[3] == "clean"} == {"dropout-zero p=0.3"}


def test_a_difference_with_an_unknown_channel_is_refused():
    with pytest.raises(ValueError, match="unknown channel 'obsrvation'"):
        ReportConfig.model_validate(
            {"differences": [{"a": "obsrvation: dropout-zero", "b": "clean"}]}
        )


def test_the_sections_a_figure_can_follow_are_registered_in_report_order():
    """A section added to the config's list without a registry entry (or out of the
    registry's order) fails here, not in a study's report."""
    names = [section.name for section in SECTIONS]
    assert len(set(names)) == len(names)
    assert [n for n in names if n in REPORT_SECTIONS] == list(REPORT_SECTIONS)
    # after them, the sections no figure follows: the clips and the report's closing lists
    assert names[len(REPORT_SECTIONS) :] == ["videos", "left_out", "missing"]
