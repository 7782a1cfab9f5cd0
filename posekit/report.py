"""The study report (SPEC section 10): tables and figures from the store's artifacts.

:func:`build_report` reads the report node's inputs and returns a :class:`BuiltReport`: its
tables and figures by stable name, the report as Markdown, and the blocks :func:`to_html`
renders as a self-contained HTML page. Reporting functions return tables and figures; the
report stage saves them (tables as Parquet and CSV, figures as PNG).

Tables: ``cells`` (one row per training cell: status ``ok | failed | missing``, the reason,
the seed's metrics), ``episodes`` (every evaluation episode of complete cells),
``table1_experts``, ``sweep_raw``, ``table2_sweep``, ``table3_mitigation``,
``table4_spearman``, ``table5_matrix_{env}`` (one full matrix per env) and ``cell_matrix``
(every env's matrix in one table). Figures: ``fig2_sweep``, ``fig3_spearman``,
``fig4_keypoint_mse``, ``fig5_walker_feet``, ``fig6_humanoid_arm``.

Numbers are the mean and std over seeds of each seed's mean over its evaluation episodes,
printed as ``12.3 ± 1.2 (n=3)``. Only complete cells (``ok``) enter a mean; every other cell
is listed with why it is missing. The same store contents give byte-identical tables and
Markdown.
"""

from __future__ import annotations

import base64
import html
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.colors import to_hex, to_rgb  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from posekit.evaluation import METRICS, summarize  # noqa: E402

__all__ = ["BuiltReport", "Block", "build_report", "to_html", "close_figures", "mean_std",
           "sweep_figure", "condition_colours", "RULE_COLOURS", "FAMILY_COLOURS"]  # fmt: skip

WALKER, HUMANOID = "Walker2d-v5", "Humanoid-v5"
FOLLOWUP = "followup"
MITIGATION = ("clean", "dropout-zero p=0.3", "dropout-masked p=0.3")
ALIGN_COLUMNS = ("spearman", "pearson", "kendall", "mean_clean", "mean_corrupted", "n_steps")
MATRIX_METRICS = ("pose_return", "env_return", "keypoint_mse", "length", "spearman")
LABELS = {"pose_return": "pose return", "env_return": "env return",
          "keypoint_mse": "keypoint MSE (m²)", "length": "episode length (steps)",
          "spearman": "Spearman ρ"}  # fmt: skip
KEY = ["group", "env", "condition"]

#: One colour per dropout rule, in every figure.
RULE_COLOURS = {"zero": "#d62728", "masked": "#1f77b4", "hold": "#2ca02c"}
#: One colour per corruption family; a family's lower levels are lighter shades of it.
FAMILY_COLOURS = {
    "clean": "#3b3b3b", "jitter": "#9467bd", "confidence": "#7f7f7f",
    "dropout-zero": RULE_COLOURS["zero"], "dropout-masked": RULE_COLOURS["masked"],
    "dropout-hold": RULE_COLOURS["hold"], "burst-zero": "#ff7f0e", "burst-masked": "#17becf",
    "burst-hold": "#bcbd22", "bias-feet": "#8c564b", "bias-arms": "#e377c2",
}  # fmt: skip
_SPARE_COLOURS = ("#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94")
_PNG = {"dpi": 120, "bbox_inches": "tight", "metadata": {"Software": None}}


@dataclass
class Block:
    """One piece of the report: a heading, a paragraph, a table or a figure."""

    kind: str  # "heading" | "text" | "table" | "figure"
    text: str = ""  # heading or paragraph text; a figure's caption
    level: int = 2
    table: pd.DataFrame | None = None  # a table block's display table (strings)
    figure: str = ""  # a figure block's figure name


@dataclass
class BuiltReport:
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    markdown: str = ""
    blocks: list[Block] = field(default_factory=list)

    def add(self, *blocks: Block) -> None:
        self.blocks.extend(blocks)


def _heading(text: str, level: int = 2) -> Block:
    return Block("heading", text, level)


def _text(text: str) -> Block:
    return Block("text", text)


def _table(table: pd.DataFrame) -> Block:
    return Block("table", table=table)


def _figure(name: str, caption: str) -> Block:
    return Block("figure", caption, figure=name)


# -- formatting ---------------------------------------------------------------------------
def _decimals(value: float) -> int:
    """Decimals that show three significant figures of ``value``."""
    if value == 0 or not math.isfinite(value):
        return 2
    return int(min(6, max(0, 2 - math.floor(math.log10(abs(value))))))


