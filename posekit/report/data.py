"""What the report reads from the store, once: experts, references (and their frames, for
the distance), sweeps, cells (with every evaluation's states, for each episode's distance and
fall), the training nodes' learning curves, the experts' selection evaluations, the clips the
study rendered (their manifests and the evaluated episode's states) and every input's manifest
(for the report's provenance).

Every read goes through the :class:`~posekit.pipeline.store.ArtifactStore` API, and every file
read is one its stage declares (:class:`~posekit.pipeline.stages.Output`: the catalog of what
each stage's artifact holds). A cell or an
expert-side artifact the store lacks is kept with why: the failure the store recorded for it
(:meth:`~posekit.pipeline.store.ArtifactStore.failure`, and for training, whose keys the report's
inputs do not hold, :meth:`~posekit.pipeline.store.ArtifactStore.failures` by node name), a missing
upstream artifact, or "not run yet". A file the store's artifacts predate (a learning curve,
an expert's ``selection.parquet``) is simply absent.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import pandas as pd

from posekit.condition import Condition
from posekit.evaluation import METRICS, OUTCOMES, episode_outcomes
from posekit.pipeline.params import CellEntry, ReportParams
from posekit.pipeline.records import failure_reason
from posekit.pipeline.stages import align as align_stage
from posekit.pipeline.stages import detect as detect_stage
from posekit.pipeline.stages import evaluate as evaluate_stage
from posekit.pipeline.stages import expert as expert_stage
from posekit.pipeline.stages import reference as reference_stage
from posekit.pipeline.stages import sweep as sweep_stage
from posekit.pipeline.stages import train as train_stage
from posekit.pipeline.stages.base import Output
from posekit.pipeline.store import ArtifactStore, VerifiedStore
from posekit.report.aggregate import KEY
from posekit.report.clips import Video, load_videos

__all__ = [
    "StudyData",
    "load_study",
    "ALIGN_COLUMNS",
    "Provenance",
]

#: the alignment columns a cell row carries
ALIGN_COLUMNS = ("spearman", "pearson", "kendall", "mean_clean", "mean_corrupted", "n_steps")
#: a cell's evaluation metrics: its means over its episodes (``distance`` from its states)
CELL_METRICS = (*METRICS, "distance")


@dataclass(frozen=True)
class Provenance:
    """What the input artifacts' manifests say of how the study was computed.

    :param newest: the newest ``created`` of the input manifests (ISO 8601), "" if none
    :param compute_s: the sum of their ``duration_s``
    :param found: how many of the report's inputs have a manifest
    :param inputs: how many inputs the report has
    """

    newest: str
    compute_s: float
    found: int
    inputs: int


@dataclass
class StudyData:
    """What the report reads from the store, once.

    :param params: the report node's parameters (:class:`posekit.pipeline.params.ReportParams`)
    :param inputs: the report node's input keys by role
    :param experts: per env: env, source, budget, status, reason, the reference summary and
        the reference's ``distance`` (m, NaN if unknown)
    :param cells: one row per cell (the ``cells`` table): the means over its episodes of
        :data:`CELL_METRICS`, ``falls`` (how many of its ``n_episodes`` fell; NA where there
        is no evaluation or it kept no states) and the alignment columns
    :param episodes: the evaluation episodes of complete cells, with each one's ``distance``
        and ``fell`` (:func:`posekit.evaluation.episode_outcomes`)
    :param sweep: every env's sweep rows
    :param problems: missing expert-side artifacts: what and why
    :param curves: the training cells' learning curves (``label``, ``group``, ``env``,
        ``condition``, ``seed``, then ``iteration``, ``timesteps`` and SB3's logger keys)
    :param expert_curves: the experts' learning curves (``env``, then the same columns)
    :param selection: the experts' selection evaluations (``env``, ``timesteps``,
        ``mean_return``, ``mean_length``, ``min_length``, ``selected``...), where they exist
    :param provenance: what the input manifests say (:class:`Provenance`)
    :param videos: the study's clips (:class:`~posekit.report.clips.Video`), by env in the
        study's order, then in the order of ``params.clips``; empty for a study without clips
    :param detectors: per env with a detect node whose artifact exists, its tables by name
        (those of :data:`posekit.pipeline.stages.detect.TABLES` but the raw per-frame ones:
        ``track``, ``keypoints``, ``bursts``, ``swaps``, ``pitch``, ``confidence``,
        ``summary``, ``fitted``, ``alignment``); empty for a study without ``detector:``
    """

    params: ReportParams
    inputs: dict[str, str]
    store: ArtifactStore
    experts: list[dict[str, Any]]
    cells: pd.DataFrame
    episodes: pd.DataFrame
    sweep: pd.DataFrame
    problems: list[dict[str, str]]
    curves: pd.DataFrame
    expert_curves: pd.DataFrame
    selection: pd.DataFrame
    provenance: Provenance
    videos: list[Video] = field(default_factory=list)
    detectors: dict[str, dict[str, pd.DataFrame]] = field(default_factory=dict)

    @property
    def envs(self) -> list[str]:
        return [e["env"] for e in self.experts if not e.get("other")]

    @property
    def conditions(self) -> list[Condition]:
        """The study's training conditions, once each, in the order of its cells."""
        return list({c.condition.text(): c.condition for c in self.params.cells}.values())

    def ok(self) -> pd.DataFrame:
        return self.cells[self.cells["status"] == "ok"]


