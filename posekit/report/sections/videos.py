"""The videos section: one clean evaluation episode per env, training condition and group
(the render stage's ``clip.mp4``: the expert's reference on the left, the policy on the
right), grouped by env and numbered ``Video 1``..., each captioned with whether and when the
policy fell.

The report holds each clip as a flat file ``video_{env}_{group}_{condition}.mp4``
(:func:`posekit.report.clips.video_file`), which the Markdown links relatively; the HTML embeds
them. Table: ``videos`` (file, render key, frames, size, fps, steps, fell); a planned clip
the store lacks is listed with why. A report has the section when the study has clips
(``videos.enabled``).
"""

from __future__ import annotations

import pandas as pd

from posekit.pipeline.stages import render as render_stage
from posekit.report.blocks import BuiltReport, heading, items, paragraph
from posekit.report.clips import Video
from posekit.report.data import StudyData
from posekit.report.sections.base import Colours, Section
from posekit.report.sections.derive import Sections

__all__ = ["video_title", "video_outcome", "video_caption", "video_not_rendered", "SECTION"]

VIDEOS = "Videos"
VIDEOS_TEXT = (
    "One clean evaluation episode per env, training condition and group (the group's first "
    "training seed), re-rendered from the MuJoCo states the evaluation stored: the expert's "
    "reference on the left, the policy on the right, filmed by a side camera that tracks the "
    "body. The side that ends first holds its last frame, greyed, and says when it ended. The "
    "HTML report embeds the clips; the Markdown links the MP4 files beside it."
)
VIDEOS_MISSING = "Not rendered:"


def video_title(v: Video) -> str:
    """What a clip's Markdown link says after its label."""
    return f"{v.env}, {v.condition}, {v.group} group, seed {v.seed}"


def video_outcome(v: Video) -> str:
    """Whether the policy fell in the clip's episode, and when."""
    if v.steps is None or v.fell is None:
        return "whether the policy fell is not recorded (its evaluation kept no states)"
    seconds = v.seconds
    when = f"{v.steps} steps" + ("" if seconds is None else f", {seconds:.2f} s")
    if v.fell:
        return f"the policy fell after {when}"
    end = ", with the reference" if v.steps == v.reference_steps else ""
    return f"the policy did not fall (its episode ended after {when}{end})"


def video_caption(v: Video) -> str:
    """A clip's caption: env, condition, group, seeds, the outcome and the clip's format."""
    which = "first" if v.episode == 0 else f"episode {v.episode} (from 0) of its"
    eval_seed = "" if v.eval_seed is None else f" (reset seed {v.eval_seed})"
    text = (
        f"{v.env}, trained with {v.condition} ({v.group} group, seed {v.seed}): the expert's "
        f"reference (left) beside the policy (right) in its {which} clean evaluation "
        f"episode{eval_seed}; {video_outcome(v)}."
    )
    if v.reference_steps is not None:
        fell = " (the expert fell while recording it)" if v.reference_fell else ""
        text += f" The reference has {v.reference_steps} frames{fell}."
    c = v.clip
    if {"frames", "width", "height", "fps", "every"} <= set(c):
        text += (
            f" {c['frames']} frames of {c['width']}×{c['height']} pixels (two panels) at "
            f"{float(c['fps']):.4g} fps, one every {c['every']} env steps."
        )
    return text


def video_not_rendered(v: Video) -> str:
    """A planned clip the store lacks, and why."""
    return f"{v.env}, {v.condition} ({v.group} group, seed {v.seed}): {v.reason}"


def _video_row(v: Video) -> dict:
    keep = ("label", "env", "group", "condition", "seed", "file", "status", "reason")
    row: dict = {k: getattr(v, k) for k in keep}
    row |= {k: v.clip.get(k) for k in ("frames", "width", "height", "fps", "every")}
    row |= {"episode": v.episode, "eval_seed": v.eval_seed, "steps": v.steps, "fell": v.fell}
    row |= {"seconds": v.seconds, "reference_steps": v.reference_steps}
    return row | {"reference_fell": v.reference_fell, "render_key": v.key}


def _clips(data: StudyData, s: Sections) -> list[Video]:
    """The study's clips that the report shows."""
    return [v for v in data.videos if v.label in s.clips]


def build(data: StudyData, built: BuiltReport, s: Sections, colours: Colours) -> None:
    """The clips, grouped by env; each MP4 read from its render artifact (``clip.mp4``)."""
    videos = _clips(data, s)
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
    built.add(heading(VIDEOS), paragraph(VIDEOS_TEXT))
    for env in dict.fromkeys(v.env for v in videos):
        built.add(heading(env, 3))
        here = [v for v in videos if v.env == env]
        for v in (v for v in here if v.status == "ok"):
            clip = render_stage.CLIP.read_bytes(data.store, v.key)
            built.add_video(v.file, clip, video_title(v), video_caption(v), None)
        absent = [video_not_rendered(v) for v in here if v.status != "ok"]
        if absent:
            built.add(paragraph(VIDEOS_MISSING), items(absent))


def present(data: StudyData, s: Sections) -> bool:
    """Whether the report has this section."""
    return bool(_clips(data, s))


SECTION = Section("videos", present=present, build=build)
