"""The study flow end to end on a real local Prefect server: the graph, caching and reruns.

Each scenario asserts the exact set of nodes that will run (from `posekit plan --json`) and
the exact set that did run (from the manifests' ids), which must agree.
"""

from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.orchestration.conftest import (
    STUDY_STAGES,
    TINY,
    flow_run_id,
    manifest_ids,
    plan_json,
    posekit,
    ran_between,
    task_runs_of,
    to_run,
    write_config,
)

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]


def run(env, config, store, *extra, **kw):
    out = posekit(env, "run", str(config), "--store", str(store), "--workers", "2", *extra, **kw)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out


def cell_nodes(env_id, condition, seed, group="main"):
    label = f"{env_id} | {condition} | seed {seed} | {group}"
    return {("train", label), ("evaluate", label), ("align", label)}


@pytest.fixture(scope="module")
def study(prefect_env, tmp_path_factory):
    """The tiny study, run once into a fresh store (with TensorBoard logs)."""
    folder = tmp_path_factory.mktemp("study")
    config = write_config(folder / "tiny.yaml", TINY)
    store = folder / "store"
    plan = plan_json(prefect_env, config, store)
    out = run(prefect_env, config, store, "--tensorboard", str(folder / "tb"))
    return {
        "env": prefect_env,
        "config": config,
        "store": store,
        "plan": plan,
        "out": out,
        "folder": folder,
        "tensorboard": folder / "tb",
    }


def test_first_run_runs_every_stage_and_records_the_whole_graph(study):
    plan = study["plan"]
    assert {d["stage"] for d in plan} == STUDY_STAGES
    assert all(d["status"] == "run" and d["reasons"] == ["new"] for d in plan)
    after = manifest_ids(study["store"])
    assert {(s, k) for s, k in after} == {(d["stage"], d["key"]) for d in plan}
    report = study["out"].stdout.split("report: ")[-1].strip()
    assert Path(report).is_file() and Path(report).read_text().startswith("# posekit study")

    # the API holds every task run of the flow run, in a final state, with the DAG's edges
    runs = task_runs_of(study["env"]["PREFECT_API_URL"], flow_run_id(study["out"]))
    by_id = {r.id: r for r in runs}
    names = {r.name for r in runs}
    assert names == {d["name"] for d in plan}
    assert all(r.state.is_final() and r.state.is_completed() for r in runs)
    expected_edges = _expected_edges(study["config"])
    for r in runs:
        upstream = {by_id[i.id].name for i in r.task_inputs.get("upstream", [])}
        assert upstream == expected_edges[r.name], r.name


