"""Input integrity: a LeRobot dataset is checked as a whole before any computation (docs/validation.md).

Two layers:

- :func:`check_info` and :func:`check_structure` run inside :func:`pacer_curate.dataset_io.read_dataset`, so
  every :class:`~pacer_curate.dataset_io.SourceDataset` is consistent: the fields of ``meta/info.json`` that
  reading needs, the columns against the declared features (dtype, shape), the episode table, the tasks and
  the totals against the rows. What the rows themselves settle (rows out of order, a wrong ``length``, a
  garbled total, ``index`` not 0..N-1) is repaired and recorded in ``src.warnings``; anything else is
  refused.
- :func:`validate_source` adds what depends on the chosen state and action features (usable float vectors,
  finite values, the stored per-episode statistics against the data) and returns every warning.

A refusal is a :class:`~pacer_curate.dataset_io.DatasetError` with one line: the file, the column or
episode, what is wrong, and how to fix it.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from pacer_curate.dataset_io import DEFAULT_CHUNK_SIZE, V30, DatasetError, _chunk_file
from pacer_curate.schema import ACTION, STATE

if TYPE_CHECKING:
    from pacer_curate.dataset_io import SourceDataset

EPISODE, FRAME, INDEX, TIMESTAMP, TASK = "episode_index", "frame_index", "index", "timestamp", "task_index"
DEFAULT_COLUMNS = (TIMESTAMP, FRAME, EPISODE, INDEX, TASK)
"""The columns every LeRobot dataset has (LeRobot's DEFAULT_FEATURES)."""
DERIVED_EPISODE_COLUMNS = (
    "length",
    "dataset_from_index",
    "dataset_to_index",
    "data/chunk_index",
    "data/file_index",
)
"""Episode-table columns that follow from the rows; they are recomputed when they disagree."""
FILE_SIZE_DEFAULTS = {"data_files_size_in_mb": 100, "video_files_size_in_mb": 200}
STATS_RTOL = 1e-4
"""Relative tolerance of the stored per-episode min/max/mean against the data (float32 data)."""
FPS_TOLERANCE = 0.05
"""Warn when the timestamps advance more than 5% off 1/fps per frame."""

_KINDS = {
    **dict.fromkeys(("float16", "float32", "float64"), "float"),
    **dict.fromkeys(("int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64"), "int"),
    "bool": "bool",
    "string": "string",
}
_DEFAULT_DECLARATIONS = {
    TIMESTAMP: {"dtype": "float32", "shape": [1], "names": None},
    **{k: {"dtype": "int64", "shape": [1], "names": None} for k in (FRAME, EPISODE, INDEX, TASK)},
}


def refusal(where: Path | str, what: str, fix: str) -> DatasetError:
    """The one-line error ``WHERE: WHAT; FIX``."""
    return DatasetError(" ".join(f"{where}: {what}; {fix}".split()))


def short(value: Any, limit: int = 40) -> str:
    """A value from a file as JSON spells it (else its ``repr``), on one line of ``limit`` characters."""
    try:
        text = json.dumps(value)
    except (TypeError, ValueError):
        text = repr(value)
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _is_positive_number(value: Any) -> bool:
    return (
        isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value) and value > 0
    )


def _is_index(value: Any) -> bool:
    """A non-negative integer from JSON (bools excluded)."""
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


# --------------------------------------------------------------------------------------------- info.json


