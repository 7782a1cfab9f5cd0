"""Where a study stands, read from its store alone: no Prefect server, any machine.

``posekit status`` runs this. For every node of the plan it reads what the store holds of it
and says which state it is in:

- ``done``: its artifact is committed, and the latest run of the study (its run record,
  :meth:`ArtifactStore.record_run`) set out to compute it; a node that was committed before
  that run (or with no run record at all) is ``cached`` and not listed;
- ``running``: a live lease (:mod:`posekit.pipeline.lock`) is on its key; a training node says how
far it is, from its progress record (when the lease holder wrote it) or its latest checkpoint;
- ``interrupted``: not committed, no live lease, but a progress record, an expired lease or a
  checkpoint says a run was computing it and stopped (killed, or its machine went away): "at
  N of the budget, resumes from the checkpoint at M";
- ``failed``: the compute raised; its failure record holds the error;
- ``waiting``: nothing of it yet.

The study's share done is counted two ways: by training steps (each training node weighs its
budget; a node not committed counts the steps a resume keeps) and by nodes. The ETA gives
each training node its steps left at its own rate (a running node's) or the median rate of
its kind (stage, env and an expert's learner, from the study's progress records; a kind not
measured yet at the median of all), shares that work over as many workers as train now (one
if none does), and waits at least for the longest chain of training nodes that wait on one
another (a Humanoid-v5 expert, then its cells).

Progress records are written by :class:`posekit.pipeline.progress.ProgressRecorder`. Checkpoints
of a remote store live on the machine that trained (:meth:`ArtifactStore.checkpoint_dir`): where
the folder is not here, the progress record's ``checkpoint`` (the newest one when the record was
written) says where a resume would start, on that machine.

Example:
    >>> import tempfile
    >>> from posekit.pipeline.loading import load_profile
    >>> from posekit.pipeline.plan import build_plan
    >>> from posekit.pipeline.store import ArtifactStore
    >>> status = study_status(build_plan(load_profile("smoke")), ArtifactStore(tempfile.mkdtemp()))
    >>> {n.state for n in status.nodes}, status.share_nodes
    ({'waiting'}, 0.0)
"""

from __future__ import annotations

import json
import math
import socket
import statistics
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

from posekit.pipeline.lock import holder_gone, parse_record
from posekit.pipeline.progress import latest_checkpoint_steps
from posekit.pipeline.store import ArtifactStore

if TYPE_CHECKING:
    from posekit.pipeline.plan import Node

__all__ = [
    "NodeStatus",
    "Estimate",
    "StudyStatus",
    "study_status",
    "format_duration",
]


#: the order states are listed in
STATES = ("running", "interrupted", "failed", "waiting", "done", "cached")


@dataclass(frozen=True)
class NodeStatus:
    """One node's state and what the store says of it.

    :param steps: training steps done (progress record or checkpoint), ``None`` if unknown
    :param checkpoint: the steps of the checkpoint a resume would start from
    :param checkpoint_host: where that checkpoint is, when it is not on this machine
    :param holder: the lease holder (``host pid N``) of a running or interrupted node
    :param inputs_waiting: stages of the inputs a waiting node still waits for
    """

    stage: str
    cell: str
    name: str
    key: str
    state: str
    budget: int | None = None
    steps: int | None = None
    checkpoint: int | None = None
    checkpoint_host: str | None = None
    steps_per_s: float | None = None
    updated: float | None = None
    holder: str | None = None
    error: str | None = None
    duration_s: float | None = None
    inputs_waiting: tuple[str, ...] = ()
    #: nodes of one kind train at about one rate: stage, env and (for an expert) learner
    kind: str | None = None

    @property
    def training(self) -> bool:
        return self.budget is not None

    @property
    def steps_kept(self) -> int:
        """Training steps that count as done: all of a committed node's, a running node's
        steps so far, and otherwise what a resume keeps (its checkpoint's)."""
        if self.budget is None:
            return 0
        if self.state in ("done", "cached"):
            return self.budget
        if self.state == "running":
            return min(self.budget, self.steps or 0)
        return min(self.budget, self.checkpoint or 0)

    def detail(self, now: float | None = None) -> str:
        """What the status line says after the node's state and name."""
        now = time.time() if now is None else now
        if self.state in ("done", "cached"):
            took = "" if self.duration_s is None else f"in {format_duration(self.duration_s)}"
            return f"{_steps(self.budget)} steps {took}".strip() if self.training else took
        parts = []
        if self.state == "running":
            if self.training:
                parts.append(f"{_fraction(self.steps, self.budget)} steps")
                if self.steps_per_s:
                    parts.append(f"{self.steps_per_s:,.0f} steps/s")
            if self.holder:
                parts.append(f"on {self.holder}")
            if self.updated is not None:
                parts.append(f"updated {format_duration(max(0.0, now - self.updated))} ago")
            return ", ".join(parts)
        if self.state in ("interrupted", "failed"):
            if self.state == "failed":
                parts.append(self.error or "failed")
            if self.training and self.steps is not None:
                parts.append(f"{self.state} at {_fraction(self.steps, self.budget)} steps")
            elif self.state == "interrupted" and self.holder:
                parts.append(f"its run ({self.holder}) stopped")
            if self.training:
                parts.append(self._resume())
            return ", ".join(parts)
        if self.inputs_waiting:
            return "waits for " + ", ".join(self.inputs_waiting)
        return "ready: its inputs are done"

    def _resume(self) -> str:
        rerun = "a rerun " if self.state == "failed" else ""
        if not self.checkpoint:
            return f"{rerun or 'a rerun '}starts over (no checkpoint)"
        where = f" if rerun on {self.checkpoint_host}" if self.checkpoint_host else ""
        return f"{rerun}resumes from the checkpoint at {_steps(self.checkpoint)}{where}"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self) | {"inputs_waiting": list(self.inputs_waiting)}