def mean_std(mean: float, std: float, n: int, digits: int | None = None) -> str:
    """``"12.3 ± 1.2 (n=3)"``: three significant figures of the mean unless ``digits``.

    The std is left out for one seed; no seeds (every cell missing) gives ``"— (n=0)"``.
    """
    if n == 0 or mean is None or not math.isfinite(mean):
        return f"— (n={n})"
    if digits is None and 0 < abs(mean) < 1e-3:
        text = f"{mean:.2e}" + (f" ± {std:.1e}" if n > 1 and math.isfinite(std) else "")
        return f"{text} (n={n})"
    d = _decimals(mean) if digits is None else digits
    text = f"{mean:.{d}f}" + (f" ± {std:.{d}f}" if n > 1 and math.isfinite(std) else "")
    return f"{text} (n={n})"


def _fmt(row: pd.Series, metric: str) -> str:
    digits = 3 if metric == "spearman" else None
    n = int(row["n_seeds"])
    text = mean_std(row[f"{metric}_mean"], row[f"{metric}_std"], n, digits)
    missing = int(row.get("n_missing", 0) or 0)
    return text[:-1] + f", {missing} missing)" if missing else text


# -- loading ------------------------------------------------------------------------------
@dataclass
class StudyData:
    """What the report reads from the store, once."""

    params: dict[str, Any]
    inputs: dict[str, str]
    store: Any
    experts: list[dict[str, Any]]
    cells: pd.DataFrame  # one row per cell (the ``cells`` table)
    episodes: pd.DataFrame  # evaluation episodes of ok cells
    sweep: pd.DataFrame  # every env's sweep rows
    problems: list[dict[str, str]]  # missing expert-side artifacts: what and why

    @property
    def envs(self) -> list[str]:
        return [e["env"] for e in self.experts]

    @property
    def conditions(self) -> list[str]:
        return list(dict.fromkeys(self.cells["condition"]))

    def ok(self) -> pd.DataFrame:
        return self.cells[self.cells["status"] == "ok"]


def _train_failures(store) -> dict[str, dict[str, str]]:
    """Recorded train failures by node name (``train {label}``); the report has no train keys."""
    folder = f"{store.root}/.failures/train"
    try:
        paths = sorted(store.fs.ls(folder, detail=False))
    except FileNotFoundError:
        return {}
    found: dict[str, dict[str, str]] = {}
    for path in paths:
        key = path.rstrip("/").rsplit("/", 1)[-1].removesuffix(".json")
        record = store.failure("train", key)
        if record and not store.exists("train", key):
            found.setdefault(record.get("name", ""), record)
    return found


def _failure_text(record: dict[str, str] | None) -> str | None:
    return None if record is None else f"{record['stage']} failed: {record['error']}"


def _upstream_reason(data_inputs: dict[str, str], store, env: str) -> str | None:
    for stage, role in (("reference", f"reference/{env}"), ("expert", f"expert/{env}")):
        key = data_inputs.get(role)
        if key is not None and not store.exists(stage, key):
            reason = _failure_text(store.failure(stage, key))
            return f"{stage} of {env} is missing" + (f" ({reason})" if reason else "")
    return None


def _cell_status(entry, inputs, store, train_failures) -> tuple[str, str]:
    label = entry["label"]
    ev_key, al_key = inputs[f"evaluate/{label}"], inputs[f"align/{label}"]
    have_ev, have_al = store.exists("evaluate", ev_key), store.exists("align", al_key)
    if have_ev and have_al:
        return "ok", ""
    recorded = []
    if not have_al:
        recorded.append(store.failure("align", al_key))
    if not have_ev:
        recorded += [store.failure("evaluate", ev_key), train_failures.get(f"train {label}")]
    for record in recorded:
        if record is not None:
            return "failed", _failure_text(record)
    upstream = _upstream_reason(inputs, store, entry["env"])
    if upstream:
        return "failed" if "failed" in upstream else "missing", upstream
    absent = [s for s, have in (("evaluate", have_ev), ("align", have_al)) if not have]
    return "missing", f"no {' or '.join(absent)} artifact and no recorded failure (not run yet?)"


