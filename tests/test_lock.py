"""Leases on artifact keys: exclusive, renewed while the holder lives, broken after it dies."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import fsspec
import pytest

from posekit.pipeline.lock import LeaseLock, LeaseLost, LockTimeout, pid_space
from posekit.pipeline.store import ArtifactStore

LEASE = 1.5

HOLDER = textwrap.dedent("""
    import sys, time, fsspec
    from posekit.pipeline.lock import LeaseLock
    lock = LeaseLock(fsspec.filesystem("file"), sys.argv[1], lease=float(sys.argv[2]))
    lock.acquire()
    print("held", flush=True)
    time.sleep(float(sys.argv[3]))
    lock.release()
    print("released", flush=True)
""")


def holder(path: str, hold: float) -> subprocess.Popen[str]:
    """A separate process that takes the lock, holds it ``hold`` seconds, and releases it."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, path, str(LEASE), str(hold)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


@pytest.fixture
def fs():
    return fsspec.filesystem("file")


def test_only_one_holder_at_a_time_among_threads(fs, tmp_path):
    path = str(tmp_path / "k.json")
    inside, overlaps, entries = [0], [], []

    def work(i):
        with LeaseLock(fs, path, lease=LEASE, poll=0.01):
            inside[0] += 1
            overlaps.append(inside[0])
            entries.append(i)
            time.sleep(0.02)
            inside[0] -= 1

    threads = [threading.Thread(target=work, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(entries) == list(range(8))
    assert max(overlaps) == 1
    assert not fs.exists(path)  # released


def test_a_killed_holders_lock_is_recovered_within_its_lease(fs, tmp_path):
    path = str(tmp_path / "k.json")
    proc = holder(path, hold=60)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert fs.exists(path)  # the dead holder left its lock behind
    t0 = time.monotonic()
    lock = LeaseLock(fs, path, lease=LEASE)
    lock.acquire(timeout=10 * LEASE)
    waited = time.monotonic() - t0
    assert waited <= LEASE + 1.0, waited  # at most one lease (plus a poll) after the last renewal
    assert json.loads(fs.cat_file(path))["owner"] == lock.owner
    lock.release()


def test_a_killed_holders_lock_on_this_machine_is_broken_at_once(fs, tmp_path):
    """The dead holder ran in this pid space and its process is gone: no wait for its lease
    (30 s) to expire. The same record from another pid space waits for the expiry."""
    path = str(tmp_path / "k.json")
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLDER, path, "30", "60"], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()  # reaped: no process has its id now
    record = json.loads(fs.cat_file(path))
    assert record["pid"] == proc.pid and record["pids"] == pid_space() != ""
    t0 = time.monotonic()
    lock = LeaseLock(fs, path, lease=LEASE)
    lock.acquire(timeout=5)
    assert time.monotonic() - t0 < 2.0
    lock.release()

    elsewhere = record | {"pids": "another-boot:1", "expires": time.time() + LEASE}
    fs.pipe_file(path, json.dumps(elsewhere).encode())
    t0 = time.monotonic()
    lock = LeaseLock(fs, path, lease=LEASE)
    lock.acquire(timeout=10 * LEASE)
    assert time.monotonic() - t0 >= LEASE - 0.5  # waited for the expiry
    lock.release()


def test_a_live_holder_keeps_its_lock_past_one_lease(fs, tmp_path):
    path = str(tmp_path / "k.json")
    proc = holder(path, hold=4 * LEASE)
    with pytest.raises(LockTimeout, match="is held by"):
        LeaseLock(fs, path, lease=LEASE).acquire(timeout=2.5 * LEASE)  # two renewals at least
    assert proc.poll() is None  # still holding, never broken
    lock = LeaseLock(fs, path, lease=LEASE)
    lock.acquire(timeout=10 * LEASE)  # after it releases
    out, _ = proc.communicate(timeout=10)
    assert proc.returncode == 0 and out.strip() == "released"
    assert not lock.lost
    lock.release()


def test_the_store_lease_lives_under_locks_and_waits_are_reported(tmp_path):
    store = ArtifactStore(tmp_path / "store")
    seen: list[dict] = []
    first = store.lease("train", "abc", lease=LEASE)
    first.acquire()
    assert (tmp_path / "store" / ".locks" / "train" / "abc.json").is_file()
    threading.Timer(0.5, first.release).start()
    with store.lease("train", "abc", lease=LEASE, on_wait=seen.append):
        pass
    assert len(seen) == 1 and seen[0]["pid"] == os.getpid()
    assert store.stages() == []  # locks are not artifacts


def test_a_bad_lease_is_refused(fs, tmp_path):
    with pytest.raises(ValueError, match="lease must be positive"):
        LeaseLock(fs, str(tmp_path / "k.json"), lease=0)


def _wait_until(condition, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def test_a_failed_renewal_is_retried_and_keeps_the_lease(fs, tmp_path, monkeypatch):
    lock = LeaseLock(fs, str(tmp_path / "k.json"), lease=LEASE)
    lock.acquire()
    overwrite = lock._overwrite
    failures: list[float] = []

    def flaky(path, data):  # the store is out of reach for one renewal
        if not failures:
            failures.append(time.time())
            raise OSError("connection reset")
        overwrite(path, data)

    monkeypatch.setattr(lock, "_overwrite", flaky)
    time.sleep(LEASE)  # three renewals: one fails, the next ones land
    assert failures and not lock.lost
    lock.ensure_held()
    lock.release()


def test_renewals_that_fail_for_a_whole_lease_lose_it(fs, tmp_path, monkeypatch):
    lock = LeaseLock(fs, str(tmp_path / "k.json"), lease=LEASE)
    lock.acquire()

    def unreachable(path, data):
        raise OSError("no route to host")

    monkeypatch.setattr(lock, "_overwrite", unreachable)
    assert _wait_until(lambda: lock.lost, timeout=2 * LEASE)
    with pytest.raises(LeaseLost, match="was lost"):
        lock.ensure_held()
    lock.release()


def test_an_expired_lease_is_refused_even_before_anyone_breaks_it(fs, tmp_path, monkeypatch):
    lock = LeaseLock(fs, str(tmp_path / "k.json"), lease=LEASE)
    monkeypatch.setattr(lock, "_renew", lambda: None)  # a holder paused past its lease
    lock.acquire()
    lock.ensure_held()
    time.sleep(LEASE)
    assert json.loads(fs.cat_file(lock.path))["owner"] == lock.owner  # still names it
    with pytest.raises(LeaseLost, match="expired"):
        lock.ensure_held()
    lock.release()


def test_a_lease_taken_over_by_another_holder_is_lost(fs, tmp_path, monkeypatch):
    path = str(tmp_path / "k.json")
    first = LeaseLock(fs, path, lease=LEASE)
    monkeypatch.setattr(first, "_renew", lambda: None)
    first.acquire()
    second = LeaseLock(fs, path, lease=LEASE)
    second.acquire(timeout=10 * LEASE)  # breaks the expired lease
    with pytest.raises(LeaseLost, match=f"now held by .* pid {os.getpid()}"):
        first.ensure_held()
    first.release()  # leaves the second holder's lock alone
    assert json.loads(fs.cat_file(path))["owner"] == second.owner
    second.release()
