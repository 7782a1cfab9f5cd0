"""Leases on artifact keys, so concurrent runs compute each artifact once.

A :class:`LeaseLock` is a small JSON file in the store (``{root}/.locks/{stage}/{key}.json``)
that names its holder and when its lease expires. It is created atomically and exclusively
(on a local folder the record is written whole under a temporary name, then hard-linked into
place, which fails if the lock exists; on S3 a PUT with ``If-None-Match: *``), so of two runs
that want the same artifact exactly one holds it, and a kill at any moment leaves no lock or
a complete one; the other waits, then finds the artifact committed and reuses it. A lock file
that holds no lease record (empty, partial, not JSON: left by an older writer, or planted)
blocks no one for long: a waiter that sees the same content for a whole lease breaks it.

The holder renews the lease from a background thread every third of its length, so a cell
that trains for hours keeps it; a holder that was killed stops renewing, and its lease is
broken by the next run once it has expired, or at once when the holder ran where the waiter
can see its process is gone (the same boot of the same machine and the same process-id
namespace, which each record names). Nothing waits forever on a dead holder.

Expiry compares the holder's wall clock with the waiter's: on several machines their clocks
must agree to well within one lease (NTP does this); the default lease is 60 s.

Example:
    >>> import fsspec, tempfile
    >>> fs = fsspec.filesystem("file")
    >>> path = tempfile.mkdtemp() + "/a.json"
    >>> with LeaseLock(fs, path, lease=5):
    ...     fs.exists(path)
    True
    >>> fs.exists(path)
    False
"""

from __future__ import annotations

import json
import logging
import os
import socket
import threading
import time
import uuid
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from posekit.errors import PosekitError

if TYPE_CHECKING:
    from fsspec import AbstractFileSystem

__all__ = [
    "LeaseLock",
    "LockTimeout",
    "LeaseLost",
    "DEFAULT_LEASE",
    "holder_gone",
    "parse_record",
    "pid_space",
]

log = logging.getLogger(__name__)

#: seconds a lease lasts without renewal
DEFAULT_LEASE = 60.0


@cache
def pid_space() -> str:
    """Where this process's process ids mean what they say: the machine's boot id and the
    process-id namespace (``""`` where ``/proc`` does not tell)."""
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
        namespace = os.stat("/proc/self/ns/pid").st_ino
    except OSError:
        return ""
    return f"{boot}:{namespace}"


def holder_gone(record: dict[str, Any]) -> bool:
    """Whether the process that wrote lease ``record`` is known to have exited: it ran in
    this process's :func:`pid_space` and no process has its id now. A holder elsewhere, or
    one whose id a process has again, is not known to be gone."""
    pid, space = record.get("pid"), pid_space()
    if not space or record.get("pids") != space:
        return False
    if isinstance(pid, bool) or not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # another user's process
        return False
    return False


#: what a lock file that holds no lease record reads as (besides its expiry)
_UNREADABLE: dict[str, Any] = {"owner": "?", "host": "?", "pid": None}


def parse_record(raw: bytes) -> dict[str, Any] | None:
    """The lease record in ``raw``: a JSON object with a numeric ``expires``; ``None`` for
    anything else (empty, partial, malformed).

    Example:
        >>> parse_record(b'{"owner": "a", "expires": 5.0}')["expires"]
        5.0
        >>> parse_record(b"") is None, parse_record(b"[]") is None
        (True, True)
    """
    try:
        record = json.loads(raw)
    except (ValueError, UnicodeDecodeError):
        return None
    if not isinstance(record, dict):
        return None
    expires = record.get("expires")
    if isinstance(expires, bool) or not isinstance(expires, int | float):
        return None
    return record


class LockTimeout(PosekitError):
    """The lock stayed held by a live holder for longer than the caller would wait."""


class LeaseLost(PosekitError):
    """The holder's lease expired or was taken over by another run before it finished."""