def _load_cells(params, inputs, store) -> tuple[pd.DataFrame, pd.DataFrame]:
    train_failures = _train_failures(store)
    rows, episodes = [], []
    for entry in params["entries"]:
        if entry["kind"] != "cell":
            continue
        status, reason = _cell_status(entry, inputs, store, train_failures)
        row: dict[str, Any] = {k: entry[k] for k in ("label", *KEY, "seed", "budget")}
        row |= {"status": status, "reason": reason, "n_episodes": 0}
        row |= {m: float("nan") for m in (*METRICS, *ALIGN_COLUMNS)}
        ev_key, al_key = inputs[f"evaluate/{entry['label']}"], inputs[f"align/{entry['label']}"]
        if store.exists("evaluate", ev_key):
            ev = store.read_table("evaluate", ev_key, "episodes")
            row |= {m: float(ev[m].mean()) for m in METRICS} | {"n_episodes": len(ev)}
            if status == "ok":
                episodes.append(ev.assign(**{k: entry[k] for k in (*KEY, "seed")}))
        if store.exists("align", al_key):
            al = store.read_table("align", al_key, "alignment").iloc[0]
            row |= {m: float(al[m]) for m in ALIGN_COLUMNS}
        rows.append(row)
    columns = ["label", *KEY, "seed", "budget", "status", "reason", "n_episodes",
               *METRICS, *ALIGN_COLUMNS]  # fmt: skip
    cells = pd.DataFrame(rows, columns=columns)
    cells = cells.astype({m: float for m in (*METRICS, *ALIGN_COLUMNS)})
    order = [*KEY, "seed", "episode"]
    if not episodes:
        return cells, pd.DataFrame(columns=[*order, "eval_seed", *METRICS])
    eps = pd.concat(episodes, ignore_index=True)
    return cells, eps[[*order, *[c for c in eps.columns if c not in order]]]


def _load_experts(params, inputs, store) -> tuple[list[dict], pd.DataFrame, list[dict]]:
    experts, sweeps, problems = [], [], []
    for entry in params["entries"]:
        if entry["kind"] != "expert":
            continue
        env = entry["env"]
        row = {"env": env, "source": entry["source"], "budget": entry.get("budget"),
               "status": "ok", "reason": ""}  # fmt: skip
        ref_key = inputs[f"reference/{env}"]
        manifest = store.manifest("reference", ref_key)
        if manifest is None:
            reason = (_failure_text(store.failure("reference", ref_key))
                      or _upstream_reason(inputs, store, env) or "no reference artifact")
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
            reason = (_failure_text(store.failure("sweep", sweep_key))
                      or _failure_text(store.failure("evaluate", expert_eval))
                      or _upstream_reason(inputs, store, env) or "no sweep artifact")  # fmt: skip
            problems.append({"what": f"sweep {env}", "reason": reason})
    columns = ["env", "rule", "p", "seed", "spearman"]
    sweep = pd.concat(sweeps, ignore_index=True) if sweeps else pd.DataFrame(columns=columns)
    return experts, sweep, problems


def load_study(params: dict[str, Any], inputs: dict[str, str], store) -> StudyData:
    experts, sweep, problems = _load_experts(params, inputs, store)
    cells, episodes = _load_cells(params, inputs, store)
    return StudyData(params, inputs, store, experts, cells, episodes, sweep, problems)


# -- aggregation --------------------------------------------------------------------------
def aggregate(cells: pd.DataFrame, by: list[str], metrics=MATRIX_METRICS) -> pd.DataFrame:
    """Mean and std over ok seeds per ``by`` group, with ``n_seeds`` and ``n_missing``.

    Every group of ``cells`` gets a row, even one whose cells all failed (``n_seeds`` 0);
    rows keep the cells' order of first appearance.
    """
    groups = cells[by].drop_duplicates().reset_index(drop=True)
    ok = cells[cells["status"] == "ok"]
    out = groups.copy()
    for m in metrics:
        out[f"{m}_mean"], out[f"{m}_std"] = float("nan"), float("nan")
    if len(ok):
        stats = summarize(ok, by, tuple(metrics))
        out = groups.merge(stats, on=by, how="left")
    counts = cells.groupby(by, sort=False).size().rename("n_cells").reset_index()
    out = out.merge(counts, on=by, how="left")
    out["n_seeds"] = out.get("n_seeds", pd.Series(0, index=out.index)).fillna(0).astype(int)
    out["n_missing"] = (out.pop("n_cells") - out["n_seeds"]).astype(int)
    ordered = [*by, *[f"{m}_{s}" for m in metrics for s in ("mean", "std")], "n_seeds",
               "n_missing"]  # fmt: skip
    return out[ordered].astype({f"{m}_{s}": float for m in metrics for s in ("mean", "std")})


def _display(matrix: pd.DataFrame, keys: list[str], metrics=MATRIX_METRICS) -> pd.DataFrame:
    shown = matrix[keys].copy()
    for m in metrics:
        shown[LABELS[m]] = [_fmt(row, m) for _, row in matrix.iterrows()]
    return shown