@dataclass(frozen=True)
class Estimate:
    """Time left: ``remaining`` training steps in ``seconds`` (``None``: unknown), which is
    ``rate`` steps/s overall: the study's effective rate, not one node's."""

    remaining: int
    rate: float | None
    seconds: float | None
    basis: str

    @property
    def headline(self) -> str:
        """The time left and the steps it is for, without the basis."""
        if self.remaining == 0:
            return "no training steps left"
        if self.seconds is None:
            return f"unknown: {_steps(self.remaining)} training steps left"
        return (
            f"{format_duration(self.seconds)}: {_steps(self.remaining)} training steps left "
            f"at {self.rate:,.0f} steps/s"
        )

    def __str__(self) -> str:
        return self.headline if self.remaining == 0 else f"{self.headline}, {self.basis}"


@dataclass(frozen=True)
class StudyStatus:
    """Every node of a study with its state, in plan order, and the study's totals."""

    study: str
    store: str
    nodes: list[NodeStatus]
    estimate: Estimate
    now: float
    run: dict[str, Any] | None = None
    counts: dict[str, int] = field(default_factory=dict)
    #: with no run of this config recorded: the latest run of each other study's config
    #: that set out to compute some of its nodes (a study run in parts, one config per part)
    parts: list[dict[str, Any]] = field(default_factory=list)

    @property
    def listed(self) -> list[NodeStatus]:
        """The nodes ``posekit status`` lists (every one but the cached), by state."""
        shown = [n for n in self.nodes if n.state != "cached"]
        return sorted(shown, key=lambda n: STATES.index(n.state))  # stable: plan order within

    @property
    def training_budget(self) -> int:
        return sum(n.budget or 0 for n in self.nodes)

    @property
    def training_done(self) -> int:
        return sum(n.steps_kept for n in self.nodes)

    @property
    def share_steps(self) -> float:
        """The share of the study's training steps done (1.0 for a study without training)."""
        total = self.training_budget
        return 1.0 if total == 0 else self.training_done / total

    @property
    def share_nodes(self) -> float:
        committed = sum(n.state in ("done", "cached") for n in self.nodes)
        return committed / len(self.nodes) if self.nodes else 1.0

    def render(self) -> str:
        """The text ``posekit status`` prints."""
        lines = [f"study {self.study}: {len(self.nodes)} nodes in {self.store}"]
        if self.run is not None:
            lines.append(_describe_run(self.run))
        keys = {n.key for n in self.nodes}
        for part in self.parts:
            mine = len(keys.intersection(part["to_run"]))
            label = f"run of {part.get('study', '?')} ({mine} of its nodes are this study's):"
            lines.append(_describe_run(part, label))
        listed = self.listed
        width = min(64, max((len(n.name) for n in listed), default=0))
        for n in listed:
            lines.append(f"  {n.state:<11} {n.name:<{width}}  {n.detail(self.now)}".rstrip())
        committed = sum(n.state in ("done", "cached") for n in self.nodes)
        cached = sum(n.state == "cached" for n in self.nodes)
        by_state = ", ".join(f"{self.counts[s]} {s}" for s in STATES if self.counts.get(s))
        lines.append(f"nodes: {by_state}")
        lines.append(
            f"done: {100 * self.share_steps:.0f}% of the study's "
            f"{_steps(self.training_budget)} training steps; {committed} of {len(self.nodes)} "
            f"nodes ({100 * self.share_nodes:.0f}%), "
            + (
                f"{cached} of them cached before the latest run"
                if self.run
                else f"{cached} of them cached before the latest run of each part"
                if self.parts
                else f"no run of this config of study {self.study} recorded in this store"
            )
        )
        lines.append(f"ETA: {self.estimate.headline}")
        if self.estimate.remaining:  # the basis, a clause a line
            lines += [f"  {clause}" for clause in self.estimate.basis.split("; ")]
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        return {
            "study": self.study,
            "store": self.store,
            "run": self.run,
            "parts": self.parts,
            "nodes": [n.to_dict() for n in self.nodes],
            "counts": self.counts,
            "training_steps": self.training_budget,
            "training_steps_done": self.training_done,
            "share_steps": self.share_steps,
            "share_nodes": self.share_nodes,
            "eta": asdict(self.estimate),
        }


