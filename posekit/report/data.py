"""What the report reads from the store, once: experts, references, sweeps, cells, the
training nodes' learning curves, the experts' selection evaluations and every input's
manifest (for the report's provenance).

Every read goes through the :class:`~posekit.store.ArtifactStore` API. A cell or an
expert-side artifact the store lacks is kept with why: the failure the store recorded for it
(:meth:`~posekit.store.ArtifactStore.failure`, and for training, whose keys the report's
inputs do not hold, :meth:`~posekit.store.ArtifactStore.failures` by node name), a missing
upstream artifact, or "not run yet". A file the store's artifacts predate (a learning curve,
an expert's ``selection.parquet``) is simply absent.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import pandas as pd

from posekit.evaluation import METRICS
from posekit.params import ReportParams
from posekit.report.aggregate import KEY
from posekit.store import ArtifactStore

__all__ = [
    "StudyData",
    "load_study",
    "pick_cell",
    "reference_track",
    "episode_track",
    "ALIGN_COLUMNS",
    "Provenance",
]

#: the alignment columns a cell row carries
ALIGN_COLUMNS = ("spearman", "pearson", "kendall", "mean_clean", "mean_corrupted", "n_steps")
Record = dict[str, str]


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

    :param params: the report node's parameters (:class:`posekit.params.ReportParams`)
    :param inputs: the report node's input keys by role
    :param experts: per env: env, source, budget, status, reason and the reference summary
    :param cells: one row per cell (the ``cells`` table)
    :param episodes: the evaluation episodes of complete cells
    :param sweep: every env's sweep rows
    :param problems: missing expert-side artifacts: what and why
    :param curves: the training cells' learning curves (``label``, ``group``, ``env``,
        ``condition``, ``seed``, then ``iteration``, ``timesteps`` and SB3's logger keys)
    :param expert_curves: the experts' learning curves (``env``, then the same columns)
    :param selection: the experts' selection evaluations (``env``, ``timesteps``,
        ``mean_return``, ``mean_length``, ``min_length``, ``selected``...), where they exist
    :param provenance: what the input manifests say (:class:`Provenance`)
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

    @property
    def envs(self) -> list[str]:
        return [e["env"] for e in self.experts]

    @property
    def conditions(self) -> list[str]:
        return list(dict.fromkeys(self.cells["condition"]))

    def ok(self) -> pd.DataFrame:
        return self.cells[self.cells["status"] == "ok"]


def _failure_text(record: Record | None) -> str | None:
    return None if record is None else f"{record['stage']} failed: {record['error']}"


def _upstream_reason(inputs: dict[str, str], store: ArtifactStore, env: str) -> str | None:
    for stage, role in (("reference", f"reference/{env}"), ("expert", f"expert/{env}")):
        key = inputs.get(role)
        if key is not None and not store.exists(stage, key):
            reason = _failure_text(store.failure(stage, key))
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
        recorded.append(store.failure("align", al_key))
    if not have_ev:
        train_key = inputs[f"train/{label}"]
        recorded.append(store.failure("evaluate", ev_key))
        if not store.exists("train", train_key):
            recorded.append(store.failure("train", train_key))
    for record in recorded:
        if record is not None:
            return "failed", _failure_text(record) or ""
    upstream = _upstream_reason(inputs, store, env)
    if upstream:
        return "failed" if "failed" in upstream else "missing", upstream
    absent = [s for s, have in (("evaluate", have_ev), ("align", have_al)) if not have]
    return "missing", f"no {' or '.join(absent)} artifact and no recorded failure (not run yet?)"


def _load_cells(
    params: ReportParams, inputs: dict[str, str], store: ArtifactStore
) -> tuple[pd.DataFrame, pd.DataFrame]:
    rows, episodes = [], []
    for entry in params.cells:
        fields = {k: getattr(entry, k) for k in ("label", *KEY, "seed", "budget")}
        status, reason = _cell_status(entry.label, entry.env, inputs, store)
        row: dict[str, Any] = fields | {"status": status, "reason": reason, "n_episodes": 0}
        row |= {m: float("nan") for m in (*METRICS, *ALIGN_COLUMNS)}
        ev_key, al_key = inputs[f"evaluate/{entry.label}"], inputs[f"align/{entry.label}"]
        if store.exists("evaluate", ev_key):
            ev = store.read_table("evaluate", ev_key, "episodes")
            row |= {m: float(ev[m].mean()) for m in METRICS} | {"n_episodes": len(ev)}
            if status == "ok":
                episodes.append(ev.assign(**{k: fields[k] for k in (*KEY, "seed")}))
        if store.exists("align", al_key):
            al = store.read_table("align", al_key, "alignment").iloc[0]
            row |= {m: float(al[m]) for m in ALIGN_COLUMNS}
        rows.append(row)
    columns = ["label", *KEY, "seed", "budget", "status", "reason", "n_episodes"]
    cells = pd.DataFrame(rows, columns=[*columns, *METRICS, *ALIGN_COLUMNS])
    cells = cells.astype({m: float for m in (*METRICS, *ALIGN_COLUMNS)})
    order = [*KEY, "seed", "episode"]
    if not episodes:
        return cells, pd.DataFrame(columns=[*order, "eval_seed", *METRICS])
    eps = pd.concat(episodes, ignore_index=True)
    return cells, eps[[*order, *[c for c in eps.columns if c not in order]]]


def _load_experts(
    params: ReportParams, inputs: dict[str, str], store: ArtifactStore
) -> tuple[list[dict[str, Any]], pd.DataFrame, list[dict[str, str]]]:
    experts, sweeps, problems = [], [], []
    for entry in params.experts:
        env = entry.env
        row = {"env": env, "source": entry.source, "budget": entry.budget}
        row |= {"status": "ok", "reason": "", "expert_summary": {}}
        expert_key = inputs.get(f"expert/{env}")
        expert = None if expert_key is None else store.manifest("expert", expert_key)
        if expert is not None:
            row["expert_summary"] = expert.summary
        ref_key = inputs[f"reference/{env}"]
        manifest = store.manifest("reference", ref_key)
        if manifest is None:
            reason = (
                _failure_text(store.failure("reference", ref_key))
                or _upstream_reason(inputs, store, env)
                or "no reference artifact"
            )
            row |= {"status": "missing", "reason": reason}
            problems.append({"what": f"reference {env}", "reason": reason})
        else:
            row["summary"] = manifest.summary
            row["keypoints_key"] = ref_key
        experts.append(row)
        sweep_key = inputs[f"sweep/{env}"]
        if store.exists("sweep", sweep_key):
            sweeps.append(store.read_table("sweep", sweep_key, "sweep"))
        else:
            expert_eval = inputs[f"evaluate/{env} | expert"]
            reason = (
                _failure_text(store.failure("sweep", sweep_key))
                or _failure_text(store.failure("evaluate", expert_eval))
                or _upstream_reason(inputs, store, env)
                or "no sweep artifact"
            )
            problems.append({"what": f"sweep {env}", "reason": reason})
    columns = ["env", "rule", "p", "seed", "spearman"]
    sweep = pd.concat(sweeps, ignore_index=True) if sweeps else pd.DataFrame(columns=columns)
    return experts, sweep, problems


def _curve(store: ArtifactStore, stage: str, key: str | None) -> pd.DataFrame | None:
    """The node's ``learning_curve`` table, None if the artifact or the file is absent."""
    manifest = None if key is None else store.manifest(stage, key)
    if manifest is None or "learning_curve.parquet" not in manifest.files:
        return None
    return store.read_table(stage, key, "learning_curve")


