"""The report of the smoke study: every table and figure file, columns, one row per cell,
failed and missing cells shown with their reason (read through the store's API), sections
driven by the report config, and the formatting of numbers."""

from __future__ import annotations

import base64
import re
import subprocess
import sys

import pandas as pd
import pytest

from posekit import report
from posekit.config import MitigationTable, ReportConfig, TrajectoryFigure, load_profile
from posekit.plan import build_plan, decide
from posekit.stages import execute
from posekit.store import ArtifactStore

#: smoke has Walker2d dropout cells but no follow-up group (so no Table 3) and no Humanoid
#: (so no Figure 6)
TABLES = [
    "cells",
    "episodes",
    "table1_experts",
    "sweep_raw",
    "table2_sweep",
    "table4_spearman",
    "table5_matrix_Hopper-v5",
    "table5_matrix_Walker2d-v5",
    "cell_matrix",
]
FIGURES = ["fig2_sweep", "fig3_spearman", "fig4_keypoint_mse", "fig5_walker_feet"]
DIVERGED = "ValueError: PPO diverged: parameters became NaN at step 256"


class PublicStore:
    """A store that offers only the :class:`ArtifactStore` methods a reader calls: the
    report must not reach the filesystem behind the store (``fs``, ``root``, paths)."""

    ALLOWED = {"exists", "manifest", "read_table", "read_bytes", "failure", "failures"}

    def __init__(self, store: ArtifactStore) -> None:
        self._store = store

    def __getattr__(self, name: str):
        if name not in self.ALLOWED:
            raise AssertionError(f"the report used store.{name}, outside the store's reading API")
        return getattr(self._store, name)


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    cfg = load_profile("smoke")
    store = ArtifactStore(tmp_path_factory.mktemp("store"))
    nodes = build_plan(cfg)
    for d in decide(nodes, store):
        execute(d.node.spec(), store)
    (node,) = [n for n in nodes if n.stage == "report"]
    return cfg, store, nodes, node


def _build(node, store, config: ReportConfig | None = None) -> report.BuiltReport:
    spec = node.spec()
    built = report.build_report(spec.params, spec.inputs, store, config)
    report.close_figures(built)
    return built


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
    assert {"report.md", "report.html"} <= set(files)
    # and nothing else: no table or figure of a section the study lacks
    names = {f.rsplit(".", 1)[0] for f in files} - {"report", "manifest"}
    assert names == set(TABLES) | set(FIGURES)


def test_one_row_per_cell_with_the_right_columns(smoke):
    cfg, store, _, node = smoke
    cells = store.read_table("report", node.key, "cells")
    expected = {(c.env, c.condition, c.seed) for c in cfg.cells()}
    assert len(cells) == len(expected) == 2 * 3 * 2
    assert set(zip(cells["env"], cells["condition"], cells["seed"])) == expected
    columns = {"label", "group", "status", "reason", "pose_return", "env_return", "length"}
    assert columns | {"keypoint_mse", "spearman", "pearson", "kendall"} <= set(cells.columns)
    assert (cells["status"] == "ok").all()

    for env in cfg.envs:
        matrix = store.read_table("report", node.key, f"table5_matrix_{env}")
        assert len(matrix) == 3  # one row per condition
        assert list(matrix["n_seeds"]) == [2, 2, 2]
        mse = matrix["keypoint_mse_mean"].tolist()
        assert mse == sorted(mse)  # sorted by keypoint MSE
        # the matrix mean is the mean over seeds of each seed's mean over its episodes
        clean = cells[(cells["env"] == env) & (cells["condition"] == "clean")]
        row = matrix[matrix["condition"] == "clean"].iloc[0]
        assert row["pose_return_mean"] == pytest.approx(clean["pose_return"].mean())
        assert row["pose_return_std"] == pytest.approx(clean["pose_return"].std(ddof=1))

    sweep = store.read_table("report", node.key, "table2_sweep")
    assert list(sweep.columns) == ["env", "rule", "p", "spearman_mean", "spearman_std", "n_seeds"]
    assert len(sweep) == 2 * 3 * 2 and (sweep["n_seeds"] == 2).all()
    t1 = store.read_table("report", node.key, "table1_experts")
    assert {"env", "source", "budget", "reference_length", "reference_return"} <= set(t1.columns)
    assert len(t1) == 2
    episodes = store.read_table("report", node.key, "episodes")
    assert len(episodes) == len(expected) * len(cfg.evaluation.seeds)


def test_markdown_and_html_show_every_section_and_embed_the_figures(smoke):
    _, store, _, node = smoke
    md = store.read_bytes("report", node.key, "report.md").decode()
    headings = ["Table 1", "Table 2", "Table 4", "Table 5", "Figure 2", "Figure 5"]
    for heading in [*headings, "Figure 3", "Figure 4", "Missing or failed cells"]:
        assert heading in md, heading
    assert "(n=2)" in md and "±" in md
    page = store.read_bytes("report", node.key, "report.html").decode()
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(images) == len(FIGURES)
    assert all(base64.b64decode(i)[:4] == b"\x89PNG" for i in images)
    assert "http://" not in page and "https://" not in page  # self-contained


