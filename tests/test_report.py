"""The report of the smoke study: every table and figure file, columns, one row per cell,
failed and missing cells shown with their reason (read through the store's API), sections
driven by the report config, the provenance header, numbering, the statistics (bootstrap
intervals as scipy makes them, paired differences), learning curves, the experts' selection,
and the formatting of numbers."""

from __future__ import annotations

import base64
import hashlib
import io
import re
import subprocess
import sys
from typing import cast

import numpy as np
import pandas as pd
import pytest
import yaml
from scipy import stats as scipy_stats

from posekit import report
from posekit.condition import parse_condition, parse_pattern
from posekit.pipeline.config import StudyConfig
from posekit.pipeline.loading import load_profile
from posekit.pipeline.plan import build_plan
from posekit.pipeline.store import ArtifactStore, Manifest
from posekit.report import stats
from posekit.report.aggregate import KEY, aggregate
from posekit.report.config import MitigationTable, ReportConfig, Statistics, TrajectoryFigure
from posekit.report.formatting import cell_text
from posekit.report.outcomes import falls_text, with_falls
from posekit.report.sections.differences_figure import IQM_VISIBLE

#: smoke has Walker2d dropout cells but no follow-up group (so no mitigation table) and no
#: Humanoid (so no arm figure)
TABLES = [
    "cells",
    "episodes",
    "table_experts",
    "expert_curves",
    "expert_selection",
    "sweep_raw",
    "table_sweep",
    "differences",
    "table_spearman",
    "learning_curves",
    "table_matrix_Hopper-v5",
    "table_matrix_Walker2d-v5",
    "cell_matrix",
]
FIGURES = [
    "fig_experts",
    "fig_sweep",
    "fig_differences",
    "fig_spearman",
    "fig_keypoint_mse",
    "fig_walker_feet",
    "fig_learning_Hopper-v5",
    "fig_learning_Walker2d-v5",
]
DIVERGED = "ValueError: PPO diverged: parameters became NaN at step 256"


class PublicStore:
    """A store that offers only the :class:`ArtifactStore` methods a reader calls: the
    report must not reach the filesystem behind the store (``fs``, ``root``, paths)."""

    ALLOWED = {
        "exists",
        "manifest",
        "manifest_problem",
        "file_inside",
        "file_matches",
        "forget_listings",
        "read_table",
        "read_bytes",
        "failure",
        "failures",
    }

    def __init__(self, store: ArtifactStore) -> None:
        self._store = store

    def __getattr__(self, name: str):
        if name not in self.ALLOWED:
            raise AssertionError(f"the report used store.{name}, outside the store's reading API")
        return getattr(self._store, name)


@pytest.fixture
def smoke(smoke_study):
    """The session's smoke study (tests/conftest.py): cfg, store, nodes, report node."""
    return smoke_study


def _build(node, store, config: ReportConfig | None = None, **kw) -> report.BuiltReport:
    spec = node.spec()
    built = report.build_report(spec.params, spec.inputs, store, config, **kw)
    report.close_figures(built)
    return built


def _report_node(cfg: StudyConfig):
    (node,) = [n for n in build_plan(cfg) if n.stage == "report"]
    return node


def _headings(built: report.BuiltReport) -> list[str]:
    return [b.text for b in built.blocks if b.kind == "heading"]


def test_every_table_and_figure_file_is_written(smoke):
    _, store, _, node = smoke
    files = store.manifest("report", node.key).files
    for name in TABLES:
        assert {f"{name}.parquet", f"{name}.csv"} <= set(files), name
    for name in FIGURES:
        assert f"{name}.png" in files, name
        assert store.read_bytes("report", node.key, f"{name}.png")[:8] == b"\x89PNG\r\n\x1a\n"
    assert {"report.md", "report.html", "study.yaml"} <= set(files)
    # and nothing else: no table or figure of a section the study lacks
    names = {f.rsplit(".", 1)[0] for f in files} - {"report", "manifest", "study"}
    assert names == set(TABLES) | set(FIGURES)


def test_one_row_per_cell_with_the_right_columns(smoke):
    cfg, store, _, node = smoke
    cells = store.read_table("report", node.key, "cells")
    expected = {(c.env, c.condition.text(), c.seed) for c in cfg.cells()}
    assert len(cells) == len(expected) == 2 * 3 * 2
    assert set(zip(cells["env"], cells["condition"], cells["seed"])) == expected
    columns = {"label", "group", "status", "reason", "pose_return", "env_return", "length"}
    assert columns | {"keypoint_mse", "spearman", "pearson", "kendall"} <= set(cells.columns)
    assert (cells["status"] == "ok").all()

    for env in cfg.envs:
        matrix = store.read_table("report", node.key, f"table_matrix_{env}")
        assert len(matrix) == 3  # one row per condition
        assert list(matrix["n_seeds"]) == [2, 2, 2]
        mse = matrix["keypoint_mse_mean"].tolist()
        assert mse == sorted(mse)  # sorted by keypoint MSE
        # the matrix mean is the mean over seeds of each seed's mean over its episodes
        clean = cells[(cells["env"] == env) & (cells["condition"] == "clean")]
        row = matrix[matrix["condition"] == "clean"].iloc[0]
        assert row["pose_return_mean"] == pytest.approx(clean["pose_return"].mean())
        assert row["pose_return_std"] == pytest.approx(clean["pose_return"].std(ddof=1))
        # and its interval is scipy's percentile bootstrap of the seeds' values
        ci = scipy_stats.bootstrap(
            (clean["pose_return"].to_numpy(),),
            np.mean,
            n_resamples=9999,
            method="percentile",
            rng=np.random.default_rng(0),
        ).confidence_interval
        assert (row["pose_return_ci_low"], row["pose_return_ci_high"]) == pytest.approx(
            (ci.low, ci.high)
        )

    sweep = store.read_table("report", node.key, "table_sweep")
    assert list(sweep.columns) == [
        "env",
        "rule",
        "p",
        "spearman_mean",
        "spearman_std",
        "spearman_ci_low",
        "spearman_ci_high",
        "spearman_n",
        "n_seeds",
    ]
    assert len(sweep) == 2 * 3 * 2 and (sweep["n_seeds"] == 2).all()
    assert (sweep["spearman_ci_low"] <= sweep["spearman_mean"]).all()
    assert (sweep["spearman_mean"] <= sweep["spearman_ci_high"]).all()
    t1 = store.read_table("report", node.key, "table_experts")
    columns = {"env", "source", "budget", "selected_timesteps", "reference_length"}
    assert columns | {"reference_return", "short"} <= set(t1.columns)
    assert len(t1) == 2
    episodes = store.read_table("report", node.key, "episodes")
    assert len(episodes) == len(expected) * len(cfg.evaluation.seeds)


