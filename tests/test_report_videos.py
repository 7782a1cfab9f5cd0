"""The report's Videos section: a study with clips has one, grouped by env and
numbered in order; the Markdown links each clip, which the report artifact holds as a flat
file beside ``report.md`` (so a folder ``posekit report --out`` copies works), and the HTML
embeds it; captions say whether and when the policy fell. A study without clips has none.

The study is tiny (two envs, two conditions, 64x64 panels; tests/studies.py) and computed once
per session.
"""

from __future__ import annotations

import base64
import re

import pandas as pd
import pytest

from posekit import report
from posekit.pipeline.params import RunOptions
from posekit.pipeline.stages import STAGES, RunContext
from posekit.pipeline.store import ArtifactStore
from posekit.report.clips import Video, video_file
from posekit.report.sections.videos import video_caption
from tests.studies import CONDITIONS, ENVS

LINK = re.compile(r"\[(Video \d+): [^\]]*\]\((video_[^)]+\.mp4)\)")


from tests import test_report  # noqa: E402


class PublicStore:
    """Only the store's reading API (the report must not reach the files behind it); a
    render key in ``hidden`` looks as if it was never committed, and failed."""

    ALLOWED = test_report.PublicStore.ALLOWED  # one list of the reading API

    def __init__(self, store: ArtifactStore, hidden: frozenset[str] = frozenset()) -> None:
        self._store, self._hidden = store, hidden

    def __getattr__(self, name: str):
        if name not in self.ALLOWED:
            raise AssertionError(f"the report used store.{name}, outside the store's reading API")
        return getattr(self._store, name)

    def manifest(self, stage, key):
        if stage == "render" and key in self._hidden:
            return None
        return self._store.manifest(stage, key)

    def exists(self, stage, key):
        return self.manifest(stage, key) is not None

    def failure(self, stage, key):
        if stage == "render" and key in self._hidden:
            return {"stage": "render", "error": "PosekitError: no OpenGL context"}
        return self._store.failure(stage, key)


@pytest.fixture
def study(videos_study):
    """The session's videos study (tests/conftest.py): cfg, store, report node, renders by cell."""
    renders = {n.cell: n for n in videos_study.of("render")}
    return videos_study.cfg, videos_study.store, videos_study.report, renders


def _build(node, store, **changes) -> report.BuiltReport:
    spec = node.spec()
    params, inputs = spec.params, spec.inputs
    if "clips" in changes:
        params = params.model_copy(update={"clips": changes["clips"]})
        inputs = {r: k for r, k in inputs.items() if r in params.input_roles()}
    built = report.build_report(params, inputs, store)
    report.close_figures(built)
    return built


def _videos(built: report.BuiltReport):
    return [b for b in built.blocks if b.kind == "video"]


def test_a_study_with_clips_has_a_videos_section_grouped_by_env(study):
    cfg, store, node, renders = study
    built = _build(node, PublicStore(store))
    headings = [(b.text, b.level) for b in built.blocks if b.kind == "heading"]
    start = headings.index(("Videos", 2))
    assert headings[start + 1 : start + 3] == [(env, 3) for env in ENVS]
    # after the matrices, then the closing sections: what was left out, what is missing
    assert headings[start + 3 :] == [("Left out of this report", 2), ("Missing or failed cells", 2)]
    videos = _videos(built)
    assert [b.label for b in videos] == [f"Video {i}" for i in range(1, 5)]
    # one clip per env and condition, grouped by env in the study's order
    expected = [(env, c) for env in ENVS for c in CONDITIONS]
    shown = [(b.text.split(": ", 1)[1].split(",")[0], b.text) for b in videos]
    assert [env for env, _ in shown] == [env for env, _ in expected]
    for (env, condition), b in zip(expected, videos):
        assert f"{env}, trained with {condition} (main group, seed 0)" in b.text
        assert "fell after" in b.text or "did not fall" in b.text
        assert b.text.endswith("(new: not in the reference study)")
    assert set(built.videos) == {b.file for b in videos}
    assert len(set(built.videos)) == 4  # one file name per clip
    for b in videos:
        assert re.fullmatch(r"video_[A-Za-z0-9.-]+_main_[A-Za-z0-9.-]+\.mp4", b.file), b.file
    assert list(built.tables["videos"]["file"]) == [b.file for b in videos]
    assert set(built.tables["videos"]["render_key"]) == {n.key for n in renders.values()}


def test_the_caption_says_whether_and_when_the_policy_fell(study):
    _, store, node, renders = study
    built = _build(node, store)
    rows = built.tables["videos"].set_index("label")
    for label, render in renders.items():
        states = store.read_table("evaluate", render.inputs["evaluation"].key, "states")
        episode = states[states["episode"] == 0]
        steps, fell = len(episode), bool(episode["terminated"].iloc[-1])
        summary = store.manifest("render", render.key).summary
        row = rows.loc[label]
        assert (row["steps"], bool(row["fell"])) == (steps, fell)
        assert row["frames"] == summary["frames"] and row["every"] == summary["every"]
        (block,) = [b for b in _videos(built) if b.file == row["file"]]
        seconds = steps / (summary["fps"] * summary["every"])
        said = "the policy " + ("fell after" if fell else "did not fall (its episode ended after")
        assert f"{said} {steps} steps, {seconds:.2f} s" in block.text
        assert f"first clean evaluation episode (reset seed 10000); {said}" in block.text
        assert f"{summary['frames']} frames of 128×64 pixels (two panels)" in block.text


