"""`posekit status` from the store alone: each state from real records, the share done, the
ETA, the progress records' throttle, and a real training killed mid-run."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pytest
import yaml

from posekit.flows.cli import main
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.loading import load_profile
from posekit.pipeline.lock import pid_space
from posekit.pipeline.plan import build_plan
from posekit.pipeline.progress import ProgressRecorder, latest_checkpoint_steps
from posekit.pipeline.status import format_duration, study_status
from posekit.pipeline.store import ArtifactStore
from tests.studies import LARGER_TINY_SIZES, tiny_study

#: one env, an expert of 512 steps and two cells of 256: 1024 training steps in all
TINY = tiny_study(
    **LARGER_TINY_SIZES,
    groups=[{"name": "main", "budget": 256, "conditions": ["clean", "dropout-zero p=0.3"]}],
)


@pytest.fixture(scope="module")
def nodes():
    return build_plan(StudyConfig.from_dict(TINY))


def node_of(nodes, stage, condition=None):
    return next(n for n in nodes if n.stage == stage and (condition is None or condition in n.cell))


def commit(store, node):
    with store.writer(node.stage, node.key) as w:
        w.file("x.bin").write_bytes(b"1")
        w.commit(cell=node.cell, name=node.name)


def lease(store, node, expires_in, host=None, pid=None, pids=None):
    """A lease record as :class:`posekit.pipeline.lock.LeaseLock` writes it."""
    path = store.root + f"/.locks/{node.stage}/{node.key}.json"
    os.makedirs(os.path.dirname(path), exist_ok=True)
    now = time.time()
    with open(path, "w") as f:
        json.dump(
            {
                "owner": "x",
                "host": host or socket.gethostname(),
                "pid": pid or os.getpid(),
                "pids": pids or pid_space(),
                "renewed": now - 1,
                "expires": now + expires_in,
            },
            f,
        )


def by_name(status):
    return {n.name: n for n in status.nodes}


def test_a_progress_record_with_a_live_lease_reads_as_running(tmp_path, nodes):
    store = ArtifactStore(tmp_path)
    train = node_of(nodes, "train", "clean")
    record = ProgressRecorder(store, "train", train.key, train.name, interval=0)(128, 256, 64.0)
    assert store.progress("train", train.key) == record
    lease(store, train, expires_in=30)
    status = study_status(nodes, store)
    running = by_name(status)[train.name]
    assert running.state == "running" and running.steps == 128 and running.steps_per_s == 64.0
    text = status.render()
    assert f"running     {train.name}" in text and "128/256 (50%) steps, 64 steps/s" in text
    assert f"on {socket.gethostname()} pid {os.getpid()}" in text


def test_an_expired_lease_reads_as_interrupted_with_its_checkpoint(tmp_path, nodes):
    store = ArtifactStore(tmp_path)
    train = node_of(nodes, "train", "clean")
    ProgressRecorder(store, "train", train.key, train.name, interval=0)(192, 256, 50.0)
    lease(store, train, expires_in=-5)  # its holder stopped renewing 5 s ago
    folder = store.checkpoint_dir("train", train.key)
    folder.mkdir(parents=True)
    for steps in (64, 128):
        (folder / f"checkpoint_{steps:012d}.pt").write_bytes(b"")
    (folder / ".checkpoint_000000000192.pt.tmp123").write_bytes(b"")  # a save cut short
    node = by_name(study_status(nodes, store))[train.name]
    assert (node.state, node.steps, node.checkpoint) == ("interrupted", 192, 128)
    assert node.detail() == "interrupted at 192/256 (75%) steps, resumes from the checkpoint at 128"
    assert node.steps_kept == 128  # what a resume keeps


def test_a_failure_record_reads_as_failed_with_its_error(tmp_path, nodes):
    store = ArtifactStore(tmp_path)
    train = node_of(nodes, "train", "dropout")

    def diverges(out):
        raise ValueError("PPO diverged at step 128: the policy's outputs are not finite")

    with pytest.raises(ValueError):
        store.compute_once("train", train.key, diverges, name=train.name)
    node = by_name(study_status(nodes, store))[train.name]
    assert node.state == "failed"
    assert node.error == "ValueError: PPO diverged at step 128: the policy's outputs are not finite"
    assert node.detail().startswith("ValueError: PPO diverged")
    assert "a rerun starts over (no checkpoint)" in node.detail()


def test_committed_nodes_are_not_listed_unless_the_latest_run_computed_them(tmp_path, nodes):
    store = ArtifactStore(tmp_path)
    expert, reference = nodes[0], nodes[1]
    commit(store, expert)
    status = study_status(nodes, store)
    assert by_name(status)[expert.name].state == "cached"
    assert expert.name not in [n.name for n in status.listed]
    assert by_name(status)[reference.name].detail() == "ready: its inputs are done"
    assert by_name(status)[node_of(nodes, "evaluate").name].detail() == "waits for reference"
    assert f"1 of {len(nodes)} nodes" in status.render()
    assert f"no run of this config of study {status.study} recorded" in status.render()
    # a run that set out to compute the reference: once committed, it is listed as done
    store.record_run(
        nodes[-1].key,
        {"started": time.time(), "host": "h", "pid": 1, "to_run": [n.key for n in nodes[1:]]},
    )
    commit(store, reference)
    status = study_status(nodes, store)
    assert by_name(status)[reference.name].state == "done"
    assert [n.name for n in status.listed if n.state == "done"] == [reference.name]
    assert "latest run: started" in status.render()
    assert "1 of them cached before the latest run" in status.render()


def test_a_study_run_in_parts_reads_its_nodes_from_the_latest_run_of_each_part(tmp_path, nodes):
    store = ArtifactStore(tmp_path)
    expert, reference, evaluate = nodes[0], nodes[1], node_of(nodes, "evaluate")
    commit(store, expert)
    commit(store, reference)
    now = time.time()

    def run(report_key, study, keys, started):
        record = {"study": study, "started": started, "host": "h", "pid": 1, "to_run": keys}
        store.record_run(report_key, record)

    # a part's record is its config's latest run: the newer run of part-a set out to compute
    # nothing of this study (it found the reference cached), so the reference reads cached
    run("a" * 24, "part-a", [], now - 5)
    # two configs that share a name are two parts
    run("b" * 24, "part-b", [evaluate.key], now)
    run("c" * 24, "part-b", [reference.key, "f" * 24], now - 10)
    run("d" * 24, "elsewhere", ["e" * 24], now)  # computes none of this study's nodes
    status = study_status(nodes, store)
    assert status.run is None
    assert [(p["study"], p["started"]) for p in status.parts] == [
        ("part-b", now - 10),
        ("part-b", now),
    ]
    assert by_name(status)[reference.name].state == "done"  # the older part-b config's
    assert by_name(status)[expert.name].state == "cached"
    text = status.render()
    assert "run of part-b (1 of its nodes are this study's): started" in text
    assert "elsewhere" not in text and "part-a" not in text
    assert "1 of them cached before the latest run of each part" in text


def test_a_run_of_an_earlier_config_of_the_study_is_not_a_part_of_this_one(tmp_path, nodes):
    store = ArtifactStore(tmp_path)
    commit(store, nodes[0])
    study = nodes[-1].cell
    store.record_run(
        "0" * 24, {"study": study, "started": time.time(), "to_run": [n.key for n in nodes]}
    )
    status = study_status(nodes, store)
    assert status.run is None and status.parts == []
    assert f"no run of this config of study {study} recorded" in status.render()


def test_share_done_and_eta_on_a_hand_case(tmp_path, nodes):
    """Expert (512) committed, one cell running at 64 steps/s with 128 of 256 done, the other
    waiting: 640 of 1024 training steps done, 384 left at 64 steps/s is 6 s."""
    store = ArtifactStore(tmp_path)
    commit(store, nodes[0])
    clean = node_of(nodes, "train", "clean")
    ProgressRecorder(store, "train", clean.key, clean.name, interval=0)(128, 256, 64.0)
    lease(store, clean, expires_in=30)
    status = study_status(nodes, store)
    assert status.training_budget == 1024 and status.training_done == 640
    assert status.share_steps == pytest.approx(0.625)
    assert status.share_nodes == pytest.approx(1 / len(nodes))
    eta = status.estimate
    assert (eta.remaining, eta.rate, eta.seconds) == (384, 64.0, 6.0)
    assert "assumes 1 worker stays busy" in eta.basis
    text = status.render()
    assert f"done: 62% of the study's 1,024 training steps; 1 of {len(nodes)} nodes" in text
    assert "ETA: 6 s: 384 training steps left at 64 steps/s\n  assumes 1 worker stays busy" in text
    assert "\n  evaluation, alignment and the report not counted" in text  # a clause a line
    assert str(eta).startswith("6 s: 384 training steps left at 64 steps/s, assumes 1 worker")

    # the other cell running too, at 32 steps/s: its 256 steps take 8 s, more than the 10 s
    # of work (2 s + 8 s) shared over the 2 workers training now
    dropout = node_of(nodes, "train", "dropout")
    ProgressRecorder(store, "train", dropout.key, dropout.name, interval=0)(0, 256, 32.0)
    lease(store, dropout, expires_in=30)
    eta = study_status(nodes, store).estimate
    assert (eta.remaining, eta.rate, eta.seconds) == (384, 48.0, 8.0)
    assert "assumes 2 workers stay busy (as many as train now)" in eta.basis
    assert f"the longest chain of training, up to {dropout.name}, takes 8 s" in eta.basis

    # nothing running (leases gone): the median recorded rate, for one worker
    for node in (clean, dropout):
        os.remove(store.root + f"/.locks/train/{node.key}.json")
    eta = study_status(nodes, store).estimate
    assert eta.rate == 48.0 and eta.remaining == 512  # no checkpoints: both start over
    assert "for one worker" in eta.basis


def test_a_live_lease_without_a_rate_gives_no_eta(tmp_path, nodes):
    """An expert that has just started (its lease live, no progress record yet): no rate
    is measured, so there is no ETA, and the basis says why."""
    store = ArtifactStore(tmp_path)
    lease(store, nodes[0], expires_in=30)
    eta = study_status(nodes, store).estimate
    assert eta.seconds is None and eta.rate is None
    assert eta.basis == "no rate measured yet (no training node has reported one)"


def test_the_eta_waits_for_the_longest_chain_and_guesses_unmeasured_kinds(tmp_path, nodes):
    """The expert running at 64 steps/s (0 of 512: 8 s) and, for the formula's sake, the
    clean cell too (0 of 256 at 64: 4 s); the waiting dropout cell at its kind's rate, the
    clean cell's (4 s). Work 16 s over 2 workers is 8 s; the chain expert, then the dropout
    cell, is 12 s."""
    store = ArtifactStore(tmp_path)
    expert = node_of(nodes, "expert")
    clean, dropout = node_of(nodes, "train", "clean"), node_of(nodes, "train", "dropout")
    for node, budget in ((expert, 512), (clean, 256)):
        ProgressRecorder(store, node.stage, node.key, node.name, interval=0)(0, budget, 64.0)
        lease(store, node, expires_in=30)
    eta = study_status(nodes, store).estimate
    assert (eta.remaining, eta.seconds) == (1024, 12.0)
    assert f"the longest chain of training, up to {dropout.name}, takes 12 s" in eta.basis
    assert "not measured yet" not in eta.basis

    # without the clean cell's rate, the train kind is unmeasured: both cells at the median
    # of every rate measured (the expert's 64): 8 s + 4 s + 4 s on one worker
    os.remove(store.root + f"/.locks/train/{clean.key}.json")
    os.remove(store.root + f"/.progress/train/{clean.key}.json")
    eta = study_status(nodes, store).estimate
    assert (eta.remaining, eta.seconds) == (1024, 16.0)
    assert "(train Hopper-v5 not measured yet: at the median)" in eta.basis
    assert "assumes 1 worker stays busy (as many as train now)" in eta.basis


def test_an_interrupted_node_is_priced_at_the_median_of_its_kinds_rates(tmp_path, nodes):
    """The clean cell interrupted at 100 steps/s (its record, no lease, no checkpoint: 256
    steps left), the dropout cell running at 50: the kind's median is 75 (each node's rate
    once), so 256 / 75 + 256 / 50 s on the one worker training now."""
    store = ArtifactStore(tmp_path)
    commit(store, nodes[0])
    clean, dropout = node_of(nodes, "train", "clean"), node_of(nodes, "train", "dropout")
    ProgressRecorder(store, "train", clean.key, clean.name, interval=0)(0, 256, 100.0)
    ProgressRecorder(store, "train", dropout.key, dropout.name, interval=0)(0, 256, 50.0)
    lease(store, dropout, expires_in=30)
    eta = study_status(nodes, store).estimate
    assert eta.seconds == pytest.approx(256 / 75 + 256 / 50)


def test_progress_records_are_throttled_and_kept_as_done_on_commit(tmp_path, nodes):
    store = ArtifactStore(tmp_path)
    train = node_of(nodes, "train", "clean")
    clock = iter([0.0, 1.0, 2.0, 6.0, 6.5]).__next__
    recorder = ProgressRecorder(store, "train", train.key, train.name, interval=5.0, clock=clock)
    written = [
        recorder(s, 256, r)
        for s, r in ((64, 0.0), (96, 40.0), (128, 41.0), (192, 42.0), (256, 43.0))
    ]
    assert [w is not None for w in written] == [True, False, False, True, True]
    record = store.progress("train", train.key)
    assert record is not None
    assert {
        k: record[k]
        for k in ("steps", "budget", "steps_per_s", "resumed_from", "done", "name", "pid")
    } == {
        "steps": 256,
        "budget": 256,
        "steps_per_s": 43.0,
        "resumed_from": 64,
        "done": False,
        "name": train.name,
        "pid": os.getpid(),
    }
    assert set(record) == {
        "stage",
        "key",
        "name",
        "steps",
        "budget",
        "steps_per_s",
        "updated",
        "started",
        "host",
        "pid",
        "checkpoint",
        "resumed_from",
        "done",
    }
    commit(store, train)
    assert (done := store.progress("train", train.key)) and done["done"] is True
    assert list(store.progress_records("train")) == [train.key]
    store.remove("train", train.key)  # gc takes the record with the artifact
    assert store.progress("train", train.key) is None


def test_a_remote_store_names_the_machine_its_checkpoint_is_on(nodes):
    store = ArtifactStore("memory://status-remote")
    train = node_of(nodes, "train", "clean")
    store.write_progress(
        "train",
        train.key,
        {
            "steps": 200,
            "budget": 256,
            "steps_per_s": 9.0,
            "host": "gpu-box-7",
            "pid": 4,
            "checkpoint": 128,
            "updated": time.time(),
            "done": False,
        },
    )
    node = by_name(study_status(nodes, store))[train.name]
    assert node.state == "interrupted" and node.checkpoint == 128
    assert node.detail().endswith("resumes from the checkpoint at 128 if rerun on gpu-box-7")


def test_checkpoint_names_match_posekit_checkpoint(tmp_path):
    from posekit.checkpoint import checkpoint_path

    for steps in (0, 1024, 123_456_789):
        checkpoint_path(tmp_path, steps).write_bytes(b"")
    assert latest_checkpoint_steps(tmp_path) == 123_456_789
    assert latest_checkpoint_steps(tmp_path / "missing") is None


def test_durations_read_naturally():
    assert [format_duration(s) for s in (4.4, 200, 7500, 3 * 86400 + 4 * 3600)] == [
        "4 s",
        "3 min 20 s",
        "2 h 05 min",
        "3 d 4 h",
    ]


KILLABLE = """
import json, sys
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.plan import build_plan
from posekit.pipeline.execute import execute
from posekit.pipeline.progress import ProgressRecorder
from posekit.pipeline.store import ArtifactStore
cfg = StudyConfig.from_dict(json.loads(sys.argv[1]))
store = ArtifactStore(sys.argv[2])
nodes = build_plan(cfg)
for n in nodes:
    if n.stage in ("expert", "reference"):
        execute(n.spec(), store)
