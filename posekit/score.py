"""Scoring a recorded keypoint track against a reference track, frame by frame (``posekit score``).

The coaching use case offline: a trainee's recorded track is scored against a coach's (or any
reference) track with the pose error of :mod:`posekit.reward`, any missing-keypoint rule of
:mod:`posekit.corruption.dropout`, optional confidence weighting, and fixed or phase-aligned
indexing (:mod:`posekit.phase`).

Inputs, both files in any of three formats (by suffix):

- CSV (``.csv``) or Parquet (``.parquet``, ``.pq``): one row per frame and keypoint, columns
  ``frame`` (an integer), ``keypoint`` (a name), ``x``, ``y`` and optionally ``confidence``
  (1 for every row when the column is absent); other columns are ignored. A table with ``x``
  and ``z`` but no ``y`` (posekit's own keypoint tables: root-relative x-z body centres in
  MuJoCo's sagittal plane) uses ``z`` as the second coordinate.
- COCO-style keypoint JSON (``.json``): a list of per-frame objects, or an object with an
  ``annotations`` list, each holding ``keypoints: [x1, y1, c1, x2, y2, c2, ...]``. The frame
  number is the object's ``frame``, else its ``image_id``, else its position in the list
  (from 0). The names come from the caller (``--names``), else ``categories[0].keypoints``. A
  triple with ``c == 0`` is absent (COCO's "not labelled", whose x and y are 0).

The reference can also be a study's reference artifact (:func:`read_reference_artifact`):
its ``keypoints.parquet``, read through the :class:`~posekit.pipeline.store.ArtifactStore` and
checked
against the sha256 its manifest records.

Choices (docs/method.md, "Scoring a recorded track"):

- Coordinates are used as the files give them (pixels, metres: both files must share units);
  optionally each frame is made relative to a root keypoint, and each track is divided by its
  own median length of a named segment (the frames where both ends are seen).
- A track keypoint is missing at a frame when its row is absent, or its confidence is below
  ``min_confidence`` (default 0: only absent keypoints are missing). With a root, a frame
  whose root is missing has all its keypoints missing. Frame numbers may have gaps: a frame
  between the first and the last that has no row has every keypoint missing.
- The reference must hold every keypoint in every frame from its first to its last (its
  confidence is not used).
- Rules: ``zero`` puts a missing keypoint at (0, 0); ``hold`` keeps the last value seen, and
  before a keypoint is first seen it holds its first seen value (a keypoint never seen is an
  error); ``masked`` leaves it out of the error, which becomes the weighted mean over the
  visible keypoints. ``zero`` and ``hold`` use the sum form, as the study's reward does.
- A frame whose weighted mean has nothing to average (under ``masked``, no visible keypoint;
  with confidence weighting, also every keypoint that enters at confidence 0) is not scored:
  its error and reward are NaN, not the reward formula's 0 and 1, and it is left out of the
  means. A track with no scored frame is an error.
- Confidence weighting (off by default) uses the weighted-mean form with ``c_k`` the track's
  confidence; a filled-in keypoint weighs 1 under ``zero`` (a zeroed keypoint is meant to
  cost) and the confidence it was held with under ``hold``.
- Indexing: fixed (track frame ``t``, counted from the track's first frame, against reference
  frame ``min(t, T - 1)``) or phase-aligned (:class:`posekit.phase.PhaseWindow`).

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

from __future__ import annotations

import hashlib
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

from posekit.corruption.base import Observed
from posekit.corruption.dropout import apply_missing, check_rule
from posekit.errors import PosekitError
from posekit.phase import PhaseWindow, phase_errors
from posekit.pipeline.validation import format_validation_error
from posekit.reward import DEFAULT_ALPHA, pose_error, pose_reward

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from posekit.pipeline.store import ArtifactStore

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

REQUIRED_COLUMNS = ("frame", "keypoint", "x", "y")
#: the second coordinate's column when a table has no ``y``: posekit's keypoints are x-z
ALTERNATE_SECOND = "z"
#: problems listed per file before "... and N more"
MAX_PROBLEMS = 20
#: a problem line is cut to this many characters
MAX_LINE = 300
#: the largest track file read, in bytes, and the most rows (keypoint observations) it may
#: hold: 2 million rows is an hour at 30 frames/s with 17 keypoints
MAX_TRACK_BYTES = 64_000_000
MAX_ROWS = 2_000_000
#: frame numbers are within +-MAX_FRAME (far beyond any video's, and exact as float64)
MAX_FRAME = 10**12
#: a track whose frame numbers span more than this many times the frames it holds (and more
#: than MAX_GAP_SPAN) is refused: its "frames" are likely timestamps
GAP_FACTOR = 100
MAX_GAP_SPAN = 10_000


@dataclass(frozen=True, eq=False)
class Track:
    """A keypoint track: frames ``first..last`` (consecutive) by named keypoints.

    :param source: where it was read from (for messages)
    :param names: keypoint names, in order
    :param frames: frame numbers ``(N,)``, consecutive
    :param xy: coordinates ``(N, K, 2)``, NaN where the keypoint is absent
    :param confidence: ``(N, K)``, NaN where the keypoint is absent
    """

    source: str
    names: tuple[str, ...]
    frames: np.ndarray
    xy: np.ndarray
    confidence: np.ndarray

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def present(self) -> np.ndarray:
        """``(N, K)``: whether the file holds the keypoint at the frame."""
        return ~np.isnan(self.confidence)

    def select(self, names: Sequence[str], new_names: Sequence[str] | None = None) -> Track:
        """The keypoints ``names`` in that order, optionally renamed to ``new_names``."""
        index = [self.names.index(n) for n in names]
        return Track(
            self.source,
            tuple(new_names if new_names is not None else names),
            self.frames,
            self.xy[:, index],
            self.confidence[:, index],
        )


class _Problems:
    """One line per problem of one input, raised together."""

    def __init__(self, heading: str) -> None:
        self.heading = heading
        self.lines: list[str] = []

    def add(self, line: str) -> None:
        if len(line) > MAX_LINE:  # keep both ends: where it is and what is wrong
            line = f"{line[: MAX_LINE - 100]} … {line[-97:]}"
        self.lines.append(line)

    def raise_if_any(self) -> None:
        if not self.lines:
            return
        shown = [f"  {line}" for line in self.lines[:MAX_PROBLEMS]]
        if len(self.lines) > MAX_PROBLEMS:
            shown.append(f"  ... and {len(self.lines) - MAX_PROBLEMS} more")
        raise PosekitError("\n".join([self.heading, *shown]))


def _plural(n: int, word: str) -> str:
    return f"{n} {word}{'' if n == 1 else 's'}"


def _build(
    source: str,
    names: Sequence[str],
    frames: np.ndarray,
    keypoints: np.ndarray,
    xy: np.ndarray,
    confidence: np.ndarray,
) -> Track:
    """A :class:`Track` from one record per present keypoint (``keypoints`` index ``names``)."""
    first, last = int(frames.min()), int(frames.max())
    span, held = last - first + 1, len(np.unique(frames))
    if span > max(GAP_FACTOR * held, MAX_GAP_SPAN):
        raise PosekitError(
            f"{source}: frame numbers run from {first} to {last} but only {held} frames are "
            "present: give frame numbers (consecutive, gaps allowed), not timestamps"
        )
    out_xy = np.full((span, len(names), 2), np.nan)
    out_c = np.full((span, len(names)), np.nan)
    out_xy[frames - first, keypoints] = xy
    out_c[frames - first, keypoints] = confidence
    return Track(source, tuple(names), np.arange(first, last + 1, dtype=np.int64), out_xy, out_c)


def _shown(value: Any) -> str:
    """A cell as a message shows it: ``'abc'``, ``NaN``, ``inf``, ``an empty cell``."""
    if isinstance(value, str):
        return "an empty cell" if value.strip() == "" else repr(value)
    if value is None or value is pd.NA or value is pd.NaT:
        return "an empty cell"
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return "NaN" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    return repr(value)


def track_from_table(table: pd.DataFrame, source: str = "track", *, csv: bool = False) -> Track:
    """A track from rows ``frame, keypoint, x, y[, confidence]``, every row checked; rows
    ``frame, keypoint, x, z[, confidence]`` (posekit's own keypoint tables) when there is no
    ``y`` column.

    :param source: the file's name, for messages
    :param csv: the table was read from a CSV file with a header line, so messages name a row
        also by its line in the file (data row 1 is line 2)
    :raise PosekitError: missing columns, an empty table, or one line per bad cell (row as
        in the file, 1-based, and column) and per duplicate ``(frame, keypoint)``
    """
    columns = [str(c) for c in table.columns]
    second = ALTERNATE_SECOND if "y" not in columns and ALTERNATE_SECOND in columns else "y"
    missing = [c for c in (*REQUIRED_COLUMNS[:3], second) if c not in columns]
    if missing:
        raise PosekitError(
            f"{source}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
            f"(columns found: {', '.join(columns) or 'none'}); a track has columns "
            f"{', '.join(REQUIRED_COLUMNS)} (or x, {ALTERNATE_SECOND}) and optionally confidence"
        )
    if len(table) == 0:
        raise PosekitError(f"{source}: the track is empty (no data rows)")
    table = table.reset_index(drop=True)
    table.columns = pd.Index(columns)
    problems = _Problems(f"{source} is not a valid keypoint track:")

    def row(i: int) -> str:
        return f"row {i + 1}" + (f" (line {i + 2})" if csv else "")

    if len(table) > MAX_ROWS:
        raise PosekitError(f"{source}: more than {MAX_ROWS:,} rows; a track holds at most that")
    frame_values = pd.to_numeric(table["frame"], errors="coerce").to_numpy(dtype=float)
    frame_int = np.isfinite(frame_values) & (frame_values == np.floor(frame_values))
    frame_ok = frame_int & (np.abs(np.where(frame_int, frame_values, 0.0)) <= MAX_FRAME)
    names_raw = table["keypoint"]
    name_ok = ~names_raw.isna().to_numpy() & (names_raw.astype(str).str.strip() != "").to_numpy()
    names = names_raw.astype(str).to_numpy()

    def context(i: int) -> str:
        parts = [f"frame {int(frame_values[i])}"] if frame_ok[i] else []
        parts += [f"keypoint {names[i]!r}"] if name_ok[i] else []
        return f" ({', '.join(parts)})" if parts else ""

    bad_rows: dict[int, list[str]] = {}
    for i in np.flatnonzero(~frame_ok).tolist():
        bad_rows.setdefault(i, []).append(
            f"{row(i)}, column frame{context(i)}: {_shown(table['frame'].iloc[i])} is not an "
            "integer frame number" + ("" if not frame_int[i] else f" within ±{MAX_FRAME:.0e}")
        )
    for i in np.flatnonzero(~name_ok).tolist():
        bad_rows.setdefault(i, []).append(
            f"{row(i)}, column keypoint{context(i)}: {_shown(names_raw.iloc[i])} is not a "
            "keypoint name"
        )
    values = {}
    for column in ("x", second, "confidence"):
        if column not in columns:
            continue
        v = pd.to_numeric(table[column], errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(v) | ((v < 0) if column == "confidence" else False)
        what = "a finite confidence >= 0" if column == "confidence" else "a finite number"
        for i in np.flatnonzero(bad).tolist():
            bad_rows.setdefault(i, []).append(
                f"{row(i)}, column {column}{context(i)}: {_shown(table[column].iloc[i])} is "
                f"not {what}"
            )
        values[column] = v
    for i in sorted(bad_rows):
        for line in bad_rows[i]:
            problems.add(line)

    keyed = pd.DataFrame({"frame": frame_values, "keypoint": names})[frame_ok & name_ok]
    duplicated = keyed[keyed.duplicated(keep=False)]
    for (frame, name), group in duplicated.groupby(["frame", "keypoint"], sort=False):
        rows = [int(i) for i in group.index]
        more = f", ... ({len(rows):,} rows)" if len(rows) > 5 else ""
        where = f"rows {', '.join(str(i + 1) for i in rows[:5])}{more}"
        if csv:
            where += f" (lines {', '.join(str(i + 2) for i in rows[:5])}{more and ', ...'})"
        problems.add(f"{where}: frame {int(frame)}, keypoint {name!r} appears more than once")
    problems.raise_if_any()

    order = list(pd.unique(names))
    index = {n: k for k, n in enumerate(order)}
    confidence = values.get("confidence", np.ones(len(table)))
    return _build(
        source,
        order,
        frame_values.astype(np.int64),
        np.array([index[n] for n in names], dtype=np.int64),
        np.stack([values["x"], values[second]], axis=-1),
        confidence,
    )


def _json(value: Any) -> str:
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


def _is_int(value: Any) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, int):
        return True
    return isinstance(value, float) and math.isfinite(value) and value == int(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def track_from_coco(
    data: Any,
    source: str = "track",
    names: Sequence[str] | None = None,
    names_from: str = "--names",
) -> Track:
    """A track from COCO-style keypoint JSON (already parsed), every entry checked.

    :param data: a list of per-frame objects, or an object with an ``annotations`` list (and
        optionally ``categories[0].keypoints``, the names)
    :param names: the keypoint names, in the order of the triples (default: the file's
        ``categories[0].keypoints``)
    :param names_from: where ``names`` came from, for messages
    :raise PosekitError: no names, no entries, or one line per bad entry (1-based, with its
        frame) and value (its index in ``keypoints``, which coordinate of which keypoint)
    """
    categories: Any = None
    if isinstance(data, dict):
        if "annotations" not in data:
            raise PosekitError(
                f"{source}: COCO keypoint JSON is a list of per-frame objects or an object with "
                f"an 'annotations' list; this object has keys {', '.join(map(str, data))}"
            )
        entries, categories = data["annotations"], data.get("categories")
    else:
        entries = data
    if not isinstance(entries, list):
        raise PosekitError(
            f"{source}: COCO keypoint JSON needs a list of per-frame objects, "
            f"not {type(entries).__name__}"
        )
    if not entries:
        raise PosekitError(f"{source}: the track is empty (no frames)")
    if names is None:
        listed = None
        if isinstance(categories, list) and categories and isinstance(categories[0], dict):
            listed = categories[0].get("keypoints")
        if not (isinstance(listed, list) and listed and all(isinstance(n, str) for n in listed)):
            raise PosekitError(
                f"{source}: COCO keypoint JSON carries no keypoint names here: give them "
                "(posekit score: --names a,b,c for the track, --reference-names for the "
                "reference, or names / reference_names in --config), or use a file with "
                "categories[0].keypoints"
            )
        names, names_from = listed, f"{source} categories[0].keypoints"
    names = tuple(names)
    if len(set(names)) != len(names) or not all(names):
        raise PosekitError(f"{names_from}: keypoint names must be distinct and non-empty")
    k = len(names)
    if len(entries) * k > MAX_ROWS:
        raise PosekitError(
            f"{source}: {len(entries):,} entries of {k} keypoints; a track holds at most "
            f"{MAX_ROWS:,} keypoint observations"
        )
    problems = _Problems(f"{source} is not a valid COCO keypoint track:")
    frames, kps, xy, conf = [], [], [], []
    seen: dict[int, list[int]] = {}
    for i, entry in enumerate(entries):
        where = f"entry {i + 1}"
        if not isinstance(entry, dict):
            problems.add(f"{where}: {_json(entry)[:40]} is not an object with 'keypoints'")
            continue
        key = next((key for key in ("frame", "image_id") if key in entry), None)
        raw = i if key is None else entry[key]
        if not _is_int(raw):
            problems.add(f"{where}, {key}: {_json(raw)} is not an integer frame number")
            continue
        if abs(int(raw)) > MAX_FRAME:
            problems.add(
                f"{where}, {key}: {_json(raw)[:40]} is not an integer frame number within "
                f"±{MAX_FRAME:.0e}"
            )
            continue
        frame = int(raw)
        where += f" (frame {frame})"
        values = entry.get("keypoints")
        if "keypoints" not in entry:
            problems.add(f"{where}: no 'keypoints' (entry keys: {', '.join(map(str, entry))})")
            continue
        if not isinstance(values, list):
            problems.add(f"{where}, keypoints: {_json(values)[:40]} is not a list")
            continue
        if len(values) % 3:
            problems.add(
                f"{where}, keypoints: {len(values)} values, not a multiple of 3 (x, y, c per "
                "keypoint)"
            )
            continue
        if len(values) // 3 != k:
            problems.add(
                f"{where}, keypoints: {len(values)} values, {_plural(len(values) // 3, 'keypoint')}"
                f", but {names_from} names {k}"
            )
            continue
        bad = False
        for j, value in enumerate(values):
            coordinate, name = "xyc"[j % 3], names[j // 3]
            if not _is_number(value) or (coordinate == "c" and value < 0):
                what = "a finite confidence >= 0" if coordinate == "c" else "a finite number"
                problems.add(
                    f"{where}, keypoints[{j}] ({coordinate} of {name!r}): {_json(value)} is not "
                    f"{what}"
                )
                bad = True
        if bad:
            continue
        seen.setdefault(frame, []).append(i)
        triples = np.asarray(values, dtype=float).reshape(k, 3)
        for kp in np.flatnonzero(triples[:, 2] > 0):  # c == 0: COCO's "not labelled"
            frames.append(frame)
            kps.append(int(kp))
            xy.append(triples[kp, :2])
            conf.append(triples[kp, 2])
    for frame, at in seen.items():
        if len(at) > 1:
            problems.add(
                f"entries {', '.join(str(i + 1) for i in at)}: frame {frame} appears more "
                "than once (one person per frame: keep one track's annotations)"
            )
    problems.raise_if_any()
    if not frames:
        raise PosekitError(f"{source}: the track is empty (every keypoint has c = 0)")
    return _build(
        source,
        names,
        np.asarray(frames, dtype=np.int64),
        np.asarray(kps, dtype=np.int64),
        np.asarray(xy, dtype=float).reshape(-1, 2),
        np.asarray(conf, dtype=float),
    )


def read_track(
    path: str | Path, names: Sequence[str] | None = None, names_from: str = "--names"
) -> Track:
    """Read a track file: ``.csv``, ``.parquet``/``.pq`` or COCO-style ``.json``.

    :param names: keypoint names for COCO JSON (ignored for tables, which name their rows)
    """
    path = Path(path)
    source = str(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".parquet", ".pq", ".json"):
        raise PosekitError(
            f"{source}: unknown track format {path.suffix or '(no suffix)'!r}; give a .csv, "
            ".parquet or COCO-style .json file"
        )
    if not path.is_file():
        raise PosekitError(f"{source}: no such file")
    size = path.stat().st_size
    if size > MAX_TRACK_BYTES:
        raise PosekitError(
            f"{source}: {size:,} bytes; a track file is at most {MAX_TRACK_BYTES:,} bytes"
        )
    try:
        if suffix == ".csv":
            table = pd.read_csv(
                path,
                dtype=str,
                keep_default_na=False,
                skipinitialspace=True,
                encoding="utf-8-sig",
                nrows=MAX_ROWS + 1,
            )
            return track_from_table(table, source, csv=True)
        if suffix in (".parquet", ".pq"):
            import pyarrow.parquet as pq

            rows = pq.ParquetFile(path).metadata.num_rows
            if rows > MAX_ROWS:
                raise PosekitError(f"{source}: {rows:,} rows; a track holds at most {MAX_ROWS:,}")
            return track_from_table(pd.read_parquet(path), source)
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise PosekitError(f"{source}: not valid JSON: {exc}") from None
    except RecursionError:
        raise PosekitError(f"{source}: JSON nested too deeply to be a keypoint track") from None
    except PosekitError:
        raise
    except (OSError, ValueError) as exc:  # pandas' parser errors, pyarrow's, decoding
        raise PosekitError(f"{source}: cannot be read as {suffix[1:]}: {exc}") from None
    return track_from_coco(data, source, names, names_from)


#: the store stage whose artifacts ``--reference-artifact`` reads, and their keypoint file
REFERENCE_STAGE = "reference"
REFERENCE_FILE = "keypoints.parquet"
#: the characters of an artifact key (a hex digest)
KEY_DIGITS = "0123456789abcdef"


def _reference_key(store: ArtifactStore, key: str) -> str:
    """The committed reference key that is ``key`` or that ``key`` uniquely starts."""
    where = store.url
    if not key or not set(key) <= set(KEY_DIGITS):
        raise PosekitError(
            f"reference key {key!r} is not a key: a key (or its prefix) is hexadecimal digits, "
            "0-9 and a-f (`posekit ls` lists a store's keys)"
        )
    try:
        keys = store.keys(REFERENCE_STAGE)
    except OSError as exc:
        raise PosekitError(f"store {where!r} cannot be listed: {exc}") from None
    if key in keys:
        return key
    hits = [k for k in keys if k.startswith(key)]
    if len(hits) == 1:
        return hits[0]
    if not hits:
        raise PosekitError(
            f"no reference artifact with key {key!r} in {where} "
            f"({_plural(len(keys), 'reference artifact')} there; `posekit ls` lists them)"
        )
    shown = ", ".join(hits[:5]) + (f" and {len(hits) - 5} more" if len(hits) > 5 else "")
    raise PosekitError(f"reference key prefix {key!r} is ambiguous in {where}: it starts {shown}")


def read_reference_artifact(store: ArtifactStore, key: str) -> Track:
    """The keypoints of a study's reference artifact (``reference/KEY/keypoints.parquet``:
    columns ``frame, keypoint, x, z``), as a :class:`Track` named ``reference/KEY``.

    The file is read through ``store`` and its bytes are checked against the sha256 the
    artifact's manifest records before they are parsed (as Parquet: nothing is unpickled).

    :param key: the artifact's key, or a prefix that starts exactly one reference key
    :raise PosekitError: one line: no such key, an ambiguous prefix, a damaged artifact (an
        unreadable manifest, the file missing, of another size or sha256 than recorded), or
        a file that does not parse as a keypoint table
    """
    key = _reference_key(store, key)
    source = f"{REFERENCE_STAGE}/{key}"
    damaged = f"{source} in {store.url} is damaged"
    problem = store.manifest_problem(REFERENCE_STAGE, key)
    if problem is not None:
        raise PosekitError(f"{damaged}: {problem}")
    manifest = store.manifest(REFERENCE_STAGE, key)
    if manifest is None:  # removed since it was listed
        raise PosekitError(f"no reference artifact with key {key!r} in {store.url}")
    record = manifest.files.get(REFERENCE_FILE)
    if record is None:
        raise PosekitError(f"{damaged}: its manifest records no {REFERENCE_FILE}")
    path = store.path(REFERENCE_STAGE, key, REFERENCE_FILE)
    try:
        size = store.fs.size(path)
    except FileNotFoundError:
        raise PosekitError(f"{damaged}: {REFERENCE_FILE} is missing") from None
    except OSError as exc:
        raise PosekitError(f"{source}: {REFERENCE_FILE} cannot be read: {exc}") from None
    if size != record.get("bytes"):
        raise PosekitError(
            f"{damaged}: {REFERENCE_FILE} is {size} bytes, its manifest records "
            f"{record.get('bytes')} (`posekit verify` checks every artifact)"
        )
    if size > MAX_TRACK_BYTES:
        raise PosekitError(
            f"{source}: {size:,} bytes; a track file is at most {MAX_TRACK_BYTES:,} bytes"
        )
    try:
        blob = store.read_bytes(REFERENCE_STAGE, key, REFERENCE_FILE)
    except FileNotFoundError:
        raise PosekitError(f"{damaged}: {REFERENCE_FILE} is missing") from None
    except OSError as exc:
        raise PosekitError(f"{source}: {REFERENCE_FILE} cannot be read: {exc}") from None
    if hashlib.sha256(blob).hexdigest() != record.get("sha256"):
        raise PosekitError(
            f"{damaged}: {REFERENCE_FILE} does not match the sha256 its manifest records "
            "(`posekit verify` checks every artifact)"
        )
    try:
        import pyarrow.parquet as pq

        parquet = pq.ParquetFile(io.BytesIO(blob))
        if parquet.metadata.num_rows > MAX_ROWS:
            raise PosekitError(
                f"{source}: {parquet.metadata.num_rows:,} rows; a track holds at most {MAX_ROWS:,}"
            )
        table = parquet.read().to_pandas()
    except PosekitError:
        raise
    except (OSError, ValueError) as exc:  # pyarrow's errors are both
        raise PosekitError(f"{source}: {REFERENCE_FILE} cannot be read as parquet: {exc}") from None
    return track_from_table(table, source)


class ScoreConfig(BaseModel):
    """What ``posekit score --config FILE`` reads (YAML or JSON); every key optional.

    :param map: track keypoint name -> reference keypoint name (null or "" drops it)
    :param names: the track's keypoint names, for COCO JSON without them
    :param reference_names: the reference's keypoint names, for COCO JSON without them
    :param body_set: an env id (``Humanoid-v5``) whose body names the reference's must be
    """

    model_config = ConfigDict(extra="forbid")

    map: dict[str, str | None] = {}
    names: list[str] | None = None
    reference_names: list[str] | None = None
    body_set: str | None = None


def load_score_config(path: str | Path) -> ScoreConfig:
    """Read a :class:`ScoreConfig` file; errors name the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise PosekitError(f"--config {str(path)!r}: no such file")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))  # JSON is YAML too
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise PosekitError(f"--config {str(path)!r}: not readable YAML or JSON: {exc}") from None
    try:
        return ScoreConfig.model_validate({} if data is None else data)
    except ValidationError as exc:
        raise PosekitError(
            format_validation_error(
                exc, str(path), heading=f"{path} is not a valid score config:", model=ScoreConfig
            )
        ) from None


