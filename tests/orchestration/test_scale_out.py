"""Scale-out on existing engines: a Dask cluster, an S3-compatible object store, and two
concurrent runs sharing one store."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time
from collections import Counter

import pytest

from posekit.flows.server import _free_port
from posekit.pipeline.store import ArtifactStore
from posekit.pipeline.verify import common_keys, compare_stores
from tests.orchestration.conftest import (
    STUDY_STAGES,
    TINY,
    manifest_ids,
    posekit,
    ran_between,
    write_config,
)
from tests.studies import copy_store

pytestmark = pytest.mark.slow


def test_two_concurrent_runs_compute_every_node_once(prefect_env, tmp_path):
    cfg = {**TINY, "seeds": [0, 1]}
    config = write_config(tmp_path / "tiny.yaml", cfg)
    store = tmp_path / "store"
    args = [
        sys.executable,
        "-m",
        "posekit.flows.cli",
        "run",
        str(config),
        "--store",
        str(store),
        "--workers",
        "1",
    ]
    procs = [
        subprocess.Popen(
            args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=prefect_env
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=600)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], "\n".join(o[-2000:] for o in outs)
    computed = Counter(
        m.group(1) for o in outs for m in re.finditer(r"computing (.+?) \([0-9a-f]{24}\)", o)
    )
    nodes = {(s, c) for s, (c, _) in manifest_ids(store).items()}
    assert len(computed) == len(nodes) and set(computed.values()) == {1}, computed
    assert sum("reusing" in o or "Cached" in o for o in outs) >= 1  # the other run waited/reused
    reports = [re.findall(r"report: (\S+)", o)[0] for o in outs]
    assert reports[0] == reports[1]  # the same report artifact, computed once
    assert not list(store.glob(".locks/*/*.json"))  # every lease released


def test_the_dask_runner_gives_the_same_artifacts_as_an_in_process_run(
    prefect_env, smoke_study, tmp_path
):
    """The smoke study on a local Dask cluster, from its experts and references (copied from
    the session's in-process smoke study): every other node, its PPO cells among them, is
    computed on the Dask workers and holds what the in-process run holds, tables (but for a
    learning curve's wall-clock columns) and PPO tensors. The in-process run holds what the
    default process pool computes (test_study_flow.py), so Dask's hold that too."""
    dask = tmp_path / "dask"
    reused = smoke_study.of("expert") + smoke_study.of("reference")
    copy_store(smoke_study.store, dask, only=[(n.stage, n.key) for n in reused])
    before = manifest_ids(dask)
    out = posekit(
        prefect_env,
        "run",
        "--profile",
        "smoke",
        "--store",
        str(dask),
        "--workers",
        "2",
        "--runner",
        "dask",
    )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert "task runner: DaskTaskRunner" in out.stdout + out.stderr
    nodes = {(n.stage, n.cell) for n in smoke_study.nodes}
    assert ran_between(before, manifest_ids(dask)) == nodes - {(n.stage, n.cell) for n in reused}
    a, b = smoke_study.store, ArtifactStore(dask)
    assert common_keys(a, b) == len(smoke_study.nodes) and compare_stores(a, b) == []


@pytest.fixture(scope="module")
def s3(tmp_path_factory):
    """moto's S3 server on a free loopback port, reached through the standard AWS variables."""
    port = _free_port()
    log = open(tmp_path_factory.mktemp("moto") / "moto.log", "w")  # noqa: SIM115
    proc = subprocess.Popen(
        [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    env = {
        "AWS_ACCESS_KEY_ID": "testing",
        "AWS_SECRET_ACCESS_KEY": "testing",
        "AWS_DEFAULT_REGION": "us-east-1",
        "AWS_ENDPOINT_URL": f"http://127.0.0.1:{port}",
    }
    deadline = time.monotonic() + 30
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            if time.monotonic() > deadline:
                pytest.fail("moto server did not start")
            time.sleep(0.2)
    old = dict(os.environ)
    os.environ.update(env)
    import s3fs

    fs = s3fs.S3FileSystem(skip_instance_cache=True)
    fs.mkdir("posekit-test")
    yield env, fs
    os.environ.clear()
    os.environ.update(old)
    proc.terminate()
    proc.wait(timeout=10)
    log.close()


def s3_manifest_ids(fs, root: str) -> dict[tuple[str, str], tuple[str, str]]:
    fs.invalidate_cache()
    out = {}
    for path in fs.glob(f"{root}/*/*/manifest.json"):
        data = json.loads(fs.cat_file(path))
        out[(data["stage"], data["key"])] = (data["cell"], data["id"])
    return out


def test_a_study_on_an_s3_store_writes_rereads_and_reruns_all_cached(prefect_env, s3, tmp_path):
    env, fs = s3
    env = {**prefect_env, **env}
    config = write_config(tmp_path / "tiny.yaml", TINY)
    url = "s3://posekit-test/tiny"
    out = posekit(env, "run", str(config), "--store", url, "--workers", "2")
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    first = s3_manifest_ids(fs, "posekit-test/tiny")
    assert {s for s, _ in first} == STUDY_STAGES
    assert not (tmp_path / "artifacts").exists()
    out = posekit(env, "verify", "--store", url)
    assert out.returncode == 0, out.stdout + out.stderr
    out = posekit(env, "run", str(config), "--store", url, "--workers", "2")
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert ran_between(first, s3_manifest_ids(fs, "posekit-test/tiny")) == set()
    report = out.stdout.split("report: ")[-1].strip()
    assert report.startswith("posekit-test/tiny/report/") or report.startswith("s3://")
    assert fs.cat_file(report.removeprefix("s3://")).startswith(b"# posekit study: tiny")