train = next(n for n in nodes if n.stage == "train")
print("TRAIN", train.key, flush=True)
hook = ProgressRecorder(store, "train", train.key, train.name, interval=0,
                        checkpoints=store.checkpoint_dir("train", train.key))
execute(train.spec(), store, hook)
"""


@pytest.mark.slow
def test_a_real_training_reads_running_then_interrupted_once_killed(tmp_path, capsys):
    """A real cell trains in another process (lease of 3 s) and is SIGKILLed right after a
    checkpoint: while it lives it is running with its steps; once its lease has expired it is
    interrupted, at the steps of its last progress record, resuming from its checkpoint."""
    data = dict(
        TINY, experts={"Hopper-v5": {"budget": 256, "ppo": {"n_steps": 128, "n_epochs": 1}}}
    )
    data["groups"] = [{"name": "main", "budget": 100_000, "conditions": ["clean"]}]
    data["training"] = {"checkpoint_every": 256, "log_every": 100_000}
    config = tmp_path / "study.yaml"
    config.write_text(yaml.safe_dump(data))
    nodes = build_plan(StudyConfig.from_dict(data))
    store_dir = tmp_path / "store"
    env = os.environ | {"POSEKIT_LEASE_SECONDS": "3"}
    cmd = [sys.executable, "-c", KILLABLE, json.dumps(data), str(store_dir)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env)
    assert proc.stdout is not None
    try:
        key = proc.stdout.readline().split()[1]
        store = ArtifactStore(store_dir)
        checkpoints = store.checkpoint_dir("train", key)
        deadline = time.monotonic() + 120
        while latest_checkpoint_steps(checkpoints) is None or store.progress("train", key) is None:
            assert proc.poll() is None and time.monotonic() < deadline, "no checkpoint"
            time.sleep(0.02)
        live = next(n for n in study_status(nodes, store).nodes if n.key == key)
        assert live.state == "running" and (live.holder or "").endswith(f"pid {proc.pid}")
        assert 0 < (live.steps or 0) < 100_000 and (live.steps_per_s or 0) > 0
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    time.sleep(3.2)  # the killed holder's lease expires
    record = store.progress("train", key)
    assert record is not None
    status = study_status(nodes, store)
    node = next(n for n in status.nodes if n.key == key)
    assert node.state == "interrupted" and node.steps == record["steps"]
    assert node.checkpoint is not None and node.checkpoint >= 256
    assert node.checkpoint == latest_checkpoint_steps(checkpoints)
    assert status.training_done == 256 + node.checkpoint  # the expert and what a resume keeps
    assert status.estimate.rate == record["steps_per_s"]

    assert main(["status", str(config), "--store", str(store_dir)]) == 0
    out = capsys.readouterr().out
    assert (
        f"interrupted at {record['steps']:,}/100,000" in out
        and f"resumes from the checkpoint at {node.checkpoint:,}" in out
    )
    assert "nodes: 1 interrupted" in out and "ETA: " in out


def test_status_of_a_profile_on_an_empty_store_lists_every_node_waiting(tmp_path, capsys):
    (tmp_path / "s").mkdir()
    assert main(["status", "--store", str(tmp_path / "s")]) == 0
    captured = capsys.readouterr()
    assert "no CONFIG or --profile given: using the 'smoke' profile" in captured.err
    n = len(build_plan(load_profile("smoke")))
    assert f"study smoke: {n} nodes" in captured.out and f"nodes: {n} waiting" in captured.out
    assert "ETA: unknown" in captured.out
    assert main(["status", "--profile", "smoke", "--store", str(tmp_path / "s"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["share_nodes"] == 0.0
    assert main(["status", "--profile", "smoke", "--store", str(tmp_path / "nope")]) == 2
    assert "there is no store at" in capsys.readouterr().err


def test_a_lease_held_by_a_dead_process_on_this_host_is_not_running(tmp_path, nodes):
    store = ArtifactStore(tmp_path)
    train = node_of(nodes, "train", "clean")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # a pid that no longer exists
    ProgressRecorder(store, "train", train.key, train.name, interval=0)(100, 256, 50.0)
    lease(store, train, expires_in=30, pid=dead.pid)  # not yet expired
    node = by_name(study_status(nodes, store))[train.name]
    assert node.state == "interrupted"
    assert node.holder is not None and "no longer running" in node.holder
    # the same pid in another pid space (another container, another boot) cannot be checked
    lease(store, train, expires_in=30, pid=dead.pid, pids="another-boot:1")
    assert by_name(study_status(nodes, store))[train.name].state == "running"


def test_a_lock_without_a_lease_record_is_said_to_be_one(tmp_path, nodes):
    store = ArtifactStore(tmp_path)
    train = node_of(nodes, "train", "clean")
    path = tmp_path / ".locks" / "train" / f"{train.key}.json"
    path.parent.mkdir(parents=True)
    path.write_bytes(b"")  # what a kill between create and write used to leave
    node = by_name(study_status(nodes, store))[train.name]
    assert node.state == "interrupted" and "no lease record" in node.detail()


def test_a_progress_record_older_than_the_newest_checkpoint_says_the_checkpoint(tmp_path, nodes):
    store = ArtifactStore(tmp_path)
    train = node_of(nodes, "train", "clean")
    ProgressRecorder(store, "train", train.key, train.name, interval=0)(64, 256, 50.0)
    folder = store.checkpoint_dir("train", train.key)
    folder.mkdir(parents=True)
    (folder / "checkpoint_000000000192.pt").write_bytes(b"")
    lease(store, train, expires_in=-5)
    node = by_name(study_status(nodes, store))[train.name]
    assert node.detail().startswith("interrupted at 192/256 (75%) steps")


@pytest.mark.parametrize(
    "where, record",
    [
        ("progress", {"steps": "abc"}),
        ("progress", {"budget": 256}),
        ("progress", {"steps": 10, "steps_per_s": "fast", "checkpoint": "x"}),
        ("progress", {"steps": 10, "steps_per_s": -5.0}),
        ("progress", {"steps": 1e30}),
        ("progress", [1, 2]),
        ("failure", ["not", "a", "record"]),
        ("failure", "a string"),
        ("run", {"to_run": 5, "started": 1e300}),
        ("run", {"to_run": [1, None], "started": "yesterday"}),
        ("run", [1]),
    ],
)
def test_a_malformed_record_never_breaks_status(tmp_path, nodes, where, record):
    """Records are data from the store, written by other processes or by hand: status reads
    what it can use of them and renders, with no negative or absurd ETA."""
    store = ArtifactStore(tmp_path)
    train = node_of(nodes, "train", "clean")
    paths = {
        "progress": f"/.progress/train/{train.key}.json",
        "failure": f"/.failures/train/{train.key}.json",
        "run": f"/.runs/{nodes[-1].key}.json",
    }
    path = store.root + paths[where]
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(record, f)
    status = study_status(nodes, store)
    text = status.render()
    assert "ETA: -" not in text
    assert by_name(status)[train.name].state in ("waiting", "interrupted", "failed")
    json.dumps(status.to_dict())  # the --json form too
