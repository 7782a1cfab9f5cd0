"""Progress records: how far a node's training is, written to the store while it trains.

:class:`ProgressRecorder` is the ``on_progress`` hook that ``tasks/`` passes to
:func:`posekit.pipeline.execute.execute`; it writes ``{root}/.progress/{stage}/{key}.json``
(:meth:`posekit.pipeline.store.ArtifactStore.write_progress`), which ``posekit status``
(:mod:`posekit.pipeline.status`) reads without a server.

Example:
    >>> import tempfile
    >>> from posekit.pipeline.store import ArtifactStore
    >>> store = ArtifactStore(tempfile.mkdtemp())
    >>> hook = ProgressRecorder(store, "train", "k" * 24, "train cell", interval=0)
    >>> hook(128, 256, 64.0)["steps"], store.progress("train", "k" * 24)["budget"]
    (128, 256)
"""

from __future__ import annotations

import logging
import os
import re
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from posekit.pipeline.store import ArtifactStore

__all__ = ["PROGRESS_INTERVAL", "ProgressRecorder", "latest_checkpoint_steps"]

log = logging.getLogger(__name__)


#: seconds between two progress records of one node (the first and the last are always written)
PROGRESS_INTERVAL = float(os.environ.get("POSEKIT_PROGRESS_SECONDS", "5"))


#: a checkpoint's file name (:func:`posekit.checkpoint.checkpoint_path`), matched here without
#: importing posekit.checkpoint, which imports torch
_CHECKPOINT = re.compile(r"^checkpoint_(\d+)\.pt$")


def latest_checkpoint_steps(folder: Path) -> int | None:
    """The steps of the newest checkpoint in ``folder`` (``None``: none, or no folder)."""
    try:
        names = os.listdir(folder)
    except OSError:
        return None
    steps = [int(m.group(1)) for n in names if (m := _CHECKPOINT.match(n))]
    return max(steps) if steps else None


class ProgressRecorder:
    """An ``on_progress(steps_done, budget, steps_per_s)`` hook that keeps a node's progress
    record in the store, at most once every ``interval`` seconds (the first call and the one
    that reaches the budget are always written).

    A record is ``{stage, key, name, steps, budget, steps_per_s, updated, started, host, pid,
    checkpoint, resumed_from, done}``: ``updated`` and ``started`` are Unix times (this
    process's first record), ``checkpoint`` the steps of the newest checkpoint in
    ``checkpoints`` when it was written, ``resumed_from`` the steps a resumed run started
    at (the hook's first call of a resumed run has a rate of 0.0), ``done`` false until the
    artifact commits. A record that cannot be written is logged, never raised: training goes
    on without it.

    :returns: (from a call) the record written, or ``None`` if the call was throttled
    """

    def __init__(
        self,
        store: ArtifactStore,
        stage: str,
        key: str,
        name: str,
        *,
        checkpoints: Path | None = None,
        interval: float = PROGRESS_INTERVAL,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.store, self.stage, self.key, self.name = store, stage, key, name
        self.checkpoints, self.interval, self.clock = checkpoints, interval, clock
        self.record: dict[str, Any] | None = None
        self._last: float | None = None
        self._started = 0.0
        self._resumed_from = 0
        self._warned = False

    def __call__(self, steps: int, budget: int, steps_per_s: float) -> dict[str, Any] | None:
        now = self.clock()
        first = self._last is None
        if not first and steps < budget and now - self._last < self.interval:  # type: ignore[operator]
            return None
        wall = time.time()
        if first:
            self._started = wall
            self._resumed_from = int(steps) if steps > 0 and steps_per_s == 0.0 else 0
        record = {
            "stage": self.stage,
            "key": self.key,
            "name": self.name,
            "steps": int(steps),
            "budget": int(budget),
            "steps_per_s": round(float(steps_per_s), 3),
            "updated": wall,
            "started": self._started,
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "checkpoint": None
            if self.checkpoints is None
            else latest_checkpoint_steps(self.checkpoints),
            "resumed_from": self._resumed_from,
            "done": False,
        }
        self._last = now
        try:
            self.store.write_progress(self.stage, self.key, record)
        except Exception as exc:  # noqa: BLE001 - progress must never stop training
            if not self._warned:
                log.warning("%s: cannot write its progress record: %s", self.name, exc)
                self._warned = True
            return None
        self.record = record
        return record