def parse_map(items: Sequence[str], option: str = "--map") -> dict[str, str | None]:
    """``["lknee=left_shin", "nose="]`` -> ``{"lknee": "left_shin", "nose": None}``."""
    out: dict[str, str | None] = {}
    for item in items:
        name, sep, target = item.partition("=")
        name, target = name.strip(), target.strip()
        if not sep or not name:
            raise PosekitError(
                f"{option} {item!r}: expected TRACK_NAME=REFERENCE_NAME (or TRACK_NAME= to drop "
                "a keypoint)"
            )
        if name in out:
            raise PosekitError(f"{option}: {name!r} is mapped twice")
        out[name] = target or None
    return out


def align_tracks(
    track: Track,
    reference: Track,
    mapping: Mapping[str, str | None] | None = None,
    body_set: str | None = None,
) -> tuple[Track, Track]:
    """Rename the track's keypoints to the reference's and put both in one order.

    A track name the mapping does not mention keeps its name (the identity mapping); one
    mapped to ``None`` is dropped. The order is the reference's, or the body set's.

    :param body_set: an env id whose keypoint bodies (:func:`posekit.keypoints.keypoint_spec`)
        the reference names must be
    :raise PosekitError: a mapped name the track lacks, two names mapped to one, keypoint sets
        that differ after mapping (naming the extra and missing names), names not in the body set
    """
    mapping = dict(mapping or {})
    unknown = [name for name in mapping if name not in track.names]
    if unknown:
        raise PosekitError(
            f"map: {', '.join(map(repr, unknown))} "
            f"{'is not a keypoint' if len(unknown) == 1 else 'are not keypoints'} of "
            f"{track.source} (its keypoints: {', '.join(track.names)})"
        )
    kept = [n for n in track.names if mapping.get(n, n)]  # None or "": dropped
    renamed = [mapping.get(n, n) or n for n in kept]
    by_target: dict[str, list[str]] = {}
    for name, target in zip(kept, renamed, strict=True):
        by_target.setdefault(target, []).append(name)
    clashes = {t: ns for t, ns in by_target.items() if len(ns) > 1}
    if clashes:
        raise PosekitError(
            "map: "
            + "; ".join(
                f"{' and '.join(map(repr, ns))} map to one name, {t!r}" for t, ns in clashes.items()
            )
        )
    extra = [n for n in renamed if n not in reference.names]
    lacking = [n for n in reference.names if n not in renamed]
    if extra or lacking:
        parts = []
        if extra:
            parts.append(f"in {track.source} but not in {reference.source}: {', '.join(extra)}")
        if lacking:
            parts.append(f"in {reference.source} but not in {track.source}: {', '.join(lacking)}")
        raise PosekitError(
            f"the keypoint sets differ after mapping: {'; '.join(parts)} (map names with --map "
            "TRACK_NAME=REFERENCE_NAME, drop one with --map TRACK_NAME=)"
        )
    order = list(reference.names)
    if body_set is not None:
        from posekit.keypoints import keypoint_spec

        bodies = keypoint_spec(body_set).names
        outside = [n for n in reference.names if n not in bodies]
        if outside:
            raise PosekitError(
                f"body set {body_set}: {', '.join(outside)} "
                f"{'is not one of its bodies' if len(outside) == 1 else 'are not its bodies'} "
                f"(its bodies: {', '.join(bodies)})"
            )
        order = [n for n in bodies if n in reference.names]
    source_of = dict(zip(renamed, kept, strict=True))
    return track.select([source_of[n] for n in order], order), reference.select(order)