def test_the_markdown_links_and_the_html_embeds_each_clip_held_in_the_report(study):
    _, store, node, renders = study
    files = store.manifest("report", node.key).files
    markdown = store.read_bytes("report", node.key, "report.md").decode()
    html = store.read_bytes("report", node.key, "report.html").decode()
    links = LINK.findall(markdown)
    assert [label for label, _ in links] == [f"Video {i}" for i in range(1, 5)]
    clips = {n.key: store.read_bytes("render", n.key, "clip.mp4") for n in renders.values()}
    videos = store.read_table("report", node.key, "videos").set_index("file")
    for label, name in links:
        assert name in files, name  # a flat file beside report.md
        data = store.read_bytes("report", node.key, name)
        assert data == clips[videos.loc[name, "render_key"]]
        assert data[4:8] == b"ftyp"  # an MP4
        encoded = base64.b64encode(data).decode("ascii")
        embedded = f'<video controls muted loop playsinline src="data:video/mp4;base64,{encoded}"'
        assert embedded in html
        assert f"*{label}: " in markdown  # its caption under the link
    assert html.count("<video ") == 4
    assert store.manifest("report", node.key).summary["videos"] == sorted(n for _, n in links)


def test_a_copied_report_folder_resolves_every_link(study, tmp_path):
    from posekit.flows.cli import main

    cfg, store, node, _ = study
    config = tmp_path / "videos.yaml"
    config.write_text(cfg.to_yaml())
    out = tmp_path / "out"
    assert main(["report", str(config), "--store", store.url, "--out", str(out)]) == 0
    markdown = (out / "report.md").read_text()
    targets = re.findall(r"\]\(([^)]+)\)", markdown)
    assert sum(t.endswith(".mp4") for t in targets) == 4
    for target in targets:
        assert (out / target).is_file(), target


def test_a_study_without_clips_has_no_videos_section(study):
    _, store, node, _ = study
    built = _build(node, PublicStore(store), clips=[])
    assert "Videos" not in [b.text for b in built.blocks if b.kind == "heading"]
    assert not _videos(built) and not built.videos and "videos" not in built.tables
    assert ".mp4" not in built.markdown and "<video" not in report.to_html(built)


def test_a_clip_the_store_lacks_is_listed_with_why_and_numbering_has_no_gap(study):
    _, store, node, renders = study
    hidden = renders[sorted(renders)[0]]
    built = _build(node, PublicStore(store, frozenset({hidden.key})))
    videos = _videos(built)
    assert [b.label for b in videos] == ["Video 1", "Video 2", "Video 3"]
    assert len(built.videos) == 3
    row = built.tables["videos"].set_index("render_key").loc[hidden.key]
    assert row["status"] == "failed" and "no OpenGL context" in row["reason"]
    assert "Not rendered:" in built.markdown
    assert "render failed: PosekitError: no OpenGL context" in built.markdown


def test_two_builds_from_the_same_store_are_identical(study):
    _, store, node, _ = study
    a, b = _build(node, store), _build(node, store)
    assert a.markdown == b.markdown
    assert a.markdown == store.read_bytes("report", node.key, "report.md").decode()
    assert a.videos == b.videos
    for name in a.tables:
        pd.testing.assert_frame_equal(a.tables[name], b.tables[name])
    pd.testing.assert_frame_equal(
        a.tables["videos"], store.read_table("report", node.key, "videos"), check_dtype=False
    )


def test_the_report_stage_names_its_flow_run_and_writes_the_clips(study, tmp_path):
    _, store, node, _ = study
    spec, url = node.spec(), "http://127.0.0.1:4200/runs/flow-run/0b1c"
    scratch = ArtifactStore(tmp_path / "scratch")
    with scratch.writer("report", spec.key) as out:
        context = RunContext(RunOptions(flow_run_url=url))
        summary = STAGES["report"].run(spec.params, spec.inputs, store, out, context)
        assert f"Prefect flow run: {url}" in out.file("report.md").read_text()
        for name in summary["videos"]:
            assert out.file(name).read_bytes() == store.read_bytes("report", node.key, name)
        out.commit(params=spec.params.model_dump(mode="json"), inputs=spec.inputs)


def test_a_caption_says_when_the_policy_fell_and_file_names_are_flat():
    clip = {"frames": 40, "width": 640, "height": 320, "fps": 31.25, "every": 4}
    v = Video(
        "main | Walker2d-v5 | jitter sigma=0.1 | s1",
        "Walker2d-v5",
        "main",
        "jitter sigma=0.1",
        1,
        "k",
        "f.mp4",
        clip=clip,
        episode=0,
        eval_seed=7,
        steps=143,
        fell=True,
        reference_steps=160,
        reference_fell=True,
    )
    text = video_caption(v)
    assert "Walker2d-v5, trained with jitter sigma=0.1 (main group, seed 1)" in text
    assert "the policy fell after 143 steps, 1.14 s." in text
    assert "The reference has 160 frames (the expert fell while recording it)." in text
    assert "40 frames of 640×320 pixels (two panels) at 31.25 fps, one every 4 env steps." in text
    unknown = Video("c", "Hopper-v5", "main", "clean", 0, "k", "f.mp4")
    assert "whether the policy fell is not recorded" in video_caption(unknown)
    name = video_file("Humanoid-v5", "follow up", "bias-arms b=0.1 + dropout-zero p=0.3")
    assert name == "video_Humanoid-v5_follow-up_bias-arms-b-0.1-dropout-zero-p-0.3.mp4"
    assert "/" not in video_file("Hopper-v5", "a/b", "../c")