def _upstream_reason(inputs: dict[str, str], store: ArtifactStore, env: str) -> str | None:
    for stage, role in (("reference", f"reference/{env}"), ("expert", f"expert/{env}")):
        key = inputs.get(role)
        if key is not None and not store.exists(stage, key):
            reason = failure_reason(store, stage, key)
            return f"{stage} of {env} is missing" + (f" ({reason})" if reason else "")
    return None


def _cell_status(
    label: str, env: str, inputs: dict[str, str], store: ArtifactStore
) -> tuple[str, str]:
    """``ok``, ``failed`` or ``missing``, and why."""
    ev_key, al_key = inputs[f"evaluate/{label}"], inputs[f"align/{label}"]
    have_ev, have_al = store.exists("evaluate", ev_key), store.exists("align", al_key)
    if have_ev and have_al:
        return "ok", ""
    recorded = []
    if not have_al:
        recorded.append(failure_reason(store, "align", al_key))
    if not have_ev:
        train_key = inputs[f"train/{label}"]
        recorded.append(failure_reason(store, "evaluate", ev_key))
        if not store.exists("train", train_key):
            recorded.append(failure_reason(store, "train", train_key))
    for reason in recorded:
        if reason is not None:
            return "failed", reason
    upstream = _upstream_reason(inputs, store, env)
    if upstream:
        return "failed" if "failed" in upstream else "missing", upstream
    absent = [s for s, have in (("evaluate", have_ev), ("align", have_al)) if not have]
    return "missing", f"no {' or '.join(absent)} artifact and no recorded failure (not run yet?)"


def _entry_fields(entry: CellEntry, names: tuple[str, ...]) -> dict[str, Any]:
    """A cell entry's fields as table values: its condition as the text the tables show."""
    fields = {k: getattr(entry, k) for k in names}
    if "condition" in fields:
        fields["condition"] = entry.condition.text()
    return fields


def _load_cells(
    params: ReportParams, inputs: dict[str, str], store: ArtifactStore
) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, pd.DataFrame]]:
    """The cells table, the episodes of its complete cells, and every evaluated cell's
    episodes by label (a clip's caption needs them whatever its cell's status)."""
    rows, episodes, evaluated = [], [], {}
    for entry in params.cells:
        fields = _entry_fields(entry, ("label", *KEY, "seed", "budget", "expert_seed"))
        tag = (
            entry.env
            if entry.expert_seed is None
            else f"{entry.env} | expert seed {entry.expert_seed}"
        )
        status, reason = _cell_status(entry.label, tag, inputs, store)
        row: dict[str, Any] = fields | {"status": status, "reason": reason, "n_episodes": 0}
        row |= {"falls": pd.NA} | {m: float("nan") for m in (*CELL_METRICS, *ALIGN_COLUMNS)}
        ev_key, al_key = inputs[f"evaluate/{entry.label}"], inputs[f"align/{entry.label}"]
        if store.exists("evaluate", ev_key):
            ev = _with_outcomes(store, ev_key, evaluate_stage.EPISODES.read(store, ev_key))
            evaluated[entry.label] = ev
            row |= {m: float(ev[m].mean()) for m in CELL_METRICS} | {"n_episodes": len(ev)}
            if ev["fell"].notna().all():
                row["falls"] = int(ev["fell"].sum())
            if status == "ok":
                episodes.append(ev.assign(**{k: fields[k] for k in (*KEY, "seed")}))
        if store.exists("align", al_key):
            al = align_stage.ALIGNMENT.read(store, al_key).iloc[0]
            row |= {m: float(al[m]) for m in ALIGN_COLUMNS}
        rows.append(row)
    columns = [
        "label",
        *KEY,
        "seed",
        "budget",
        "expert_seed",
        "status",
        "reason",
        "n_episodes",
        "falls",
    ]
    cells = pd.DataFrame(rows, columns=[*columns, *CELL_METRICS, *ALIGN_COLUMNS])
    types: dict[str, Any] = {m: float for m in (*CELL_METRICS, *ALIGN_COLUMNS)}
    cells = cells.astype(types | {"falls": "Int64", "expert_seed": "Int64"})
    order = [*KEY, "seed", "episode"]
    if not episodes:
        return cells, pd.DataFrame(columns=[*order, "eval_seed", *METRICS, *OUTCOMES]), evaluated
    eps = pd.concat(episodes, ignore_index=True)
    return cells, eps[[*order, *[c for c in eps.columns if c not in order]]], evaluated