@dataclass(frozen=True)
class ScoreOptions:
    """How a track is scored.

    :param rule: ``zero``, ``hold`` or ``masked`` (module docstring)
    :param min_confidence: a present keypoint whose confidence is below this is missing
    :param confidence_weighting: weight each keypoint by the track's confidence (weighted-mean
        form)
    :param phase: a phase window for phase-aligned indexing; ``None``: fixed indexing
    :param alpha: reward sharpness, ``r = exp(-alpha * E)``
    :param root: subtract this keypoint from every keypoint, per frame
    :param segment: divide each track by its median length of this segment (two keypoints)
    """

    rule: str = "masked"
    min_confidence: float = 0.0
    confidence_weighting: bool = False
    phase: PhaseWindow | None = None
    alpha: float = DEFAULT_ALPHA
    root: str | None = None
    segment: tuple[str, str] | None = None

    def __post_init__(self) -> None:
        check_rule(self.rule)
        if not (math.isfinite(self.min_confidence) and self.min_confidence >= 0):
            raise PosekitError(
                f"min confidence must be a finite number >= 0, got {self.min_confidence}"
            )
        if not (math.isfinite(self.alpha) and self.alpha > 0):
            raise PosekitError(f"alpha must be a finite number > 0, got {self.alpha}")
        if self.segment is not None and (
            len(self.segment) != 2 or self.segment[0] == self.segment[1]
        ):
            raise PosekitError(f"a scale segment is two distinct keypoints, got {self.segment}")

    @property
    def indexing(self) -> str:
        if self.phase is None:
            return "fixed index"
        lag = "" if self.phase.max_lag is None else f", max lag {self.phase.max_lag}"
        return f"phase-aligned (window {self.phase.window}{lag})"