def check_info(info: Any, path: Path, version: str) -> list[str]:
    """Check the fields of ``meta/info.json`` that reading needs; repair in place what has a safe default.

    Refused: not an object, no ``features``, a feature without a dtype or with a bad shape, a missing or
    non-positive ``fps`` (or, for v2.1, one that is not a whole number), a bad ``chunks_size``. Repaired
    (one warning each): a missing ``chunks_size`` and missing or non-positive ``data_files_size_in_mb`` /
    ``video_files_size_in_mb`` (LeRobot's defaults).
    """
    if not isinstance(info, dict):
        raise refusal(
            path, f"holds a JSON {type(info).__name__}, not an object", "restore the dataset's info.json"
        )
    features = info.get("features")
    if not isinstance(features, dict) or not features:
        raise refusal(
            path, "has no 'features' object", "restore the dataset's info.json (it declares every column)"
        )
    for name, ft in features.items():
        if not isinstance(ft, dict) or not isinstance(ft.get("dtype"), str):
            raise refusal(path, f"feature '{name}' has no dtype", 'give it one, e.g. "dtype": "float32"')
        shape = ft.get("shape")
        if not (isinstance(shape, list | tuple) and shape and all(_is_index(s) and s > 0 for s in shape)):
            raise refusal(
                path,
                f"feature '{name}' has shape {short(shape)}, not a list of positive integers",
                'fix it, e.g. "shape": [7]',
            )
    warnings = []
    fps = info.get("fps")
    if not _is_positive_number(fps):
        what = "has no fps" if "fps" not in info else f"fps is {short(fps)}, not a positive number"
        raise refusal(path, what, 'set "fps" to the recording rate in frames per second, e.g. "fps": 30')
    if version != V30 and isinstance(fps, float) and not fps.is_integer():  # OUT is v3.0: integer fps
        raise refusal(
            path,
            f"fps is {short(fps)}, not a whole number, and a LeRobot v3.0 OUT stores an integer fps",
            "set it to the nominal whole rate if the timestamps follow it (e.g. 30 for 29.97), else resample",
        )
    if "chunks_size" not in info:
        info["chunks_size"] = DEFAULT_CHUNK_SIZE
        warnings.append(f"{path}: chunks_size is missing; using LeRobot's default {DEFAULT_CHUNK_SIZE}")
    elif not _is_index(info["chunks_size"]) or info["chunks_size"] == 0:
        raise refusal(
            path,
            f"chunks_size is {short(info['chunks_size'])}, not a positive integer",
            f'set "chunks_size" to the files per chunk folder (LeRobot writes {DEFAULT_CHUNK_SIZE})',
        )
    for key, default in FILE_SIZE_DEFAULTS.items():
        if key in info and not _is_positive_number(info[key]) or key not in info and version == V30:
            was = "missing" if key not in info else f"{short(info[key])}, not a positive number"
            info[key] = default
            warnings.append(f"{path}: {key} is {was}; using LeRobot's default {default}")
    return warnings


def check_template(template: Any, fields: dict[str, int], path: Path, key: str, example: str) -> str:
    """``template`` formatted with ``fields``; a refusal naming ``key`` when it is not a usable template."""
    if not isinstance(template, str):
        raise refusal(path, f"{key} is {short(template)}, not a path template", f'set "{key}": "{example}"')
    try:
        return template.format(**fields)
    except (KeyError, IndexError, ValueError, TypeError, AttributeError) as err:
        raise refusal(
            path,
            f"{key} {short(template, 80)} is not a valid path template ({err})",
            f'set "{key}": "{example}"',
        ) from None


# ---------------------------------------------------------------------------------- columns vs features


def column_kind(kind: pa.DataType) -> str:
    """``float`` / ``int`` / ``bool`` / ``string`` / ``struct`` / the arrow type name."""
    if pa.types.is_floating(kind):
        return "float"
    if pa.types.is_integer(kind):
        return "int"
    if pa.types.is_boolean(kind):
        return "bool"
    if pa.types.is_string(kind) or pa.types.is_large_string(kind):
        return "string"
    if pa.types.is_struct(kind):
        return "struct"
    return str(kind)


def _is_list(kind: pa.DataType) -> bool:
    return pa.types.is_fixed_size_list(kind) or pa.types.is_list(kind) or pa.types.is_large_list(kind)


def list_depth(kind: pa.DataType) -> int:
    """How many list levels wrap the values of a column type (0 for a scalar column)."""
    depth = 0
    while _is_list(kind):
        kind, depth = kind.value_type, depth + 1
    return depth


def leaf_and_width(column: pa.ChunkedArray | pa.Array) -> tuple[pa.DataType, int | None]:
    """The innermost value type of a (nested) list column and its values per row; width None when ragged."""
    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    width = 1
    while _is_list(arr.type):
        if pa.types.is_fixed_size_list(arr.type):
            width *= arr.type.list_size
        elif len(arr):
            lengths = pc.list_value_length(arr).fill_null(0)
            low, high = pc.min(lengths).as_py(), pc.max(lengths).as_py()
            if low != high:
                return arr.type.value_type, None
            width *= low
        arr = arr.flatten()
    return arr.type, width


def _check_column(name: str, feature: dict, column: pa.ChunkedArray, where: Path, info_path: Path) -> None:
    dtype = feature["dtype"]
    expected = _KINDS.get(dtype)
    if expected is None:  # image, video, audio...: stored as LeRobot decides, not checked here
        return
    leaf, width = leaf_and_width(column)
    actual = column_kind(leaf)
    shape = [int(s) for s in feature["shape"]]
    depth = list_depth(column.type)
    if actual == expected and depth != len(shape) and not (shape == [1] and depth == 0):
        raise refusal(
            where,
            f"column '{name}' is nested {depth} level(s) deep but meta/info.json declares shape {shape}",
            "rewrite the column with the declared shape or fix the shape",
        )
    if actual != expected:
        raise refusal(
            where,
            f"column '{name}' holds {actual} values but meta/info.json declares it {dtype}",
            f"rewrite the column as {dtype} or fix its dtype in meta/info.json",
        )
    if expected == "string":
        return
    if width is None:
        raise refusal(
            where, f"column '{name}' has rows of different lengths", f"every frame needs shape {shape}"
        )
    if len(column) and width != math.prod(shape):
        raise refusal(
            where,
            f"column '{name}' has {width} values per frame but meta/info.json declares shape {shape}",
            f"fix the feature's shape (e.g. [{width}]) or rewrite the column",
        )