def study_status(
    nodes: Sequence[Node], store: ArtifactStore, now: float | None = None
) -> StudyStatus:
    """The state of every node of ``nodes`` (a plan, its report last) in ``store``."""
    now = time.time() if now is None else now
    study = nodes[-1].cell if nodes and nodes[-1].stage == "report" else "study"
    run = _run_record(store.run_record(nodes[-1].key)) if nodes else None
    parts = [] if run or not nodes else _part_runs(store, study, {n.key for n in nodes})
    to_run = set(run["to_run"]) if run else {k for part in parts for k in part["to_run"]}
    stages = {n.stage for n in nodes}
    present = {stage: set(store.keys(stage)) for stage in stages}
    failures = {
        stage: {
            k: r if isinstance(r, dict) else {"error": "(an unreadable failure record)"}
            for k, r in store.failures(stage).items()
        }
        for stage in stages
    }
    progress = {
        stage: {
            key: clean
            for key, record in store.progress_records(stage).items()
            if (clean := _progress_record(record)) is not None
        }
        for stage in stages
    }
    out = []
    for node in nodes:
        committed = node.key in present[node.stage]
        out.append(
            _node_status(
                node,
                store,
                committed,
                node.key in to_run,
                failures[node.stage].get(node.key),
                progress[node.stage].get(node.key),
                present,
                now,
            )
        )
    counts = {s: sum(n.state == s for n in out) for s in STATES}
    estimate = _estimate(nodes, out, progress)
    return StudyStatus(study, store.url, out, estimate, now, run, counts, parts)


def _part_runs(store: ArtifactStore, study: str, keys: set[str]) -> list[dict[str, Any]]:
    """The runs of other studies that set out to compute some of ``keys``: a study run in
    parts, one config (and so one run record, its latest run) per part. A run of another
    config named ``study`` is an earlier version of this one, not a part of it."""
    parts = []
    for record in store.run_records().values():
        run = _run_record(record)
        if run is None or run.get("study") == study or not keys.intersection(run["to_run"]):
            continue
        parts.append(run)
    return sorted(parts, key=lambda r: (str(r.get("study", "?")), r["started"] or 0.0))


def _count(value: Any) -> int | None:
    """A non-negative whole number as a record holds one (an int, or an integral float, up
    to 2**53), or ``None`` for anything else."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    if not math.isfinite(value) or value < 0 or value > 2**53 or value != int(value):
        return None
    return int(value)


def _positive(value: Any) -> float | None:
    """A finite positive number, or ``None`` for anything else."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) and value > 0 else None


def _progress_record(record: Any) -> dict[str, Any] | None:
    """A progress record with only the fields status can use (``None`` if it is not an
    object or has no step count): a record is data from the store, written by another
    process or by hand."""
    if not isinstance(record, dict) or _count(record.get("steps")) is None:
        return None
    return record | {
        "steps": _count(record.get("steps")),
        "steps_per_s": _positive(record.get("steps_per_s")),
        "checkpoint": _count(record.get("checkpoint")),
        "updated": _positive(record.get("updated")),
    }