def test_markdown_and_html_show_every_section_and_embed_the_figures(smoke):
    _, store, _, node = smoke
    md = store.read_bytes("report", node.key, "report.md").decode()
    headings = ["Provenance", "Experts and references", "Dropout sweep", "Learning curves"]
    for heading in [*headings, "Full matrices", "Missing or failed cells"]:
        assert f"## {heading}" in md, heading
    assert "(n=2)" in md and "±" in md and "(n=2 paired)" in md
    assert re.search(r"\d ± \d\.\d+ \[-?\d\.\d+, -?\d\.\d+\] \(n=2\)", md)  # mean ± std [ci]
    page = store.read_bytes("report", node.key, "report.html").decode()
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(images) == len(FIGURES)
    assert all(base64.b64decode(i)[:4] == b"\x89PNG" for i in images)
    assert "http://" not in page and "https://" not in page  # self-contained


def test_sections_the_study_lacks_are_left_out_and_the_report_says_why(smoke):
    """smoke has no follow-up (mitigation) group and no Humanoid: no mitigation table and no
    arm figure, and a section near the end names each with why; nothing else is listed."""
    _, store, _, node = smoke
    md = store.read_bytes("report", node.key, "report.md").decode()
    built = _build(node, store)
    assert "table_mitigation" not in built.tables and "fig_humanoid_arm" not in built.figures
    assert "Table 3)" not in md and "## Walker2d-v5 mitigation" not in md
    left_out = md.split("## Left out of this report\n\n", 1)[1].split("\n## ", 1)[0]
    listed = [line for line in left_out.splitlines() if line.startswith("- ")]
    assert listed == [
        "- the mitigation table (Walker2d-v5, group followup): the study has no cell of group "
        "followup in Walker2d-v5 under clean, dropout-zero p=0.3 and dropout-masked p=0.3",
        "- the figure fig_humanoid_arm (Humanoid-v5, arm trajectories): the study has no "
        "Humanoid-v5",
    ]
    assert _headings(built)[-2:] == ["Left out of this report", "Missing or failed cells"]
    assert built.markdown == md

    # a study that has every configured section lists none
    config = ReportConfig(mitigation=None, trajectories=[])
    assert "Left out" not in _build(node, store, config).markdown


def test_the_report_config_drives_the_sections(smoke):
    _, store, _, node = smoke
    config = ReportConfig(
        mitigation=MitigationTable(group="main", env="Hopper-v5", reference=None),
        exclude_groups=[],
        differences=[],
        trajectories=[
            TrajectoryFigure(
                name="fig_hopper_foot",
                env="Hopper-v5",
                keypoints=["foot"],
                # a family: every dropout-masked level
                conditions=[parse_pattern("clean"), parse_pattern("dropout-masked")],
                after="sweep",
            )
        ],
    )
    built = _build(node, store, config)
    headings = _headings(built)
    mitigation = "Hopper-v5 mitigation at p = 0.3 (main group)"
    assert mitigation in headings
    assert list(built.tables["table_mitigation"]["condition"]) == [
        "clean",
        "dropout-zero p=0.3",
        "dropout-masked p=0.3",
    ]
    captions = {b.figure or b.label: b.text for b in built.blocks if b.label}
    # the new figure follows the sweep; Walker2d's feet are not configured, so not drawn
    assert headings.index("Hopper-v5 foot trajectories") < headings.index(mitigation)
    # no differences configured: no differences figure
    assert set(built.figures) == set(FIGURES) - {"fig_walker_feet", "fig_differences"} | {
        "fig_hopper_foot"
    }
    assert "differences" not in built.tables and "## Differences" not in built.markdown
    assert "trained with clean and dropout-masked rewards" in captions["fig_hopper_foot"]
    assert captions["fig_hopper_foot"].endswith("(new: not in the reference study)")
    assert captions["fig_hopper_foot"].startswith("Figure 3: ")  # experts, sweep, then this

    # by default the mitigation group is left out of Table 4: here that is every cell
    built = _build(node, store, config.model_copy(update={"exclude_groups": None}))
    assert "table_spearman" not in built.tables and "fig_spearman" not in built.figures
    assert "(reference study: Table 4)" not in built.markdown

    built = _build(node, store, ReportConfig(mitigation=None, trajectories=[]))
    assert "table_mitigation" not in built.tables and "fig_walker_feet" not in built.figures


def test_the_same_store_gives_the_same_tables_and_markdown(smoke):
    _, store, _, node = smoke
    a, b = _build(node, store), _build(node, store)
    assert a.markdown == b.markdown
    assert a.markdown == store.read_bytes("report", node.key, "report.md").decode()
    for name in a.tables:
        pd.testing.assert_frame_equal(a.tables[name], b.tables[name])
    # a flow-run link changes the header, never a table
    url = "http://127.0.0.1:4200/runs/flow-run/0b1c"
    c = _build(node, store, flow_run_url=url)
    assert f"Prefect flow run: {url}" in c.markdown and c.markdown != a.markdown
    assert set(c.tables) == set(a.tables)
    for name in a.tables:
        pd.testing.assert_frame_equal(a.tables[name], c.tables[name])


