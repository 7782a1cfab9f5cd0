"""Code versions follow the code a stage runs (posekit.pipeline.codeversion), and library versions
are in the keys.

The edit tests copy the real posekit package to a temporary folder, edit the copy, and
recompute the smoke plan's keys in a subprocess that imports the copy.
"""

from __future__ import annotations

import ast
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

import posekit
from posekit.pipeline import codeversion
from posekit.pipeline.decide import decide
from posekit.pipeline.execute import manifest_fields
from posekit.pipeline.loading import load_profile
from posekit.pipeline.plan import build_plan
from posekit.pipeline.stages import STAGES, RunContext
from posekit.pipeline.store import ArtifactStore
from tests.studies import tiny_study

PACKAGE = Path(posekit.__file__).resolve().parent

_KEYS = """
import json, posekit
from posekit.pipeline.loading import load_profile
from posekit.pipeline.plan import build_plan
from posekit.pipeline.execute import manifest_fields
from posekit.pipeline.stages import STAGES, RunContext
assert posekit.__file__.startswith({root!r}), posekit.__file__
print(json.dumps({{
    "keys": {{f"{{n.stage}}|{{n.cell}}": n.key for n in build_plan(load_profile({profile!r}))}},
    "code": {{name: s.code_version for name, s in STAGES.items()}},
}}))
"""


def plan_of(root: Path, profile: str = "smoke") -> dict:
    """A profile's plan keys and the stages' code versions, computed from ``root/posekit``."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    out = subprocess.run(
        [sys.executable, "-c", _KEYS.format(root=str(root), profile=profile)],
        capture_output=True,
        text=True,
        env=env,
        cwd=root,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


@pytest.fixture(scope="module")
def baseline(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("baseline")
    shutil.copytree(PACKAGE, root / "posekit", ignore=shutil.ignore_patterns("__pycache__"))
    return plan_of(root)


def edited(tmp_path: Path, module: str, edit: Callable[[str], str]) -> dict:
    """The plan of a copy of posekit in which ``module``'s source went through ``edit``."""
    shutil.copytree(PACKAGE, tmp_path / "posekit", ignore=shutil.ignore_patterns("__pycache__"))
    path = tmp_path / "posekit" / module
    before = path.read_text()
    after = edit(before)
    assert after != before, "the edit changed nothing"
    path.write_text(after)
    return plan_of(tmp_path)


def rekeyed(baseline: dict, other: dict) -> set[str]:
    return {stage for stage, code in other["code"].items() if code != baseline["code"][stage]}


def changed_stages(baseline: dict, other: dict) -> set[str]:
    return {n.split("|")[0] for n, k in other["keys"].items() if baseline["keys"][n] != k}


def test_the_copy_gives_this_installation_s_keys(baseline):
    keys = {f"{n.stage}|{n.cell}": n.key for n in build_plan(load_profile("smoke"))}
    assert baseline["keys"] == keys


def test_a_semantic_edit_rekeys_its_stage_and_downstream_only(baseline, tmp_path):
    # the rollout function runs in evaluate only; align, sweep and report follow by input
    other = edited(tmp_path, "rollout.py", lambda s: _append_statement(s, "rollout", "n = 1"))
    assert rekeyed(baseline, other) == {"evaluate"}
    assert changed_stages(baseline, other) == {"evaluate", "align", "sweep", "report"}


def test_an_edit_in_sb3_kwargs_rekeys_expert_and_train(baseline, tmp_path):
    other = edited(
        tmp_path,
        "pipeline/learning.py",
        lambda s: s.replace(
            "        kwargs = self.model_dump()\n",
            "        kwargs = self.model_dump()\n        kwargs['seed'] = 1\n",
            1,
        ),
    )
    assert rekeyed(baseline, other) == {"expert", "train"}
    # everything smoke has is downstream of its experts
    assert changed_stages(baseline, other) == {n.stage for n in build_plan(load_profile("smoke"))}


#: an import only a type checker sees: it never runs, so it cannot change a number
_TYPE_CHECKING_IMPORT = """
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from posekit.pipeline.store import ArtifactStore
"""

