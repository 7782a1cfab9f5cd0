"""The study report (SPEC section 10): tables and figures from the store's artifacts.

Reporting functions return tables and figures; the report stage saves them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from posekit.evaluation import METRICS, summarize  # noqa: E402

__all__ = ["BuiltReport", "build_report", "to_html", "close_figures"]


@dataclass
class BuiltReport:
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    markdown: str = ""


def _cell_tables(params, inputs, store) -> tuple[pd.DataFrame, pd.DataFrame]:
    episodes, align = [], []
    for entry in params["entries"]:
        if entry["kind"] != "cell":
            continue
        ident = {k: entry[k] for k in ("group", "env", "condition", "seed")}
        ev = store.read_table("evaluate", inputs[f"evaluate/{entry['label']}"], "episodes")
        episodes.append(ev.assign(**ident))
        al = store.read_table("align", inputs[f"align/{entry['label']}"], "alignment")
        align.append(al.assign(**ident))
    cols = ["group", "env", "condition", "seed"]
    if not episodes:
        return pd.DataFrame(columns=cols), pd.DataFrame(columns=cols)
    return pd.concat(episodes, ignore_index=True), pd.concat(align, ignore_index=True)


def build_report(params: dict[str, Any], inputs: dict[str, str], store) -> BuiltReport:
    built = BuiltReport()
    experts = []
    for entry in params["entries"]:
        if entry["kind"] != "expert":
            continue
        ref = store.manifest("reference", inputs[f"reference/{entry['env']}"]).summary
        experts.append({"env": entry["env"], "source": entry["source"],
                        "budget": entry["budget"], "reference_length": ref["length"],
                        "requested_length": ref["requested_length"],
                        "reference_return": ref["env_return"],
                        "fell": bool(ref["terminated"])})  # fmt: skip
    built.tables["table1_experts"] = pd.DataFrame(experts)
    sweeps = [store.read_table("sweep", inputs[f"sweep/{e['env']}"], "sweep")
              for e in params["entries"] if e["kind"] == "expert"]  # fmt: skip
    sweep = pd.concat(sweeps, ignore_index=True)
    built.tables["sweep_raw"] = sweep
    built.tables["table2_sweep"] = (
        sweep.groupby(["env", "rule", "p"], sort=True)["spearman"]
        .agg(["mean", "std", "count"]).reset_index()
        .rename(columns={"mean": "spearman_mean", "std": "spearman_std", "count": "n_seeds"})
    )  # fmt: skip
    episodes, align = _cell_tables(params, inputs, store)
    built.tables["cell_episodes"] = episodes
    built.tables["cell_alignment"] = align
    if len(episodes):
        matrix = summarize(episodes, ["group", "env", "condition"], METRICS)
        spear = summarize(align, ["group", "env", "condition"], ("spearman",))
        built.tables["cell_matrix"] = matrix.merge(
            spear.drop(columns="n_seeds"), on=["group", "env", "condition"]
        ).sort_values(["group", "env", "keypoint_mse_mean"], kind="stable")
    lines = [f"# posekit study: {params['study']}", "", "## Table 1: experts", "",
             built.tables["table1_experts"].to_markdown(index=False), "",
             "## Table 2: dropout sweep (Spearman, mean over seeds)", "",
             built.tables["table2_sweep"].to_markdown(index=False), ""]  # fmt: skip
    if "cell_matrix" in built.tables:
        lines += ["## Per-condition results", "",
                  built.tables["cell_matrix"].to_markdown(index=False), ""]
    built.markdown = "\n".join(lines)
    return built


def to_html(built: BuiltReport, folder: Path) -> str:
    body = "".join(f"<h2>{n}</h2>{t.to_html(index=False)}" for n, t in built.tables.items())
    return f"<!doctype html><html><body>{body}</body></html>"


def close_figures(built: BuiltReport) -> None:
    for figure in built.figures.values():
        plt.close(figure)