def _load_curves(
    params: ReportParams, inputs: dict[str, str], store: ArtifactStore
) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Every cell's and expert's learning curve and the experts' selection evaluations."""
    cells, experts, selections = [], [], []
    for entry in params.cells:
        curve = _curve(store, "train", inputs.get(f"train/{entry.label}"))
        if curve is not None and len(curve):
            fields = {k: getattr(entry, k) for k in ("label", *KEY, "seed")}
            cells.append(curve.assign(**fields))
    for entry in params.experts:
        key = inputs.get(f"expert/{entry.env}")
        curve = _curve(store, "expert", key)
        if curve is not None and len(curve):
            experts.append(curve.assign(env=entry.env))
        manifest = None if key is None else store.manifest("expert", key)
        if manifest is not None and "selection.parquet" in manifest.files:
            selection = store.read_table("expert", key, "selection")
            scalar = [c for c in selection.columns if selection[c].dtype != object]
            selections.append(selection[scalar].assign(env=entry.env))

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


def load_study(params: ReportParams, inputs: dict[str, str], store: ArtifactStore) -> StudyData:
    """Read the report node's inputs from ``store``.

    :param params: the report node's parameters: ``experts`` and ``cells`` entries, ``study``,
        ``reference_length``, ``eval_episodes`` (:class:`posekit.params.ReportParams`)
    :param inputs: the report node's input keys by role (``evaluate/{label}``, ...)
    """
    experts, sweep, problems = _load_experts(params, inputs, store)
    cells, episodes = _load_cells(params, inputs, store)
    curves, expert_curves, selection = _load_curves(params, inputs, store)
    return StudyData(
        params,
        inputs,
        store,
        experts,
        cells,
        episodes,
        sweep,
        problems,
        curves,
        expert_curves,
        selection,
        _provenance(inputs, store),
    )


def pick_cell(data: StudyData, env: str, condition: str, groups: list[str]) -> pd.Series | None:
    """The complete cell of ``env`` and ``condition`` in the first of ``groups`` that has
    one, lowest seed first; None if no group has one."""
    cells = data.cells
    for group in groups:
        found = cells[
            (cells["env"] == env)
            & (cells["condition"] == condition)
            & (cells["group"] == group)
            & (cells["status"] == "ok")
        ]
        if len(found):
            return found.sort_values("seed", kind="stable").iloc[0]
    return None


def reference_track(
    data: StudyData, env: str, keypoints: list[str]
) -> tuple[pd.DataFrame | None, str]:
    """The reference's ``keypoint``, ``frame``, ``x``, ``z`` rows of ``keypoints`` (None
    without a reference), and the name of the root body the keypoints are relative to."""
    key = data.inputs[f"reference/{env}"]
    if not data.store.exists("reference", key):
        return None, "root"
    frames = data.store.read_table("reference", key, "keypoints")
    root = str(frames["keypoint"].iloc[0])  # keypoints are root-relative, root first
    chosen = frames[frames["keypoint"].isin(keypoints)]
    return chosen.sort_values(["keypoint", "frame"], kind="stable"), root


def episode_track(data: StudyData, label: str, keypoints: list[str]) -> pd.DataFrame:
    """``keypoint``, ``step``, ``x``, ``z`` rows of ``keypoints`` in the first evaluation
    episode of cell ``label``."""
    kp = data.store.read_table("evaluate", data.inputs[f"evaluate/{label}"], "keypoints")
    chosen = kp[(kp["episode"] == 0) & kp["keypoint"].isin(keypoints)]
    return chosen.sort_values(["keypoint", "step"], kind="stable")