#: a new registered corruption family, which no condition of the smoke study names
_NEW_FAMILY = """
from dataclasses import dataclass
from typing import ClassVar

from posekit.corruption.base import Corruption


@dataclass(frozen=True)
class Scale(Corruption):
    family: ClassVar[str] = "scale"
    examples: ClassVar[tuple[str, ...]] = ("scale factor=2.0",)
    factor: float

    def start(self, spec, rng, initial):
        raise NotImplementedError
"""


def test_a_new_corruption_family_rekeys_only_the_report(baseline, tmp_path):
    # the cells' versions cover the families their conditions name; the report, which does
    # not say which conditions it parses, covers every family (codeversion.REGISTRIES)
    shutil.copytree(PACKAGE, tmp_path / "posekit", ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "posekit" / "corruption" / "scale.py").write_text(_NEW_FAMILY)
    other = plan_of(tmp_path)
    assert changed_stages(baseline, other) == {"report"}


#: a new registered env, which no smoke node runs
_NEW_ENV = """

SWIMMER = register_env(
    EnvProfile(
        "Swimmer-v5",
        bodies=("torso", "mid_body", "back_body"),
        groups={},
        pairs=(),
        camera=CameraSpec(distance=4.0),
        landmarks={
            "torso": _one("nose"),
            "mid_body": _one("left_hip"),
            "back_body": _one("left_ankle"),
        },
    )
)
"""


def test_a_new_env_rekeys_no_node_but_the_report(baseline, tmp_path):
    # each node's version covers the envs it runs (codeversion.REGISTRIES["envs"]); the
    # report's header lists the stage-wide versions, which cover every env
    other = edited(tmp_path, "envs.py", lambda s: s + _NEW_ENV)
    assert rekeyed(baseline, other) == set(STAGES)
    assert changed_stages(baseline, other) == {"report"}


def test_an_edit_of_one_env_rekeys_its_nodes_and_no_other_env_s(baseline, tmp_path):
    other = edited(
        tmp_path,
        "envs.py",
        lambda s: s.replace(
            'groups={"feet": ("foot",)},', 'groups={"feet": ("foot",), "leg": ("leg",)},', 1
        ),
    )
    moved = {n for n, k in other["keys"].items() if baseline["keys"][n] != k}
    hopper = {n for n in baseline["keys"] if "Hopper-v5" in n}
    assert hopper and moved == hopper | {n for n in baseline["keys"] if n.startswith("report|")}


def test_an_env_registered_without_a_name_is_refused():
    from posekit.envs import ENVS, EnvProfile, env_profile, register_env
    from posekit.errors import PosekitError
    from posekit.pipeline.params import ReferenceParams

    walker = env_profile("Walker2d-v5")
    register_env(
        EnvProfile(
            "Walker2d-copy",
            walker.bodies,
            walker.groups,
            walker.pairs,
            walker.camera,
            walker.landmarks,
        )
    )
    try:
        params = ReferenceParams(env="Walker2d-copy", seed=0, length=10)
        with pytest.raises(PosekitError, match="not as a module-level name of posekit.envs"):
            STAGES["reference"].node_code_version(params)
    finally:
        del ENVS["Walker2d-copy"]


def test_a_misspelt_registry_name_is_refused():
    """A node's entries under a name that is no registry would silently cover every entry
    of the registry meant; it is refused instead."""
    with pytest.raises(ValueError, match=r"no registry named \['family'\]"):
        codeversion.reach("posekit.pipeline.stages.train", "run_train", registered={"family": ()})


def test_an_edit_in_a_family_rekeys_the_cells_that_name_it(baseline, tmp_path):
    other = edited(
        tmp_path,
        "corruption/dropout.py",
        lambda s: _append_method_statement(s, "Dropout", "start", "n = 1"),
    )
    moved = {n for n, k in other["keys"].items() if baseline["keys"][n] != k}
    clean = {n for n in baseline["keys"] if n.startswith(("train|", "evaluate|")) and "clean" in n}
    assert clean, "smoke has clean cells"
    assert not clean & moved
    # every dropout cell, and only those, of train and align; the sweep (which builds its
    # dropout corruptions itself) and what follows from the moved cells
    assert {n for n in moved if n.startswith(("train|", "align|"))} == {
        n for n in baseline["keys"] if n.startswith(("train|", "align|")) and "dropout" in n
    }
    assert {n.split("|")[0] for n in moved} == {"train", "evaluate", "align", "sweep", "report"}
    assert not any(n.startswith(("expert|", "reference|")) for n in moved)