@dataclass(frozen=True)
class ScoreResult:
    """Per-frame and per-keypoint tables of one scored track, and what produced them.

    ``per_frame``: ``frame`` (the track's), ``reference_frame`` (the reference's frame it was
    scored against), ``error``, ``reward`` (both NaN at a frame that is not scored),
    ``visible`` (keypoints not missing).
    ``per_keypoint``: ``keypoint``, ``mse`` (mean squared distance ``||p - p*||^2`` over the
    frames where the keypoint enters the error: all of them under ``zero`` and ``hold``, its
    visible ones under ``masked``; NaN if none), ``missing`` (frames), ``missing_rate``,
    ``mean_confidence`` (over the frames the file holds it; NaN if none).
    """

    per_frame: pd.DataFrame
    per_keypoint: pd.DataFrame
    options: ScoreOptions
    track: str
    reference: str
    reference_frames: int

    @property
    def unscored(self) -> np.ndarray:
        """``(N,)``: the frames not scored (NaN error)."""
        return self.per_frame["error"].isna().to_numpy()

    def unscored_notes(self) -> list[str]:
        """Why frames are not scored, one sentence per cause (empty when every frame is)."""
        unscored = self.unscored
        nothing = unscored & (self.per_frame["visible"] == 0).to_numpy()
        notes = []
        if nothing.any():
            n = int(nothing.sum())
            notes.append(
                f"{_plural(n, 'frame')} had no visible keypoint and {'is' if n == 1 else 'are'} "
                "not scored"
            )
        weightless = int((unscored & ~nothing).sum())
        if weightless:
            notes.append(
                f"{_plural(weightless, 'frame')} had only keypoints of confidence 0 (no weight "
                f"with confidence weighting) and {'is' if weightless == 1 else 'are'} not scored"
            )
        return notes

    def summary(self) -> dict[str, Any]:
        """The summary numbers; the means are over the scored frames only."""
        frames = len(self.per_frame)
        missing = int(self.per_keypoint["missing"].sum())
        scored = self.per_frame[~self.unscored]
        return {
            "track": self.track,
            "reference": self.reference,
            "frames": frames,
            "frames_scored": len(scored),
            "reference_frames": self.reference_frames,
            "rule": self.options.rule,
            "indexing": self.options.indexing,
            "mean_error": float(scored["error"].mean()) if len(scored) else math.nan,
            "mean_reward": float(scored["reward"].mean()) if len(scored) else math.nan,
            "missing_rate": missing / (frames * len(self.per_keypoint)),
            "frames_nothing_visible": int((self.per_frame["visible"] == 0).sum()),
        }

    def summary_text(self) -> str:
        s = self.summary()
        weighting = ", confidence-weighted" if self.options.confidence_weighting else ""
        some = s["frames_scored"] < s["frames"]
        count = f"{s['frames_scored']} of {s['frames']}" if some else str(s["frames"])
        over = f" (over the {_plural(s['frames_scored'], 'scored frame')})" if some else ""
        lines = [
            f"scored {count} frames of {s['track']} against {s['reference_frames']} "
            f"frames of {s['reference']} (rule {s['rule']}{weighting}, {s['indexing']}, "
            f"alpha {self.options.alpha:g})",
            f"mean error {s['mean_error']:.6g}, mean reward {s['mean_reward']:.4f}{over}, "
            f"missing rate {100 * s['missing_rate']:.1f}% of keypoint-frames",
        ]
        lines += [
            f"{note} (NaN error and reward in per_frame, left out of the means)"
            for note in self.unscored_notes()
        ]
        blind = int(((self.per_frame["visible"] == 0).to_numpy() & ~self.unscored).sum())
        if blind:  # zero and hold score them on filled-in keypoints
            lines.append(
                f"{blind} frame(s) with no keypoint visible (scored on "
                f"{'zeroed' if s['rule'] == 'zero' else 'held'} keypoints)"
            )
        return "\n".join(lines)


