"""Build the report: read the study, then each of its sections in order.

Each section adds its tables and figures to the :class:`BuiltReport` by stable name and
appends its blocks; :mod:`posekit.report.sections` says which sections the study has.
"""

from __future__ import annotations

from types import ModuleType

import pandas as pd

from posekit.config import ReportConfig
from posekit.params import ReportParams
from posekit.report import prose
from posekit.report.aggregate import KEY, MATRIX_METRICS, aggregate
from posekit.report.blocks import BuiltReport, figure, heading, paragraph, table
from posekit.report.colours import condition_colours
from posekit.report.data import StudyData, episode_track, load_study, pick_cell, reference_track
from posekit.report.formatting import display
from posekit.report.markdown import to_markdown
from posekit.report.sections import ORDER, Mitigation, Sections, Trajectory, derive_sections
from posekit.report.tables import (
    keypoint_mse_by_condition,
    matrix,
    table1_experts,
    table2_sweep,
    table3_mitigation,
    table4_spearman,
)
from posekit.store import ArtifactStore

__all__ = ["build_report", "close_figures"]

Colours = dict[str, str]


def _draw() -> ModuleType:
    """The figures module; matplotlib is imported when a report draws, not with the package."""
    from posekit.report import figures

    return figures


def _intro(data: StudyData, built: BuiltReport) -> None:
    cells = data.cells
    bad = int((cells["status"] != "ok").sum())
    built.add(heading(prose.title(data), 1), paragraph(prose.introduction(data)))
    if bad or data.problems:
        built.add(paragraph(prose.incomplete(bad, len(cells), len(data.problems))))
    built.tables["cells"] = cells.reset_index(drop=True)
    built.tables["episodes"] = data.episodes.reset_index(drop=True)


def _experts(data: StudyData, built: BuiltReport) -> None:
    data_table, shown = table1_experts(data)
    built.tables["table1_experts"] = data_table
    short = data_table[data_table["short"]]
    built.add(heading(prose.EXPERTS), table(shown), paragraph(prose.references(list(short["env"]))))


def _sweep(data: StudyData, built: BuiltReport, wanted: str) -> None:
    data_table, shown = table2_sweep(data.sweep)
    built.tables["sweep_raw"] = data.sweep.reset_index(drop=True)
    built.tables["table2_sweep"] = data_table
    built.add(heading(prose.SWEEP), paragraph(prose.SWEEP_TEXT))
    built.add(table(shown) if len(data_table) else paragraph(prose.NO_SWEEP))
    envs = list(dict.fromkeys(data.sweep["env"]))
    if not envs:
        built.add(paragraph(prose.NO_SWEEP_FIGURE))
        return
    env = wanted if wanted in envs else envs[0]
    built.figures["fig2_sweep"] = _draw().sweep_figure(data.sweep, env)
    built.add(figure("fig2_sweep", prose.sweep_caption(env, wanted)))


def _mitigation(data: StudyData, built: BuiltReport, mitigation: Mitigation) -> None:
    data_table, shown = table3_mitigation(data, mitigation)
    built.tables["table3_mitigation"] = data_table
    built.add(heading(prose.mitigation_heading(mitigation)))
    built.add(paragraph(prose.mitigation_text(mitigation)), table(shown))


def _conditions(data: StudyData, built: BuiltReport, excluded: tuple[str, ...], colours: Colours):
    data_table, shown = table4_spearman(data, excluded)
    built.tables["table4_spearman"] = data_table
    built.add(heading(prose.CONDITIONS), paragraph(prose.conditions_text(excluded)), table(shown))
    envs = [e for e in data.envs if e in set(data_table["env"])]
    draw = _draw()
    built.figures["fig3_spearman"] = draw.grouped_bars(
        data_table,
        "spearman",
        envs,
        colours,
        "Reward alignment by training condition",
        "Spearman ρ, clean vs corrupted reward",
    )
    built.add(figure("fig3_spearman", prose.FIG3_CAPTION))
    built.figures["fig4_keypoint_mse"] = draw.grouped_bars(
        keypoint_mse_by_condition(data, excluded),
        "keypoint_mse",
        envs,
        colours,
        "Imitation error by training condition",
        "keypoint MSE to the reference (m²)",
    )
    built.add(figure("fig4_keypoint_mse", prose.FIG4_CAPTION))


