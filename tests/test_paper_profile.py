"""The paper profile: its grid, and its per-env parts (docs/results/paper/configs)."""

from __future__ import annotations

from collections import Counter

import yaml

from posekit.pipeline.config import StudyConfig
from posekit.pipeline.loading import load_profile
from posekit.pipeline.params import ExpertParams
from posekit.pipeline.plan import build_plan
from tests.scripts import ROOT, load_script

PARTS = ("walker2d", "hopper", "humanoid")


def _keys(cfg: StudyConfig) -> set[tuple[str, str]]:
    return {(n.stage, n.key) for n in build_plan(cfg) if n.stage != "report"}


def test_the_parts_are_the_paper_profile_node_for_node():
    parts = load_script("docs/results/paper/configs/parts.py")
    union: set[tuple[str, str]] = set()
    for name, env in parts.PARTS.items():
        committed = yaml.safe_load((ROOT / f"docs/results/paper/configs/{name}.yaml").read_text())
        assert committed == parts.part(env), f"{name}.yaml is stale: rerun parts.py"
        union |= _keys(StudyConfig.from_dict(committed))
    assert union == _keys(load_profile("paper"))


def test_ten_seeds_where_the_claims_rest_and_three_elsewhere():
    cells = load_profile("paper").cells()
    seeds = Counter((c.group, c.env, c.condition.text()) for c in cells)
    for env in ("Walker2d-v5", "Hopper-v5", "Humanoid-v5"):
        for condition in ("clean", "dropout-zero p=0.3", "dropout-masked p=0.3"):
            assert seeds["main", env, condition] == 10
        assert seeds["main", env, "jitter sigma=0.05"] == 3
    assert seeds["main", "Walker2d-v5", "dropout-rescaled p=0.3"] == 10
    assert not any(k[2] == "dropout-rescaled p=0.3" and k[1] != "Walker2d-v5" for k in seeds)
    for condition in (
        "clean",
        "dropout-zero p=0.3",
        "dropout-masked p=0.3",
        "dropout-rescaled p=0.3",
    ):
        assert seeds["followup", "Walker2d-v5", condition] == 10
    for group, expert in (("expert1", 1), ("expert2", 2)):
        chosen = [c for c in cells if c.group == group]
        assert {c.expert_seed for c in chosen} == {expert}
        assert sorted({c.seed for c in chosen}) == [0, 1, 2, 3, 4] and len(chosen) == 15


def test_the_other_experts_differ_from_the_first_by_their_training_seed_only():
    params = [n.params for n in build_plan(load_profile("paper")) if n.stage == "expert"]
    experts = [p for p in params if isinstance(p, ExpertParams)]
    assert len(experts) == len(params)
    walker = [p for p in experts if p.env == "Walker2d-v5"]
    assert [p.seed for p in walker] == [0, 1, 2]
    first = walker[0].model_dump()
    for other in walker[1:]:
        assert {k for k, v in other.model_dump().items() if first[k] != v} == {"seed"}
    (humanoid,) = [p for p in experts if p.env == "Humanoid-v5"]
    assert humanoid.algo == "sac" and humanoid.ppo is None