def test_failed_and_missing_cells_are_shown_with_their_reason(smoke, smoke_copy):
    cfg, _, nodes, node = smoke
    # a copy of the store in which one cell failed in training and one was never run
    copy = smoke_copy
    evals = [n for n in nodes if n.stage == "evaluate" and "expert" not in n.cell]
    failed, never = evals[0], evals[1]
    train = failed.inputs["train"]
    for n in (failed, never):
        copy.remove("evaluate", n.key)
    copy.remove("train", train.key)
    copy.record_failure("train", train.key, train.name, DIVERGED)

    built = _build(node, PublicStore(copy))  # failures are read through the store's API
    cells = built.tables["cells"]
    assert len(cells) == 12  # nothing dropped
    by_label = cells.set_index("label")
    bad = by_label.loc[failed.cell]
    assert bad["status"] == "failed"
    assert bad["reason"] == f"train failed: {DIVERGED}"
    missing = by_label.loc[never.cell]
    assert missing["status"] == "missing" and "not run" in missing["reason"]
    assert (cells["status"] == "ok").sum() == 10
    # the means leave them out and say so
    env, condition = bad["env"], bad["condition"]
    matrix = built.tables[f"table_matrix_{env}"]
    row = matrix[matrix["condition"] == condition].iloc[0]
    assert row["n_seeds"] + row["n_missing"] == 2 and row["n_missing"] >= 1
    # the missing-cells list shows the recorded train failure
    start = next(i for i, b in enumerate(built.blocks) if b.text == "Missing or failed cells")
    listed = [b.table for b in built.blocks[start:] if b.kind == "table"]
    shown = pd.concat(listed).set_index("cell")
    assert shown.loc[failed.cell, "reason"] == f"train failed: {DIVERGED}"
    assert shown.loc[never.cell, "status"] == "missing"


def test_importing_the_report_does_not_import_matplotlib():
    """Not the package, nor any of its modules: a figure imports matplotlib when drawn."""
    code = (
        "import importlib, pkgutil, sys, posekit.report as r\n"
        "for m in pkgutil.walk_packages(r.__path__, 'posekit.report.'):\n"
        "    importlib.import_module(m.name)\n"
        "print('matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize(
    "mean, std, n, digits, text",
    [
        (12.345, 1.234, 3, None, "12.3 ± 1.2 (n=3)"),
        (0.98765, 0.01234, 2, 3, "0.988 ± 0.012 (n=2)"),
        (512.0, 0.0, 1, None, "512 (n=1)"),
        (float("nan"), float("nan"), 0, None, "— (n=0)"),
        (0.0001234, 0.00001, 3, None, "1.23e-04 ± 1.0e-05 (n=3)"),
    ],
)
def test_mean_std_format(mean, std, n, digits, text):
    assert report.mean_std(mean, std, n, digits) == text


def test_mean_std_with_an_interval():
    assert report.mean_std(12.345, 1.234, 3, None, 11.0, 13.51) == "12.3 ± 1.2 [11.0, 13.5] (n=3)"
    assert report.mean_std(512.0, 0.0, 1, None, 512.0, 512.0) == "512 (n=1)"  # no interval
    assert report.mean_std(1.2e-4, 1e-5, 2, None, 1.1e-4, 1.3e-4) == (
        "1.20e-04 ± 1.0e-05 [1.1e-04, 1.3e-04] (n=2)"
    )


def test_a_metric_undefined_for_a_seed_says_how_many_seeds_it_is_over():
    cells = pd.DataFrame(
        {
            "group": "main",
            "env": "Hopper-v5",
            "condition": "clean",
            "seed": [0, 1, 2, 3],
            "status": ["ok", "ok", "ok", "failed"],
            "spearman": [0.5, np.nan, 0.7, 0.9],  # seed 1: a constant reward
            "env_return": [10.0, 20.0, 30.0, np.nan],
        }
    )
    row = aggregate(cells, KEY, ("spearman", "env_return"), Statistics(resamples=999)).iloc[0]
    assert (row["n_seeds"], row["n_missing"]) == (3, 1)
    assert (row["spearman_n"], row["env_return_n"]) == (2, 3)
    assert row["spearman_mean"] == pytest.approx(0.6)
    assert row["spearman_std"] == pytest.approx(np.std([0.5, 0.7], ddof=1))
    assert cell_text(row, "spearman").endswith("(n=2 of 3, 1 missing)")
    assert cell_text(row, "env_return").endswith("(n=3, 1 missing)")
    # an older artifact's nullable column (pd.NA where a value is missing), or an infinite one
    nullable = cells.astype({"spearman": "Float64"})
    nullable["env_return"] = [10.0, np.inf, 30.0, np.nan]
    again = aggregate(nullable, KEY, ("spearman", "env_return"), Statistics(resamples=999))
    assert (again.iloc[0]["spearman_n"], again.iloc[0]["env_return_n"]) == (2, 2)
    assert again.iloc[0]["spearman_mean"] == pytest.approx(0.6)


def test_colours_are_consistent_per_rule_and_family():
    conditions = ["clean", "dropout-zero p=0.3", "dropout-masked p=0.3"]
    texts = [*conditions, "jitter sigma=0.05", "jitter sigma=0.1"]
    colours = report.condition_colours([parse_condition(t) for t in texts])
    assert colours["dropout-zero p=0.3"] == report.RULE_COLOURS["zero"]
    assert colours["dropout-masked p=0.3"] == report.RULE_COLOURS["masked"]
    # a family's strongest level has the family colour, a weaker one a lighter shade of it
    assert colours["jitter sigma=0.1"] == report.FAMILY_COLOURS["jitter"]
    assert colours["jitter sigma=0.05"] != colours["jitter sigma=0.1"]


def test_every_registered_family_has_its_own_colour_in_every_figure():
    """Derived from the registry: each name a family writes has a colour, no two alike, and
    the same whichever other conditions a figure shows."""
    from posekit.corruption import known_names
    from posekit.report.colours import family_colour

    names = ["clean", *known_names()]
    colours = [family_colour(n) for n in names]
    assert None not in colours and len(set(colours)) == len(names)
    swap, ar1 = parse_condition("swap p=0.1 length=2.0"), parse_condition("ar1 sigma=0.1 rho=0.9")
    alone = report.condition_colours([swap])
    together = report.condition_colours([ar1, swap])
    assert alone["swap p=0.1 length=2.0"] == together["swap p=0.1 length=2.0"]