def _with_outcomes(store: ArtifactStore, key: str, episodes: pd.DataFrame) -> pd.DataFrame:
    """``episodes`` of evaluation ``key`` with each one's ``distance`` and ``fell``
    (:func:`posekit.evaluation.episode_outcomes`); NaN and NA where it kept no states."""
    manifest = store.manifest("evaluate", key)
    if manifest is None or not evaluate_stage.STATES.held_by(manifest.files):
        unknown = pd.array([pd.NA] * len(episodes), dtype="boolean")
        return episodes.assign(distance=float("nan"), fell=unknown)
    outcomes = episode_outcomes(evaluate_stage.STATES.read(store, key))
    merged = episodes.merge(outcomes, on="episode", how="left")
    return merged.astype({"fell": "boolean"})


def _reference_distance(store: ArtifactStore, key: str, files: list[str]) -> float:
    """The root's displacement along x over the reference's frames (m; NaN without them)."""
    if not reference_stage.FRAMES.held_by(files):
        return float("nan")
    frames = reference_stage.FRAMES.read(store, key)
    if "qpos_0" not in frames.columns or not len(frames):
        return float("nan")
    return float(frames["qpos_0"].iloc[-1] - frames["qpos_0"].iloc[0])


def _load_experts(
    params: ReportParams, inputs: dict[str, str], store: ArtifactStore
) -> tuple[list[dict[str, Any]], pd.DataFrame, list[dict[str, str]]]:
    experts, sweeps, problems = [], [], []
    for entry in params.experts:
        env, tag = entry.env, entry.tag
        row: dict[str, Any] = {"env": env, "source": entry.source, "budget": entry.budget}
        row |= {"expert_seed": entry.seed, "other": entry.other, "algo": entry.algo}
        row |= {"deviation": entry.deviation}
        row |= {"status": "ok", "reason": "", "expert_summary": {}, "distance": float("nan")}
        expert_key = inputs.get(f"expert/{tag}")
        expert = None if expert_key is None else store.manifest("expert", expert_key)
        if expert is not None:
            row["expert_summary"] = expert.summary
            row["expert_params"] = expert.data.get("params", {})
        ref_key = inputs[f"reference/{tag}"]
        manifest = store.manifest("reference", ref_key)
        if manifest is None:
            reason = (
                failure_reason(store, "reference", ref_key)
                or _upstream_reason(inputs, store, tag)
                or "no reference artifact"
            )
            row |= {"status": "missing", "reason": reason}
            problems.append({"what": f"reference {tag}", "reason": reason})
        else:
            row["summary"] = manifest.summary
            row["keypoints_key"] = ref_key
            row["distance"] = _reference_distance(store, ref_key, list(manifest.files))
        experts.append(row)
        if entry.other:  # another expert of the env: no sweep of its own
            continue
        sweep_key = inputs[f"sweep/{env}"]
        if store.exists("sweep", sweep_key):
            sweeps.append(sweep_stage.SWEEP.read(store, sweep_key))
        else:
            expert_eval = inputs[f"evaluate/{env} | expert"]
            reason = (
                failure_reason(store, "sweep", sweep_key)
                or failure_reason(store, "evaluate", expert_eval)
                or _upstream_reason(inputs, store, env)
                or "no sweep artifact"
            )
            problems.append({"what": f"sweep {env}", "reason": reason})
    columns = ["env", "rule", "p", "seed", "spearman"]
    sweep = pd.concat(sweeps, ignore_index=True) if sweeps else pd.DataFrame(columns=columns)
    return experts, sweep, problems