def _run_record(run: Any) -> dict[str, Any] | None:
    """A run record with a list of keys to run and a start time status can show (``None``
    if it is not an object)."""
    if not isinstance(run, dict):
        return None
    to_run = run.get("to_run")
    started = _positive(run.get("started"))
    try:
        datetime.fromtimestamp(started or 0.0, UTC)
    except (OverflowError, OSError, ValueError):
        started = None
    keys = [k for k in to_run if isinstance(k, str)] if isinstance(to_run, list) else []
    return run | {"to_run": keys, "started": started}


def _node_status(
    node: Node,
    store: ArtifactStore,
    committed: bool,
    in_run: bool,
    failure: dict[str, Any] | None,
    record: dict[str, Any] | None,
    present: dict[str, set[str]],
    now: float,
) -> NodeStatus:
    budget = getattr(node.params, "budget", None) if node.stage in ("expert", "train") else None
    base: dict[str, Any] = dict(
        stage=node.stage, cell=node.cell, name=node.name, key=node.key, budget=budget
    )
    if budget is not None:
        algo = getattr(node.params, "algo", None) if node.stage == "expert" else None
        env = getattr(node.params, "env", None)
        base["kind"] = " ".join(str(x) for x in (node.stage, env, algo) if x)
    if committed:
        readable = in_run and store.manifest_problem(node.stage, node.key) is None
        manifest = store.manifest(node.stage, node.key) if readable else None
        duration = None if manifest is None else manifest.data.get("duration_s")
        return NodeStatus(**base, state="done" if in_run else "cached", duration_s=duration)
    if record is not None and record.get("done"):  # of an artifact since removed
        record = None
    lease = store.lease_holder(node.stage, node.key)
    if lease is not None and parse_record(json.dumps(lease).encode()) is None:
        lease = None  # not a lease record
    expires = None if lease is None else _positive(lease.get("expires"))
    live = lease is not None and now <= (expires or 0.0) and not holder_gone(lease)
    holder = None if lease is None else f"{lease.get('host')} pid {lease.get('pid')}"
    if lease is not None and holder_gone(lease):
        holder = f"{holder}, no longer running"
    elif lease is None and store.has_lock(node.stage, node.key):
        holder = "a lock file with no lease record, taken over by the next run after a lease"
    checkpoint, checkpoint_host = None, None
    if budget is not None:
        checkpoint = latest_checkpoint_steps(store.checkpoint_dir(node.stage, node.key))
        if checkpoint is None and record is not None and record.get("checkpoint"):
            checkpoint = int(record["checkpoint"])
            if record.get("host") != socket.gethostname():
                checkpoint_host = record.get("host")
    state_fields: dict[str, Any] = {"checkpoint": checkpoint, "checkpoint_host": checkpoint_host}
    if live:
        assert lease is not None
        # the progress record counts if the lease holder wrote it (not an earlier, killed run)
        ident = (lease.get("host"), lease.get("pid"))
        own = (
            record
            if record is not None and (record.get("host"), record.get("pid")) == ident
            else None
        )
        return NodeStatus(
            **base,
            **state_fields,
            state="running",
            holder=holder,
            steps=checkpoint if own is None else int(own["steps"]),
            steps_per_s=None if own is None else own.get("steps_per_s"),
            updated=None if own is None else own.get("updated"),
        )
    steps = int(record["steps"]) if record is not None else checkpoint
    if steps is not None and checkpoint is not None:
        steps = max(steps, checkpoint)  # a progress record older than the newest checkpoint
    rate = None if record is None else record.get("steps_per_s")
    updated = None if record is None else record.get("updated")
    if failure is not None:
        lines = str(failure.get("error", "")).strip().splitlines()
        error = _shorten(lines[0] if lines else "failed")
        return NodeStatus(
            **base,
            **state_fields,
            state="failed",
            steps=steps,
            steps_per_s=rate,
            updated=updated,
            error=error,
        )
    if record is not None or holder is not None or checkpoint:
        return NodeStatus(
            **base,
            **state_fields,
            state="interrupted",
            steps=steps,
            steps_per_s=rate,
            updated=updated,
            holder=holder,
        )
    waiting = tuple(
        sorted(
            {up.stage for up in node.inputs.values() if up.key not in present.get(up.stage, set())}
        )
    )
    return NodeStatus(**base, state="waiting", inputs_waiting=waiting)