def test_training_nodes_show_progress_log_to_tensorboard_and_the_report_links_the_run(study):
    """The flow run owns the study's artifacts (report, cells, sweep) and one progress bar of
    the whole study, updated in place to 100%; no task run has an artifact of its own (a
    paper run's Artifacts tab is four cards, not one per training node). Each training node
    kept a progress record as done in the store; each wrote one TensorBoard run named after
    its cell; the flow run recorded the store's absolute path, and the report's header links
    the flow run; `posekit status` (no server) lists every node as done by this run."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import ArtifactFilter, ArtifactFilterFlowRunId
    from prefect.settings import PREFECT_API_URL, temporary_settings

    run_id = flow_run_id(study["out"])
    training = {d["name"]: d for d in study["plan"] if d["stage"] in ("expert", "train")}
    assert len(training) == 3
    with temporary_settings({PREFECT_API_URL: study["env"]["PREFECT_API_URL"]}):
        with get_client(sync_client=True) as client:
            artifacts = client.read_artifacts(
                artifact_filter=ArtifactFilter(flow_run_id=ArtifactFilterFlowRunId(any_=[run_id]))
            )
            parameters = client.read_flow_run(run_id).parameters
    shown = [a for a in artifacts if a.type != "result"]
    assert sorted(str(a.key) for a in shown) == [
        "tiny-cells",
        "tiny-progress",
        "tiny-report",
        "tiny-sweep",
    ]
    assert all(a.task_run_id is None for a in shown)
    progress = next(a for a in shown if a.type == "progress")
    assert progress.data == 100.0
    nodes = len(study["plan"])
    assert (progress.description or "").startswith(f"{nodes} of {nodes} nodes committed")

    store = study["store"]
    for d in training.values():
        record = json.loads((store / ".progress" / d["stage"] / f"{d['key']}.json").read_text())
        assert record["done"] and record["steps"] == record["budget"]
        assert record["name"] == d["name"]

    logs = sorted(p.name for p in study["tensorboard"].iterdir())
    assert logs == sorted(
        f"{d['cell'] if d['stage'] == 'train' else d['name']}_1" for d in training.values()
    )
    assert all(any(p.glob("events.out.tfevents.*")) for p in study["tensorboard"].iterdir())

    assert parameters["store_url"] == str(store) and Path(parameters["store_url"]).is_absolute()
    report = Path(study["out"].stdout.split("report: ")[-1].strip()).read_text()
    # the UI's address of the flow run, as Prefect's own "View at" line gives it (the page
    # the browser test opens), in the report and in `posekit status`
    assert f"/runs/flow-run/{run_id}" in report

    out = posekit(study["env"], "status", str(study["config"]), "--store", str(store))
    assert out.returncode == 0, out.stderr
    assert f"nodes: {len(study['plan'])} done" in out.stdout
    assert f"/runs/flow-run/{run_id}" in out.stdout
    assert "done: 100% of the study's" in out.stdout and "no training steps left" in out.stdout


def _expected_edges(config) -> dict[str, set[str]]:
    from posekit.pipeline.loading import load_config
    from posekit.pipeline.plan import build_plan

    return {n.name: {up.name for up in n.inputs.values()} for n in build_plan(load_config(config))}


def test_rerun_with_nothing_changed_is_all_cached_and_byte_identical(study):
    store = study["store"]
    before = manifest_ids(store)
    tables = {p: p.read_bytes() for p in store.glob("report/*/*.parquet")}
    plan = plan_json(study["env"], study["config"], store)
    assert to_run(plan) == set()
    out = run(study["env"], study["config"], store)
    assert "Cached" in out.stdout + out.stderr
    assert ran_between(before, manifest_ids(store)) == set()
    assert {p: p.read_bytes() for p in store.glob("report/*/*.parquet")} == tables


def _read_only_copy(store: Path, folder: Path) -> tuple[Path, list[str]]:
    """A copy of ``store`` with every file and folder read-only, and the command prefix
    under which the owner cannot override that: as root, the capabilities that ignore file
    permissions dropped (``setpriv``)."""
    copy_ = folder / "store"
    shutil.copytree(store, copy_)
    for path in [copy_, *copy_.rglob("*")]:
        path.chmod(0o555 if path.is_dir() else 0o444)
    if os.geteuid() == 0:
        drop = "-dac_override,-dac_read_search,-fowner"
        return copy_, ["setpriv", "--bounding-set", drop, "--"]
    return copy_, []


def _state(store: Path) -> dict[str, tuple[int, float]]:
    return {str(p): (p.stat().st_size, p.stat().st_mtime) for p in sorted(store.rglob("*"))}


@pytest.fixture
def writable_again(tmp_path):
    """``tmp_path``, whose read-only folders are made writable again for its clean-up."""
    yield tmp_path
    for path in tmp_path.rglob("*"):
        if path.is_dir() and not path.is_symlink():
            path.chmod(0o755)


def test_a_fully_cached_run_only_reads_and_works_on_a_read_only_store(study, writable_again):
    """Every node cached: `posekit run` on a store it cannot write answers from it, prints
    the report, and leaves every file as it was; with one node to run, the same store is
    refused before anything starts, in one line."""
    tmp_path = writable_again
    store, prefix = _read_only_copy(study["store"], tmp_path)
    home = tmp_path / "home"
    config = tmp_path / "tiny.yaml"
    shutil.copy(study["config"], config)
    env = study["env"] | {"PREFECT_HOME": str(home / "prefect"), "MPLCONFIGDIR": str(home)}
    before = _state(store)
    cli = [sys.executable, "-m", "posekit.flows.cli", "run", str(config), "--store", str(store)]
    out = subprocess.run(
        [*prefix, *cli], env=env, capture_output=True, text=True, timeout=600, cwd=ROOT
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert out.stdout.split("report: ")[-1].strip() == str(next(store.glob("report/*/report.md")))
    assert _state(store) == before

    cfg = copy.deepcopy(TINY)
    cfg["seeds"] = [0, 1]  # one seed's cells to run
    cli[4] = str(write_config(tmp_path / "two.yaml", cfg))
    out = subprocess.run(
        [*prefix, *cli], env=env, capture_output=True, text=True, timeout=600, cwd=ROOT
    )
    assert out.returncode == 2, out.stdout[-3000:] + out.stderr[-3000:]
    assert out.stderr.strip().startswith(f"posekit run: store '{store}' cannot be written")
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr
    assert _state(store) == before


def test_adding_a_seed_runs_exactly_that_seeds_cells(study):
    cfg = copy.deepcopy(TINY)
    cfg["seeds"] = [0, 1]
    config = write_config(study["folder"] / "seed.yaml", cfg)
    expected = {("report", "tiny")}
    for condition in ("clean", "dropout-zero p=0.3"):
        expected |= cell_nodes("Hopper-v5", condition, 1)
    _assert_plan_and_run(study, config, expected)


def test_changing_one_condition_runs_exactly_that_conditions_cells(study):
    cfg = copy.deepcopy(TINY)
    cfg["seeds"] = [0, 1]
    cfg["groups"][0]["conditions"] = ["clean", "dropout-zero p=0.5"]
    config = write_config(study["folder"] / "condition.yaml", cfg)
    expected = {("report", "tiny")}
    for seed in (0, 1):
        expected |= cell_nodes("Hopper-v5", "dropout-zero p=0.5", seed)
    _assert_plan_and_run(study, config, expected)


def test_changing_alpha_reruns_every_pose_reward_node_but_no_expert_or_reference(study):
    cfg = copy.deepcopy(TINY)
    cfg["reward"]["alpha"] = 3.0
    config = write_config(study["folder"] / "alpha.yaml", cfg)
    expected = {("report", "tiny"), ("evaluate", "Hopper-v5 | expert"), ("sweep", "Hopper-v5")}
    for condition in ("clean", "dropout-zero p=0.3"):
        expected |= cell_nodes("Hopper-v5", condition, 0)
    plan = plan_json(study["env"], config, study["store"])
    assert to_run(plan) == expected
    reasons = {d["stage"]: d["reasons"] for d in plan if d["status"] == "run"}
    assert "parameters changed: alpha" in reasons["train"]


def test_editing_a_stages_code_reruns_that_stage_and_its_descendants_only(study, tmp_path):
    source = tmp_path / "src"  # laid out as installed: tasks/ and flows/ inside posekit/
    shutil.copytree(ROOT / "posekit", source / "posekit")
    for package in ("tasks", "flows"):
        shutil.copytree(ROOT / package, source / "posekit" / package)
    shutil.copytree(ROOT / "tests", source / "tests", ignore=shutil.ignore_patterns("*.pyc"))
    _edit_function(source / "posekit" / "report" / "build.py", "build_report")
    plan = plan_json(study["env"], study["config"], study["store"], pythonpath=source)
    assert to_run(plan) == {("report", "tiny")}
    assert "code changed" in next(d["reasons"] for d in plan if d["status"] == "run")

    _edit_function(source / "posekit" / "evaluation.py", "episode_metrics")
    plan = plan_json(study["env"], study["config"], study["store"], pythonpath=source)
    labels = [f"Hopper-v5 | {c} | seed 0 | main" for c in ("clean", "dropout-zero p=0.3")]
    expected = {("report", "tiny"), ("evaluate", "Hopper-v5 | expert"), ("sweep", "Hopper-v5")}
    expected |= {(stage, label) for label in labels for stage in ("evaluate", "align")}
    assert to_run(plan) == expected  # evaluation's code is in `evaluate` and `report`

    before = manifest_ids(study["store"])
    out = posekit(
        study["env"], "run", str(study["config"]), "--store", str(study["store"]), pythonpath=source
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert ran_between(before, manifest_ids(study["store"])) == expected


def _edit_function(path: Path, name: str) -> None:
    """Change the code of function ``name`` in ``path`` (an unreachable statement after its
    last line): a comment would not do, code versions hash the AST."""
    import ast

    lines = path.read_text().splitlines()
    function = next(
        n
        for n in ast.walk(ast.parse("\n".join(lines)))
        if isinstance(n, ast.FunctionDef) and n.name == name
    )
    indent = " " * function.body[0].col_offset
    assert function.end_lineno is not None
    lines.insert(function.end_lineno, f"{indent}_an_edit = 1  # noqa")
    path.write_text("\n".join(lines) + "\n")


def test_deleting_a_manifest_reruns_that_artifact_and_its_descendants(study):
    store, config = study["store"], study["config"]
    plan = plan_json(study["env"], config, store)
    label = "Hopper-v5 | clean | seed 0 | main"
    target = next(d for d in plan if (d["stage"], d["cell"]) == ("evaluate", label))
    (store / "evaluate" / target["key"] / "manifest.json").unlink()
    expected = {("evaluate", label), ("align", label), ("report", "tiny")}
    plan = plan_json(study["env"], config, store)
    assert to_run(plan) == expected
    before = manifest_ids(store)
    run(study["env"], config, store)
    assert ran_between(before, manifest_ids(store)) == expected


def _assert_plan_and_run(study, config, expected):
    plan = plan_json(study["env"], config, study["store"])
    assert to_run(plan) == expected
    before = manifest_ids(study["store"])
    run(study["env"], config, study["store"])
    assert ran_between(before, manifest_ids(study["store"])) == expected


def test_the_smoke_profile_end_to_end_with_independent_nodes_in_parallel(smoke_run):
    """`posekit run --profile smoke`: every stage, every task run recorded, and the two experts
    (independent nodes) running at the same time on the two worker processes."""
    store, out, api_url = smoke_run
    stages = {stage for stage, _ in manifest_ids(store)}
    assert stages == STUDY_STAGES
    assert Path(out.stdout.split("report: ")[-1].strip()).is_file()
    # on the server `posekit run` started for itself
    runs = task_runs_of(api_url, flow_run_id(out))
    from posekit.pipeline.loading import load_profile
    from posekit.pipeline.plan import build_plan

    nodes = build_plan(load_profile("smoke"))
    assert len(runs) == len(nodes)  # publishing is the flow's own, not a task run
    assert all(r.state.is_completed() for r in runs)
    experts = [r for r in runs if r.name.startswith("expert ")]
    assert len(experts) == 2
    a, b = sorted(experts, key=lambda r: r.start_time)
    assert b.start_time < a.end_time, "the two experts did not overlap: the runner serialised them"


def test_posekit_run_and_an_in_process_run_give_identical_results(smoke_run, smoke_study):
    """The smoke study computed twice into empty stores, by `posekit run` on two worker
    processes and node after node in the test process: the same tables byte for byte, the same
    learning curves but for their wall-clock columns, and PPO parameters equal tensor for
    tensor (CPU, the same seeds)."""
    import pandas as pd
    import torch
    from stable_baselines3 import PPO

    from posekit.pipeline.store import ArtifactStore
    from posekit.pipeline.verify import VOLATILE_COLUMNS

    a, b = ArtifactStore(smoke_run[0]), smoke_study.store
    compared = 0
    for node in smoke_study.nodes:
        if node.stage == "report":  # it says when and where it was made
            continue
        manifest = a.manifest(node.stage, node.key)
        assert manifest is not None, (node.stage, node.cell)
        files = manifest.files
        for name, record in files.items():
            if name == "learning_curve.parquet":  # its wall-clock columns differ run to run
                table = name.removesuffix(".parquet")
                ca, cb = (store.read_table(node.stage, node.key, table) for store in (a, b))
                volatile = [c for c in VOLATILE_COLUMNS if c in ca.columns]
                pd.testing.assert_frame_equal(ca.drop(columns=volatile), cb.drop(columns=volatile))
                compared += 1
            elif name.endswith(".parquet"):  # references, sweeps, evaluations, alignments
                other = b.manifest(node.stage, node.key).files[name]["sha256"]
                assert record["sha256"] == other, (node.stage, node.cell, name)
                compared += 1
        if "model.zip" in files:  # PPO with the same seed on CPU: identical parameters
            pa = PPO.load(a.local_path(node.stage, node.key, "model.zip"), device="cpu")
            pb = PPO.load(b.local_path(node.stage, node.key, "model.zip"), device="cpu")
            for (na, ta), (nb, tb) in zip(
                pa.policy.state_dict().items(), pb.policy.state_dict().items()
            ):
                assert na == nb and torch.equal(ta, tb), (node.cell, na)
    assert compared > 40


def test_corrupted_reward_streams_are_reproducible(smoke_run, smoke_study):
    import numpy as np

    from posekit.alignment import matched_rewards
    from posekit.corruption import parse
    from posekit.pipeline.stages import load_reference, load_rollout
    from posekit.pipeline.store import ArtifactStore

    align = next(n for n in smoke_study.of("align") if "dropout-zero" in n.cell)
    streams = []
    for store in (ArtifactStore(smoke_run[0]), smoke_study.store):
        ref = load_reference(store, align.inputs["reference"].key)
        played = load_rollout(store, align.inputs["evaluation"].key)
        streams.append(matched_rewards(played, ref, parse("dropout-zero p=0.3"), 0)[1])
    np.testing.assert_array_equal(streams[0], streams[1])


def test_the_server_posekit_starts_is_idle_between_runs(study, prefect_env):
    """The local server gets batched task-run recording (flows/server.py). A flush interval
    below one second once made its recorder loop spin on a core between runs; an idle server
    must use next to no CPU (a spinning loop uses all of the 3 s measured here)."""
    import json
    import os
    import time

    state = json.loads((Path(prefect_env["PREFECT_HOME"]) / "posekit-server.json").read_text())
    ticks = os.sysconf("SC_CLK_TCK")

    def cpu_seconds() -> float:
        fields = Path(f"/proc/{state['pid']}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / ticks

    time.sleep(2)  # let the last run's events settle
    before = cpu_seconds()
    time.sleep(3)
    assert cpu_seconds() - before < 1.0


def test_there_is_one_prefect_task_per_registered_stage():
    from posekit.pipeline.stages import STAGES
    from posekit.tasks.stages import STAGE_TASKS

    assert list(STAGE_TASKS) == list(STAGES)
    assert all(STAGE_TASKS[name].name == name for name in STAGES)


def test_the_planned_id_of_a_new_node_is_none_without_reading_the_store(tmp_path):
    from posekit.flows.study import manifest_id
    from posekit.pipeline.decide import Decision
    from posekit.pipeline.loading import load_profile
    from posekit.pipeline.plan import build_plan
    from posekit.pipeline.store import ArtifactStore

    node = build_plan(load_profile("smoke"))[0]

    class Unread(ArtifactStore):
        def manifest(self, stage, key):
            raise AssertionError("a new node has no manifest to read")

    assert manifest_id(Unread(tmp_path), Decision(node, "run", ("new",))) is None
    store = ArtifactStore(tmp_path)
    with store.writer(node.stage, node.key) as w:
        w.file("x").write_bytes(b"1")
        committed = w.commit(cell=node.cell)
    rerun = Decision(node, "run", ("inputs rerun: reference",))
    assert manifest_id(store, rerun) == committed.data["id"]