def _curve(store: ArtifactStore, curve: Output, key: str | None) -> pd.DataFrame | None:
    """The node's ``curve`` (its stage's learning curve), None if the artifact or the file is
    absent."""
    if key is None:
        return None
    manifest = store.manifest(curve.stage, key)
    if manifest is None or not curve.held_by(manifest.files):
        return None
    return curve.read(store, key)


def _load_curves(
    params: ReportParams, inputs: dict[str, str], store: ArtifactStore
) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Every cell's and expert's learning curve and the experts' selection evaluations."""
    cells, experts, selections = [], [], []
    for entry in params.cells:
        curve = _curve(store, train_stage.LEARNING_CURVE, inputs.get(f"train/{entry.label}"))
        if curve is not None and len(curve):
            fields = _entry_fields(entry, ("label", *KEY, "seed"))
            cells.append(curve.assign(**fields))
    for expert in (e for e in params.experts if not e.other):
        key = inputs.get(f"expert/{expert.env}")
        curve = _curve(store, expert_stage.LEARNING_CURVE, key)
        if curve is not None and len(curve):
            experts.append(curve.assign(env=expert.env))
        manifest = None if key is None else store.manifest("expert", key)
        held = manifest is not None and expert_stage.SELECTION.held_by(manifest.files)
        if key is not None and held:
            selection = expert_stage.SELECTION.read(store, key)
            scalar = [c for c in selection.columns if selection[c].dtype != object]
            selections.append(selection[scalar].assign(env=expert.env))

    def frame(parts: list[pd.DataFrame], first: list[str]) -> pd.DataFrame:
        if not parts:
            return pd.DataFrame(columns=[*first, "timesteps"])
        out = pd.concat(parts, ignore_index=True)
        return out[[*first, *[c for c in out.columns if c not in first]]]

    return (
        frame(cells, ["label", *KEY, "seed"]),
        frame(experts, ["env"]),
        frame(selections, ["env"]),
    )


def _provenance(inputs: dict[str, str], store: ArtifactStore) -> Provenance:
    """The newest creation time and summed duration of the inputs' manifests."""
    created, total, found = [], 0.0, 0
    for role, key in sorted(inputs.items()):
        manifest = store.manifest(role.split("/", 1)[0], key)
        if manifest is None:
            continue
        found += 1
        total += float(manifest.data.get("duration_s") or 0.0)
        if manifest.data.get("created"):
            created.append(str(manifest.data["created"]))
    newest = max(created, key=_instant) if created else ""
    return Provenance(newest, total, found, len(inputs))


def _instant(text: str) -> datetime:
    when = datetime.fromisoformat(text)
    return when if when.tzinfo else when.replace(tzinfo=UTC)


def _load_detectors(
    params: ReportParams, inputs: dict[str, str], store: ArtifactStore
) -> tuple[dict[str, dict[str, pd.DataFrame]], list[dict[str, str]]]:
    """Each env's detect tables, and a problem for each detect artifact the store lacks."""
    detectors: dict[str, dict[str, pd.DataFrame]] = {}
    problems = []
    for env in params.detectors:
        key = inputs.get(f"detect/{env}")
        manifest = None if key is None else store.manifest("detect", key)
        if key is None or manifest is None:
            recorded = failure_reason(store, "detect", key) if key else None
            reason = recorded or "no detect artifact (not run yet?)"
            problems.append({"what": f"detect {env}", "reason": reason})
            continue
        detectors[env] = {
            name: table.read(store, key)
            for name, table in detect_stage.TABLES.items()
            if not table.raw and table.held_by(manifest.files)
        }
    return detectors, problems


def load_study(params: ReportParams, inputs: dict[str, str], store: ArtifactStore) -> StudyData:
    """Read the report node's inputs from ``store``.

    :param params: the report node's parameters: ``experts`` and ``cells`` entries, ``study``,
        ``reference_length``, ``eval_episodes`` (:class:`posekit.pipeline.params.ReportParams`)
    :param inputs: the report node's input keys by role (``evaluate/{label}``, ...)
    """
    store = store if isinstance(store, VerifiedStore) else VerifiedStore(store)
    experts, sweep, problems = _load_experts(params, inputs, store)
    cells, episodes, evaluated = _load_cells(params, inputs, store)
    curves, expert_curves, selection = _load_curves(params, inputs, store)
    videos = load_videos(params, inputs, store, cells, evaluated)
    detectors, missing = _load_detectors(params, inputs, store)
    return StudyData(
        params,
        inputs,
        store,
        experts,
        cells,
        episodes,
        sweep,
        problems + missing + store.damaged(),
        curves,
        expert_curves,
        selection,
        _provenance(inputs, store),
        videos,
        detectors,
    )