def test_sections_the_study_lacks_are_left_out_without_a_placeholder(smoke):
    """smoke has no follow-up (mitigation) group and no Humanoid: no Table 3, no Figure 6,
    and no word of either."""
    _, store, _, node = smoke
    md = store.read_bytes("report", node.key, "report.md").decode()
    for absent in ("Table 3", "Figure 6", "followup", "Humanoid", "not part of this study"):
        assert absent not in md, absent
    built = _build(node, store)
    assert "table3_mitigation" not in built.tables and "fig6_humanoid_arm" not in built.figures
    assert built.markdown == md


def test_the_report_config_drives_the_sections(smoke):
    _, store, _, node = smoke
    config = ReportConfig(
        sweep_env="Hopper-v5",
        mitigation=MitigationTable(group="main", env="Hopper-v5"),
        exclude_groups=[],
        trajectories=[
            TrajectoryFigure(
                name="fig7_hopper_foot",
                number=7,
                env="Hopper-v5",
                keypoint="foot",
                conditions=["clean", "dropout-masked"],  # a family: every dropout-masked level
                after="sweep",
            )
        ],
    )
    built = _build(node, store, config)
    headings = _headings(built)
    mitigation = "Table 3: Hopper-v5 mitigation at p = 0.3 (main group)"
    assert mitigation in headings
    assert list(built.tables["table3_mitigation"]["condition"]) == [
        "clean",
        "dropout-zero p=0.3",
        "dropout-masked p=0.3",
    ]
    assert "Figure 2: dropout sweep on Hopper-v5" in built.markdown
    # the new figure follows the sweep; Walker2d's Figure 5 is not configured, so not drawn
    assert headings.index("Figure 7: Hopper-v5 foot trajectories") < headings.index(mitigation)
    assert set(built.figures) == {
        "fig2_sweep",
        "fig3_spearman",
        "fig4_keypoint_mse",
        "fig7_hopper_foot",
    }
    assert "Figure 5" not in built.markdown
    caption = next(b.text for b in built.blocks if b.figure == "fig7_hopper_foot")
    assert "trained with clean and dropout-masked rewards" in caption

    # by default the mitigation group is left out of Table 4: here that is every cell
    built = _build(node, store, config.model_copy(update={"exclude_groups": None}))
    assert "table4_spearman" not in built.tables and "fig3_spearman" not in built.figures
    assert not any(h.startswith("Table 4") for h in _headings(built))

    built = _build(node, store, ReportConfig(mitigation=None, trajectories=[]))
    assert not any(h.startswith(("Table 3", "Figure 5")) for h in _headings(built))


def test_the_same_store_gives_the_same_tables_and_markdown(smoke):
    _, store, _, node = smoke
    a, b = _build(node, store), _build(node, store)
    assert a.markdown == b.markdown
    for name in a.tables:
        pd.testing.assert_frame_equal(a.tables[name], b.tables[name])


def test_failed_and_missing_cells_are_shown_with_their_reason(smoke, tmp_path):
    cfg, store, nodes, node = smoke
    # a copy of the store in which one cell failed in training and one was never run
    copy = ArtifactStore(tmp_path / "copy")
    store.fs.copy(str(store.root), str(tmp_path / "copy"), recursive=True)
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
    matrix = built.tables[f"table5_matrix_{env}"]
    row = matrix[matrix["condition"] == condition].iloc[0]
    assert row["n_seeds"] + row["n_missing"] == 2 and row["n_missing"] >= 1
    # the missing-cells list shows the recorded train failure
    start = next(i for i, b in enumerate(built.blocks) if b.text == "Missing or failed cells")
    listed = [b.table for b in built.blocks[start:] if b.kind == "table"]
    shown = pd.concat(listed).set_index("cell")
    assert shown.loc[failed.cell, "reason"] == f"train failed: {DIVERGED}"
    assert shown.loc[never.cell, "status"] == "missing"


def test_importing_the_report_does_not_import_matplotlib():
    code = "import posekit.report, sys; print('matplotlib' in sys.modules)"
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


def test_colours_are_consistent_per_rule_and_family():
    conditions = ["clean", "dropout-zero p=0.3", "dropout-masked p=0.3"]
    colours = report.condition_colours([*conditions, "jitter sigma=0.05", "jitter sigma=0.1"])
    assert colours["dropout-zero p=0.3"] == report.RULE_COLOURS["zero"]
    assert colours["dropout-masked p=0.3"] == report.RULE_COLOURS["masked"]
    # a family's strongest level has the family colour, a weaker one a lighter shade of it
    assert colours["jitter sigma=0.1"] == report.FAMILY_COLOURS["jitter"]
    assert colours["jitter sigma=0.05"] != colours["jitter sigma=0.1"]


def test_posekit_report_copies_the_report_files(smoke, tmp_path, capsys):
    from posekit.flows.cli import main

    _, store, _, node = smoke
    out = tmp_path / "out"
    args = ["report", "--profile", "smoke", "--store", store.url, "--out", str(out)]
    assert main([*args, "--only", ".md", ".png", ".csv"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"report.md", *(f"{f}.png" for f in FIGURES), *(f"{t}.csv" for t in TABLES)} == names
    assert (out / "report.md").read_bytes() == store.read_bytes("report", node.key, "report.md")
    empty = ["report", "--profile", "smoke", "--store", str(tmp_path / "empty")]
    assert main([*empty, "--out", str(out)]) == 2
    assert "has no report" in capsys.readouterr().err
