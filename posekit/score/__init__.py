"""Scoring a recorded keypoint track against a reference track, frame by frame (``posekit score``).

The coaching use case offline: a trainee's recorded track is scored against a coach's (or any
reference) track with the pose error of :mod:`posekit.reward`, any missing-keypoint rule of
:mod:`posekit.corruption.dropout`, optional confidence weighting, and fixed or phase-aligned
indexing (:mod:`posekit.phase`).

Modules, one concern each: :mod:`~posekit.score.tracks` (:class:`Track` and reading one from
a CSV, Parquet or COCO-style JSON file, every value checked), :mod:`~posekit.score.artifact`
(a study's reference artifact as a track, read through the store),
:mod:`~posekit.score.config` (the ``--config`` file), :mod:`~posekit.score.align` (one set of
keypoint names in one order for both tracks), :mod:`~posekit.score.scoring` (the options, the
rules for missing keypoints and the result's tables), :mod:`~posekit.score.output` (the figure
and the files written; matplotlib is imported when the figure is drawn) and
:mod:`~posekit.score.problems` (every problem of an input raised as one error).

Example:
    >>> import pandas as pd
    >>> rows = pd.DataFrame({"frame": [0, 0, 1, 1], "keypoint": ["hip", "knee"] * 2,
    ...                      "x": [0.0, 1.0, 0.0, 1.0], "y": [0.0, 0.0, 0.0, 2.0]})
    >>> reference = track_from_table(rows, "reference")
    >>> track = track_from_table(rows.assign(y=[0.0, 0.0, 0.0, 1.0]), "track")
    >>> result = score_tracks(track, reference, ScoreOptions(rule="zero"))
    >>> result.per_frame["error"].tolist()
    [0.0, 1.0]
    >>> result.per_keypoint[["keypoint", "mse"]].values.tolist()
    [['hip', 0.0], ['knee', 0.5]]
    >>> track_from_table(rows.drop(columns="x"), "track.csv")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    posekit.errors.PosekitError: track.csv: missing column x (columns found: frame, keypoint, ...
"""

from posekit.pipeline.plan import KEY_DIGITS as KEY_DIGITS
from posekit.score.align import align_tracks, parse_map
from posekit.score.artifact import REFERENCE_FILE as REFERENCE_FILE
from posekit.score.artifact import REFERENCE_STAGE as REFERENCE_STAGE
from posekit.score.artifact import read_reference_artifact
from posekit.score.config import ScoreConfig, load_score_config
from posekit.score.output import score_figure, write_score
from posekit.score.problems import MAX_LINE as MAX_LINE
from posekit.score.problems import MAX_PROBLEMS as MAX_PROBLEMS
from posekit.score.scoring import ScoreOptions, ScoreResult, score_tracks
from posekit.score.tracks import ALTERNATE_SECOND as ALTERNATE_SECOND
from posekit.score.tracks import GAP_FACTOR as GAP_FACTOR
from posekit.score.tracks import MAX_FRAME as MAX_FRAME
from posekit.score.tracks import MAX_GAP_SPAN as MAX_GAP_SPAN
from posekit.score.tracks import MAX_ROWS as MAX_ROWS
from posekit.score.tracks import MAX_TRACK_BYTES as MAX_TRACK_BYTES
from posekit.score.tracks import (
    REQUIRED_COLUMNS,
    Track,
    read_track,
    track_from_coco,
    track_from_table,
)

__all__ = [
    "Track",
    "ScoreConfig",
    "ScoreOptions",
    "ScoreResult",
    "REQUIRED_COLUMNS",
    "read_track",
    "read_reference_artifact",
    "track_from_table",
    "track_from_coco",
    "load_score_config",
    "parse_map",
    "align_tracks",
    "score_tracks",
    "score_figure",
    "write_score",
]