def _estimate(
    plan: Sequence[Node], nodes: list[NodeStatus], records: dict[str, dict[str, dict[str, Any]]]
) -> Estimate:
    """The time the training left takes: each node's steps left at its own rate (a running
    node's) or its kind's (the median of the kind's measured rates; a kind not measured yet at
    the median of all), shared over as many workers as train now (one if none does), and
    never less than the longest chain of training nodes that wait on one another."""
    remaining = sum((n.budget or 0) - n.steps_kept for n in nodes)
    if remaining == 0:
        return Estimate(0, None, 0.0, "")
    keys = {(n.stage, n.key): n for n in nodes if n.training}
    by_kind: dict[str, list[float]] = {}
    for stage, by_key in records.items():
        for key, record in by_key.items():
            status = keys.get((stage, key))
            if status is not None and status.kind and record.get("steps_per_s"):
                by_kind.setdefault(status.kind, []).append(float(record["steps_per_s"]))
    # a running node's rate is in its own progress record, counted above
    running = [n for n in nodes if n.state == "running" and n.training]
    measured = [rate for rates in by_kind.values() for rate in rates]
    if not measured:
        return Estimate(
            remaining, None, None, "no rate measured yet (no training node has reported one)"
        )
    fallback = statistics.median(measured)
    guessed = set()

    def seconds(n: NodeStatus) -> float:
        left = (n.budget or 0) - n.steps_kept
        if left <= 0:
            return 0.0
        if n.state == "running" and n.steps_per_s:
            return left / float(n.steps_per_s)
        rates = by_kind.get(n.kind or "")
        if not rates:
            guessed.add(n.kind)
        return left / (statistics.median(rates) if rates else fallback)

    if len(plan) != len(nodes):
        raise ValueError(f"{len(nodes)} node states for a plan of {len(plan)} nodes")
    own = [seconds(n) for n in nodes]
    workers = max(1, len(running))
    # the longest chain: a node starts once the training nodes it waits on are done (a
    # running node has started)
    index = {id(planned): i for i, planned in enumerate(plan)}
    chain = [0.0] * len(plan)
    for i, planned in enumerate(plan):
        ups = () if nodes[i].state == "running" else planned.inputs.values()
        before = [chain[index[id(up)]] for up in ups if id(up) in index]
        chain[i] = own[i] + max(before, default=0.0)
    longest = max(range(len(plan)), key=chain.__getitem__)
    total = max(sum(own) / workers, chain[longest])
    if running:
        basis = (
            f"assumes {workers} worker{'s stay' if workers > 1 else ' stays'} busy (as many as "
            "train now), each node at its own rate or its kind's measured one"
        )
    else:
        basis = "for one worker (nothing trains now), each node at its kind's measured rate"
    if guessed:
        basis += f" ({', '.join(sorted(k for k in guessed if k))} not measured yet: at the median)"
    if chain[longest] >= sum(own) / workers:
        basis += (
            f"; the longest chain of training, up to {nodes[longest].name}, "
            f"takes {format_duration(chain[longest])}"
        )
    basis += "; evaluation, alignment and the report not counted"
    return Estimate(remaining, remaining / total, total, basis)


def _describe_run(run: dict[str, Any], label: str = "latest run:") -> str:
    started = run.get("started")
    when = (
        datetime.fromtimestamp(float(started), UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
        if isinstance(started, int | float)
        else "?"
    )
    line = (
        f"{label} started {when} on {run.get('host', '?')} (pid {run.get('pid', '?')}), "
        f"{len(run.get('to_run', []))} nodes to compute"
    )
    if run.get("flow_run_url"):
        line += f"; flow run {run['flow_run_url']}"
    return line


def format_duration(seconds: float) -> str:
    """``45 s``, ``3 min 20 s``, ``2 h 05 min``, ``3 d 4 h``."""
    if not math.isfinite(seconds):
        return "forever"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    if s < 86400:
        return f"{s // 3600} h {s % 3600 // 60:02d} min"
    return f"{s // 86400} d {s % 86400 // 3600} h"


def _steps(n: int | None) -> str:
    return "?" if n is None else f"{n:,}"


def _fraction(steps: int | None, budget: int | None) -> str:
    if steps is None or not budget:
        return f"?/{_steps(budget)}"
    return f"{steps:,}/{budget:,} ({100 * steps / budget:.0f}%)"


def _shorten(text: str, limit: int = 200) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."