# -- tables -------------------------------------------------------------------------------
def table1_experts(data: StudyData) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Experts and their references; a reference shorter than requested is flagged."""
    rows = []
    for e in data.experts:
        s = e.get("summary", {})
        length = s.get("length")
        requested = s.get("requested_length", data.params.get("reference_length"))
        short = length is not None and length < requested
        fell = bool(s.get("terminated", False))
        note = e["reason"] if e["status"] != "ok" else (
            f"SHORTER THAN REQUESTED: the expert fell after {length} of {requested} frames"
            if short else ("the expert fell on the last frame" if fell else ""))  # fmt: skip
        rows.append({"env": e["env"], "source": e["source"], "budget": e["budget"],
                     "reference_length": length, "requested_length": requested,
                     "reference_return": s.get("env_return"), "fell": fell, "short": short,
                     "status": e["status"], "note": note})  # fmt: skip
    table = pd.DataFrame(rows).astype({"reference_return": float, "budget": "Int64",
                                       "reference_length": "Int64", "requested_length": "Int64"})
    shown = pd.DataFrame({
        "env": table["env"], "source": table["source"],
        "budget (steps)": [("—" if pd.isna(b) else f"{int(b):,}") for b in table["budget"]],
        "reference frames": [("—" if pd.isna(n) else str(n)) for n in table["reference_length"]],
        "requested frames": table["requested_length"].astype(str),
        "reference env return": [("—" if pd.isna(r) else f"{r:.1f}")
                                 for r in table["reference_return"]],
        "flag": [f"⚠ {n}" if n else "" for n in table["note"]],
    })  # fmt: skip
    return table, shown


def table2_sweep(sweep: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Spearman of the dropout sweep by env x rule x p: mean, std and seed count."""
    grouped = sweep.groupby(["env", "rule", "p"], sort=False)["spearman"]
    table = grouped.agg(["mean", "std", "count"]).reset_index()
    table.columns = ["env", "rule", "p", "spearman_mean", "spearman_std", "n_seeds"]
    table = table.astype({"p": float, "spearman_mean": float, "spearman_std": float,
                          "n_seeds": int})  # fmt: skip
    shown = table.assign(text=[mean_std(r.spearman_mean, r.spearman_std, r.n_seeds, 3)
                               for r in table.itertuples()])  # fmt: skip
    shown = shown.pivot(index=["env", "rule"], columns="p", values="text")
    shown = shown.reindex(table[["env", "rule"]].drop_duplicates().apply(tuple, axis=1))
    shown.columns = [f"p = {p:g}" for p in shown.columns]
    return table, shown.reset_index()


def table3_mitigation(data: StudyData) -> tuple[pd.DataFrame, pd.DataFrame, str | None]:
    """Walker2d at p = 0.3 in the follow-up group; the third value says why it is absent."""
    cells = data.cells
    chosen = cells[(cells["group"] == FOLLOWUP) & (cells["env"] == WALKER)
                   & cells["condition"].isin(MITIGATION)]  # fmt: skip
    metrics = ("pose_return", "env_return", "keypoint_mse", "length")
    if chosen.empty:
        groups = set(cells["group"])
        why = (f"the study has no '{FOLLOWUP}' group" if FOLLOWUP not in groups else
               f"the '{FOLLOWUP}' group has no {WALKER} cells with conditions "
               f"{', '.join(MITIGATION)}")  # fmt: skip
        empty = aggregate(cells.iloc[:0], ["condition"], metrics)
        return empty, empty, why
    order = {c: i for i, c in enumerate(MITIGATION)}
    table = aggregate(chosen, ["condition"], metrics)
    table = table.sort_values("condition", key=lambda c: c.map(order), kind="stable")
    table = table.reset_index(drop=True)
    return table, _display(table, ["condition"], metrics), None


def _main_cells(data: StudyData) -> pd.DataFrame:
    """Cells of every group but the follow-up (which repeats conditions at another budget)."""
    return data.cells[data.cells["group"] != FOLLOWUP]