def check_columns(src: SourceDataset, info_path: Path) -> list[str]:
    """Columns against ``features``: the default columns exist, every declared feature has its column with the
    declared dtype and shape, and no column is undeclared. A missing declaration of a default column whose
    type is right is added (warning)."""
    warnings = []
    where = src.root / (src.input_files[0].rel_path if src.input_files else "data")
    columns = src.data_columns
    for name in DEFAULT_COLUMNS:
        if name not in columns:
            raise refusal(
                where,
                f"has no '{name}' column",
                "LeRobot datasets need timestamp, frame_index, episode_index, index and task_index; "
                "re-export the dataset with LeRobot",
            )
        if name not in src.features:
            src.features[name] = dict(_DEFAULT_DECLARATIONS[name])
            warnings.append(f"{info_path}: the default feature '{name}' was not declared; added it")
    for name, ft in src.features.items():
        if ft["dtype"] == "video":
            if name in columns:
                raise refusal(
                    where,
                    f"has a column '{name}' but meta/info.json declares it a video (stored as mp4 files)",
                    "fix the feature's dtype in meta/info.json",
                )
            continue
        if name not in columns:
            raise refusal(
                info_path,
                f"declares feature '{name}' ({ft['dtype']}) but the data files have no such column",
                f"remove '{name}' from features or restore the column",
            )
        if name not in src.streamed:  # streamed (image) columns are stored as LeRobot decides: not checked
            _check_column(name, ft, src.table.column(name), where, info_path)
    for name in columns:
        if name not in src.features:
            raise refusal(
                where,
                f"has column '{name}' that meta/info.json does not declare",
                "declare it under features (dtype, shape) or drop the column",
            )
    for name in (EPISODE, FRAME, INDEX, TASK):
        leaf, _ = leaf_and_width(src.table.column(name))
        if not pa.types.is_integer(leaf) or _is_list(src.table.schema.field(name).type):
            holds = f"lists of {column_kind(leaf)}" if _is_list(src.table.schema.field(name).type) else None
            raise refusal(
                where,
                f"column '{name}' holds {holds or column_kind(leaf) + ' values'}",
                f"LeRobot stores {name} as one int64 per frame; rewrite the column",
            )
    ts = src.table.schema.field(TIMESTAMP).type
    if not pa.types.is_floating(ts):
        raise refusal(
            where,
            f"column 'timestamp' holds {column_kind(ts)} values",
            "LeRobot stores it as float32 seconds",
        )
    for name in DEFAULT_COLUMNS:
        nulls = src.table.column(name).null_count
        if nulls:
            raise refusal(
                where, f"column '{name}' has {nulls} empty (null) rows", "fill or drop those frames"
            )
    return warnings


# ------------------------------------------------------------------------------------------- structure


class _Rows:
    """The default columns as numpy arrays, with the input file of every row (for messages)."""

    def __init__(self, src: SourceDataset) -> None:
        table = src.table
        self.episode = table.column(EPISODE).to_numpy().astype(np.int64)
        self.frame = table.column(FRAME).to_numpy().astype(np.int64)
        self.index = table.column(INDEX).to_numpy().astype(np.int64)
        self.task = table.column(TASK).to_numpy().astype(np.int64)
        self.timestamp = table.column(TIMESTAMP).to_numpy().astype(np.float64)
        self.files = [f.rel_path for f in src.input_files] or ["data"]
        self.file_id = np.zeros(table.num_rows, dtype=np.int64)
        for i, f in enumerate(src.input_files):
            self.file_id[f.start : f.stop] = i
        self.root = src.root

    def where(self, row: int) -> Path:
        return self.root / self.files[int(self.file_id[row])]

    def take(self, order: np.ndarray) -> None:
        for name in ("episode", "frame", "index", "task", "timestamp", "file_id"):
            setattr(self, name, getattr(self, name)[order])


def _episodes_rel(src: SourceDataset) -> str:
    return "meta/episodes" if src.version == V30 else "meta/episodes.jsonl"


def _episodes_where(src: SourceDataset) -> Path:
    return src.root / _episodes_rel(src)