class LeaseLock:
    """An exclusive lease on ``path`` in the fsspec filesystem ``fs``.

    :param lease: seconds the lease lasts unless renewed (renewed every ``lease / 3``)
    :param poll: seconds between attempts while another holder has it
    :param on_wait: called with the holder's record when a wait starts (for a log line)
    """

    def __init__(
        self,
        fs: AbstractFileSystem,
        path: str,
        lease: float = DEFAULT_LEASE,
        poll: float | None = None,
        on_wait: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        if lease <= 0:
            raise PosekitError(f"a lease must be positive, got {lease}")
        self.fs, self.path, self.lease = fs, path, float(lease)
        self.poll = min(1.0, lease / 4) if poll is None else poll
        self.on_wait = on_wait
        self.owner = uuid.uuid4().hex
        protocol = fs.protocol if isinstance(fs.protocol, tuple) else (fs.protocol,)
        self._local = "file" in protocol
        self._stop = threading.Event()
        self._renewer: threading.Thread | None = None
        #: set once the lease is gone: taken by someone else, or not renewed for a whole lease
        self.lost = False
        #: wall-clock time until which the last record this holder wrote keeps the lease
        self._expires = 0.0

    # -- records ---------------------------------------------------------------------------
    def _record(self) -> bytes:
        now = time.time()
        record = {
            "owner": self.owner,
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "pids": pid_space(),
            "renewed": now,
            "expires": now + self.lease,
        }
        return json.dumps(record).encode()

    def _raw(self, path: str) -> bytes | None:
        """The bytes at ``path``, ``None`` if there is none; raises if it cannot be read."""
        try:
            return bytes(self.fs.cat_file(path))
        except FileNotFoundError:
            return None

    def _read(self, path: str) -> dict[str, Any] | None:
        """The record at ``path`` (``None`` if there is none); one that cannot be read or
        parsed reads as held for one more poll, so a waiter looks again rather than
        breaking it (:meth:`acquire` breaks one that stays so for a whole lease)."""
        try:
            raw = self._raw(path)
        except OSError:
            return _UNREADABLE | {"expires": time.time() + self.poll}
        if raw is None:
            return None
        return parse_record(raw) or _UNREADABLE | {"expires": time.time() + self.poll}

    def _read_strict(self, path: str) -> dict[str, Any] | None:
        """The record at ``path``, ``None`` if there is none; raises if it cannot be read."""
        raw = self._raw(path)
        if raw is None:
            return None
        record = parse_record(raw)
        if record is None:
            raise ValueError(f"{path} holds no lease record: {raw[:60]!r}")
        return record

    def _create(self, path: str, data: bytes) -> bool:
        """Write ``path`` only if it does not exist, atomically; whether it was written.

        On a local folder the record is written whole under a temporary name first and then
        hard-linked to ``path`` (which fails if ``path`` exists), so a process killed at any
        moment leaves either no lock or a complete one, never an empty file.
        """
        try:
            if self._local:  # fsspec's local "create" checks, then writes: not atomic
                tmp = f"{path}.{self.owner}.new"
                with open(tmp, "wb") as f:
                    f.write(data)
                try:
                    os.link(tmp, path)
                finally:
                    os.unlink(tmp)
            else:  # s3fs: a PUT with If-None-Match: *
                self.fs.pipe_file(path, data, mode="create")
            return True
        except FileExistsError:
            return False

    def _overwrite(self, path: str, data: bytes) -> None:
        """Replace ``path`` so that a reader sees the old or the new record, never a part."""
        if self._local:
            tmp = f"{path}.{self.owner}.tmp"
            with open(tmp, "wb") as f:
                f.write(data)
            os.replace(tmp, path)
        else:  # an object PUT is atomic
            self.fs.pipe_file(path, data)

    # -- acquire and release ---------------------------------------------------------------
    def acquire(self, timeout: float | None = None) -> None:
        """Hold the lock, waiting while a live holder has it; break it once it has expired.

        :raises LockTimeout: if ``timeout`` seconds pass first
        """
        self.fs.makedirs(self.path.rsplit("/", 1)[0], exist_ok=True)
        start, waited_for = time.monotonic(), None
        #: when each unparsable content of the lock file was first seen
        unparsable: dict[bytes, float] = {}
        while True:
            record = self._record()
            if self._create(self.path, record):
                self._expires = json.loads(record)["expires"]
                break
            try:
                raw = self._raw(self.path)
            except OSError:
                raw = b""
            if raw is None:  # released in between
                continue
            held = parse_record(raw)
            if held is None:  # empty, partial or not a lease record (an old, killed writer's)
                first = unparsable.setdefault(raw, time.monotonic())
                if time.monotonic() - first > self.lease:
                    log.warning("breaking %s: no lease record for %.0f s", self.path, self.lease)
                    self._break_raw(raw)
                    continue
                held = _UNREADABLE | {"expires": time.time() + self.poll}
            expired = time.time() > held["expires"]
            if expired or holder_gone(held):
                host, pid = held.get("host"), held.get("pid")
                what = "the expired lease" if expired else "the lease of a holder that is gone"
                log.warning("breaking %s on %s (holder %s pid %s)", what, self.path, host, pid)
                self._break(held)
                continue
            if held.get("owner") != waited_for:
                waited_for = held.get("owner")
                if self.on_wait is not None:
                    self.on_wait(held)
            if timeout is not None and time.monotonic() - start > timeout:
                raise LockTimeout(
                    f"{self.path} is held by {held.get('host')} pid {held.get('pid')} "
                    f"(lease renewed until {time.ctime(held['expires'])}); waited {timeout:g} s"
                )
            time.sleep(self.poll)
        self.lost = False
        self._stop.clear()
        self._renewer = threading.Thread(target=self._renew, name="posekit-lease", daemon=True)
        self._renewer.start()

    def _break(self, seen: dict[str, Any]) -> None:
        """Remove an expired lock, one breaker at a time (so no breaker removes a new lock)."""
        token = self.path + ".break"
        if not self._create(token, self._record()):
            other = self._read(token)
            if other is not None and time.time() > other["expires"]:  # a breaker that died
                self.fs.rm_file(token)
            time.sleep(self.poll)
            return
        try:
            if self._read(self.path) == seen:
                self.fs.rm_file(self.path)
        finally:
            self.fs.rm_file(token)

    def _break_raw(self, seen: bytes) -> None:
        """Remove a lock file that held ``seen`` (no lease record) for a whole lease."""
        token = self.path + ".break"
        if not self._create(token, self._record()):
            time.sleep(self.poll)
            return
        try:
            if self._raw(self.path) == seen:
                self.fs.rm_file(self.path)
        finally:
            self.fs.rm_file(token)

    def _renew(self) -> None:
        """Renew every third of a lease until released; give up once the lease is lost.

        A renewal that fails (the store out of reach) is retried on the next beat: the lease
        still runs until the last record written expires. Past that, another run may have
        broken it, so the holder counts it lost even if the store comes back.
        """
        while not self._stop.wait(self.lease / 3):
            try:
                held = self._read_strict(self.path)  # a failed read is retried, not "lost"
                if held is None or held.get("owner") != self.owner:
                    holder = None if held is None else held.get("host")
                    log.error("lost the lease on %s (now held by %s)", self.path, holder)
                    self.lost = True
                    return
                record = self._record()
                self._overwrite(self.path, record)
                self._expires = json.loads(record)["expires"]
            except Exception as exc:  # noqa: BLE001 - any failure to renew is retried
                if time.time() > self._expires:
                    message = "lost the lease on %s: renewals failed for a whole lease (%s)"
                    log.error(message, self.path, exc)
                    self.lost = True
                    return
                log.warning("renewing the lease on %s failed, retrying: %s", self.path, exc)

    def ensure_held(self) -> None:
        """Raise :class:`LeaseLost` unless this holder still has the lease.

        Call it right before writing what the lease protects: the lock file must still name
        this holder, with the record it last wrote not yet expired (past its expiry another
        run may break the lease at any moment), and no renewal may have found it lost.
        """
        try:
            held = self._read_strict(self.path)
        except (ValueError, OSError) as exc:  # cannot tell: assume the worst
            raise LeaseLost(f"the lease on {self.path} cannot be confirmed: {exc}") from exc
        if self.lost or held is None or held.get("owner") != self.owner:
            now = "nobody" if held is None else f"{held.get('host')} pid {held.get('pid')}"
            raise LeaseLost(f"the lease on {self.path} was lost (now held by {now})")
        if time.time() >= min(self._expires, held.get("expires", 0.0)):
            raise LeaseLost(
                f"the lease on {self.path} expired at {time.ctime(self._expires)} "
                "without a renewal; another run may have taken it over"
            )

    def release(self) -> None:
        self._stop.set()
        if self._renewer is not None:
            self._renewer.join()
            self._renewer = None
        held = self._read(self.path)
        if held is not None and held.get("owner") == self.owner:
            self.fs.rm_file(self.path)

    def __enter__(self) -> LeaseLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