def _append_method_statement(source: str, cls: str, method: str, statement: str) -> str:
    """``source`` with ``statement`` added as the first line of ``cls.method``."""
    tree = ast.parse(source)
    node = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == cls)
    fn = next(n for n in node.body if isinstance(n, ast.FunctionDef) and n.name == method)
    first = fn.body[1] if ast.get_docstring(fn) else fn.body[0]
    lines = source.splitlines(keepends=True)
    lines.insert(first.lineno - 1, f"{' ' * first.col_offset}{statement}\n")
    return "".join(lines)


def _append_statement(source: str, function: str, statement: str) -> str:
    """``source`` with ``statement`` added as the first line of top-level ``function``."""
    tree = ast.parse(source)
    node = next(n for n in tree.body if getattr(n, "name", None) == function)
    assert isinstance(node, ast.FunctionDef)
    first = node.body[1] if ast.get_docstring(node) else node.body[0]
    lines = source.splitlines(keepends=True)
    indent = " " * first.col_offset
    lines.insert(first.lineno - 1, f"{indent}{statement}\n")
    return "".join(lines)


def _reformat(source: str) -> str:
    """The same module as ``ast.unparse`` writes it: new layout, quotes and no comments."""
    return ast.unparse(ast.parse(source))


@pytest.mark.parametrize(
    ("module", "edit"),
    [
        ("reward.py", lambda s: s.replace('"""', '"""Edited. ', 1)),
        ("reward.py", lambda s: s.replace("\ndef ", "\n# a comment\ndef ", 1)),
        ("reward.py", _reformat),
        ("corruption/base.py", lambda s: s + "\n\ndef unused_helper(x):\n    return x + 1\n"),
        ("reward.py", lambda s: s + "\n\nclass Unused:\n    def f(self):\n        return 2\n"),
        ("reward.py", lambda s: s + _TYPE_CHECKING_IMPORT),
    ],
    ids=["docstring", "comment", "reformatting", "new-helper", "new-class", "type-checking"],
)
def test_edits_that_cannot_change_a_number_rekey_nothing(baseline, tmp_path, module, edit):
    other = edited(tmp_path, module, edit)
    assert other["keys"] == baseline["keys"]


def test_a_function_docstring_edit_rekeys_nothing(baseline, tmp_path):
    def edit(source: str) -> str:
        tree = ast.parse(source)
        fn = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and ast.get_docstring(n))
        doc = fn.body[0]
        lines = source.splitlines(keepends=True)
        lines[doc.lineno - 1] = lines[doc.lineno - 1].replace('"""', '"""Reworded: ', 1)
        return "".join(lines)

    other = edited(tmp_path, "reward.py", edit)
    assert other["keys"] == baseline["keys"]


# -- library versions --------------------------------------------------------------------------
def _commit(store: ArtifactStore, node) -> None:
    with store.writer(node.stage, node.key) as out:
        out.file("x").write_bytes(b"x")
        out.commit(**manifest_fields(node.spec()))


def test_a_library_upgrade_rekeys_the_stages_it_counts_for(tmp_path, monkeypatch):
    from posekit.pipeline.stages import base as stages

    store = ArtifactStore(tmp_path / "store")
    before = build_plan(load_profile("smoke"))
    for node in before:
        _commit(store, node)
    installed = stages._installed
    mujoco = installed("mujoco")
    monkeypatch.setattr(stages, "_installed", lambda d: "99.0.0" if d == "mujoco" else installed(d))
    after = build_plan(load_profile("smoke"))
    reasons = {(d.node.stage, d.node.cell): d.reasons for d in decide(after, store)}
    assert reasons[("expert", "Hopper-v5")] == (f"library changed: mujoco {mujoco} -> 99.0.0",)
    assert reasons[("sweep", "Hopper-v5")] == ("input changed: evaluation, reference",)
    assert all("mujoco" not in STAGES[s].libraries for s in ("align", "sweep", "report"))


