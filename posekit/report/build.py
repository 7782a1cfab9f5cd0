"""Build the report: read the study, then its header and each of its sections in order.

Each section adds its tables, figures and videos to the :class:`BuiltReport` by stable name
and appends its blocks; tables, figures and videos are numbered as they are added, so the
numbers run in order of appearance without gaps. :mod:`posekit.report.sections` says which
sections the study has; the videos (if the study has clips) come after the full matrices.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pandas as pd

from posekit.pipeline.params import ReportParams
from posekit.pipeline.store import ArtifactStore
from posekit.report import beyond, detector, prose
from posekit.report.aggregate import KEY, MATRIX_METRICS, aggregate
from posekit.report.blocks import BuiltReport, heading, items, notice, paragraph
from posekit.report.colours import condition_colours
from posekit.report.config import ReportConfig
from posekit.report.data import (
    StudyData,
    Video,
    episode_track,
    load_study,
    pick_cell,
    reference_track,
)
from posekit.report.formatting import display
from posekit.report.html import to_html
from posekit.report.markdown import to_markdown
from posekit.report.sections import ORDER, Sections, Trajectory, derive_sections
from posekit.report.tables import (
    FALLS,
    differences,
    expert_return_column,
    falls_text,
    keypoint_mse_by_condition,
    learning_curves,
    matrix,
    table_experts,
    table_mitigation,
    table_spearman,
    table_sweep,
    with_falls,
)

__all__ = ["SECTIONS", "build_report", "close_figures", "save"]

Colours = dict[str, str]


def _draw() -> ModuleType:
    """The figures module; matplotlib is imported when a report draws, not with the package."""
    from posekit.report import figures

    return figures


def _header(
    data: StudyData,
    built: BuiltReport,
    s: Sections,
    flow_run_url: str | None,
    first: str | None,
) -> None:
    for text in (first, s.notice):
        if text:
            built.add(notice(text))
    built.add(heading(prose.title(data), 1))
    built.add(heading(prose.PROVENANCE))
    built.add(items(prose.provenance(data.params, data.provenance, flow_run_url)))
    cells = data.cells
    bad = int((cells["status"] != "ok").sum())
    built.add(heading(prose.STUDY), paragraph(prose.introduction(data)))
    built.add(paragraph(prose.statistics(s.statistics)))
    if bad or data.problems:
        built.add(paragraph(prose.incomplete(bad, len(cells), len(data.problems))))
    built.tables["cells"] = cells.reset_index(drop=True)
    built.tables["episodes"] = data.episodes.reset_index(drop=True)


def _experts(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    data_table, shown = table_experts(data)
    built.tables["table_experts"] = data_table
    built.add(heading(prose.EXPERTS))
    built.add_table(shown, prose.EXPERTS_CAPTION, "Table 1")
    short = data_table[data_table["short"]]
    built.add(paragraph(prose.references(list(short["env"]))))
    fewer = prose.fewer_evaluations(data_table[~data_table["other"]].to_dict("records"))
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
    figure = _draw().experts_figure(
        curves,
        selection,
        data.envs,
        expert_return_column(curves),
        {e: (None if pd.isna(n) else int(n)) for e, n in requested.items()},
    )
    caption = prose.experts_caption(not selection.empty, data.params.reference_length)
    built.add_figure("fig_experts", figure, caption, None)


def _sweep(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    data_table, shown = table_sweep(beyond.simulator_rows(data.sweep), s.statistics)
    built.tables["sweep_raw"] = data.sweep.reset_index(drop=True)
    built.tables["table_sweep"] = data_table
    built.add(heading(prose.SWEEP), paragraph(prose.SWEEP_TEXT))
    if not len(data_table):
        built.add(paragraph(prose.NO_SWEEP))
        return
    built.add_table(shown, prose.SWEEP_TABLE, "Table 2")
    envs = list(s.envs) or list(dict.fromkeys(data_table["env"]))
    missing = [e for e in envs if e not in set(data_table["env"])]
    figure = _draw().sweep_panels(data_table, envs)
    built.add_figure("fig_sweep", figure, prose.sweep_caption(envs, missing), "Figure 2")


def _mitigation(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    m = s.mitigation
    if m is None:
        return
    data_table, shown = table_mitigation(data, m, s.statistics)
    built.tables["table_mitigation"] = data_table
    built.add(heading(prose.mitigation_heading(m)), paragraph(prose.mitigation_text(m)))
    built.add_table(shown, prose.mitigation_caption(m), m.reference)


def _differences(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    if not s.differences:
        return
    data_table, shown = differences(data, s.differences, s.statistics)
    built.tables["differences"] = data_table
    built.add(heading(prose.DIFFERENCES), paragraph(prose.differences_text()))
    built.add_table(shown, prose.differences_caption(data_table, s.statistics), None)
    if len(data_table):
        built.add_figure(
            "fig_differences",
            _draw().differences_figure(data_table),
            "the differences of the table above as a forest plot, a panel per metric and a row "
            "per env, group and pair a − b. On every row, the mean difference with its "
            f"{s.statistics.level:.0%} bootstrap interval (filled marker, thick line). Only on "
            "rows where the interquartile mean (IQM) or an end of its interval is more than "
            f"{_draw().IQM_VISIBLE:.0%} of the panel's x span from the mean's, the IQM with its "
            "interval (hollow marker, thin line, just below the mean); below 4 seeds the IQM is "
            "the mean, so it is never drawn there. The grey line is no difference.",
            None,
        )


def _conditions(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    if not s.conditions:
        return
    data_table, shown = table_spearman(data, s.excluded, s.statistics)
    built.tables["table_spearman"] = data_table
    built.add(heading(prose.CONDITIONS), paragraph(prose.conditions_text(s.excluded)))
    built.add_table(shown, prose.CONDITIONS_CAPTION, "Table 4")
    envs = [e for e in data.envs if e in set(data_table["env"])]
    draw = _draw()
    figure = draw.grouped_bars(
        data_table,
        "spearman",
        envs,
        colours,
        "Reward alignment by training condition",
        "Spearman ρ, clean vs corrupted reward",
    )
    built.add_figure("fig_spearman", figure, prose.SPEARMAN_CAPTION, "Figure 3")
    figure = draw.grouped_bars(
        keypoint_mse_by_condition(data, s.excluded, s.statistics),
        "keypoint_mse",
        envs,
        colours,
        "Imitation error by training condition",
        "keypoint MSE to the reference",
        "m²",
    )
    built.add_figure("fig_keypoint_mse", figure, prose.KEYPOINT_MSE_CAPTION, "Figure 4")


def _trajectory(data: StudyData, built: BuiltReport, t: Trajectory, colours: Colours) -> None:
    built.add(heading(prose.trajectory_heading(t), 3))
    picks = [(c, pick_cell(data, t.env, c, list(t.groups))) for c in t.conditions]
    found = [(c, p) for c, p in picks if p is not None]
    if not found:
        built.add(paragraph(prose.trajectory_not_drawn(t)))
        return
    reference, root = reference_track(data, t.env, list(t.keypoints))
    series = [
        (
            f"trained with {c} ({p['group']}, seed {p['seed']})",
            episode_track(data, p["label"], list(t.keypoints)),
            colours[c],
        )
        for c, p in found
    ]
    figure = _draw().trajectory_figure(
        reference, root, series, t.keypoints, f"{t.env}, first evaluation episode"
    )
    absent = [c for c, p in picks if p is None]
    built.add_figure(t.name, figure, prose.trajectory_caption(t, absent), t.reference)


def _learning(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    table = learning_curves(data.curves, s.curves)
    envs = [e for e in s.matrix_envs if e in set(table["env"])]
    if not envs:
        return  # no training node stored a learning curve (docs/architecture.md)
    built.tables["learning_curves"] = table
    built.add(heading(prose.LEARNING))
    draw = _draw()
    for env in envs:
        columns = [c for c in s.curves if c in set(table[table["env"] == env]["metric"])]
        figure = draw.learning_figure(table, env, columns, colours)
        built.add_figure(f"fig_learning_{env}", figure, prose.learning_caption(env, columns), None)


def _matrices(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    parts = []
    if s.matrix_envs:
        built.add(heading(prose.MATRICES), paragraph(prose.MATRICES_TEXT))
    for env in s.matrix_envs:
        data_table = matrix(data, env, s.statistics)
        built.tables[f"table_matrix_{env}"] = data_table
        parts.append(data_table)
        shown = display(data_table, ["condition", "group"], MATRIX_METRICS)
        shown = shown.assign(**{FALLS: falls_text(data_table)})
        built.add_table(shown, prose.matrix_caption(env), prose.MATRIX_REFERENCE)
    built.tables["cell_matrix"] = (
        pd.concat(parts, ignore_index=True)
        if parts
        else with_falls(aggregate(data.cells, KEY, stats=s.statistics), data.cells, KEY)
    )


def _video_row(v: Video) -> dict:
    keep = ("label", "env", "group", "condition", "seed", "file", "status", "reason")
    row: dict = {k: getattr(v, k) for k in keep}
    row |= {k: v.clip.get(k) for k in ("frames", "width", "height", "fps", "every")}
    row |= {"episode": v.episode, "eval_seed": v.eval_seed, "steps": v.steps, "fell": v.fell}
    row |= {"seconds": v.seconds, "reference_steps": v.reference_steps}
    return row | {"reference_fell": v.reference_fell, "render_key": v.key}


def _videos(data: StudyData, built: BuiltReport, s: Sections) -> None:
    """The clips, grouped by env; each MP4 read from its render artifact (``clip.mp4``)."""
    videos = [v for v in data.videos if v.label in s.clips]
    if not videos:
        return
    table = pd.DataFrame([_video_row(v) for v in videos])
    built.tables["videos"] = table.astype(
        {
            "seed": "int64",
            "episode": "int64",
            "eval_seed": "Int64",
            "steps": "Int64",
            "frames": "Int64",
            "width": "Int64",
            "height": "Int64",
            "every": "Int64",
            "fps": "float64",
            "seconds": "float64",
            "reference_steps": "Int64",
            "fell": "boolean",
            "reference_fell": "boolean",
        }
    )
    built.add(heading(prose.VIDEOS), paragraph(prose.VIDEOS_TEXT))
    for env in dict.fromkeys(v.env for v in videos):
        built.add(heading(env, 3))
        here = [v for v in videos if v.env == env]
        for v in (v for v in here if v.status == "ok"):
            clip = data.store.read_bytes("render", v.key, "clip.mp4")
            built.add_video(v.file, clip, prose.video_title(v), prose.video_caption(v), None)
        absent = [prose.video_not_rendered(v) for v in here if v.status != "ok"]
        if absent:
            built.add(paragraph(prose.VIDEOS_MISSING), items(absent))


def _left_out(built: BuiltReport, s: Sections) -> None:
    if s.left_out:
        built.add(heading(prose.LEFT_OUT), paragraph(prose.LEFT_OUT_TEXT), items(list(s.left_out)))


def _missing(data: StudyData, built: BuiltReport) -> None:
    built.add(heading(prose.MISSING))
    bad = data.cells[data.cells["status"] != "ok"]
    if bad.empty and not data.problems:
        built.add(paragraph(prose.all_complete(len(data.cells))))
        return
    if data.problems:
        shown = pd.DataFrame(data.problems, columns=["what", "reason"])
        built.add_table(shown, prose.MISSING_ARTIFACTS, None)
    if len(bad):
        shown = bad[["label", "status", "reason"]].rename(columns={"label": "cell"})
        built.add_table(shown, prose.MISSING_CELLS, None)


def _camera(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    if beyond.has_camera_rows(data.sweep):
        beyond.add_camera(data, built, s)


def _detector(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    if detector.has_detectors(data):
        detector.add_detector(data, built)


def _comparisons(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    if s.comparisons:
        beyond.add_comparisons(data, built, s)


#: each section of :data:`ORDER` by name: it adds its blocks, tables and figures, or nothing
#: where the study lacks it (:class:`Sections` says which it has)
SECTIONS: dict[str, Callable[[StudyData, BuiltReport, Sections, Colours], None]] = {
    "experts": _experts,
    "sweep": _sweep,
    "camera": _camera,
    "detector": _detector,
    "mitigation": _mitigation,
    "differences": _differences,
    "comparisons": _comparisons,
    "conditions": _conditions,
    "learning": _learning,
    "matrices": _matrices,
}


def _section(data: StudyData, built: BuiltReport, name: str, s: Sections, colours: Colours):
    """Section ``name`` if the study has it, then the trajectory figures that follow it."""
    SECTIONS[name](data, built, s, colours)
    for t in s.following(name):
        _trajectory(data, built, t, colours)


def build_report(
    params: ReportParams,
    inputs: dict[str, str],
    store: ArtifactStore,
    config: ReportConfig | None = None,
    flow_run_url: str | None = None,
    notice: str | None = None,
) -> BuiltReport:
    """Every table, figure and the Markdown of the report node ``params`` / ``inputs``.

    :param params: the report node's parameters (:class:`posekit.pipeline.params.ReportParams`)
    :param inputs: the report node's input keys by role
    :param store: the store the inputs are read from (through its API only)
    :param config: which sections to build (default: the one ``params`` carries, else
        :class:`~posekit.report.config.ReportConfig`'s defaults)
    :param flow_run_url: the Prefect flow run computing the report, for its header (None:
        "not run under Prefect"); it changes the Markdown, never a table
    :param notice: a notice before the study's own (a rebuilt report's provenance:
        :mod:`posekit.report.rebuild`); it changes the Markdown, never a table
    """
    data = load_study(params, inputs, store)
    sections = derive_sections(params, config)
    colours = condition_colours(data.conditions)
    built = BuiltReport()
    _header(data, built, sections, flow_run_url, notice)
    for name in ORDER:
        _section(data, built, name, sections, colours)
    _videos(data, built, sections)
    _left_out(built, sections)
    _missing(data, built)
    built.markdown = to_markdown(built)
    return built


def save(built: BuiltReport, folder: Path) -> dict[str, list[str]]:
    """Write ``built`` to ``folder``: every table as Parquet and CSV, every figure as PNG, the
    clips, ``report.md`` and the self-contained ``report.html``; then release its figures.

    :return: the names of the tables, figures and videos written
    """
    for name, table in built.tables.items():
        table.to_parquet(folder / f"{name}.parquet", index=False)
        table.to_csv(folder / f"{name}.csv", index=False)
    for name, figure in built.figures.items():
        figure.savefig(
            folder / f"{name}.png", dpi=120, bbox_inches="tight", metadata={"Software": None}
        )
    for name, clip in built.videos.items():  # flat files beside report.md, which links them
        (folder / name).write_bytes(clip)
    (folder / "report.md").write_text(built.markdown)
    (folder / "report.html").write_text(to_html(built, folder))
    close_figures(built)
    return {
        "tables": sorted(built.tables),
        "figures": sorted(built.figures),
        "videos": sorted(built.videos),
    }


def close_figures(built: BuiltReport) -> None:
    """Release the figures of ``built`` once they are saved."""
    if built.figures:
        _draw().close(built.figures.values())