def _check_reference(reference: Track) -> None:
    absent = ~reference.present
    if not absent.any():
        return
    problems = _Problems(
        f"{reference.source}: a reference must hold every keypoint in every frame from its "
        f"first ({reference.frames[0]}) to its last ({reference.frames[-1]}):"
    )
    for k in np.flatnonzero(absent.any(axis=0)):
        frames = reference.frames[absent[:, k]]
        shown = ", ".join(str(f) for f in frames[:10])
        more = f" and {len(frames) - 10} more" if len(frames) > 10 else ""
        problems.add(f"keypoint {reference.names[k]!r} is missing in frames {shown}{more}")
    problems.raise_if_any()


def _segment_length(xy: np.ndarray, seen: np.ndarray, a: int, b: int, source: str) -> float:
    both = seen[:, a] & seen[:, b]
    if not both.any():
        raise PosekitError(f"{source}: the scale segment's two keypoints are never both seen")
    length = float(np.median(np.linalg.norm(xy[both, a] - xy[both, b], axis=-1)))
    if not length > 0:
        raise PosekitError(f"{source}: the scale segment's median length is 0")
    return length


def _nothing_scored(source: str, options: ScoreOptions, nothing_visible: bool) -> str:
    """Why no frame of ``source`` can be scored, in one line."""
    if nothing_visible:
        above = f" with confidence >= {options.min_confidence:g}" if options.min_confidence else ""
        why = f"no frame has a visible keypoint{above}"
    else:
        why = "every frame's keypoints weigh 0 (confidence 0, with --confidence-weighting)"
    return (
        f"{source}: no frame can be scored: {why}, and rule {options.rule} leaves such a frame "
        "unscored" + (" (--rule zero or hold scores it)" if options.rule == "masked" else "")
    )