def test_a_store_of_the_older_scheme_says_so(tmp_path):
    store = ArtifactStore(tmp_path / "store")
    nodes = build_plan(load_profile("smoke"))
    old = nodes[0]
    # the same cell under another key, committed without the scheme field (as before)
    with store.writer(old.stage, "0" * 24) as out:
        out.file("x").write_bytes(b"x")
        out.commit(cell=old.cell, params={}, inputs={}, code_version="abc")
    decision = decide(nodes, store)[0]
    assert decision.reasons == ("code version scheme changed",)


# -- what a stage runs is what its version covers ------------------------------------------
TINY = tiny_study(
    groups=[{"name": "main", "budget": 128, "conditions": ["dropout-hold p=0.3"]}],
    videos={"enabled": True, "width": 64, "height": 64},
)


def _executed(run: Callable[[], object]) -> set[tuple[str, str]]:
    """(module, qualname) of every posekit function that runs while ``run()`` does."""
    seen: set[tuple[str, str]] = set()
    root = str(PACKAGE)

    def profile(frame, event, arg):
        if event == "call":
            filename = frame.f_code.co_filename
            if filename.startswith(root):
                rel = Path(filename).relative_to(PACKAGE.parent).with_suffix("")
                parts = [p for p in rel.parts if p != "__init__"]
                seen.add((".".join(parts), frame.f_code.co_qualname))

    sys.setprofile(profile)
    try:
        run()
    finally:
        sys.setprofile(None)
    return seen


@pytest.mark.slow
def test_every_posekit_function_a_stage_runs_is_in_its_code_version(tmp_path):
    from posekit.pipeline.config import StudyConfig

    store = ArtifactStore(tmp_path / "store")
    executed: dict[str, set[tuple[str, str]]] = {}
    covered: dict[str, codeversion.Covered] = {}
    nodes = build_plan(StudyConfig.from_dict(TINY))
    # every stage but detect, which needs the estimator: tests/test_detector_stage.py checks it
    assert {n.stage for n in nodes} == set(STAGES) - {"detect"}, "the tiny study runs every stage"
    for node in nodes:
        spec, stage = node.spec(), STAGES[node.stage]
        with store.writer(spec.stage, spec.key) as out:
            context = RunContext(spec.options)
            ran = _executed(lambda: stage.run(spec.params, spec.inputs, store, out, context))  # noqa: B023
            executed[spec.name] = ran
            # the node's version: its stage's code, the families its conditions name and the
            # learner its algo names
            covered[spec.name] = codeversion.reach(
                stage.run.__module__, stage.run.__name__, registered=stage.registered(spec.params)
            )
            assert covered[spec.name].digest == spec.code_version
            out.commit(params=spec.params.model_dump(mode="json"), inputs=spec.inputs)
    for name, ran in executed.items():
        outside = sorted(f"{m}:{q}" for m, q in ran if not covered[name].covers(m, q))
        assert not outside, f"{name} ran code its version does not cover: {outside}"
    # the check has teeth: another stage's version does not cover what train runs, and the
    # train cell's own stage without the family its condition names does not either
    train = next(n for n in nodes if n.stage == "train")
    reference = codeversion.reach("posekit.pipeline.stages.reference", "run_reference")
    assert any(not reference.covers(m, q) for m, q in executed[train.name])
    bare = codeversion.reach(
        "posekit.pipeline.stages.train", "run_train", registered={"families": ()}
    )
    assert ("posekit.corruption.dropout", "Dropout.start") in executed[train.name]
    assert not bare.covers("posekit.corruption.dropout", "Dropout.start")