def check_structure(src: SourceDataset) -> None:
    """Check and repair ``src`` in place: rows, episode table, tasks and totals; warnings go to src.warnings.

    Called by :func:`pacer_curate.dataset_io.read_dataset` once the files are read.
    """
    info_path = src.root / "meta" / "info.json"
    src.warnings += check_columns(src, info_path)
    empty = [f.rel_path for f in src.data_files if f.stop == f.start]
    if empty:  # LeRobot's loader fails on a data file without rows
        src.data_files = [f for f in src.data_files if f.stop > f.start]
        src.warnings.append(f"{src.root / empty[0]}: data file without frames; left out of OUT")
    rows = _Rows(src)
    _check_episode_ids(src, rows)
    _order_rows(src, rows)
    _check_index(src, rows)
    starts, lengths = _episode_bounds(rows.episode)
    src.episode_files = {int(rows.episode[s]): rows.files[int(rows.file_id[s])] for s in starts}
    _rebuild_episode_table(src, starts, lengths)
    _check_tasks(src, rows, starts)
    _check_totals(src, info_path)
    _check_fps(src, rows, info_path)


def _episode_bounds(episode: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start row and length of each run of equal (sorted) episode indices."""
    if not len(episode):
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    starts = np.flatnonzero(np.concatenate(([True], episode[1:] != episode[:-1])))
    return starts, np.diff(np.append(starts, len(episode)))


def _check_episode_ids(src: SourceDataset, rows: _Rows) -> None:
    """Episode indices of the rows against the episode table: both 0..E-1, the same set, no duplicates."""
    where = _episodes_where(src)
    if rows.episode.size and rows.episode.min() < 0:
        row = int(np.argmin(rows.episode))
        raise refusal(
            rows.where(row),
            f"episode_index {rows.episode[row]} is negative",
            "episode indices must be 0..E-1; renumber the episodes",
        )
    if EPISODE not in src.episodes.column_names:
        raise refusal(where, "has no episode_index column", "re-export the dataset with LeRobot")
    ids = src.episodes.column(EPISODE)
    if not pa.types.is_integer(ids.type) or ids.null_count:
        raise refusal(where, f"episode_index holds {column_kind(ids.type)} values", "it must be 0..E-1")
    _drop_duplicate_episodes(src, where)
    listed = set(src.episodes.column(EPISODE).to_pylist())
    present = set(np.unique(rows.episode).tolist())
    lengths = (
        dict(
            zip(
                src.episodes.column(EPISODE).to_pylist(),
                src.episodes.column("length").to_pylist(),
                strict=True,
            )
        )
        if "length" in src.episodes.column_names
        else {}
    )
    for e in sorted(listed - present):
        if lengths.get(e) == 0:
            raise refusal(
                where,
                f"episode {e} has zero frames",
                "delete it (lerobot-edit-dataset --operation.type delete_episodes) and retry",
            )
        raise refusal(
            where,
            f"episode {e} is listed but data/ has no frames of it",
            "restore its data file or delete the episode (lerobot-edit-dataset --operation.type "
            "delete_episodes)",
        )
    for e in sorted(present - listed):
        row = int(np.flatnonzero(rows.episode == e)[0])
        raise refusal(
            rows.where(row),
            f"holds frames of episode {e}, which {_episodes_rel(src)} does not list",
            f"restore episode {e}'s entry in {_episodes_rel(src)} or delete its frames",
        )
    expected = set(range(len(present)))
    if present != expected:
        gap = min(expected - present)
        raise refusal(
            where,
            f"episode indices are not 0..{len(present) - 1} (episode {gap} is missing, the largest is "
            f"{max(present)})",
            "LeRobot addresses episodes by position: restore the missing episode or renumber them 0..E-1",
        )


def _drop_duplicate_episodes(src: SourceDataset, where: Path) -> None:
    """Drop repeated rows of one episode when they agree (derived columns aside); refuse when they differ."""
    ids = np.asarray(src.episodes.column(EPISODE).to_pylist(), dtype=np.int64)
    unique, first, counts = np.unique(ids, return_index=True, return_counts=True)
    if (counts == 1).all():
        return
    kept = [c for c in src.episodes.column_names if c not in DERIVED_EPISODE_COLUMNS]
    rows = src.episodes.select(kept).to_pylist()
    for e in unique[counts > 1]:
        copies = [rows[i] for i in np.flatnonzero(ids == e)]
        if any(_canonical(c) != _canonical(copies[0]) for c in copies[1:]):
            raise refusal(
                where,
                f"episode {e} is listed {len(copies)} times with different contents",
                "keep one entry per episode",
            )
    src.episodes = src.episodes.take(pa.array(np.sort(first)))
    dup = unique[counts > 1].tolist()
    src.warnings.append(f"{where}: episode(s) {_list(dup)} listed more than once; kept one entry each")


def _canonical(value: Any) -> Any:
    """A comparable form of a row from ``to_pylist`` (NaN equal to NaN)."""
    if isinstance(value, dict):
        return tuple((k, _canonical(v)) for k, v in sorted(value.items()))
    if isinstance(value, list | tuple):
        return tuple(_canonical(v) for v in value)
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    return value


def _list(values: list, limit: int = 8) -> str:
    text = ", ".join(str(v) for v in values[:limit])
    return text + (f" and {len(values) - limit} more" if len(values) > limit else "")


def _order_rows(src: SourceDataset, rows: _Rows) -> None:
    """frame_index must be 0..T-1 in time order within each episode; rows out of that order are sorted."""
    order = np.lexsort((rows.frame, rows.episode))
    in_order = bool(np.array_equal(order, np.arange(len(order))))
    episode, frame, timestamp = rows.episode[order], rows.frame[order], rows.timestamp[order]
    same = episode[1:] == episode[:-1]
    dup = np.flatnonzero(same & (frame[1:] == frame[:-1]))
    if dup.size:
        k = int(dup[0])
        e, f = int(episode[k]), int(frame[k])
        count = int(((rows.episode == e) & (rows.frame == f)).sum())
        raise refusal(
            rows.where(int(order[k])),
            f"episode {e} has {count} frames with frame_index {f}",
            "every frame of an episode needs its own frame_index 0..T-1; drop the duplicates or renumber",
        )
    starts, lengths = _episode_bounds(episode)
    position = np.arange(len(episode)) - np.repeat(starts, lengths)
    bad = np.flatnonzero(frame != position)
    if bad.size:
        k = int(bad[0])
        e = int(episode[k])
        what = (
            f"episode {e} starts at frame_index {frame[k]}, not 0"
            if position[k] == 0
            else f"episode {e} jumps from frame_index {frame[k - 1]} to {frame[k]} (frames are missing)"
        )
        raise refusal(
            rows.where(int(order[k])),
            what,
            "frame_index must run 0..T-1 within each episode; restore the missing frames or renumber them",
        )
    if not np.isfinite(timestamp).all():
        k = int(np.flatnonzero(~np.isfinite(timestamp))[0])
        raise refusal(
            rows.where(int(order[k])),
            f"episode {episode[k]} frame {frame[k]} has timestamp {timestamp[k]}",
            "timestamps must be finite seconds; rewrite the column (frame_index / fps)",
        )
    back = np.flatnonzero(same & (np.diff(timestamp) <= 0))
    if back.size:
        k = int(back[0])
        raise refusal(
            rows.where(int(order[k])),
            f"episode {episode[k]}: timestamp does not increase with frame_index (frame {frame[k]} at "
            f"{timestamp[k]:.4g} s, frame {frame[k + 1]} at {timestamp[k + 1]:.4g} s)",
            "frame_index must follow recording time: rewrite frame_index (or timestamp) in time order",
        )
    if in_order:
        return
    moved = int((order != np.arange(len(order))).sum())
    files = sorted({rows.files[i] for i in np.unique(rows.file_id[order != np.arange(len(order))])})
    src.table = src.table.take(pa.array(order))
    rows.take(order)
    src.warnings.append(
        f"{src.root / files[0]}{' and others' if len(files) > 1 else ''}: {moved} rows were not in "
        "episode/frame_index order; sorted them"
    )
    starts, _ = _episode_bounds(rows.episode)
    first_rows = set(starts.tolist()) | {len(rows.episode)}
    if any(f.start not in first_rows or f.stop not in first_rows for f in src.data_files):
        from pacer_curate.dataset_io import _partition_by_episode

        src.load_streamed()  # the file sizes count every column
        size = int(src.info.get("data_files_size_in_mb", 100))
        src.data_files = _partition_by_episode(src.table, size, int(src.info["chunks_size"]))


def _check_index(src: SourceDataset, rows: _Rows) -> None:
    """``index`` is the global frame number 0..N-1 in frame order; anything else is rewritten."""
    n = len(rows.index)
    expected = np.arange(n, dtype=np.int64)
    if np.array_equal(rows.index, expected):
        return
    bad = int((rows.index != expected).sum())
    kind = src.table.schema.field(INDEX).type
    src.table = src.table.set_column(
        src.table.column_names.index(INDEX), INDEX, pa.array(expected).cast(kind)
    )
    rows.index = expected
    src.warnings.append(
        f"{rows.where(0)}: column 'index' is not 0..{n - 1} in frame order ({bad} rows differ); rewrote it"
    )


def _int_column(table: pa.Table, name: str) -> np.ndarray | None:
    """An integer column as int64, or None when it is missing, not integer or has nulls."""
    if name not in table.column_names:
        return None
    col = table.column(name)
    if not pa.types.is_integer(col.type) or col.null_count:
        return None
    return col.to_numpy().astype(np.int64)


def _rebuild_episode_table(src: SourceDataset, starts: np.ndarray, lengths: np.ndarray) -> None:
    """length, dataset_from/to_index and data/chunk/file_index follow from the rows; repaired when off."""
    where = _episodes_where(src)
    episodes = src.episodes.sort_by(EPISODE)
    file_of = np.searchsorted([f.start for f in src.data_files], starts, side="right") - 1
    chunk_file = [_chunk_file(f.rel_path) for f in src.data_files]
    expected = {
        "length": lengths,
        "dataset_from_index": starts,
        "dataset_to_index": starts + lengths,
        "data/chunk_index": np.array([chunk_file[i][0] for i in file_of], dtype=np.int64),
        "data/file_index": np.array([chunk_file[i][1] for i in file_of], dtype=np.int64),
    }
    wrong: dict[str, list[int]] = {}
    ids = episodes.column(EPISODE).to_pylist()
    for name, values in expected.items():
        current = _int_column(episodes, name)
        if current is not None and np.array_equal(current, values):
            continue
        differ = np.ones(len(ids), bool) if current is None else current != values
        wrong[name] = [ids[i] for i in np.flatnonzero(differ)]
        column = pa.array(values.astype(np.int64))
        if name in episodes.column_names:
            episodes = episodes.set_column(episodes.column_names.index(name), name, column)
        else:
            episodes = episodes.append_column(name, column)
    for name in ("meta/episodes/chunk_index", "meta/episodes/file_index"):
        current = _int_column(episodes, name)
        if current is None or (current < 0).any():
            column = pa.array(np.zeros(len(ids), dtype=np.int64))
            if name in episodes.column_names:
                episodes = episodes.set_column(episodes.column_names.index(name), name, column)
            else:
                episodes = episodes.append_column(name, column)
            wrong[name] = ids
    src.episodes = episodes
    if wrong:
        eps = sorted({e for v in wrong.values() for e in v})
        src.warnings.append(
            f"{where}: {', '.join(wrong)} of episode(s) {_list(eps)} disagree with the rows in data/; "
            "recomputed them from the rows"
        )


def task_names(src: SourceDataset) -> dict[int, str]:
    """task_index -> task of ``src.tasks``; refuses a table without unique integer indices and names."""
    where = src.root / ("meta/tasks.parquet" if src.version == V30 else "meta/tasks.jsonl")
    tasks = src.tasks
    if TASK not in tasks.column_names or "task" not in tasks.column_names:
        raise refusal(where, "needs the columns task_index and task", "re-export the dataset with LeRobot")
    index, names = tasks.column(TASK), tasks.column("task")
    if not pa.types.is_integer(index.type) or index.null_count or column_kind(names.type) != "string":
        raise refusal(
            where, "task_index must hold integers and task strings", "re-export the dataset with LeRobot"
        )
    index_list, name_list = index.to_pylist(), names.to_pylist()
    for values, label in ((index_list, "task_index"), (name_list, "task")):
        seen: set = set()
        for v in values:
            if v in seen:
                raise refusal(where, f"{label} {short(v)} appears twice", "give each task one row")
            seen.add(v)
    return dict(zip(index_list, name_list, strict=True))


def _check_tasks(src: SourceDataset, rows: _Rows, starts: np.ndarray) -> None:
    """Every task_index of the rows is a task; the episodes' task lists match their rows (repaired)."""
    names = task_names(src)
    unknown = np.flatnonzero(~np.isin(rows.task, list(names)))
    if unknown.size:
        k = int(unknown[0])
        known = _list(sorted(names)) or "none"
        tasks_file = "meta/tasks.parquet" if src.version == V30 else "meta/tasks.jsonl"
        raise refusal(
            rows.where(k),
            f"task_index {rows.task[k]} (episode {rows.episode[k]}) is not in {tasks_file}, which has "
            f"task_index {known}",
            f"add the task to {tasks_file} or fix task_index",
        )
    ends = np.append(starts[1:], len(rows.task))
    expected = [
        sorted({names[int(t)] for t in np.unique(rows.task[a:b])}) for a, b in zip(starts, ends, strict=True)
    ]
    current = src.episodes.column("tasks").to_pylist() if "tasks" in src.episodes.column_names else None
    ok = current is not None and all(
        isinstance(c, list) and sorted(map(str, c)) == e for c, e in zip(current, expected, strict=True)
    )
    if ok:
        return
    ids = src.episodes.column(EPISODE).to_pylist()
    wrong = [
        i
        for k, (i, e) in enumerate(zip(ids, expected, strict=True))
        if current is None or not isinstance(current[k], list) or sorted(map(str, current[k])) != e
    ]
    column = pa.array(expected, type=pa.list_(pa.string()))
    if current is None:
        src.episodes = src.episodes.append_column("tasks", column)
    else:
        src.episodes = src.episodes.set_column(src.episodes.column_names.index("tasks"), "tasks", column)
    src.warnings.append(
        f"{_episodes_where(src)}: the tasks of episode(s) {_list(wrong)} disagree with their task_index "
        "rows; recomputed them from the rows"
    )


def _check_totals(src: SourceDataset, info_path: Path) -> None:
    """total_episodes / total_frames / total_tasks and the default split follow from the data (repaired)."""
    actual = {
        "total_episodes": src.episodes.num_rows,
        "total_frames": src.table.num_rows,
        "total_tasks": src.tasks.num_rows,
    }
    for key, value in actual.items():
        if src.info.get(key) != value or isinstance(src.info.get(key), bool):
            was = "missing" if key not in src.info else short(src.info[key])
            src.info[key] = value
            src.warnings.append(f"{info_path}: {key} is {was} but the data has {value}; recomputed it")
    splits = src.info.get("splits")
    if not _valid_splits(splits, actual["total_episodes"]):
        src.info["splits"] = {"train": f"0:{actual['total_episodes']}"}
        if splits is not None:
            src.warnings.append(
                f"{info_path}: splits {short(splits)} do not fit the {actual['total_episodes']} episodes; "
                f"set to train 0:{actual['total_episodes']}"
            )


def _valid_splits(splits: Any, n_episodes: int) -> bool:
    if not isinstance(splits, dict) or not splits:
        return False
    for value in splits.values():
        try:
            a, b = (int(x) for x in str(value).split(":"))
        except ValueError:
            return False
        if not 0 <= a <= b <= n_episodes:
            return False
    return True


def _check_fps(src: SourceDataset, rows: _Rows, info_path: Path) -> None:
    """A warning when the timestamps advance far from 1/fps per frame (fps is not changed)."""
    same = rows.episode[1:] == rows.episode[:-1]
    if not same.any():
        return
    step = float(np.median(np.diff(rows.timestamp)[same]))
    fps = float(src.info["fps"])
    if abs(step * fps - 1.0) > FPS_TOLERANCE:
        src.warnings.append(
            f"{info_path}: fps is {src.info['fps']} but the timestamps advance {step:.4g} s per frame "
            f"({1 / step:.3g} fps); check fps"
        )


# --------------------------------------------------------------------------------------- validate_source


def validate_source(
    src: SourceDataset, *, state_key: str = STATE, action_key: str = ACTION, pool_tasks: bool = False
) -> list[str]:
    """Check ``src`` for curation with ``state_key`` / ``action_key``; return every warning (read ones too).

    Call it right after :func:`pacer_curate.dataset_io.read_dataset` and before any computation. Refuses
    (one-line :class:`DatasetError`): fewer than 2 episodes (per task unless ``pool_tasks``), an episode
    with several tasks (unless ``pool_tasks``), a state or action feature that is not a float vector, empty
    or NaN/inf values in it, and per-episode min/max/mean stored in ``meta/episodes`` that disagree with the
    data (a sign of a corrupt data file).
    """
    episode = src.column_numpy(EPISODE).astype(np.int64)
    episodes = int(np.unique(episode).size)
    if episodes < 2:
        raise refusal(
            src.root,
            f"has {episodes} episode",
            "PACER's leave-one-out consensus needs >= 2 demonstrations; curate a dataset with more episodes",
        )
    if not pool_tasks:
        _check_tasks_for_consensus(src, episode)
    starts = np.asarray(src.episodes.column("dataset_from_index").to_pylist(), dtype=np.int64)
    for role, key in (("state", state_key), ("action", action_key)):
        _check_nulls(src, role, key)
        values = src.vector(key, role)
        _check_finite(src, role, key, values)
        check_episode_stats(src, key, values, starts)
    return list(src.warnings)


def _check_tasks_for_consensus(src: SourceDataset, episode: np.ndarray) -> None:
    """Per-task curation: one task per episode and >= 2 episodes per task."""
    task = src.column_numpy(TASK).astype(np.int64)
    pairs = _unique_pairs(episode, task)
    eps, counts = np.unique(pairs[:, 0], return_counts=True)
    if (counts > 1).any():
        e = int(eps[counts > 1][0])
        tasks = _list(pairs[pairs[:, 0] == e, 1].tolist())
        raise refusal(
            src.root / src.episode_files.get(e, "data"),
            f"episode {e} has frames of several tasks (task_index {tasks})",
            "pass --pool-tasks for one consensus over all tasks, or give each episode one task_index",
        )
    names = task_names(src)
    task_ids, per_task = np.unique(pairs[:, 1], return_counts=True)
    if (per_task < 2).any():
        t = int(task_ids[per_task < 2][0])
        raise refusal(
            src.root / ("meta/tasks.parquet" if src.version == V30 else "meta/tasks.jsonl"),
            f"task {t} ({short(names.get(t))}) has only 1 episode (the leave-one-out consensus needs >= 2 "
            "per task)",
            "pass --pool-tasks for one consensus over all tasks, or add episodes of that task",
        )


def _unique_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.unique(np.stack([a, b], axis=1), axis=0)`` for int64 columns, as one 1-D unique of a combined
    key (10x faster at 1M frames than the row-wise unique) where the key fits in int64."""
    if not a.size:
        return np.empty((0, 2), dtype=np.int64)
    a0, b0 = int(a.min()), int(b.min())
    span_a, span_b = int(a.max()) - a0 + 1, int(b.max()) - b0 + 1
    if span_a * span_b >= 2**62:
        return np.unique(np.stack([a, b], axis=1), axis=0)
    key = np.unique((a - a0) * span_b + (b - b0))
    return np.stack([key // span_b + a0, key % span_b + b0], axis=1)


def _check_nulls(src: SourceDataset, role: str, key: str) -> None:
    if key not in src.table.column_names or not src.table.column(key).null_count:
        return
    col = src.table.column(key).combine_chunks()
    row = int(pc.index(col.is_null(), True).as_py())
    episode = int(src.table.column(EPISODE)[row].as_py())
    raise refusal(
        src.root / src.episode_files.get(episode, "data"),
        f"{role} '{key}' has {col.null_count} empty (null) frames (first: episode {episode}, frame "
        f"{src.table.column(FRAME)[row].as_py()})",
        f"fill or drop those frames, or pick another --{role}-key",
    )


def _check_finite(src: SourceDataset, role: str, key: str, values: np.ndarray) -> None:
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if not bad.size:
        return
    row = int(bad[0])
    episode = int(src.table.column(EPISODE)[row].as_py())
    frame = int(src.table.column(FRAME)[row].as_py())
    raise refusal(
        src.root / src.episode_files.get(episode, "data"),
        f"{role} '{key}' has {bad.size} frames with NaN/inf values (first: episode {episode}, frame {frame})",
        f"clean or drop those frames, or pick another --{role}-key",
    )


def check_episode_stats(src: SourceDataset, key: str, values: np.ndarray, starts: np.ndarray) -> None:
    """The per-episode ``stats/KEY/{min,max,mean}`` of meta/episodes against the data (cheap: one pass).

    A mismatch beyond float32 rounding means the data changed after the stats were computed (a corrupt
    parquet page, a hand edit): refused. Episodes without stored stats are skipped.
    """
    where = _episodes_where(src)
    if not len(starts) or not len(values):
        return
    lengths = np.diff(np.append(starts, len(values)))
    actual = {
        "min": np.minimum.reduceat(values, starts, axis=0),
        "max": np.maximum.reduceat(values, starts, axis=0),
        "mean": np.add.reduceat(values, starts, axis=0) / lengths[:, None],
    }
    scale = np.maximum(np.abs(actual["min"]), np.abs(actual["max"]))
    ids = src.episodes.column(EPISODE).to_pylist()
    dim = values.shape[1]
    for stat, computed in actual.items():
        name = f"stats/{key}/{stat}"
        if name not in src.episodes.column_names:
            continue
        for i, stored in enumerate(src.episodes.column(name).to_pylist()):
            if stored is None:
                continue
            try:
                arr = np.asarray(stored, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                raise refusal(
                    where,
                    f"{name} of episode {ids[i]} is {short(stored)}, not numbers",
                    "re-export the dataset",
                ) from None
            if arr.size != dim:
                raise refusal(
                    where,
                    f"{name} of episode {ids[i]} has {arr.size} values but '{key}' has {dim}",
                    "re-export the dataset (its statistics do not match its features)",
                )
            tol = 1e-6 + STATS_RTOL * scale[i]
            off = np.flatnonzero(~(np.abs(arr - computed[i]) <= tol))
            if off.size:
                j = int(off[0])
                raise refusal(
                    src.root / src.episode_files.get(ids[i], "data"),
                    f"episode {ids[i]} '{key}'[{j}] has {stat} {computed[i][j]:.6g} but {name} in "
                    f"meta/episodes says {arr[j]:.6g}",
                    "the data file is probably corrupt: re-download or re-export IN "
                    "(or recompute its statistics if the data was edited on purpose)",
                )
