"""The clips a report shows: which render node each is, its file name in the report, and
what it shows (the evaluated episode's length and end, the reference's)."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import pandas as pd

from posekit.pipeline.params import ReportParams
from posekit.pipeline.records import failure_reason
from posekit.pipeline.store import ArtifactStore

__all__ = ["Video", "video_file", "load_videos"]


@dataclass(frozen=True)
class Video:
    """One clip of the study: the render node of a cell, what it shows and whether it exists.

    :param label: the cell the clip is of (its first seed of its group, env and condition)
    :param key: the render node's key (``render/{label}``)
    :param file: the clip's file name in the report artifact (:func:`video_file`)
    :param status: ``ok`` (the render artifact exists), ``failed`` or ``missing``
    :param reason: why a clip that is not ``ok`` is absent
    :param clip: the render manifest's summary: ``frames``, ``width``, ``height``, ``fps``
        (the camera rate), ``every`` (one frame every ``every`` env steps)
    :param episode: the evaluation episode drawn
    :param eval_seed: that episode's reset seed, from the evaluation's episodes table
    :param steps: the policy's episode length in env steps (None: no evaluation states)
    :param fell: whether the policy's episode ended by termination (None: unknown)
    :param reference_steps: the reference's length in frames (None: no reference manifest)
    :param reference_fell: whether the expert fell while recording the reference
    """

    label: str
    env: str
    group: str
    condition: str
    seed: int
    key: str
    file: str
    status: str = "ok"
    reason: str = ""
    clip: dict[str, Any] = field(default_factory=dict)
    episode: int = 0
    eval_seed: int | None = None
    steps: int | None = None
    fell: bool | None = None
    reference_steps: int | None = None
    reference_fell: bool | None = None

    @property
    def seconds(self) -> float | None:
        """The policy's episode length in simulated seconds (None: unknown)."""
        fps, every = self.clip.get("fps"), self.clip.get("every")
        if self.steps is None or not fps or not every:
            return None
        return self.steps / (float(fps) * int(every))  # one env step is 1 / (fps * every) s


def _slug(text: str) -> str:
    """``text`` as a file-name part: letters, digits and dots, the rest one ``-``."""
    return re.sub(r"[^0-9A-Za-z.]+", "-", text).strip("-.") or "clip"


def video_file(env: str, group: str, condition: str) -> str:
    """The report's file name of the clip of ``env``'s ``condition`` in ``group``.

    Example:
        >>> video_file("Hopper-v5", "main", "dropout-zero p=0.3 + jitter sigma=0.05")
        'video_Hopper-v5_main_dropout-zero-p-0.3-jitter-sigma-0.05.mp4'
    """
    return f"video_{_slug(env)}_{_slug(group)}_{_slug(condition)}.mp4"


def _episode_end(
    episodes: pd.DataFrame | None, episode: int
) -> tuple[int | None, bool | None, int | None]:
    """Steps and termination of ``episode`` of an evaluation's ``episodes`` (with their
    ``fell`` outcome), and its reset seed; None where there is no such episode, or no states
    to tell a fall by."""
    rows = None if episodes is None else episodes[episodes["episode"] == episode]
    if rows is None or rows.empty:
        return None, None, None
    row = rows.iloc[0]
    seed = None if pd.isna(row.get("eval_seed")) else int(row["eval_seed"])
    if pd.isna(row.get("fell")):
        return None, None, seed
    return int(row["length"]), bool(row["fell"]), seed


def load_videos(
    params: ReportParams,
    inputs: dict[str, str],
    store: ArtifactStore,
    cells: pd.DataFrame,
    evaluated: dict[str, pd.DataFrame],
) -> list[Video]:
    """The clips of ``params.clips``, by env in the study's order, each with what it shows.

    :param cells: the report's cells table (its ``label``, ``status`` and ``reason``: why a
        clip whose cell is not ``ok`` is absent)
    :param evaluated: each cell's evaluation episodes by label, with their ``fell`` outcome
    """
    entries = {c.label: c for c in params.cells}
    chosen = [entries[label] for label in params.clips if label in entries]
    envs = list(
        dict.fromkeys([e.env for e in params.experts] + [c.env for c in chosen])
    )  # once each
    status = dict(zip(cells["label"], zip(cells["status"], cells["reason"])))
    videos, files = [], set()
    for env in envs:
        for c in (c for c in chosen if c.env == env):
            name = video_file(c.env, c.group, c.condition.text())
            stem, n = name[: -len(".mp4")], 2
            while name in files:  # two slugs alike: number the later ones
                name, n = f"{stem}-{n}.mp4", n + 1
            files.add(name)
            key = inputs.get(f"render/{c.label}", "")
            fields: dict[str, Any] = {
                "label": c.label,
                "env": c.env,
                "group": c.group,
                "condition": c.condition.text(),
                "seed": c.seed,
                "key": key,
                "file": name,
            }
            manifest = store.manifest("render", key) if key else None
            if manifest is None:
                cell_status, cell_reason = status.get(c.label, ("missing", ""))
                reason = failure_reason(store, "render", key) if key else None
                if reason is None and cell_status != "ok":
                    reason = f"its cell is {cell_status}: {cell_reason}"
                failed = reason is not None and "failed" in reason
                videos.append(
                    Video(
                        **fields,
                        status="failed" if failed else "missing",
                        reason=reason
                        or "no render artifact and no recorded failure (not run yet?)",
                    )
                )
                continue
            episode = int(manifest.params.get("episode", 0))
            steps, fell, eval_seed = _episode_end(evaluated.get(c.label), episode)
            ref_key = inputs.get(f"reference/{c.env}")
            ref = None if ref_key is None else store.manifest("reference", ref_key)
            ref_summary = {} if ref is None else ref.summary
            videos.append(
                Video(
                    **fields,
                    clip=dict(manifest.summary),
                    episode=episode,
                    eval_seed=eval_seed,
                    steps=steps,
                    fell=fell,
                    reference_steps=ref_summary.get("length"),
                    reference_fell=ref_summary.get("terminated"),
                )
            )
    return videos