def score_tracks(track: Track, reference: Track, options: ScoreOptions) -> ScoreResult:
    """Score ``track`` against ``reference`` frame by frame (both as :func:`align_tracks`
    returns them: the same keypoint names in the same order).

    A frame whose weighted mean has nothing to average (under ``masked``, no keypoint
    visible) is not scored: NaN error and reward.

    :raise PosekitError: besides the checks above, no frame can be scored
    """
    if track.names != reference.names:
        raise PosekitError(
            f"{track.source} and {reference.source} have different keypoints "
            f"({', '.join(track.names)} vs {', '.join(reference.names)}): align them first"
        )
    _check_reference(reference)
    names = track.names
    for name in [options.root, *(options.segment or ())]:
        if name is not None and name not in names:
            raise PosekitError(
                f"{name!r} (--root / --scale) is not a keypoint of both tracks "
                f"(their keypoints: {', '.join(names)})"
            )
    n, k = track.xy.shape[:2]
    conf = np.nan_to_num(track.confidence, nan=0.0)
    missing = ~track.present | (conf < options.min_confidence)
    xy, ref = track.xy.copy(), reference.xy.copy()
    if options.root is not None:
        r = names.index(options.root)
        missing |= missing[:, r : r + 1]
        xy -= xy[:, r : r + 1]
        ref -= ref[:, r : r + 1]
    if options.segment is not None:
        a, b = (names.index(s) for s in options.segment)
        xy /= _segment_length(xy, ~missing, a, b, track.source)
        ref /= _segment_length(ref, np.ones(ref.shape[:2], bool), a, b, reference.source)
    xy = np.where(missing[..., None], 0.0, xy)  # finite everywhere; the rule decides the rest
    conf = np.where(missing, 0.0, conf)
    zeros = np.zeros((k, 2))
    mask: np.ndarray | None
    if options.rule == "hold":
        seen = ~missing
        never = [names[i] for i in np.flatnonzero(~seen.any(axis=0))]
        if never:
            raise PosekitError(
                f"{track.source}: {', '.join(never)} never seen"
                + (
                    f" with confidence >= {options.min_confidence:g}"
                    if options.min_confidence
                    else ""
                )
                + ": hold has no value to hold (use --rule zero or masked)"
            )
        stacked = np.concatenate([xy, conf[..., None]], axis=-1)  # hold the confidence too
        first = np.argmax(seen, axis=0)
        held, _ = apply_missing(Observed(stacked, None), missing, "hold", stacked[first, range(k)])
        p, weight = held.keypoints[..., :2], held.keypoints[..., 2]
        mask = weight if options.confidence_weighting else None
    elif options.rule == "zero":
        p = apply_missing(Observed(xy, None), missing, "zero", zeros)[0].keypoints
        mask = np.where(missing, 1.0, conf) if options.confidence_weighting else None
    else:
        observed = Observed(xy, conf if options.confidence_weighting else None)
        p, mask = xy, apply_missing(observed, missing, "masked", zeros)[0].confidence
    visible = (~missing).sum(axis=1)
    # a weighted mean over nothing (masked with no keypoint visible, or every weight 0) is no
    # score: the reward's formula would call it a perfect 0
    unscored = np.zeros(n, bool) if mask is None else ~(np.sum(mask, axis=1) > 0)
    if unscored.all():
        raise PosekitError(_nothing_scored(track.source, options, bool((visible == 0).all())))
    if options.phase is None:
        index = np.minimum(np.arange(n), len(reference) - 1)
        errors = pose_error(p, ref[index], None, mask)
    else:
        errors, index = phase_errors(p, ref, options.phase, None, mask)
    errors = np.where(unscored, np.nan, errors)
    per_frame = pd.DataFrame(
        {
            "frame": track.frames,
            "reference_frame": reference.frames[index],
            "error": errors,
            "reward": pose_reward(errors, options.alpha),
            "visible": visible,
        }
    )
    sq = np.sum((p - ref[index]) ** 2, axis=-1)
    enters = ~missing if options.rule == "masked" else np.ones_like(missing)
    counted = enters.sum(axis=0)
    present = track.present
    in_file = present.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mse = np.where(counted > 0, np.sum(np.where(enters, sq, 0.0), axis=0) / counted, np.nan)
        mean_confidence = np.where(
            in_file > 0, np.sum(np.where(present, track.confidence, 0.0), axis=0) / in_file, np.nan
        )
    per_keypoint = pd.DataFrame(
        {
            "keypoint": list(names),
            "mse": mse,
            "missing": missing.sum(axis=0),
            "missing_rate": missing.mean(axis=0),
            "mean_confidence": mean_confidence,
        }
    )
    return ScoreResult(
        per_frame, per_keypoint, options, track.source, reference.source, len(reference)
    )


