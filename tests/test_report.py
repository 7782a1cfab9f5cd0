"""The report of the smoke study: every table and figure file, columns, one row per cell,
failed and missing cells shown with their reason, and the formatting of numbers."""

from __future__ import annotations

import base64
import re

import pandas as pd
import pytest

from posekit import report
from posekit.config import load_profile
from posekit.plan import build_plan, decide
from posekit.stages import execute
from posekit.store import ArtifactStore

TABLES = ["cells", "episodes", "table1_experts", "sweep_raw", "table2_sweep",
          "table3_mitigation", "table4_spearman", "table5_matrix_Hopper-v5",
          "table5_matrix_Walker2d-v5", "cell_matrix"]  # fmt: skip
#: smoke has Walker2d dropout cells but no follow-up group and no Humanoid
FIGURES = ["fig2_sweep", "fig3_spearman", "fig4_keypoint_mse", "fig5_walker_feet"]


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    cfg = load_profile("smoke")
    store = ArtifactStore(tmp_path_factory.mktemp("store"))
    nodes = build_plan(cfg)
    for d in decide(nodes, store):
        execute(d.node.spec(), store)
    (node,) = [n for n in nodes if n.stage == "report"]
    return cfg, store, nodes, node


def test_every_table_and_figure_file_is_written(smoke):
    _, store, _, node = smoke
    files = store.manifest("report", node.key).files
    for name in TABLES:
        assert {f"{name}.parquet", f"{name}.csv"} <= set(files), name
    for name in FIGURES:
        assert f"{name}.png" in files, name
        assert store.read_bytes("report", node.key, f"{name}.png")[:8] == b"\x89PNG\r\n\x1a\n"
    assert {"report.md", "report.html"} <= set(files)


def test_one_row_per_cell_with_the_right_columns(smoke):
    cfg, store, _, node = smoke
    cells = store.read_table("report", node.key, "cells")
    expected = {(c.env, c.condition, c.seed) for c in cfg.cells()}
    assert len(cells) == len(expected) == 2 * 3 * 2
    assert set(zip(cells["env"], cells["condition"], cells["seed"])) == expected
    assert {"label", "group", "status", "reason", "pose_return", "env_return", "length",
            "keypoint_mse", "spearman", "pearson", "kendall"} <= set(cells.columns)  # fmt: skip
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
    for heading in ("Table 1", "Table 2", "Table 3", "Table 4", "Table 5", "Figure 2",
                    "Figure 6", "Missing or failed cells"):  # fmt: skip
        assert heading in md, heading
    assert "(n=2)" in md and "±" in md
    assert "Table 3 is not part of this study" in md  # smoke has no follow-up group
    page = store.read_bytes("report", node.key, "report.html").decode()
    images = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert len(images) == len(FIGURES)
    assert all(base64.b64decode(i)[:4] == b"\x89PNG" for i in images)
    assert "http://" not in page and "https://" not in page  # self-contained


def test_the_same_store_gives_the_same_tables_and_markdown(smoke):
    _, store, _, node = smoke
    spec = node.spec()
    a = report.build_report(spec.params, spec.inputs, store)
    b = report.build_report(spec.params, spec.inputs, store)
    report.close_figures(a)
    report.close_figures(b)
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
    copy.record_failure("train", train.key, train.name,
                        "ValueError: PPO diverged: parameters became NaN at step 256")

    spec = node.spec()
    built = report.build_report(spec.params, spec.inputs, copy)
    report.close_figures(built)
    cells = built.tables["cells"]
    assert len(cells) == 12  # nothing dropped
    by_label = cells.set_index("label")
    bad = by_label.loc[failed.cell]
    assert bad["status"] == "failed"
    assert "diverged" in bad["reason"] and "ValueError" in bad["reason"]
    missing = by_label.loc[never.cell]
    assert missing["status"] == "missing" and "not run" in missing["reason"]
    assert (cells["status"] == "ok").sum() == 10
    # the means leave them out and say so
    env, condition = bad["env"], bad["condition"]
    matrix = built.tables[f"table5_matrix_{env}"]
    row = matrix[matrix["condition"] == condition].iloc[0]
    assert row["n_seeds"] + row["n_missing"] == 2 and row["n_missing"] >= 1
    assert "Missing or failed cells" in built.markdown
    assert "diverged" in built.markdown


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
    colours = report.condition_colours(["clean", "dropout-zero p=0.3", "dropout-masked p=0.3",
                                        "jitter sigma=0.05", "jitter sigma=0.1"])  # fmt: skip
    assert colours["dropout-zero p=0.3"] == report.RULE_COLOURS["zero"]
    assert colours["dropout-masked p=0.3"] == report.RULE_COLOURS["masked"]
    # a family's strongest level has the family colour, a weaker one a lighter shade of it
    assert colours["jitter sigma=0.1"] == report.FAMILY_COLOURS["jitter"]
    assert colours["jitter sigma=0.05"] != colours["jitter sigma=0.1"]


def test_posekit_report_copies_the_report_files(smoke, tmp_path, capsys):
    from flows.cli import main

    _, store, _, node = smoke
    out = tmp_path / "out"
    assert main(["report", "--profile", "smoke", "--store", store.url, "--out", str(out),
                 "--only", ".md", ".png", ".csv"]) == 0  # fmt: skip
    names = {p.name for p in out.iterdir()}
    assert {"report.md", *(f"{f}.png" for f in FIGURES), *(f"{t}.csv" for t in TABLES)} == names
    assert (out / "report.md").read_bytes() == store.read_bytes("report", node.key, "report.md")
    assert main(["report", "--profile", "smoke", "--store", str(tmp_path / "empty"),
                 "--out", str(out)]) == 2  # fmt: skip
    assert "has no report" in capsys.readouterr().err
