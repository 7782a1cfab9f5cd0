"""Keypoint tracks, and reading one from a file with every value checked.

A track file (the track or the reference) is in any of three formats (by suffix):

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

A malformed file is refused with one line per bad cell or entry; a file is read only within
:data:`MAX_TRACK_BYTES` bytes and :data:`MAX_ROWS` rows.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Sequence
from csv import Error as CsvError
from csv import reader as csv_reader
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from posekit.errors import PosekitError
from posekit.score.problems import Problems, plural
from posekit.yamlfile import shown_key

REQUIRED_COLUMNS = ("frame", "keypoint", "x", "y")
#: the second coordinate's column when a table has no ``y``: posekit's keypoints are x-z
ALTERNATE_SECOND = "z"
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
#: the most keypoint slots (frames spanned times keypoint names) a track is laid out in:
#: four times the most rows, so a track with gaps fits and a few rows cannot ask for GBs
MAX_SLOTS = 4 * MAX_ROWS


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
    if span * len(names) > MAX_SLOTS:
        raise PosekitError(
            f"{source}: {span:,} frames of {len(names):,} keypoints would be "
            f"{span * len(names):,} keypoint slots; a track holds at most {MAX_SLOTS:,}"
        )
    out_xy = np.full((span, len(names), 2), np.nan)
    out_c = np.full((span, len(names)), np.nan)
    out_xy[frames - first, keypoints] = xy
    out_c[frames - first, keypoints] = confidence
    return Track(source, tuple(names), np.arange(first, last + 1, dtype=np.int64), out_xy, out_c)


def _named_once(columns: Sequence[str], source: str) -> None:
    """Refuse a table that names a column twice (which of the two would be read?)."""
    repeated = sorted(c for c, n in Counter(columns).items() if n > 1)
    if repeated:
        raise PosekitError(
            f"{source}: column{'s' if len(repeated) > 1 else ''} "
            f"{', '.join(repeated)} appear{'' if len(repeated) > 1 else 's'} "
            "more than once; each column is named once"
        )


def first_line(exc: BaseException) -> str:
    """An error's message up to its first line break (pyarrow's run over several lines)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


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
    _named_once(columns, source)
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
    problems = Problems(f"{source} is not a valid keypoint track:")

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
    problems = Problems(f"{source} is not a valid COCO keypoint track:")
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
                f"{where}, keypoints: {len(values)} values, {plural(len(values) // 3, 'keypoint')}"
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


class _RepeatedKey(ValueError):
    """A JSON object with a key given twice (``json`` keeps the last without a word)."""


def _one_each(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object's pairs as a dict, refusing a key given twice."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _RepeatedKey(f"key {shown_key(key)} is given twice in one object")
        out[key] = value
    return out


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
            with open(path, encoding="utf-8-sig", newline="") as stream:
                header = next(csv_reader(stream, skipinitialspace=True), [])
            _named_once(header, source)  # pandas would read a second x as x.1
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
        data = json.loads(path.read_text(encoding="utf-8"), object_pairs_hook=_one_each)
    except _RepeatedKey as exc:
        raise PosekitError(f"{source}: not a keypoint track: {exc}") from None
    except json.JSONDecodeError as exc:
        raise PosekitError(f"{source}: not valid JSON: {exc}") from None
    except RecursionError:
        raise PosekitError(f"{source}: JSON nested too deeply to be a keypoint track") from None
    except PosekitError:
        raise
    except (OSError, ValueError, CsvError) as exc:  # pandas' and csv's parser errors, pyarrow's
        raise PosekitError(f"{source}: cannot be read as {suffix[1:]}: {first_line(exc)}") from None
    return track_from_coco(data, source, names, names_from)