def _trajectory(data: StudyData, built: BuiltReport, t: Trajectory, colours: Colours) -> None:
    built.add(heading(prose.trajectory_heading(t)))
    picks = [(c, pick_cell(data, t.env, c, list(t.groups))) for c in t.conditions]
    found = [(c, p) for c, p in picks if p is not None]
    if not found:
        built.add(paragraph(prose.trajectory_not_drawn(t)))
        return
    reference, root = reference_track(data, t.env, t.keypoint)
    series = [
        (
            f"trained with {c} ({p['group']}, seed {p['seed']})",
            episode_track(data, p["label"], t.keypoint),
            colours[c],
        )
        for c, p in found
    ]
    built.figures[t.name] = _draw().trajectory_figure(
        reference, root, series, t.keypoint, f"{t.env}, first evaluation episode"
    )
    absent = [c for c, p in picks if p is None]
    built.add(figure(t.name, prose.trajectory_caption(t, absent)))


def _matrices(data: StudyData, built: BuiltReport, envs: tuple[str, ...]) -> None:
    parts = []
    if envs:
        built.add(heading(prose.MATRICES), paragraph(prose.MATRICES_TEXT))
    for env in envs:
        data_table = matrix(data, env)
        built.tables[f"table5_matrix_{env}"] = data_table
        parts.append(data_table)
        built.add(heading(f"Table 5 ({env})", 3))
        built.add(table(display(data_table, ["condition", "group"], MATRIX_METRICS)))
    built.tables["cell_matrix"] = (
        pd.concat(parts, ignore_index=True) if parts else aggregate(data.cells, KEY)
    )


def _missing(data: StudyData, built: BuiltReport) -> None:
    built.add(heading(prose.MISSING))
    bad = data.cells[data.cells["status"] != "ok"]
    if bad.empty and not data.problems:
        built.add(paragraph(prose.all_complete(len(data.cells))))
        return
    if data.problems:
        built.add(table(pd.DataFrame(data.problems, columns=["what", "reason"])))
    if len(bad):
        built.add(table(bad[["label", "status", "reason"]].rename(columns={"label": "cell"})))


def _section(data: StudyData, built: BuiltReport, name: str, s: Sections, colours: Colours):
    """Section ``name`` if the study has it, then the trajectory figures that follow it."""
    if name == "experts":
        _experts(data, built)
    elif name == "sweep":
        _sweep(data, built, s.sweep_env)
    elif name == "mitigation" and s.mitigation is not None:
        _mitigation(data, built, s.mitigation)
    elif name == "conditions" and s.conditions:
        _conditions(data, built, s.excluded, colours)
    elif name == "matrices":
        _matrices(data, built, s.matrix_envs)
    for t in s.following(name):
        _trajectory(data, built, t, colours)


def build_report(
    params: ReportParams,
    inputs: dict[str, str],
    store: ArtifactStore,
    config: ReportConfig | None = None,
) -> BuiltReport:
    """Every table, figure and the Markdown of the report node ``params`` / ``inputs``.

    :param params: the report node's parameters (:class:`posekit.params.ReportParams`)
    :param inputs: the report node's input keys by role
    :param store: the store the inputs are read from (through its API only)
    :param config: which sections to build (default: the one ``params`` carries, else
        :class:`~posekit.config.ReportConfig`'s defaults)
    """
    data = load_study(params, inputs, store)
    sections = derive_sections(params, config)
    colours = condition_colours(data.conditions)
    built = BuiltReport()
    _intro(data, built)
    for name in ORDER:
        _section(data, built, name, sections, colours)
    _missing(data, built)
    built.markdown = to_markdown(built)
    return built


def close_figures(built: BuiltReport) -> None:
    """Release the figures of ``built`` once they are saved."""
    if built.figures:
        _draw().close(built.figures.values())
