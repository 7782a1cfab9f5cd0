"""The experts section: Table 1 (each env's expert, the model kept from its training run and
its reference) and the experts' training figure.

Tables: ``table_experts`` (with the kept model's ``selected_timesteps``), ``expert_curves``
and ``expert_selection`` (the experts' training and selection evaluations, where stored).
Figure: ``fig_experts``, a column per env: env return and episode length over the training
run, the selection evaluations and the kept model. Every report has the section.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from posekit.report.blocks import BuiltReport, heading, paragraph
from posekit.report.data import StudyData
from posekit.report.formatting import steps
from posekit.report.plotting import legend_below, plain, pyplot, scale_exponent, scaled_label
from posekit.report.sections.base import Colours, Section, always
from posekit.report.sections.derive import Sections

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.figure import Figure

__all__ = [
    "table_experts",
    "expert_return_column",
    "experts_figure",
    "references",
    "fewer_evaluations",
    "experts_caption",
    "SECTION",
]

EXPERTS = "Experts and references"
EXPERTS_CAPTION = "experts and references: the model kept from each training run"
_NAN = float("nan")


def _selected(data: StudyData, expert: dict) -> tuple[int | None, int | None]:
    """The kept model's step and the number of selection evaluations that ran, where
    recorded: the rows of the selection table (loaded for the env's own expert only), else
    the count in the expert's summary."""
    summary = expert.get("expert_summary", {})
    chosen = summary.get("selected_timesteps")
    env, own = expert["env"], not expert.get("other", False)
    sel = data.selection[data.selection["env"] == env] if own and len(data.selection) else None
    evaluations = len(sel) if sel is not None and len(sel) else summary.get("n_evaluations")
    if chosen is None and sel is not None and evaluations and "selected" in sel.columns:
        kept = sel[sel["selected"].astype(bool)]
        chosen = int(kept["timesteps"].iloc[0]) if len(kept) else None
    return (None if chosen is None else int(chosen)), evaluations


def _selection_every(expert: dict) -> int | None:
    """The steps between the expert's selection evaluations (None: no selection)."""
    selection = (expert.get("expert_params") or {}).get("selection") or {}
    return selection.get("every")


def _rollout_steps(expert: dict) -> int | None:
    """The steps of one PPO rollout of the expert's training run (None: not PPO, or not
    recorded)."""
    params = expert.get("expert_params") or {}
    if params.get("algo", "ppo") != "ppo" or expert.get("source") != "train":
        return None
    return (params.get("ppo") or {}).get("n_steps")


def _kept_text(source: str, status: str, chosen: int | None, evaluations: int | None) -> str:
    if source == "file":
        return "the user's file"
    if chosen is None:
        return "—" if status != "ok" else "the final model (no selection recorded)"
    of = f" (best of {evaluations} evaluations)" if evaluations else ""
    return f"step {chosen:,}{of}"


def table_experts(data: StudyData) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Experts, the model kept from their training run, and their references; a reference
    shorter than requested is flagged."""
    rows = []
    for e in data.experts:
        s = e.get("summary", {})
        length = s.get("length")
        requested = s.get("requested_length", data.params.reference_length)
        short = length is not None and length < requested
        fell = bool(s.get("terminated", False))
        chosen, evaluations = _selected(data, e)
        if e["status"] != "ok":
            note = e["reason"]
        elif short:
            note = f"SHORTER THAN REQUESTED: the expert fell after {length} of {requested} frames"
        else:
            note = "the expert fell on the last frame" if fell else ""
        rows.append(
            {
                "env": e["env"],
                "expert_seed": e.get("expert_seed"),
                "other": bool(e.get("other", False)),
                "algo": e.get("algo", "ppo"),
                "deviation": e.get("deviation", ""),
                "source": e["source"],
                "budget": e["budget"],
                "selected_timesteps": chosen,
                "selection_evaluations": evaluations,
                "selection_every": _selection_every(e),
                "rollout_steps": _rollout_steps(e),
                "reference_length": length,
                "requested_length": requested,
                "reference_return": s.get("env_return"),
                "reference_distance": e.get("distance", _NAN),
                "fell": fell,
                "short": short,
                "status": e["status"],
                "note": note,
            }
        )
    integers: dict[str, Any] = {
        c: "Int64"
        for c in (
            "budget",
            "selected_timesteps",
            "selection_evaluations",
            "selection_every",
            "rollout_steps",
            "reference_length",
            "requested_length",
        )
    }
    table = pd.DataFrame(rows).astype(
        {"reference_return": float, "reference_distance": float}
        | integers
        | {"expert_seed": "Int64"}
    )
    kept = [
        _kept_text(source, status, None if pd.isna(c) else int(c), None if pd.isna(n) else n)
        for source, status, c, n in zip(
            table["source"],
            table["status"],
            table["selected_timesteps"],
            table["selection_evaluations"],
        )
    ]
    shown = pd.DataFrame(
        {
            "env": table["env"],
            "learner": [a.upper() for a in table["algo"]],
            "training seed": ["—" if pd.isna(s) else str(s) for s in table["expert_seed"]],
            "source": table["source"],
            "budget (steps)": [steps(b) for b in table["budget"]],
            "kept model": kept,
            "reference frames": ["—" if pd.isna(n) else str(n) for n in table["reference_length"]],
            "requested frames": table["requested_length"].astype(str),
            "reference env return": [
                "—" if pd.isna(r) else f"{r:.1f}" for r in table["reference_return"]
            ],
            "reference distance (m)": [
                "—" if pd.isna(d) else f"{d:.2f}" for d in table["reference_distance"]
            ],
            "flag": [
                "; ".join(t for t in (f"⚠ {n}" if n else "", f"deviation: {d}" if d else "") if t)
                for n, d in zip(table["note"], table["deviation"])
            ],
        }
    )
    return table, shown


def expert_return_column(curves: pd.DataFrame) -> str:
    """The experts' env-return column: posekit's own, else SB3's ``ep_rew_mean``."""
    own = "rollout/ep_env_return_mean"
    return own if own in curves.columns and curves[own].notna().any() else "rollout/ep_rew_mean"


def experts_figure(
    curves: pd.DataFrame,
    selection: pd.DataFrame,
    envs: Sequence[str],
    return_column: str,
    requested: dict[str, int | None],
) -> Figure:
    """A column per env: the expert's env return (top) and episode length (bottom) over its
    training run, and its selection evaluations with the kept model starred.

    :param curves: the experts' learning curves (``env``, ``timesteps``, ``return_column``,
        ``rollout/ep_len_mean``)
    :param selection: the selection evaluations (``env``, ``timesteps``, ``mean_return``,
        ``mean_length``, ``min_length``, ``selected``), possibly empty
    :param requested: the requested reference length per env (a dashed line)
    """
    fig, axes = pyplot().subplots(
        2, len(envs), figsize=(4.3 * len(envs) + 0.5, 5.6), sharex="col", squeeze=False
    )
    frames = [curves, selection]
    k = scale_exponent(
        np.concatenate(
            [f["timesteps"].to_numpy(dtype=float) for f in frames if len(f)] or [np.zeros(1)]
        )
    )
    x_factor = 10.0**-k
    for j, env in enumerate(envs):
        top, bottom = axes[0][j], axes[1][j]
        top.set_title(env)
        curve = curves[curves["env"] == env] if len(curves) else curves
        chosen = selection[selection["env"] == env] if len(selection) else selection
        if curve.empty and chosen.empty:
            top.text(
                0.5, 0.5, "no training record", ha="center", va="center", transform=top.transAxes
            )
        if len(curve):
            x = curve["timesteps"] * x_factor
            if return_column in curve:
                top.plot(x, curve[return_column], color="#3b3b3b", label="training episodes")
            if "rollout/ep_len_mean" in curve:
                bottom.plot(
                    x, curve["rollout/ep_len_mean"], color="#3b3b3b", label="training episodes"
                )
        if len(chosen):
            x = chosen["timesteps"] * x_factor
            if "mean_return" in chosen:
                spread = chosen["std_return"] if "std_return" in chosen else None
                top.errorbar(
                    x,
                    chosen["mean_return"],
                    yerr=spread,
                    color="#1f77b4",
                    marker="o",
                    markersize=3,
                    capsize=2,
                    elinewidth=0.8,
                    label="selection evaluations (mean ± std)",
                )
            for column, style, label in (
                ("mean_length", "o-", "selection evaluations (mean)"),
                ("min_length", "v:", "selection evaluations (shortest)"),
            ):
                if column in chosen:
                    bottom.plot(
                        x, chosen[column], style, color="#1f77b4", markersize=3, label=label
                    )
            kept = chosen[chosen["selected"].astype(bool)] if "selected" in chosen else chosen[:0]
            if len(kept) and "mean_return" in kept:
                top.plot(
                    kept["timesteps"] * x_factor,
                    kept["mean_return"],
                    "*",
                    color="#d62728",
                    markersize=13,
                    label="kept model",
                )
        if requested.get(env):
            bottom.axhline(
                requested[env],
                color="#d62728",
                linestyle="--",
                linewidth=1,
                label="requested reference length",
            )
        top.set_ylabel("env return")
        bottom.set_ylabel("episode length (steps)")
        bottom.set_xlabel(scaled_label("env steps", "", k))
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
            plain(ax)
    handles: dict[str, Artist] = {}
    for ax in axes.ravel():
        for h, label in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(label, h)
    if handles:
        legend_below(fig, list(handles.values()), list(handles), ncol=2)
    fig.tight_layout()
    return fig


def references(short: list[str]) -> str:
    """Which references are shorter than requested."""
    if not short:
        return "Every reference has the requested length."
    return (
        f"{len(short)} reference(s) are shorter than requested because the expert fell: "
        f"{', '.join(short)}. Their cells imitate the shorter reference."
    )


def fewer_evaluations(rows: list[dict]) -> str:
    """Why an expert ran fewer selection evaluations than its interval asks for, from what
    ran (``env``, ``budget``, ``selection_evaluations``, ``selection_every``,
    ``rollout_steps`` of Table 1's rows); empty if none did."""
    said = []
    for r in rows:
        names = ("selection_evaluations", "selection_every", "budget", "rollout_steps")
        values = [r.get(k) for k in names]
        if any(v is None or pd.isna(v) for v in values):
            continue
        ran, every, budget, rollout = (int(v) for v in values)  # type: ignore[arg-type]
        asked = budget // every
        if ran < asked and rollout > every:
            said.append(
                f"{r['env']}'s expert ran {ran} selection evaluations where its interval of "
                f"{every:,} steps over {budget:,} asks for {asked}: an evaluation waits "
                f"for the next rollout start, and its rollouts are {rollout:,} steps long, "
                "so evaluations due within one rollout are one."
            )
    return " ".join(said)


def experts_caption(selected: bool, eval_length: int) -> str:
    """The experts' training figure: with selection evaluations where the study has them."""
    chosen = (
        " Points are the periodic selection evaluations (mean and std, ddof = 0, over "
        f"deterministic episodes capped at {eval_length} frames; lengths also their shortest "
        "episode); the star is the model kept as the expert."
        if selected
        else " No expert of this study recorded selection evaluations: each is its final model."
    )
    return (
        "the experts' training runs, one column per env: env return (top) and episode length "
        "(bottom) of training episodes (SB3's mean over its last 100 episodes); the dashed "
        f"line is the requested reference length.{chosen}"
    )


def build(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    """Table 1 with what it flags, the experts' curves and selection, their figure."""
    data_table, shown = table_experts(data)
    built.tables["table_experts"] = data_table
    built.add(heading(EXPERTS))
    built.add_table(shown, EXPERTS_CAPTION, "Table 1")
    short = data_table[data_table["short"]]
    built.add(paragraph(references(list(short["env"]))))
    fewer = fewer_evaluations(data_table[~data_table["other"]].to_dict("records"))
    if fewer:
        built.add(paragraph(fewer))
    curves, selection = data.expert_curves, data.selection
    if len(curves):
        keep = ["env", "iteration", "timesteps"]
        keep += [c for c in curves.columns if c.startswith("rollout/") and c not in keep]
        built.tables["expert_curves"] = curves[[c for c in keep if c in curves]].reset_index(
            drop=True
        )
    if len(selection):
        built.tables["expert_selection"] = selection.reset_index(drop=True)
    if curves.empty and selection.empty:
        return
    requested = dict(zip(data_table["env"], data_table["requested_length"]))
    figure = experts_figure(
        curves,
        selection,
        data.envs,
        expert_return_column(curves),
        {e: (None if pd.isna(n) else int(n)) for e, n in requested.items()},
    )
    caption = experts_caption(not selection.empty, data.params.reference_length)
    built.add_figure("fig_experts", figure, caption, None)


SECTION = Section("experts", present=always, build=build)