@pytest.mark.slow
def test_the_render_stage_writes_a_clip_of_the_evaluated_episode(videos_study):
    import imageio
    import numpy as np

    store = videos_study.store
    render = videos_study.of("render")[0]
    summary = store.manifest("render", render.key).summary
    evaluation = store.read_table("evaluate", render.inputs["evaluation"].key, "states")
    reference = store.manifest("reference", render.inputs["reference"].key).summary
    steps = max(reference["length"], int((evaluation["episode"] == 0).sum()))
    assert summary["frames"] == -(-steps // summary["every"])  # one frame per camera period
    reader = imageio.get_reader(str(store.local_path("render", render.key, "clip.mp4")), "FFMPEG")
    frames = np.array([np.asarray(f) for f in reader.iter_data()])
    reader.close()
    assert frames.shape == (summary["frames"], 64, 128, 3)


def test_a_version_is_the_same_whatever_the_process_computed_before_it():
    """The walk reuses what it computed for one version in the next (codeversion's memo).
    Stages' versions (names two reached definitions share are tagged differently in each)
    and nodes' with some registered entries come out the same in one process, in either
    order, as each computed alone."""
    from posekit.pipeline.stages import learner_classes

    stages = [STAGES[name].run for name in ("expert", "train", "align", "report")]
    calls: list[tuple[str, str, codeversion.Registered | None]]
    calls = [(run.__module__, run.__name__, None) for run in stages]
    calls += [
        ("posekit.pipeline.stages.expert", "run_expert", {"learners": learner_classes(("ppo",))}),
        ("posekit.pipeline.stages.train", "run_train", {"families": frozenset()}),
    ]

    def versions(order: list[int], fresh: bool) -> dict[int, str]:
        codeversion._parsed.cache_clear()
        out = {}
        for i in order:
            if fresh:
                codeversion._parsed.cache_clear()
            module, name, registered = calls[i]
            out[i] = codeversion.code_version(module, name, registered=registered)
        return out

    alone = versions(list(range(len(calls))), fresh=True)
    assert versions(list(range(len(calls))), fresh=False) == alone
    assert versions(list(reversed(range(len(calls)))), fresh=False) == alone
    codeversion._parsed.cache_clear()


def test_an_edit_in_the_sac_learner_rekeys_no_ppo_expert(baseline, tmp_path):
    # an expert's version covers only the learner its algo names (codeversion.REGISTRIES)
    other = edited(tmp_path, "offpolicy.py", lambda s: _append_statement(s, "_build_sac", "n = 1"))
    # no node moves but the report, whose header lists the stage-wide versions (which cover
    # every learner)
    assert changed_stages(baseline, other) == {"report"}
    assert rekeyed(baseline, other) == {"expert"}


def test_a_sac_expert_covers_the_off_policy_code_and_a_ppo_expert_does_not():
    from posekit.pipeline.stages import learner_classes

    sac = codeversion.reach(
        "posekit.pipeline.stages.expert",
        "run_expert",
        registered={"learners": learner_classes(("sac",))},
    )
    ppo = codeversion.reach(
        "posekit.pipeline.stages.expert",
        "run_expert",
        registered={"learners": learner_classes(("ppo",))},
    )
    assert ("posekit.offpolicy", "SAC_ALGORITHM") in sac.definitions
    assert ("posekit.offpolicy", "SAC_ALGORITHM") not in ppo.definitions
    assert ("posekit.training", "PPO_ALGORITHM") in ppo.definitions
    assert ("posekit.training", "train") in sac.definitions
    assert ("posekit.learners.sac", "SACLearner") not in ppo.definitions


def _copy(tmp_path: Path) -> Path:
    shutil.copytree(PACKAGE, tmp_path / "posekit", ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path / "posekit"


def test_renaming_a_module_rekeys_nothing(baseline, tmp_path):
    """A module renamed, with every import and use of it renamed too, runs the same code."""
    package = _copy(tmp_path)
    (package / "sb3zip.py").rename(package / "policyfiles.py")
    for path in package.rglob("*.py"):
        text = path.read_text()
        if "sb3zip" in text:
            path.write_text(text.replace("sb3zip", "policyfiles"))
    assert plan_of(tmp_path)["keys"] == baseline["keys"]


def test_moving_definitions_to_another_module_rekeys_nothing(baseline, tmp_path):
    """``pose_error`` and its constant moved out of reward.py into a module of their own,
    imported back: the same code runs, so every key stays; an edit of the moved function
    still re-keys what runs it."""
    package = _copy(tmp_path)
    source = (package / "reward.py").read_text()
    tree = ast.parse(source)
    lines = source.splitlines(keepends=True)
    moved = [
        stmt
        for stmt in tree.body
        if (isinstance(stmt, ast.FunctionDef) and stmt.name == "pose_error")
        or (isinstance(stmt, ast.Assign) and ast.unparse(stmt.targets[0]) == "MASK_EPS")
    ]
    assert len(moved) == 2
    taken = set()
    for stmt in moved:
        taken |= set(range(stmt.lineno - 1, stmt.end_lineno or stmt.lineno))
    body = "".join(lines[i] for i in sorted(taken))
    (package / "poseerror.py").write_text(
        f"from __future__ import annotations\n\nimport numpy as np\n\n{body}"
    )
    kept = "".join(line for i, line in enumerate(lines) if i not in taken)
    kept = kept.replace(
        "from __future__ import annotations\n",
        "from __future__ import annotations\n\n"
        "from posekit.poseerror import MASK_EPS, pose_error\n",
        1,
    )
    (package / "reward.py").write_text(kept)
    assert plan_of(tmp_path)["keys"] == baseline["keys"]

    poseerror = package / "poseerror.py"
    poseerror.write_text(_append_statement(poseerror.read_text(), "pose_error", "n = 1"))
    assert "train" in changed_stages(baseline, plan_of(tmp_path))


@pytest.mark.heavy
def test_an_edit_in_swap_rekeys_exactly_the_cells_that_name_swap_or_a_detector_family(tmp_path):
    """The corruption package is opaque to a node's version but for the families its
    condition names: in the detector profile, an edit of the swap episode re-keys the
    detector-fitted and detector-replay cells (their fit composes swap) and no clean, jitter
    or dropout cell."""
    before = plan_of(_copy(tmp_path / "a").parent, "detector")
    package = _copy(tmp_path / "b")
    swap = package / "corruption" / "swap.py"
    swap.write_text(_append_method_statement(swap.read_text(), "_SwapEpisode", "__call__", "n = 1"))
    after = plan_of(package.parent, "detector")
    cells = {n for n in before["keys"] if n.split("|")[0] in ("train", "align")}
    moved = {n for n in cells if before["keys"][n] != after["keys"][n]}
    named = {n for n in cells if "swap" in n or "detector-" in n}
    assert named and moved == named
    assert any("| clean |" in n for n in cells - moved)


def test_a_registry_lookup_renamed_without_its_entry_stops_every_version(tmp_path):
    """Renaming the family lookup without updating ``REGISTRIES`` fails loudly instead of
    silently dropping the families from train and align versions."""
    package = _copy(tmp_path)
    text = package / "corruption" / "text.py"
    text.write_text(text.read_text().replace("family_named", "find_family"))
    with pytest.raises(LookupError, match="REGISTRIES names posekit.corruption.text.family_named"):
        codeversion.reach("posekit.pipeline.stages.train", "run_train", tmp_path)


def test_every_reader_of_a_registry_is_its_registered_lookup():
    """Code that reads ``FAMILIES`` or ``LEARNERS`` to find a class is the lookup that
    ``REGISTRIES`` names (or only lists names, or registers): a new way to look a family up
    cannot bypass the versions."""
    package = codeversion.Package(PACKAGE.parent)
    registries = {"FAMILIES": "posekit.corruption.base", "LEARNERS": "posekit.learners.base"}
    allowed = {r.lookup for r in codeversion.REGISTRIES.values()} | {
        ("posekit.corruption.text", "known_names"),  # names and variants only
        ("posekit.corruption.base", "Corruption"),  # registers (__init_subclass__)
        ("posekit.learners.base", "Learner"),
        ("posekit.learners.base", "LEARNERS"),
        ("posekit.corruption.base", "FAMILIES"),
        ("posekit.corruption", "__all__"),  # the exports: names only
    }
    readers = set()
    for module_name, module in package.modules.items():
        for name, stmts in module.defs.items():
            for stmt in stmts:
                used = {n.id for n in ast.walk(stmt) if isinstance(n, ast.Name)}
                for registry, home in registries.items():
                    if registry in used and package.resolve(module_name, registry) == (
                        "def",
                        home,
                        registry,
                    ):
                        readers.add((module_name, name))
    assert readers and readers <= allowed, sorted(readers - allowed)


def _measurement(env_id: str):
    """``env_id``'s keypoint spec and a small detect measurement of it (a fit and a 20-frame
    track), for binding the detector families."""
    import numpy as np

    from posekit.corruption.detector import DetectorFit, ReplayTrack
    from posekit.keypoints import keypoint_spec

    spec = keypoint_spec(env_id)
    k = len(spec.names)
    fit = DetectorFit(env_id, np.zeros((k, 2)), 0.05, 0.81, 0.2, 3.0, 0.1, 2.0, 1 / 30)
    frames = 20
    track = ReplayTrack(
        env_id,
        np.full((frames, k, 2), 0.01),
        np.tile(np.arange(k), (frames, 1)),
        np.ones((frames, k), dtype=bool),
        np.zeros(frames, dtype=int),
        1 / 30,
    )
    return spec, {"fit": fit, "track": track}


@pytest.mark.parametrize(
    "family, text",
    [
        (name, text)
        for name, cls in __import__("posekit.corruption", fromlist=["FAMILIES"]).FAMILIES.items()
        for text in cls.examples
    ],
)
def test_every_family_runs_only_code_the_version_of_a_cell_naming_it_covers(family, text):
    """For every registered family: parsing its example, binding it, and running an episode
    of it execute only posekit code that the train version of a cell naming it covers."""
    import numpy as np

    from posekit.corruption import FAMILIES, Observed, parse
    from posekit.corruption.base import BindContext, bind

    # Humanoid-v5 has every part a family may need: the feet and arms groups, left-right pairs
    spec, measured = _measurement("Humanoid-v5")

    def no_tables(role, name):
        raise AssertionError(f"the example asked for {role} {name}")

    def run() -> None:
        context = BindContext(spec, 0.008, no_tables, dict(measured))
        corruption = bind(parse(text), context)[0]
        k = len(spec.names)
        episode = corruption.start(spec, np.random.default_rng(0), np.zeros((k, 2)))
        episode(Observed(np.zeros((5, k, 2)), None))

    ran = {(m, q) for m, q in _executed(run) if m.startswith("posekit.corruption")}
    cls = FAMILIES[family]
    covered = codeversion.reach(
        "posekit.pipeline.stages.train",
        "run_train",
        registered={"families": [(cls.__module__, cls.__qualname__)]},
    )
    assert ran
    outside = sorted(f"{m}:{q}" for m, q in ran if not covered.covers(m, q))
    assert not outside, f"{family}: ran code a cell's version does not cover: {outside}"


@pytest.mark.heavy
def test_renaming_a_module_that_shares_a_definition_name_with_another_rekeys_nothing(tmp_path):
    """``offpolicy.model_state`` shares its name with ``checkpoint.model_state``; renaming
    ``offpolicy`` keeps the paper profile's keys (its Humanoid-v5 expert is SAC), and a call
    moved from one ``model_state`` to the other still re-keys."""
    before = plan_of(_copy(tmp_path / "a").parent, "paper")
    package = _copy(tmp_path / "b")
    (package / "offpolicy.py").rename(package / "sactraining.py")
    for path in package.rglob("*.py"):
        text = path.read_text()
        if "offpolicy" in text:
            path.write_text(text.replace("offpolicy", "sactraining"))
    assert plan_of(package.parent, "paper")["keys"] == before["keys"]

    sac = package / "sactraining.py"
    text = sac.read_text()
    assert "\n    model_state,\n" in text  # SAC_ALGORITHM's
    sac.write_text(text.replace("\n    model_state,\n", "\n    checkpoint.model_state,\n"))
    after = plan_of(package.parent, "paper")
    sac_experts = {n for n in before["keys"] if n.startswith("expert|Humanoid-v5")}
    assert sac_experts
    assert {n for n in after["keys"] if after["keys"][n] != before["keys"][n]} >= sac_experts