def test_posekit_report_copies_the_report_files(smoke, tmp_path, capsys):
    from posekit.flows.cli import main

    _, store, _, node = smoke
    out = tmp_path / "out"
    args = ["report", "--profile", "smoke", "--store", store.url, "--out", str(out)]
    assert main([*args, "--only", ".md", ".png", ".csv"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"report.md", *(f"{f}.png" for f in FIGURES), *(f"{t}.csv" for t in TABLES)} == names
    assert (out / "report.md").read_bytes() == store.read_bytes("report", node.key, "report.md")
    (tmp_path / "empty").mkdir()  # a store with nothing in it (no store at all: test_hostile)
    empty = ["report", "--profile", "smoke", "--store", str(tmp_path / "empty")]
    assert main([*empty, "--out", str(out)]) == 2
    assert "has no report" in capsys.readouterr().err


# -- the provenance header, the notice and numbering ------------------------------------------


def test_the_provenance_header_names_each_field(smoke):
    cfg, store, _, node = smoke
    built = _build(node, store)
    header = next(b.items for b in built.blocks if b.kind == "list")
    fields = dict(item.split(": ", 1) for item in header)
    params = node.params
    assert fields["study"] == "smoke"
    assert (
        params.config_hash
        and params.config_hash in fields["config hash (sha256 of the study config)"]
    )
    assert fields["posekit version"] == params.posekit_version != ""
    for stage, version in params.code_versions.items():
        assert f"{stage} {version}" in fields["code versions (per stage)"]
    for library, version in params.libraries.items():
        assert f"{library} {version}" in fields["library versions"]
    assert "scipy" in params.libraries
    # the date is the newest input manifest's, the compute time their summed duration
    manifests = [
        store.manifest(role.split("/")[0], key) for role, key in node.spec().inputs.items()
    ]
    newest = max(m.data["created"] for m in manifests)
    assert fields["date"].startswith(f"{newest} (the newest input artifact")
    total = sum(m.data["duration_s"] for m in manifests)
    assert fields["compute time, summed over nodes"].startswith(report.formatting.duration(total))
    assert f"all {len(manifests)} input artifacts" in fields["compute time, summed over nodes"]
    assert fields["Prefect flow run"] == "not run under Prefect"
    assert fields["regenerate with"] == "posekit run --profile smoke"
    # the Markdown and the page show it
    md = built.markdown
    assert (
        "- Prefect flow run: not run under Prefect" in md and "- regenerate with: posekit run" in md
    )
    page = report.to_html(built)
    assert "<li>Prefect flow run: not run under Prefect</li>" in page


def test_a_report_saves_its_study_config_and_the_command_that_runs_it(smoke, tmp_path):
    """The report holds its study config as ``study.yaml``, which reads back as the same
    config; an edited config of a profile's name is regenerated from that file, not from a
    profile or from a file the report does not have."""
    cfg, store, _, node = smoke
    built = _build(node, store)
    folder = tmp_path / "report"
    folder.mkdir()
    report.save(built, folder)
    assert StudyConfig.from_dict(yaml.safe_load((folder / "study.yaml").read_text())) == cfg
    data = cfg.model_dump(mode="json")
    data["report"]["notice"] = "an edited notice"
    edited = StudyConfig.from_dict(data)
    command = _report_node(edited).params.command
    assert command.startswith("posekit run study.yaml  # the study config, edited from the smoke")
    assert _report_node(cfg).params.command == "posekit run --profile smoke"


def test_the_smoke_report_opens_with_its_notice(smoke):
    cfg, store, _, node = smoke
    md = store.read_bytes("report", node.key, "report.md").decode()
    first = md.splitlines()[0]
    assert first == f"**{cfg.report.notice}**" and "numbers mean nothing" in first
    page = store.read_bytes("report", node.key, "report.html").decode()
    assert page.index('class="notice"') < page.index("<h1>")
    # a study without a notice opens with its title
    plain = _build(node, store, ReportConfig())
    assert plain.markdown.splitlines()[0] == "# posekit study: smoke"


def _labels(built: report.BuiltReport, kind: str) -> list[int]:
    return [int(b.label.split()[1]) for b in built.blocks if b.label.startswith(kind)]


def test_tables_and_figures_are_numbered_in_order_with_their_reference(smoke):
    _, store, _, node = smoke
    for config in (None, ReportConfig(trajectories=[], differences=[]), ReportConfig()):
        built = _build(node, store, config)
        for kind in ("Table", "Figure"):
            numbers = _labels(built, kind)
            assert numbers == list(range(1, len(numbers) + 1)), (kind, numbers)
        numbered = [b for b in built.blocks if b.kind in ("table", "figure")]
        assert all(b.label and b.text.startswith(f"{b.label}: ") for b in numbered)
        for b in numbered:
            assert re.search(r"\((reference study: .+|new: not in the reference study)\)$", b.text)
        # headings carry no number: a number belongs to one table or figure
        assert not any(re.match(r"(Table|Figure) \d", h) for h in _headings(built))
    built = _build(node, store)
    by_name = {b.figure: b.text for b in built.blocks if b.kind == "figure"}
    assert by_name["fig_sweep"].endswith("(reference study: Figure 2)")
    assert by_name["fig_walker_feet"].endswith("(reference study: Figure 5)")
    assert by_name["fig_spearman"].endswith("(reference study: Figure 3)")
    assert by_name["fig_experts"].endswith("(new: not in the reference study)")
    # the Markdown's captions are numbered the same way
    md_tables = [int(n) for n in re.findall(r"^\*Table (\d+):", built.markdown, re.M)]
    assert md_tables == list(range(1, len(md_tables) + 1))


def test_a_hopper_only_study_has_one_sweep_panel_and_nothing_of_walker(smoke):
    """The Hopper nodes of a Hopper-only smoke study have the smoke store's keys."""
    _, store, _, _ = smoke
    data = load_profile("smoke").model_dump(mode="json")
    data |= {"envs": ["Hopper-v5"], "experts": {"Hopper-v5": data["experts"]["Hopper-v5"]}}
    node = _report_node(StudyConfig.from_dict(data))
    spec = node.spec()
    built = report.build_report(spec.params, spec.inputs, store)
    try:
        assert (built.tables["cells"]["status"] == "ok").all()
        sweep = built.figures["fig_sweep"]
        assert [ax.get_title() for ax in sweep.axes] == ["Hopper-v5"]  # one panel
        shown, left_out = built.markdown.split("## Left out of this report", 1)
        assert "Walker" not in shown  # only where the configured Walker2d sections are listed
        assert (
            "the figure fig_walker_feet (Walker2d-v5, foot trajectories (both feet)): the "
            "study has no Walker2d-v5" in left_out
        )
        assert "fig_walker_feet" not in built.figures and "table_mitigation" not in built.tables
        assert set(built.tables["differences"]["env"]) == {"Hopper-v5"}
        assert set(built.figures) == {
            "fig_experts",
            "fig_sweep",
            "fig_differences",
            "fig_spearman",
            "fig_keypoint_mse",
            "fig_learning_Hopper-v5",
        }
        for kind in ("Table", "Figure"):
            numbers = _labels(built, kind)
            assert numbers == list(range(1, len(numbers) + 1))
    finally:
        report.close_figures(built)


def test_the_sweep_figure_has_a_panel_per_env(smoke):
    _, store, _, node = smoke
    spec = node.spec()
    built = report.build_report(spec.params, spec.inputs, store)
    try:
        titles = [ax.get_title() for ax in built.figures["fig_sweep"].axes]
        assert titles == ["Hopper-v5", "Walker2d-v5"]
        caption = next(b.text for b in built.blocks if b.figure == "fig_sweep")
        assert "one panel per env (Hopper-v5, Walker2d-v5)" in caption
    finally:
        report.close_figures(built)


# -- statistics ------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["percentile", "BCa"])
def test_a_bootstrap_interval_is_scipys(method):
    values = [12.0, 15.5, 13.25]  # three seeds
    config = Statistics(method=method, resamples=9999, seed=7)
    got = stats.interval(values, config)
    expected = scipy_stats.bootstrap(
        (np.array(values),),
        np.mean,
        n_resamples=9999,
        confidence_level=0.95,
        method=method,
        rng=np.random.default_rng(7),
    ).confidence_interval
    assert (got.low, got.high) == (expected.low, expected.high)
    assert got.method == method
    assert stats.interval(values, config) == got  # deterministic
    assert np.isnan(stats.interval([12.0], config).low)  # one seed: no interval
    assert stats.sample_std(values) == pytest.approx(np.std(values, ddof=1))


def test_bca_that_cannot_be_computed_falls_back_to_percentile(monkeypatch):
    config = Statistics(method="BCa")
    same = stats.interval([2.0, 2.0, 2.0], config)  # identical values: no resampling needed
    assert (same.low, same.high) == (2.0, 2.0)
    real = scipy_stats.bootstrap

    def degenerate(data, statistic, **kw):  # what scipy returns when BCa degenerates
        result = real(data, statistic, **kw)
        if kw["method"] == "BCa":
            result.confidence_interval = type(result.confidence_interval)(np.nan, np.nan)
        return result

    monkeypatch.setattr(scipy_stats, "bootstrap", degenerate)
    got = stats.interval([1.0, 2.0, 4.0], config)
    expected = real(
        (np.array([1.0, 2.0, 4.0]),),
        np.mean,
        n_resamples=9999,
        method="percentile",
        rng=np.random.default_rng(0),
    ).confidence_interval
    assert got.method == "percentile" and (got.low, got.high) == (expected.low, expected.high)


@pytest.mark.parametrize("method", ["percentile", "BCa"])
def test_a_paired_difference_that_is_constant_has_zero_width(method):
    a = {0: 3.0, 1: 5.5, 2: 4.25}
    b = {0: 1.0, 1: 3.5, 2: 2.25}  # a - b = 2 for every seed
    d = stats.difference(a, b, Statistics(method=method))
    assert (d.pairing, d.n, d.mean, d.std) == ("paired", 3, 2.0, 0.0)
    assert d.low == d.high == 2.0
    # the same values without shared seeds: unpaired, and no longer of zero width
    u = stats.difference(a, {10 + s: v for s, v in b.items()}, Statistics(method=method))
    assert u.pairing == "unpaired" and u.mean == pytest.approx(2.0) and np.isnan(u.std)
    assert u.low < 2.0 < u.high


def test_a_paired_difference_is_the_interval_of_per_seed_differences():
    a, b = {0: 1.0, 1: 4.0, 2: 2.0}, {0: 0.5, 1: 1.0, 2: 2.5}
    d = stats.difference(a, b, Statistics())
    diffs = np.array([0.5, 3.0, -0.5])
    expected = scipy_stats.bootstrap(
        (diffs,), np.mean, n_resamples=9999, method="percentile", rng=np.random.default_rng(0)
    ).confidence_interval
    assert (d.low, d.high) == (expected.low, expected.high)
    assert d.std == pytest.approx(np.std(diffs, ddof=1))


def test_the_differences_figure_caption_says_when_the_iqm_is_drawn(smoke):
    _, store, _, node = smoke
    built = _build(node, store)
    (caption,) = [b.text for b in built.blocks if b.figure == "fig_differences"]
    assert "95% bootstrap interval" in caption
    assert f"more than {IQM_VISIBLE:.0%} of the panel's x span from the mean's" in caption
    # 2 seeds: the IQM is the mean, so only the mean is drawn
    gids = {line.get_gid() for ax in built.figures["fig_differences"].axes for line in ax.lines}
    assert gids == {None, "mean", "mean-interval"}


def test_the_differences_table_pairs_cells_by_seed(smoke):
    _, store, _, node = smoke
    built = _build(node, store)
    table = built.tables["differences"]
    cells = built.tables["cells"].set_index(["env", "condition", "seed"])
    row = table[
        (table["env"] == "Walker2d-v5")
        & (table["a"] == "dropout-masked p=0.3")
        & (table["b"] == "dropout-zero p=0.3")
        & (table["metric"] == "spearman")
    ].iloc[0]

    def spearman(condition: str, seed: int) -> float:
        return cast(float, cells.loc[("Walker2d-v5", condition, seed), "spearman"])

    per_seed = [
        spearman("dropout-masked p=0.3", s) - spearman("dropout-zero p=0.3", s) for s in (0, 1)
    ]
    assert (row["pairing"], row["n"]) == ("paired", 2)
    assert row["mean"] == pytest.approx(np.mean(per_seed))
    assert row["std"] == pytest.approx(np.std(per_seed, ddof=1))
    assert row["ci_low"] <= row["mean"] <= row["ci_high"]
    # the claim statistics: 2 seeds, 4 sign flips, so a two-sided p of 0.5 or 1
    assert row["iqm"] == pytest.approx(np.mean(per_seed))  # 2 values: nothing cut
    assert row["poi"] == np.mean([(d > 0) + 0.5 * (d == 0) for d in per_seed])
    assert (row["permutations"], row["exact"]) == (4, True) and row["p_value"] in (0.5, 1.0)
    assert row["better"] == "higher"
    assert set(table[table["metric"] == "keypoint_mse"]["better"]) == {"lower"}
    header = r"\|\s*P\(a better\) \[CI\]\s*\|\s*permutation p\s*\|\s*seeds for 80% power\s*\|"
    assert re.search(header, built.markdown)
    pairs = set(zip(table["env"], table["a"], table["b"]))
    assert pairs == {
        (env, a, b)
        for env in ("Hopper-v5", "Walker2d-v5")
        for a, b in (
            ("dropout-masked p=0.3", "dropout-zero p=0.3"),
            ("dropout-zero p=0.3", "clean"),
        )
    }


# -- learning curves, experts and axes -------------------------------------------------------


def _curve(group, condition, seed, offset, steps=(100_000, 200_000, 300_000)):
    return pd.DataFrame(
        {
            "label": f"Hopper-v5 | {condition} | seed {seed} | {group}",
            "group": group,
            "env": "Hopper-v5",
            "condition": condition,
            "seed": seed,
            "iteration": range(1, len(steps) + 1),
            "timesteps": list(steps),
            "rollout/ep_trained_return_mean": [offset + i for i in range(len(steps))],
            "rollout/ep_pose_clean_return_mean": [2 * offset + i for i in range(len(steps))],
        }
    )


def test_the_learning_curve_figure_has_a_line_per_condition():
    from posekit.report.sections.learning import learning_curves, learning_figure

    curves = pd.concat(
        [
            _curve("main", "clean", 0, 10.0),
            _curve("main", "clean", 1, 12.0),
            _curve("main", "dropout-zero p=0.3", 0, 5.0),
            _curve("main", "dropout-zero p=0.3", 1, 7.0),
            _curve("main", "dropout-masked p=0.3", 0, 8.0),  # one seed: no band
            _curve("followup", "clean", 0, 20.0, steps=(250_000, 500_000)),
        ],
        ignore_index=True,
    )
    columns = ("rollout/ep_trained_return_mean", "rollout/ep_pose_clean_return_mean")
    table = learning_curves(curves, (*columns, "rollout/not_logged"))
    assert list(dict.fromkeys(table["metric"])) == list(columns)  # absent columns skipped
    clean = table[(table["condition"] == "clean") & (table["group"] == "main")]
    first = clean[clean["metric"] == columns[0]].iloc[0]
    assert (first["mean"], first["min"], first["max"], first["n_seeds"]) == (11.0, 10.0, 12.0, 2)
    colours = report.condition_colours([parse_condition(t) for t in curves["condition"]])
    figure = learning_figure(table, "Hopper-v5", columns, colours)
    try:
        assert len(figure.axes) == 2  # a panel per column
        for ax in figure.axes:
            labels = [line.get_label() for line in ax.get_lines()]
            assert labels == [
                "clean [main] (n=2)",
                "dropout-zero p=0.3 (n=2)",
                "dropout-masked p=0.3 (n=1)",
                "clean [followup] (n=1)",
            ]
            assert len(ax.collections) == 2  # bands for the conditions with two seeds
            assert ax.get_xlabel() == "env steps (×10³)"
            figure.canvas.draw()
            assert ax.xaxis.get_offset_text().get_text() == ""
            assert ax.yaxis.get_offset_text().get_text() == ""
        line = figure.axes[0].get_lines()[0]
        assert np.asarray(line.get_xdata()).tolist() == [100.0, 200.0, 300.0]  # scaled
    finally:
        report.close_figures(report.BuiltReport(figures={"f": figure}))


def test_no_figure_has_a_floating_scale_factor(smoke):
    _, store, _, node = smoke
    spec = node.spec()
    built = report.build_report(spec.params, spec.inputs, store)
    try:
        for name, figure in built.figures.items():
            figure.canvas.draw()
            for ax in figure.axes:
                for axis in (ax.xaxis, ax.yaxis):
                    assert axis.get_offset_text().get_text() == "", (name, ax.get_ylabel())
        mse = built.figures["fig_keypoint_mse"].axes[0].get_ylabel()
        assert re.fullmatch(r"keypoint MSE to the reference \((10[⁻⁰¹²³⁴⁵⁶⁷⁸⁹]+ )?m²\)", mse)
    finally:
        report.close_figures(built)


class SelectionStore(PublicStore):
    """The smoke store with each expert's ``selection.parquet`` and ``selected_timesteps``
    replaced by a hand-made one, or removed (None: an expert made before selection)."""

    def __init__(self, store: ArtifactStore, selections: dict[str, pd.DataFrame | None]):
        super().__init__(store)
        self._selections = selections  # by expert key
        self._bytes = {}
        for key, table in selections.items():
            if table is not None:
                buffer = io.BytesIO()
                table.to_parquet(buffer)
                self._bytes[key] = buffer.getvalue()

    def manifest(self, stage, key):
        m = self._store.manifest(stage, key)
        if stage != "expert" or m is None or key not in self._selections:
            return m
        data = dict(m.data)
        files = {k: v for k, v in m.files.items() if not k.startswith("selection")}
        summary = {k: v for k, v in m.summary.items() if not k.startswith("selected")}
        kept = self._selections[key]
        if kept is not None:
            blob = self._bytes[key]
            files["selection.parquet"] = {
                "bytes": len(blob),
                "sha256": hashlib.sha256(blob).hexdigest(),
            }
            summary["selected_timesteps"] = int(kept.loc[kept["selected"], "timesteps"].iloc[0])
        data["files"], data["summary"] = files, summary
        return Manifest(stage, key, data)

    def read_bytes(self, stage, key, name, limit=None):
        if stage == "expert" and name == "selection.parquet" and key in self._selections:
            assert self._selections[key] is not None, "read a selection the manifest lacks"
            return self._bytes[key]
        return self._store.read_bytes(stage, key, name, limit)

    def file_matches(self, stage, key, name, record):
        if stage == "expert" and name == "selection.parquet" and key in self._selections:
            return hashlib.sha256(self.read_bytes(stage, key, name)).hexdigest() == record["sha256"]
        return self._store.file_matches(stage, key, name, record)

    def read_table(self, stage, key, name):
        return pd.read_parquet(io.BytesIO(self.read_bytes(stage, key, f"{name}.parquet")))


def test_table_1_shows_the_kept_checkpoint_and_the_selection_curve(smoke):
    _, store, _, node = smoke
    inputs = node.spec().inputs
    walker, hopper = inputs["expert/Walker2d-v5"], inputs["expert/Hopper-v5"]
    # the smoke experts select: Table 1 says which step each kept
    built = _build(node, store)
    t1 = built.tables["table_experts"].set_index("env")
    for env in ("Hopper-v5", "Walker2d-v5"):
        summary = store.manifest("expert", inputs[f"expert/{env}"]).summary
        assert t1.loc[env, "selected_timesteps"] == summary["selected_timesteps"]
    selection = pd.DataFrame(
        {
            "timesteps": [0, 1024, 2048],
            "mean_return": [3.0, 9.5, 7.0],
            "mean_length": [12.0, 40.0, 31.0],
            "min_length": [9, 40, 20],
            "selected": [False, True, False],
        }
    )
    # a hand-made selection for Walker2d; Hopper's expert as made before selection existed
    selections = {walker: selection, hopper: None}
    built = _build(node, SelectionStore(store, selections))
    t1 = built.tables["table_experts"].set_index("env")
    assert t1.loc["Walker2d-v5", "selected_timesteps"] == 1024
    assert t1.loc["Walker2d-v5", "selection_evaluations"] == 3
    assert pd.isna(t1.loc["Hopper-v5", "selected_timesteps"])  # no selection: tolerated
    shown = next(b.table for b in built.blocks if b.label == "Table 1")
    assert shown is not None
    shown = shown.set_index("env")
    assert shown.loc["Walker2d-v5", "kept model"] == "step 1,024 (best of 3 evaluations)"
    assert shown.loc["Hopper-v5", "kept model"] == "the final model (no selection recorded)"
    assert list(built.tables["expert_selection"]["env"]) == ["Walker2d-v5"] * 3
    caption = next(b.text for b in built.blocks if b.figure == "fig_experts")
    assert "the star is the model kept as the expert" in caption
    # the figure is drawn again here (the _build above closed it) to look at its panels
    spec = node.spec()
    reader = SelectionStore(store, selections)
    again = report.build_report(spec.params, spec.inputs, reader)  # type: ignore[arg-type]  # a reader
    try:
        top = again.figures["fig_experts"].axes[1]  # Walker2d-v5's return panel
        stars = [line for line in top.get_lines() if line.get_label() == "kept model"]
        assert len(stars) == 1 and list(stars[0].get_ydata()) == [9.5]
    finally:
        report.close_figures(again)
    # no expert with a selection: the caption says each is its final model
    built = _build(node, SelectionStore(store, {walker: None, hopper: None}))
    assert "expert_selection" not in built.tables
    caption = next(b.text for b in built.blocks if b.figure == "fig_experts")
    assert "each is its final model" in caption


def test_a_reference_shorter_than_requested_is_flagged(smoke):
    _, store, _, node = smoke

    class Short(PublicStore):
        def manifest(self, stage, key):
            m = self._store.manifest(stage, key)
            if stage == "reference" and m is not None and m.data["cell"] == "Hopper-v5":
                data = dict(m.data)
                data["summary"] = {**m.summary, "length": 17, "terminated": True}
                return Manifest(stage, key, data)
            return m

    built = _build(node, Short(store))
    t1 = built.tables["table_experts"].set_index("env")
    assert bool(t1.loc["Hopper-v5", "short"]) and not bool(t1.loc["Walker2d-v5", "short"])
    assert "SHORTER THAN REQUESTED: the expert fell after 17 of 40 frames" in built.markdown


class StatesStore(PublicStore):
    """The smoke store with one evaluation's ``states`` replaced by a hand-made table and
    another's removed (an evaluation made before states were kept)."""

    def __init__(self, store: ArtifactStore, replaced: str, states: pd.DataFrame, removed: str):
        super().__init__(store)
        self._replaced, self._removed = replaced, removed
        buffer = io.BytesIO()
        states.to_parquet(buffer)
        self._states = buffer.getvalue()

    def manifest(self, stage, key):
        m = self._store.manifest(stage, key)
        if stage != "evaluate" or key not in (self._removed, self._replaced) or m is None:
            return m
        data = dict(m.data)
        files = {k: v for k, v in m.files.items() if k != "states.parquet"}
        if key == self._replaced:  # committed with these states (their sha256 recorded)
            files["states.parquet"] = {"sha256": hashlib.sha256(self._states).hexdigest()}
        data["files"] = files
        return Manifest(stage, key, data)

    def read_bytes(self, stage, key, name, limit=None):
        if stage == "evaluate" and name == "states.parquet":
            assert key != self._removed, "read states the manifest lacks"
            if key == self._replaced:
                return self._states
        return self._store.read_bytes(stage, key, name, limit)

    def file_matches(self, stage, key, name, record):
        if stage == "evaluate" and name == "states.parquet" and key == self._replaced:
            return hashlib.sha256(self._states).hexdigest() == record["sha256"]
        return self._store.file_matches(stage, key, name, record)

    def read_table(self, stage, key, name):
        return pd.read_parquet(io.BytesIO(self.read_bytes(stage, key, f"{name}.parquet")))


def test_distance_and_falls_come_from_the_stored_states(smoke):
    cfg, store, _, node = smoke
    inputs = node.spec().inputs
    cells = store.read_table("report", node.key, "cells").set_index("label")
    episodes = store.read_table("report", node.key, "episodes")
    # every cell: its episodes' distances and falls are those of its evaluation's states
    for cell in cfg.cells():
        states = store.read_table("evaluate", inputs[f"evaluate/{cell.label}"], "states")
        last = states.groupby("episode").last()
        first = states.groupby("episode").first()
        mine = episodes[
            (episodes["env"] == cell.env)
            & (episodes["group"] == cell.group)
            & (episodes["condition"] == cell.condition.text())
            & (episodes["seed"] == cell.seed)
        ].set_index("episode")
        assert mine["distance"].to_numpy() == pytest.approx(
            (last["qpos_0"] - first["qpos_0"]).to_numpy()
        )
        assert list(mine["fell"]) == list(last["terminated"])
        row = cells.loc[cell.label]
        assert row["distance"] == pytest.approx(mine["distance"].mean())
        assert row["falls"] == int(last["terminated"].sum())
    # Table 1: the reference's distance over its frames
    t1 = store.read_table("report", node.key, "table_experts").set_index("env")
    for env in cfg.envs:
        frames = store.read_table("reference", inputs[f"reference/{env}"], "frames")
        x = frames["qpos_0"]
        assert t1.loc[env, "reference_distance"] == pytest.approx(x.iloc[-1] - x.iloc[0])

    # hand-made states for one cell's two episodes: episode 0 goes 0.5 -> 2.5 m and stays
    # up, episode 1 goes back 0.75 m and falls; another cell's evaluation has no states
    assert len(cfg.evaluation.seeds) == 2
    a, b = [c for c in cfg.cells() if c.env == "Hopper-v5" and c.condition.text() == "clean"]
    made = pd.DataFrame(
        {
            "episode": [0, 0, 0, 1, 1],
            "step": [0, 1, 2, 0, 1],
            "qpos_0": [0.5, 1.0, 2.5, 0.25, -0.5],
            "terminated": [False, False, False, False, True],
        }
    )
    reader = StatesStore(
        store, inputs[f"evaluate/{a.label}"], made, removed=inputs[f"evaluate/{b.label}"]
    )
    built = _build(node, reader)
    mine = built.tables["cells"].set_index("label")
    eps = built.tables["episodes"]
    a_eps = eps[(eps["env"] == "Hopper-v5") & (eps["condition"] == "clean")]
    a_eps = a_eps[a_eps["seed"] == a.seed].set_index("episode")
    assert list(a_eps["distance"]) == pytest.approx([2.0, -0.75])
    assert list(a_eps["fell"]) == [False, True]
    assert mine.loc[a.label, "distance"] == pytest.approx(0.625)
    assert mine.loc[a.label, "falls"] == 1
    assert pd.isna(mine.loc[b.label, "distance"]) and pd.isna(mine.loc[b.label, "falls"])
    b_eps = eps[(eps["env"] == "Hopper-v5") & (eps["condition"] == "clean")]
    assert b_eps[b_eps["seed"] == b.seed]["fell"].isna().all()
    # the matrix: the clean row's distance and falls are over the seed that has them
    matrix = built.tables["table_matrix_Hopper-v5"].set_index("condition")
    assert matrix.loc["clean", "distance_mean"] == pytest.approx(0.625)
    assert (matrix.loc["clean", "falls"], matrix.loc["clean", "episodes"]) == (1, 2)
    caption = "full matrix of Hopper-v5"
    shown = next(b.table for b in built.blocks if b.kind == "table" and caption in b.text)
    assert shown is not None
    texts = shown.set_index("condition")["episodes that fell"]
    assert texts.loc["clean"] == "1 of 2"
    # shown in centimetres (n counts the row's seeds, not those with a distance)
    assert str(shown.set_index("condition").loc["clean", "distance (m)"]).startswith("0.62 (n=")
    # the other conditions count every episode of their seeds
    hopper = cells[cells["env"] == "Hopper-v5"]
    for condition, row in matrix.drop(index="clean").iterrows():
        part = hopper[hopper["condition"] == condition]
        assert row["falls"] == part["falls"].sum() and row["episodes"] == part["n_episodes"].sum()
        assert texts.loc[str(condition)] == f"{int(row['falls'])} of {int(row['episodes'])}"
    # distance can be compared like any metric: further is better, paired by seed
    config = ReportConfig.model_validate(
        {"differences": [{"a": "dropout-masked", "b": "clean", "metrics": ["distance"]}]}
    )
    table = _build(node, store, config).tables["differences"]
    row = table[table["env"] == "Hopper-v5"].iloc[0]
    per_seed = [
        cells.loc[f"Hopper-v5 | dropout-masked p=0.3 | seed {s} | main", "distance"]
        - cells.loc[f"Hopper-v5 | clean | seed {s} | main", "distance"]
        for s in (0, 1)
    ]
    assert (row["metric"], row["better"], row["n"]) == ("distance", "higher", 2)
    assert row["mean"] == pytest.approx(np.mean(per_seed))
    # a failed cell's episodes are not counted, even where its falls are known
    failed = built.tables["cells"].copy()
    failed.loc[failed["label"] == a.label, "status"] = "failed"
    counted = with_falls(matrix.reset_index()[KEY], failed, KEY)
    assert counted.set_index("condition").loc["clean", "falls"] is pd.NA
    # no cell with known falls: the count is unknown, not 0
    none_known = built.tables["cells"].copy()
    none_known["falls"] = pd.array([pd.NA] * len(none_known), dtype="Int64")
    empty = with_falls(matrix.reset_index()[KEY], none_known, KEY)
    assert empty["falls"].isna().all() and falls_text(empty) == ["—"] * len(empty)


def test_table_1_says_how_many_selection_evaluations_ran_and_why_fewer_than_asked(smoke):
    """smoke's experts ask for 20 evaluations over 2,048 steps (one every 102), but an
    evaluation waits for a rollout start and their rollouts are 512 steps: 4 ran (at 512,
    1,024, 1,536 and the end), which Table 1 counts from the expert's own record and a
    sentence below it explains with those numbers."""
    _, store, _, node = smoke
    built = _build(node, store)
    t1 = built.tables["table_experts"].set_index("env")
    for env in ("Hopper-v5", "Walker2d-v5"):
        assert t1.loc[env, "selection_evaluations"] == 4
        assert t1.loc[env, "selection_every"] == 2048 // 20
        assert t1.loc[env, "rollout_steps"] == 512
        assert (
            f"{env}'s expert ran 4 selection evaluations where its interval of 102 steps over "
            "2,048 asks for 20: an evaluation waits for the next rollout start, and its "
            "rollouts are 512 steps long" in built.markdown
        )
    assert built.markdown.count("(best of 4 evaluations)") == 2