def table4_spearman(data: StudyData) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Spearman per training condition (rows) and env (columns)."""
    cells = _main_cells(data)
    table = aggregate(cells, ["group", "condition", "env"], ("spearman",))
    texts = table.assign(text=[_fmt(r, "spearman") for _, r in table.iterrows()])
    shown = texts.pivot(index=["group", "condition"], columns="env", values="text")
    rows = table[["group", "condition"]].drop_duplicates().apply(tuple, axis=1)
    envs = [e for e in data.envs if e in set(table["env"])]
    shown = shown.reindex(index=list(rows), columns=envs).fillna("not run")
    return table, shown.reset_index().rename_axis(columns=None)


def matrix(data: StudyData, env: str) -> pd.DataFrame:
    """Every (group, condition) of ``env``, sorted by keypoint MSE (cells all missing last)."""
    cells = data.cells[data.cells["env"] == env]
    table = aggregate(cells, KEY)
    return table.sort_values("keypoint_mse_mean", kind="stable", na_position="last").reset_index(
        drop=True
    )


# -- colours and figures -------------------------------------------------------------------
def _family(condition: str) -> str:
    return "clean" if condition == "clean" else " ".join(
        t for t in condition.split() if "=" not in t)  # fmt: skip


def _level(condition: str) -> tuple[float, ...]:
    return tuple(float(v) for v in re.findall(r"=([-+0-9.eE]+)", condition))


def condition_colours(conditions: list[str]) -> dict[str, str]:
    """A colour per condition: its family's colour, lighter for a family's lower levels."""
    families: dict[str, list[str]] = {}
    for c in dict.fromkeys(conditions):
        families.setdefault(_family(c), []).append(c)
    spare = iter(_SPARE_COLOURS * (1 + len(families)))
    colours = {}
    for family, members in sorted(families.items()):
        base = np.array(to_rgb(FAMILY_COLOURS.get(family) or next(spare)))
        members = sorted(members, key=_level)
        for rank, c in enumerate(members):
            lighten = 0.55 * (len(members) - 1 - rank) / max(1, len(members) - 1)
            colours[c] = to_hex(base + (1 - base) * lighten)
    return colours


def sweep_figure(table: pd.DataFrame, env: str | None = None, ax=None) -> Figure:
    """Spearman against dropout rate, one line per rule; error bars are the std over seeds."""
    if env is not None and "env" in table.columns:
        table = table[table["env"] == env]
    if ax is None:
        fig, ax = plt.subplots(figsize=(5.5, 3.8))
    fig = ax.figure
    stats = table.groupby(["rule", "p"], sort=False)["spearman"].agg(["mean", "std", "count"])
    for i, rule in enumerate(dict.fromkeys(table["rule"])):
        s = stats.loc[rule].sort_index()
        colour = RULE_COLOURS.get(rule, _SPARE_COLOURS[i % len(_SPARE_COLOURS)])
        ax.errorbar(s.index, s["mean"], yerr=s["std"], color=colour, marker="o",
                    capsize=3, label=rule)  # fmt: skip
    n = int(stats["count"].max()) if len(stats) else 0
    rates = sorted(set(table["p"]))
    if rates:
        ax.set_xticks(rates, [f"{r:g}" for r in rates])
    ax.set_xlabel("dropout rate p (probability a keypoint is missing at a step)")
    ax.set_ylabel("Spearman ρ, clean vs corrupted reward")
    ax.set_title(f"Reward alignment under keypoint dropout{f' ({env})' if env else ''}")
    ax.grid(alpha=0.3)
    if len(stats):
        ax.legend(title=f"dropout rule (n={n} seeds)", frameon=False)
    return fig


def _grouped_bars(table: pd.DataFrame, metric: str, envs: list[str], colours, title: str,
                  ylabel: str) -> Figure:  # fmt: skip
    rows = table[["group", "condition"]].drop_duplicates()
    duplicated = rows["condition"].duplicated(keep=False)
    series = [(g, c, f"{c} [{g}]" if d else c)
              for (g, c), d in zip(rows.itertuples(index=False), duplicated)]  # fmt: skip
    fig, ax = plt.subplots(figsize=(min(12.0, max(6.0, 0.5 * len(envs) * len(series))), 4.0))
    width = 0.8 / max(1, len(series))
    for i, (group, condition, label) in enumerate(series):
        part = table[(table["group"] == group) & (table["condition"] == condition)]
        part = part.set_index("env").reindex(envs)
        x = np.arange(len(envs)) - 0.4 + width * (i + 0.5)
        ax.bar(x, part[f"{metric}_mean"], width, yerr=part[f"{metric}_std"],
               color=colours[condition], capsize=2, label=label, edgecolor="white",
               linewidth=0.5)  # fmt: skip
    ax.set_xticks(np.arange(len(envs)), envs)
    ax.set_xlabel("environment")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    if metric != "spearman":
        ax.ticklabel_format(axis="y", style="sci", scilimits=(-2, 3))
    ax.legend(title="training condition", frameon=False, fontsize="small",
              bbox_to_anchor=(1.01, 1), loc="upper left")  # fmt: skip
    return fig


def _trajectory_figure(data: StudyData, env: str, keypoint: str, series, title: str) -> Figure:
    """x and z of one keypoint against step: the reference and each cell's first episode.

    :param series: (legend label, evaluate key, colour) per trained cell
    """
    fig, axes = plt.subplots(2, 1, figsize=(6.5, 5.2), sharex=True)
    root = "root"
    ref_key = data.inputs[f"reference/{env}"]
    if data.store.exists("reference", ref_key):
        ref = data.store.read_table("reference", ref_key, "keypoints")
        root = str(ref["keypoint"].iloc[0])  # keypoints are root-relative, root first
        ref = ref[ref["keypoint"] == keypoint].sort_values("frame")
        for ax, coord in zip(axes, ("x", "z")):
            ax.plot(ref["frame"], ref[coord], color="black", linestyle="--", linewidth=1.5,
                    label="reference (expert)")  # fmt: skip
    for label, key, colour in series:
        kp = data.store.read_table("evaluate", key, "keypoints")
        kp = kp[(kp["episode"] == 0) & (kp["keypoint"] == keypoint)].sort_values("step")
        for ax, coord in zip(axes, ("x", "z")):
            ax.plot(kp["step"], kp[coord], color=colour, linewidth=1.3, label=label)
    for ax, coord in zip(axes, ("x", "z")):
        ax.set_ylabel(f"{coord} − {root} {coord} (m)")
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("step")
    axes[0].set_title(f"{title}: keypoint '{keypoint}'")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=1,
               frameon=False, fontsize="small")  # fmt: skip
    fig.tight_layout()
    return fig


def _pick_cell(data: StudyData, env: str, condition: str, groups: list[str]) -> pd.Series | None:
    """The ok cell of ``env`` and ``condition``: first of ``groups`` that has one, lowest seed."""
    cells = data.cells
    for group in groups:
        found = cells[(cells["env"] == env) & (cells["condition"] == condition)
                      & (cells["group"] == group) & (cells["status"] == "ok")]  # fmt: skip
        if len(found):
            return found.sort_values("seed", kind="stable").iloc[0]
    return None


# -- sections -----------------------------------------------------------------------------
def _intro(data: StudyData, built: BuiltReport) -> None:
    cells = data.cells
    bad = int((cells["status"] != "ok").sum())
    built.add(_heading(f"posekit study: {data.params['study']}", 1), _text(
        f"{len(data.envs)} environments ({', '.join(data.envs)}); {len(cells)} training cells "
        f"in groups {', '.join(dict.fromkeys(cells['group'])) or 'none'}; each cell evaluated "
        f"on {data.params['eval_episodes']} clean deterministic episode(s) against a reference "
        f"of at most {data.params['reference_length']} frames. Numbers are mean ± std over "
        f"training seeds (n = seeds) of each seed's mean over its episodes."))  # fmt: skip
    if bad or data.problems:
        built.add(_text(f"{bad} of {len(cells)} cells and {len(data.problems)} expert-side "
                        "artifacts are missing or failed; they are listed under 'Missing or "
                        "failed cells' and left out of every mean."))  # fmt: skip
    built.tables["cells"] = cells.reset_index(drop=True)
    built.tables["episodes"] = data.episodes.reset_index(drop=True)


def _section_experts(data: StudyData, built: BuiltReport) -> None:
    table, shown = table1_experts(data)
    built.tables["table1_experts"] = table
    built.add(_heading("Table 1: experts and references"), _table(shown))
    short = table[table["short"]]
    built.add(_text(
        f"{len(short)} reference(s) are shorter than requested because the expert fell: "
        f"{', '.join(short['env'])}. Their cells imitate the shorter reference."
        if len(short) else "Every reference has the requested length."))  # fmt: skip


def _section_sweep(data: StudyData, built: BuiltReport) -> None:
    table, shown = table2_sweep(data.sweep)
    built.tables["sweep_raw"] = data.sweep.reset_index(drop=True)
    built.tables["table2_sweep"] = table
    built.add(_heading("Table 2: dropout sweep"), _text(
        "Spearman ρ between clean and dropout-corrupted pose rewards on the expert's own "
        "clean evaluation states, by env, rule and dropout rate p (over sweep seeds)."))
    built.add(_table(shown) if len(table) else _text("No sweep is available."))
    envs = list(dict.fromkeys(data.sweep["env"]))
    if not envs:
        built.add(_text("Figure 2 is not drawn: no env has a sweep."))
        return
    env = WALKER if WALKER in envs else envs[0]
    note = "" if env == WALKER else f" {WALKER} is not in this study's sweeps; showing {env}."
    built.figures["fig2_sweep"] = sweep_figure(data.sweep, env)
    built.add(_figure("fig2_sweep", f"Figure 2: dropout sweep on {env}: Spearman ρ against "
                      f"dropout rate p, one line per rule; error bars are the std over sweep "
                      f"seeds.{note}"))  # fmt: skip


def _section_mitigation(data: StudyData, built: BuiltReport, colours) -> None:
    table, shown, why = table3_mitigation(data)
    built.tables["table3_mitigation"] = table
    built.add(_heading(f"Table 3: {WALKER} mitigation at p = 0.3 ({FOLLOWUP} group)"))
    if why:
        built.add(_text(f"Table 3 is not part of this study: {why}."))
    else:
        built.add(_text(f"Clean evaluation of {WALKER} policies trained in the '{FOLLOWUP}' "
                        "group with clean, dropout-zero and dropout-masked rewards."),
                  _table(shown))  # fmt: skip
    built.add(_heading(f"Figure 5: {WALKER} foot trajectories"))
    groups = [FOLLOWUP, "main", *dict.fromkeys(data.cells["group"])]
    picks = [(c, _pick_cell(data, WALKER, c, groups)) for c in MITIGATION[1:]]
    found = [(c, p) for c, p in picks if p is not None]
    if not found:
        built.add(_text(f"Figure 5 is not drawn: the study has no complete {WALKER} cells "
                        f"with {' or '.join(MITIGATION[1:])}."))  # fmt: skip
        return
    series = [(f"trained with {c} ({p['group']}, seed {p['seed']})",
               data.inputs[f"evaluate/{p['label']}"], colours[c]) for c, p in found]
    built.figures["fig5_walker_feet"] = _trajectory_figure(
        data, WALKER, "foot", series, f"{WALKER}, first evaluation episode")
    absent = [c for c, p in picks if p is None]
    built.add(_figure("fig5_walker_feet", (
        f"Figure 5: {WALKER} foot keypoint (x and z relative to the torso) against step in the "
        "first evaluation episode, for policies trained with dropout-zero and dropout-masked "
        "rewards at p = 0.3, and the expert's reference." + (
            f" Not drawn (no complete cell): {', '.join(absent)}." if absent else ""))))


def _section_conditions(data: StudyData, built: BuiltReport, colours) -> None:
    table, shown = table4_spearman(data)
    built.tables["table4_spearman"] = table
    built.add(_heading("Table 4: Spearman ρ by training condition and env"), _text(
        "Alignment of each training condition's corrupted reward with the clean reward on the "
        f"trained policy's own clean states (groups other than '{FOLLOWUP}')."))
    if table.empty:
        built.add(_text("No cells outside the follow-up group."))
        return
    built.add(_table(shown))
    envs = [e for e in data.envs if e in set(table["env"])]
    built.figures["fig3_spearman"] = _grouped_bars(
        table, "spearman", envs, colours, "Reward alignment by training condition",
        "Spearman ρ, clean vs corrupted reward")  # fmt: skip
    built.add(_figure("fig3_spearman", "Figure 3: Spearman ρ by training condition across "
                      "envs; bars are means and error bars the std over training seeds."))
    mse = aggregate(_main_cells(data), ["group", "condition", "env"], ("keypoint_mse",))
    built.figures["fig4_keypoint_mse"] = _grouped_bars(
        mse, "keypoint_mse", envs, colours, "Imitation error by training condition",
        "keypoint MSE to the reference (m²)")  # fmt: skip
    built.add(_figure("fig4_keypoint_mse", "Figure 4: clean-evaluation keypoint MSE to the "
                      "reference by training condition across envs (lower imitates better); "
                      "error bars are the std over training seeds."))  # fmt: skip


def _section_humanoid(data: StudyData, built: BuiltReport, colours) -> None:
    built.add(_heading(f"Figure 6: {HUMANOID} arm trajectories"))
    arms = [c for c in data.conditions if c.startswith("bias-arms")]
    if HUMANOID not in data.envs or not arms:
        missing = HUMANOID if HUMANOID not in data.envs else "bias-arms cells"
        built.add(_text(f"Figure 6 is not part of this study: it has no {missing}."))
        return
    groups = ["main", "arms", *dict.fromkeys(data.cells["group"])]
    picks = [(c, _pick_cell(data, HUMANOID, c, groups)) for c in ["clean", *arms]]
    found = [(c, p) for c, p in picks if p is not None]
    if not found:
        built.add(_text(f"Figure 6 is not drawn: no complete {HUMANOID} clean or bias-arms cell."))
        return
    series = [(f"trained with {c} ({p['group']}, seed {p['seed']})",
               data.inputs[f"evaluate/{p['label']}"], colours[c]) for c, p in found]
    built.figures["fig6_humanoid_arm"] = _trajectory_figure(
        data, HUMANOID, "right_lower_arm", series,
        f"{HUMANOID}, first evaluation episode")  # fmt: skip
    absent = [c for c, p in picks if p is None]
    built.add(_figure("fig6_humanoid_arm", (
        f"Figure 6: {HUMANOID} right lower arm keypoint (x and z relative to the torso) against "
        "step in the first evaluation episode, clean vs arm-bias training, with the reference."
        + (f" Not drawn (no complete cell): {', '.join(absent)}." if absent else ""))))


def _section_matrices(data: StudyData, built: BuiltReport) -> None:
    built.add(_heading("Table 5: full matrix per env"), _text(
        "Every (group, condition) of each env, sorted by keypoint MSE (lower first)."))
    parts = []
    for env in data.envs:
        table = matrix(data, env)
        built.tables[f"table5_matrix_{env}"] = table
        parts.append(table)
        built.add(_heading(f"Table 5 ({env})", 3))
        built.add(_table(_display(table, ["condition", "group"])) if len(table)
                  else _text(f"{env} has no training cells."))  # fmt: skip
    built.tables["cell_matrix"] = (pd.concat(parts, ignore_index=True) if parts
                                   else aggregate(data.cells, KEY))  # fmt: skip


def _section_missing(data: StudyData, built: BuiltReport) -> None:
    built.add(_heading("Missing or failed cells"))
    bad = data.cells[data.cells["status"] != "ok"]
    if bad.empty and not data.problems:
        built.add(_text(f"None: all {len(data.cells)} cells and every expert-side artifact "
                        "are complete."))  # fmt: skip
        return
    if data.problems:
        built.add(_table(pd.DataFrame(data.problems, columns=["what", "reason"])))
    if len(bad):
        built.add(_table(bad[["label", "status", "reason"]].rename(columns={"label": "cell"})))


def build_report(params: dict[str, Any], inputs: dict[str, str], store) -> BuiltReport:
    """Every table, figure and the Markdown of the report node ``params`` / ``inputs``."""
    data = load_study(params, inputs, store)
    colours = condition_colours(data.conditions)
    built = BuiltReport()
    _intro(data, built)
    _section_experts(data, built)
    _section_sweep(data, built)
    _section_mitigation(data, built, colours)
    _section_conditions(data, built, colours)
    _section_humanoid(data, built, colours)
    _section_matrices(data, built)
    _section_missing(data, built)
    built.markdown = to_markdown(built)
    return built


# -- rendering ----------------------------------------------------------------------------
def to_markdown(built: BuiltReport) -> str:
    lines: list[str] = []
    for b in built.blocks:
        if b.kind == "heading":
            lines += ["#" * b.level + " " + b.text, ""]
        elif b.kind == "text":
            lines += [b.text, ""]
        elif b.kind == "table":
            cells = b.table.astype(str).replace({r"\|": r"\\|"}, regex=True)  # labels hold |
            lines += [cells.to_markdown(index=False, disable_numparse=True), ""]
        elif b.kind == "figure":
            lines += [f"![{b.text.split(':')[0]}]({b.figure}.png)", "", f"*{b.text}*", ""]
    return "\n".join(lines)


def _png(built: BuiltReport, name: str, folder: Path | None) -> bytes:
    """The saved PNG of figure ``name`` if ``folder`` has it, else the figure rendered now."""
    if folder is not None and (Path(folder) / f"{name}.png").is_file():
        return (Path(folder) / f"{name}.png").read_bytes()
    buffer = io.BytesIO()
    built.figures[name].savefig(buffer, format="png", **_PNG)
    return buffer.getvalue()


_CSS = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}"
        "table{border-collapse:collapse;margin:1em 0;font-size:0.9em}"
        "td,th{border:1px solid #ccc;padding:3px 8px;text-align:left}"
        "th{background:#f2f2f2}figure{margin:1em 0}img{max-width:100%}"
        "figcaption{font-style:italic;font-size:0.9em}")  # fmt: skip


def to_html(built: BuiltReport, folder: Path | None = None) -> str:
    """The report as one self-contained HTML page: figures embedded as base64 PNG data URIs."""
    title = next((b.text for b in built.blocks if b.kind == "heading"), "posekit report")
    parts = ["<!doctype html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>"]
    for b in built.blocks:
        if b.kind == "heading":
            parts.append(f"<h{b.level}>{html.escape(b.text)}</h{b.level}>")
        elif b.kind == "text":
            parts.append(f"<p>{html.escape(b.text)}</p>")
        elif b.kind == "table":
            parts.append(b.table.to_html(index=False, border=0, escape=True, na_rep=""))
        elif b.kind == "figure" and b.figure in built.figures:
            data = base64.b64encode(_png(built, b.figure, folder)).decode("ascii")
            parts.append(f'<figure><img alt="{html.escape(b.figure)}" '
                         f'src="data:image/png;base64,{data}"><figcaption>'
                         f"{html.escape(b.text)}</figcaption></figure>")  # fmt: skip
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def close_figures(built: BuiltReport) -> None:
    for figure in built.figures.values():
        plt.close(figure)