def score_figure(result: ScoreResult) -> Figure:
    """The error per frame over time (top) and each keypoint's mean squared distance, its
    missing rate written above its bar (bottom)."""
    from matplotlib.figure import Figure

    from posekit.report.colours import RULE_COLOURS
    from posekit.report.plotting import scale_exponent, scaled_label

    fig = Figure(figsize=(7.5, 7.0), layout="constrained")
    top, bottom = fig.subplots(2, 1)
    colour = RULE_COLOURS.get(result.options.rule, "#1f77b4")
    frame = result.per_frame
    e = scale_exponent(frame["error"])
    frames = frame["frame"].to_numpy()
    shown = frame["error"].to_numpy() / 10.0**e
    top.plot(frames, shown, color=colour, lw=1.2)  # NaN (not scored) breaks the line
    unscored = result.unscored
    if unscored.any():
        # a scored frame with no scored neighbour has no segment to draw: mark it
        before = np.concatenate([[True], unscored[:-1]])
        after = np.concatenate([unscored[1:], [True]])
        alone = ~unscored & before & after
        top.plot(frames[alone], shown[alone], ls="none", marker="o", ms=3, color=colour)
        starts = np.flatnonzero(unscored & ~np.concatenate([[False], unscored[:-1]]))
        ends = np.flatnonzero(unscored & ~np.concatenate([unscored[1:], [False]]))
        for i, (a, b) in enumerate(zip(starts, ends, strict=True)):
            top.axvspan(
                frames[a] - 0.5,
                frames[b] + 0.5,
                color="0.85",
                lw=0,
                zorder=0,
                label="; ".join(result.unscored_notes()) if i == 0 else None,
            )
        top.legend(loc="upper right", fontsize=7, framealpha=0.9)
    top.set_xlabel("track frame")
    top.set_ylabel(scaled_label("pose error", "units²", e))
    top.ticklabel_format(axis="both", style="plain", useOffset=False)
    weighting = ", confidence-weighted" if result.options.confidence_weighting else ""
    top.set_title(
        f"{Path(result.track).name} vs {Path(result.reference).name}: rule "
        f"{result.options.rule}{weighting}, {result.options.indexing}",
        fontsize="medium",
    )
    table = result.per_keypoint
    m = scale_exponent(table["mse"])
    bars = bottom.bar(table["keypoint"], np.nan_to_num(table["mse"] / 10.0**m), color=colour)
    bottom.bar_label(
        bars, labels=[f"{100 * r:.0f}% missing" for r in table["missing_rate"]], fontsize=7
    )
    bottom.set_title("per keypoint, over the frames it enters the error", fontsize="medium")
    bottom.set_ylabel(scaled_label("mean squared distance", "units²", m))
    bottom.ticklabel_format(axis="y", style="plain", useOffset=False)
    bottom.tick_params(axis="x", labelrotation=45, labelsize=8)
    return fig


def write_score(result: ScoreResult, out: str | Path) -> list[Path]:
    """Write ``per_frame`` and ``per_keypoint`` as CSV and Parquet, and ``score.png``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, table in (("per_frame", result.per_frame), ("per_keypoint", result.per_keypoint)):
        for suffix in ("csv", "parquet"):
            path = out / f"{name}.{suffix}"
            if suffix == "csv":
                table.to_csv(path, index=False)
            else:
                table.to_parquet(path, index=False)
            written.append(path)
    figure = score_figure(result)
    figure.savefig(out / "score.png", dpi=120)
    written.append(out / "score.png")
    return written
