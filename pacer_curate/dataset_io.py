"""Read the tabular part of a LeRobot dataset (v3.0 or v2.1) and write a curated LeRobot v3.0 dataset.

Reading never needs the videos or the Hub: ``meta/`` and ``data/`` parquet/json files are read directly with
pyarrow, and v2.1 layouts (one parquet per episode, ``meta/*.jsonl``) are mapped to the v3.0 layout in memory.
Writing goes to a temporary directory beside OUT that is renamed into place only when everything succeeded
(:func:`atomic_directory`), so an exception or Ctrl-C leaves no partial OUT. Neither reading nor writing
imports torch, LeRobot or ``datasets`` on the common path (``import lerobot.datasets.*`` loads torch and
torchvision: seconds and ~700 MB): the data files, their schema, the JSON files and the statistics are
written by hand-written copies of LeRobot's functions (``lerobot.datasets.io_utils``, ``feature_utils``,
``compute_stats``, ``lerobot.utils.io_utils``), each pinned to give LeRobot's bytes and floats by a test;
every hand-written piece says why in a ``# hand-written:`` line (table: docs/ecosystem.md, "What
dataset_io.py reuses from LeRobot and what it writes itself").
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import re
import shutil
import tempfile
import time
import uuid
from collections.abc import Callable, Collection, Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pacer_curate.schema import column_to_numpy

V21, V30 = "v2.1", "v3.0"
SUPPORTED_VERSIONS = (V21, V30)
FLOAT_DTYPES = ("float16", "float32", "float64")
STREAMED_DTYPES: tuple[str, ...] = ("image",)
"""Features whose columns are not read into memory with the rest (not in LeRobot): LeRobot stores ``image``
features as encoded frames inside the data files, often most of their bytes. The curation never reads
them; :func:`write_curated` copies them from IN one episode at a time (v3.0 input), so a dataset of images
larger than memory is curated in the memory of its other columns."""
SOURCE_ROW = "__pacer_source_row"
"""Hidden column of :attr:`SourceDataset.table` when columns are streamed: each row's position in IN's data
files (read order), carried through every repair that reorders or filters rows; never written."""
# hand-written: LeRobot's (lerobot.datasets.utils) import torch, which reading must not; a test pins them
DEFAULT_CHUNK_SIZE = 1000
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
DEFAULT_QUANTILES = [0.01, 0.10, 0.50, 0.90, 0.99]
"""The quantiles of LeRobot's statistics (``lerobot.datasets.compute_stats.DEFAULT_QUANTILES``)."""
LANGUAGE_COLUMNS = ("language_persistent", "language_events")
"""LeRobot's language columns (``lerobot.datasets.language``): their HF features are LeRobot's own."""


class DatasetError(ValueError):
    """Bad input or output location; the message is one line naming the problem and the fix."""


@dataclass
class DataFile:
    """One output data parquet file holding rows ``[start, stop)`` of :attr:`SourceDataset.table`."""

    rel_path: str
    start: int
    stop: int


@dataclass
class VideoFile:
    """A video file of IN and where it goes in OUT (relative path)."""

    src: Path
    dst: str

    @property
    def exists(self) -> bool:
        return self.src.is_file()


@dataclass
class SourceDataset:
    """The tabular content of a LeRobot dataset, already in the v3.0 layout.

    ``table`` holds every frame (all original columns, in stored order); ``episodes`` is the v3.0 episode
    metadata table (``episode_index``, ``tasks``, ``length``, ``data/*``, ``videos/*``, ``stats/*``...).
    """

    root: Path
    version: str
    info: dict
    table: pa.Table
    data_files: list[DataFile]
    episodes: pa.Table
    tasks: pa.Table
    stats: dict[str, dict[str, np.ndarray]]
    videos: list[VideoFile] = field(default_factory=list)
    input_files: list[DataFile] = field(default_factory=list)
    """The data files as read (relative path, rows of ``table`` before any repair); for messages."""
    warnings: list[str] = field(default_factory=list)
    """Problems repaired while reading, one line each (see :func:`pacer_curate.validate.validate_source`)."""
    episode_files: dict[int, str] = field(default_factory=dict)
    """The input data file that holds each episode's frames (relative path); for messages."""
    streamed: list[str] = field(default_factory=list)
    """Columns of IN's data files left out of ``table`` (:data:`STREAMED_DTYPES`), in IN's column order;
    ``table`` then has the :data:`SOURCE_ROW` column, and the writer reads them per file."""
    column_order: list[str] = field(default_factory=list)
    """IN's data columns in stored order, streamed ones included (for the writer)."""
    _vectors: dict[str, tuple[pa.Table, np.ndarray]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )
    """:meth:`vector`'s arrays by key, with the table they were read from (a new table reads anew)."""
    _row_groups: dict[str, tuple[pq.FileMetaData, np.ndarray]] = field(
        default_factory=dict, init=False, repr=False, compare=False
    )
    """Footer and cumulative row-group sizes of each IN data file the writer reads streamed columns from."""

    @property
    def features(self) -> dict[str, dict]:
        return self.info["features"]

    @property
    def fps(self) -> float:
        return float(self.info["fps"])

    @property
    def num_frames(self) -> int:
        return self.table.num_rows

    @property
    def num_episodes(self) -> int:
        return self.episodes.num_rows

    def float_vector_keys(self) -> list[str]:
        """Features usable as state or action: float dtype, 1-D shape, and a column in the data."""
        return [
            k
            for k, ft in self.features.items()
            if ft["dtype"] in FLOAT_DTYPES and len(ft.get("shape", ())) == 1 and k in self.table.column_names
        ]

    def vector(self, key: str, role: str = "feature") -> np.ndarray:
        """Column ``key`` as a float64 (N, d) array; a one-line :class:`DatasetError` if it is unusable.

        Read-only and converted once per table: validation and curation share the array (at 1M x 14 the
        float64 conversion costs ~0.4 s and 112 MB each time)."""
        cached = self._vectors.get(key)
        if cached is not None and cached[0] is self.table:
            return cached[1]
        if key in self.features and key not in self.data_columns:
            raise DatasetError(
                f"{self.root}: {role} key '{key}' is declared in meta/info.json but the data files have no "
                f"such column; restore the column or pass another --{role}-key"
            )
        if key not in self.features:
            present = ", ".join(self.float_vector_keys()) or "none"
            raise DatasetError(
                f"{role} key '{key}' not found in {self.root}; float vector features present: {present} "
                f"(pass --{role}-key NAME)"
            )
        if key not in self.float_vector_keys():
            present = ", ".join(self.float_vector_keys()) or "none"
            ft = self.features[key]
            raise DatasetError(
                f"{role} key '{key}' of {self.root} is {ft['dtype']} with shape {list(ft.get('shape', []))}, "
                f"not a float vector; float vector features present: {present} (pass --{role}-key NAME)"
            )
        try:
            values = column_to_numpy(self.table.column(key), f"{role} '{key}'")
        except ValueError as err:
            raise DatasetError(f"{self.root}: {err}") from None
        values.flags.writeable = False
        self._vectors[key] = (self.table, values)
        return values

    def column_numpy(self, key: str) -> np.ndarray:
        return self.table.column(key).to_numpy()

    @property
    def data_columns(self) -> list[str]:
        """The dataset's data columns: ``table``'s and the streamed ones (not :data:`SOURCE_ROW`)."""
        return [c for c in self.table.column_names if c != SOURCE_ROW] + self.streamed

    def load_streamed(self) -> None:
        """Read the streamed columns into ``table`` (in IN's column order), for the rare repairs that need
        every byte of the rows (re-partitioning rows that were out of order)."""
        if not self.streamed:
            return
        rows = self.table.column(SOURCE_ROW).to_numpy()
        loaded = _streamed_columns(self, rows)
        table = self.table.drop_columns([SOURCE_ROW])
        self.table = _in_order(table, loaded, self.column_order)
        self.streamed = []


# hand-written: LeRobot builds columns with datasets.Dataset.from_dict (torch import); this keeps IN's type
def numpy_to_column(values: np.ndarray, feature: dict, like: pa.DataType | None = None) -> pa.Array:
    """Arrow column for ``values`` laid out as LeRobot stores ``feature`` (scalar when shape is (1,))."""
    values = np.asarray(values, dtype=feature["dtype"])
    shape = tuple(feature["shape"])
    if shape == (1,):
        arr = pa.array(values.reshape(-1))
    else:
        arr = pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), int(np.prod(shape)))
    if like is not None and arr.type != like:
        arr = arr.cast(like)
    return arr


# ----------------------------------------------------------------------------------------------- reading


def _one_line(err: BaseException, limit: int = 120) -> str:
    """A library exception's message cut to one short line (for the parenthesis of a refusal)."""
    text = " ".join(str(err).split())
    text = re.sub(r"\b[A-Z]\w*(?:Exception|Error)\b:?\s*", "", text).strip() or "no details"  # no class names
    return text if len(text) <= limit else text[: limit - 3] + "..."


# hand-written: lerobot.utils.io_utils.load_json imports torch and fails with a traceback, not one line
def _load_text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except OSError as err:
        raise DatasetError(
            f"{path} cannot be read ({err.strerror}); check that it is a readable file"
        ) from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise DatasetError(
            f"{path} is not UTF-8 text (byte {data[err.start]:#04x} at offset {err.start}); restore the file "
            "or re-save it as UTF-8"
        ) from None


def _parse_json(text: str, path: Path, lineno: int | None = None) -> Any:
    """``json.loads(text)`` of ``path`` (of its line ``lineno``); a one-line DatasetError naming the place."""
    where = f"{path}" if lineno is None else f"{path} line {lineno}"
    fix = "repair the file" if lineno is None else "repair the line"
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        at = f"line {err.lineno} column {err.colno}" if lineno is None else f"column {err.colno}"
        raise DatasetError(f"{where} is not valid JSON ({err.msg} at {at}); {fix}") from None
    except RecursionError:
        why = " to be a LeRobot metadata file; restore it" if lineno is None else f"; {fix}"
        raise DatasetError(f"{where} is nested too deeply{why}") from None


def _load_json(path: Path) -> Any:
    """The JSON value of ``path``; one-line errors naming the file (unreadable, not UTF-8, invalid JSON)."""
    return _parse_json(_load_text(path), path)


# hand-written: LeRobot's load_jsonlines lives in its converter script (jsonlines extra, whole dataset stack)
def _load_jsonl_lines(path: Path) -> list[tuple[int, dict]]:
    """``(line number, object)`` for every non-empty line of a JSON-lines file."""
    entries = []
    for lineno, line in enumerate(_load_text(path).splitlines(), start=1):
        if not line.strip():
            continue
        value = _parse_json(line, path, lineno)
        if not isinstance(value, dict):
            raise DatasetError(f"{path} line {lineno} is not a JSON object; repair the line")
        entries.append((lineno, value))
    return entries


def _load_jsonl(path: Path) -> list[dict]:
    return [value for _, value in _load_jsonl_lines(path)]


# hand-written: LeRobot reads through datasets.Dataset.from_parquet (torch import, an on-disk arrow cache)
def _read_parquet(path: Path) -> pa.Table:
    """The parquet file ``path`` as a table, with a one-line error naming the file (truncated, garbled, not
    parquet...). Through ``pq.ParquetFile``, which gives ``pq.read_table``'s table for one file without
    ``pyarrow.dataset`` (whose import costs ~0.1 s of a small curation)."""
    return _read_parquet_skipping(path)[0]


def _read_parquet_skipping(path: Path, skip: Collection[str] = ()) -> tuple[pa.Table, pa.Schema]:
    """:func:`_read_parquet` without the columns ``skip``, and the file's whole schema."""
    try:
        with pq.ParquetFile(path) as file:
            schema = file.schema_arrow
            if not skip:
                return file.read(), schema
            return file.read(columns=[n for n in schema.names if n not in skip]), schema
    except KeyboardInterrupt:
        raise
    except Exception as err:  # pyarrow raises OSError, ArrowInvalid, ArrowTypeError... for a damaged file
        detail = re.sub(r"^Could not open Parquet input source '.*?': ", "", _one_line(err, 1000))
        raise DatasetError(
            f"{path} is not a readable parquet file ({detail[:100]}); re-download or re-export it"
        ) from None


# hand-written: LeRobot has no such check; mismatched data files fail later inside datasets or pyarrow
def _check_same_schema(root: Path, schemas: list[tuple[str, pa.Schema]]) -> None:
    """Every data file has the first file's columns and types (else concatenation would mix or fail)."""
    first_rel, first = schemas[0]
    reference = first.remove_metadata()
    for rel, stored in schemas[1:]:
        schema = stored.remove_metadata()
        if schema.equals(reference):
            continue
        missing = [n for n in reference.names if n not in schema.names]
        extra = [n for n in schema.names if n not in reference.names]
        if missing or extra:
            what = f"lacks column '{missing[0]}'" if missing else f"has an extra column '{extra[0]}'"
        else:
            name = next(n for n in reference.names if schema.field(n).type != reference.field(n).type)
            what = f"column '{name}' is {schema.field(name).type}, not {reference.field(name).type}"
        raise DatasetError(
            f"{root / rel}: {what} (as in {first_rel}); every data file needs the same columns and types"
        )


def _concat(tables: list[pa.Table]) -> pa.Table:
    tables = [t.replace_schema_metadata(None) for t in tables]
    return pa.concat_tables(tables, promote_options="default") if len(tables) > 1 else tables[0]


# hand-written: LeRobot's check_version_compatibility raises for v2.1 and get_safe_version asks the Hub
def detect_version(root: Path) -> str:
    """The ``codebase_version`` of ``root``; one-line errors for a missing path or a non-LeRobot folder."""
    if not root.exists():
        raise DatasetError(f"input {root} does not exist; pass a LeRobot dataset directory or repo id")
    if not root.is_dir():
        raise DatasetError(f"input {root} is not a directory; pass a LeRobot dataset directory or repo id")
    info_path = root / INFO_PATH
    if not info_path.is_file():
        raise DatasetError(
            f"{root} is not a LeRobot dataset (no meta/info.json); pass the dataset's root folder"
        )
    info = _load_json(info_path)
    if not isinstance(info, dict):
        raise DatasetError(f"{info_path} holds a JSON {type(info).__name__}, not an object; restore the file")
    if "codebase_version" not in info:
        raise DatasetError(
            f'{info_path} has no codebase_version; add the dataset\'s version ("codebase_version": "v3.0")'
        )
    version = " ".join(str(info["codebase_version"]).split())[:40]
    if version not in SUPPORTED_VERSIONS:
        raise DatasetError(
            f"{root} is a LeRobot {version} dataset; supported versions are {', '.join(SUPPORTED_VERSIONS)} "
            "(convert it with LeRobot's converters first)"
        )
    return version


def read_dataset(root: str | Path) -> SourceDataset:
    """Read the tabular part of the LeRobot dataset at ``root`` (v3.0 or v2.1), without touching it.

    The result is checked as a whole (:func:`pacer_curate.validate.check_structure`): inconsistencies the
    rows settle are repaired and listed in ``warnings``; anything else raises a one-line DatasetError.
    """
    from pacer_curate.validate import check_structure

    root = Path(root)
    version = detect_version(root)
    reader = _read_v30 if version == V30 else _read_v21
    try:
        with _system_pool():
            src = reader(root)
        check_structure(src)
    except (DatasetError, KeyboardInterrupt):
        raise
    except Exception as err:  # not foreseen by the checks: still one line naming IN
        raise DatasetError(
            f"{root}: could not read this LeRobot {version} dataset ({_one_line(err)}); check its meta/ and "
            "data/ files (--debug shows where it failed)"
        ) from err
    return src


# not in LeRobot: its reads go through datasets' arrow cache, on disk
@contextmanager
def _system_pool() -> Iterator[None]:
    """Decode (or encode) parquet with the system allocator, and hand its freed pages back after.

    Arrow's default allocator (mimalloc) keeps the freed decode buffers of a large read resident: reading
    1M frames of 14-D state and action (146 MB of columns) left ~350 MB resident with it and ~290 MB with
    the system allocator after ``release_unused``. The tables stay valid after the default pool is restored
    (every buffer keeps its own pool)."""
    previous, pool = pa.default_memory_pool(), pa.system_memory_pool()
    pa.set_memory_pool(pool)
    try:
        yield
    finally:
        pa.set_memory_pool(previous)
        pool.release_unused()


_V30_DATA_FILE = re.compile(r"data/chunk-\d+/file-\d+\.parquet")


def _template_matches(template: Any, expected: list[tuple[str, dict]]) -> bool:
    """Whether ``template.format(**fields) == path`` for every ``(path, fields)``."""
    if not isinstance(template, str):
        return False
    try:
        return all(template.format(**fields) == path for path, fields in expected)
    except (KeyError, IndexError, ValueError, TypeError, AttributeError):
        return False


# hand-written: LeRobotDatasetMetadata downloads into IN when a file is missing, drops info keys and stats/*
def _read_v30(root: Path) -> SourceDataset:
    from pacer_curate.validate import check_info, check_template

    info_path = root / INFO_PATH
    info = _load_json(info_path)
    warnings = check_info(info, info_path, V30)
    paths = sorted((root / "data").glob("*/*.parquet"))  # the files LeRobot itself loads, in its order
    if not paths:
        raise DatasetError(
            f"{root} has no data/chunk-*/file-*.parquet files; the dataset is empty or incomplete"
        )
    streamed_names = {k for k, ft in info["features"].items() if ft["dtype"] in STREAMED_DTYPES}  # checked
    tables, schemas, files, start = [], [], [], 0
    for path in paths:
        rel = path.relative_to(root).as_posix()
        if not _V30_DATA_FILE.fullmatch(rel):
            raise DatasetError(
                f"{path} is not named data/chunk-NNN/file-NNN.parquet as LeRobot v3.0 names data files; "
                "rename it or move it out of data/"
            )
        table, schema = _read_parquet_skipping(path, streamed_names)
        if streamed_names & set(schema.names):
            table = table.append_column(SOURCE_ROW, pa.array(np.arange(start, start + table.num_rows)))
        tables.append((rel, table))
        schemas.append((rel, schema))
        files.append(DataFile(rel, start, start + table.num_rows))
        start += table.num_rows
    _check_same_schema(root, schemas)
    column_order = schemas[0][1].names
    streamed = [n for n in column_order if n in streamed_names]
    located = [
        (f.rel_path, dict(zip(("chunk_index", "file_index"), _chunk_file(f.rel_path), strict=True)))
        for f in files
    ]
    if not _template_matches(info.get("data_path"), located):
        warnings.append(
            f"{info_path}: data_path {_short(info.get('data_path'))} does not point at the data files; "
            f"set it to LeRobot's {DATA_PATH}"
        )
        info["data_path"] = DATA_PATH

    ep_paths = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not ep_paths:
        raise DatasetError(f"{root} has no meta/episodes/*/*.parquet; the dataset was not finalized")
    try:
        episodes = _concat([_read_parquet(p) for p in ep_paths])
    except pa.ArrowException as err:
        raise DatasetError(
            f"{root / 'meta' / 'episodes'}: the episode files have incompatible columns ({_one_line(err)}); "
            "re-export the dataset"
        ) from None
    tasks_path = root / "meta" / "tasks.parquet"
    if not tasks_path.is_file():
        raise DatasetError(f"{tasks_path} is missing; restore it (every LeRobot v3.0 dataset has one)")
    tasks = _read_parquet(tasks_path)
    stats_path = root / "meta" / "stats.json"
    stats = _stats_to_numpy(_load_json(stats_path), stats_path) if stats_path.is_file() else {}
    videos = []
    video_keys = [k for k, ft in info["features"].items() if ft["dtype"] == "video"]
    template = info.get("video_path") or VIDEO_PATH
    for key in video_keys:
        chunk_col, file_col = f"videos/{key}/chunk_index", f"videos/{key}/file_index"
        if chunk_col not in episodes.column_names or file_col not in episodes.column_names:
            raise DatasetError(
                f"{info_path}: declares the video feature '{key}' but meta/episodes has no {chunk_col} / "
                f"{file_col} columns; remove the feature or restore the episode table"
            )
        pairs = set(
            zip(episodes.column(chunk_col).to_pylist(), episodes.column(file_col).to_pylist(), strict=True)
        )
        if not all(isinstance(v, int) and v >= 0 for pair in pairs for v in pair):
            raise DatasetError(
                f"{root / 'meta' / 'episodes'}: {chunk_col} / {file_col} hold values that are not "
                "non-negative integers; re-export the dataset"
            )
        for chunk, file in sorted(pairs):
            fields = {"video_key": key, "chunk_index": chunk, "file_index": file}
            rel = check_template(template, fields, info_path, "video_path", VIDEO_PATH)
            videos.append(VideoFile(root / rel, rel))
    return SourceDataset(
        root,
        V30,
        info,
        _concat([t for _, t in tables]),
        files,
        episodes,
        tasks,
        stats,
        videos,
        input_files=[DataFile(f.rel_path, f.start, f.stop) for f in files],
        warnings=warnings,
        streamed=streamed,
        column_order=list(column_order),
    )


def _streamed_columns(src: SourceDataset, rows: np.ndarray) -> dict[str, pa.ChunkedArray]:
    """The streamed columns of IN's rows ``rows`` (positions in IN's data files, in any order), read from
    the files that hold them, each file once."""
    starts = np.array([f.start for f in src.input_files])
    which = np.searchsorted(starts, rows, side="right") - 1
    order = np.argsort(which, kind="stable")  # the rows grouped by file
    pieces = []
    for group in np.split(order, np.flatnonzero(np.diff(which[order])) + 1) if len(rows) else []:
        f = src.input_files[int(which[group[0]])]
        local = rows[group] - f.start
        lo, hi = int(local.min()), int(local.max()) + 1
        columns = _read_rows(src, f.rel_path, lo, hi)
        if np.array_equal(local, np.arange(lo, hi)):  # a run of the file (the usual case): no copy
            pieces.append(columns)
        else:
            pieces.append(columns.take(pa.array(local - lo)))
    if not pieces:
        return {name: pa.chunked_array([], type=pa.null()) for name in src.streamed}
    grouped = pa.concat_tables(pieces)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(len(order))  # grouped row of each of `rows`
    identity = np.array_equal(order, np.arange(len(order)))
    return {
        name: grouped.column(name) if identity else grouped.column(name).take(pa.array(inverse))
        for name in src.streamed
    }


def _read_rows(src: SourceDataset, rel: str, lo: int, hi: int) -> pa.Table:
    """Rows ``lo .. hi - 1`` of IN's data file ``rel``, only the streamed columns, reading only the row
    groups that hold them (an episode's, in a LeRobot data file). The file's footer is parsed once per
    file, not once per episode (~2 ms at 1000 row groups)."""
    path = src.root / rel
    try:
        if rel not in src._row_groups:
            metadata = pq.read_metadata(path)
            sizes = [metadata.row_group(i).num_rows for i in range(metadata.num_row_groups)]
            src._row_groups[rel] = metadata, np.cumsum(sizes)
        metadata, ends = src._row_groups[rel]
        # the row groups holding rows lo and hi - 1
        first, last = np.searchsorted(ends, [lo, hi - 1], side="right").tolist()
        with pq.ParquetFile(path, metadata=metadata) as file:
            table = file.read_row_groups(list(range(first, last + 1)), columns=src.streamed)
    except KeyboardInterrupt:
        raise
    except Exception as err:  # IN changed since it was read
        raise DatasetError(
            f"{path} could not be read again ({_one_line(err)}); keep IN unchanged while it is curated"
        ) from None
    begin = int(ends[first - 1]) if first else 0
    return table.slice(lo - begin, hi - lo)


def _in_order(table: pa.Table, extra: dict[str, pa.ChunkedArray], order: list[str]) -> pa.Table:
    """``table`` with the columns ``extra`` added, columns in ``order`` first (then ``table``'s others)."""
    names = [n for n in order if n in extra or n in table.column_names]
    names += [n for n in table.column_names if n not in names]
    return pa.table({n: extra[n] if n in extra else table.column(n) for n in names})


# hand-written: LeRobot 0.6.1 no longer defines the v2.1 path templates (its converter globs the files)
V21_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
V21_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"


# hand-written: LeRobot's legacy_load_* raise KeyError on a line without index, keep a conflicting line
def _v21_episodes(path: Path) -> tuple[list[dict], list[str]]:
    """meta/episodes.jsonl sorted by episode_index; identical repeated lines dropped (warning)."""
    from pacer_curate.validate import short

    by_index: dict[int, dict] = {}
    repeated = []
    for lineno, entry in _load_jsonl_lines(path):
        idx = entry.get("episode_index")
        if not isinstance(idx, int) or isinstance(idx, bool) or idx < 0:
            raise DatasetError(
                f"{path} line {lineno}: episode_index is {short(idx)}, not an integer >= 0; fix the line"
            )
        if idx in by_index:
            if entry != by_index[idx]:
                raise DatasetError(
                    f"{path} line {lineno}: episode {idx} is listed again with different contents; keep one "
                    "line per episode"
                )
            repeated.append(idx)
            continue
        by_index[idx] = entry
    if not by_index:
        raise DatasetError(f"{path} lists no episodes; the dataset is empty or incomplete")
    warnings = []
    if repeated:
        warnings.append(
            f"{path}: episode(s) {sorted(set(repeated))} listed more than once; kept one line each"
        )
    return [by_index[i] for i in sorted(by_index)], warnings


# hand-written: LeRobot's legacy_load_tasks keeps the last of two conflicting lines without a word
def _v21_tasks(path: Path) -> list[dict]:
    """meta/tasks.jsonl sorted by task_index; identical repeated lines dropped."""
    from pacer_curate.validate import short

    by_index: dict[int, dict] = {}
    for lineno, entry in _load_jsonl_lines(path):
        idx, task = entry.get("task_index"), entry.get("task")
        if not isinstance(idx, int) or isinstance(idx, bool) or idx < 0 or not isinstance(task, str):
            raise DatasetError(
                f"{path} line {lineno}: needs an integer task_index and a task string (got {short(idx)}, "
                f"{short(task)}); fix the line"
            )
        if idx in by_index and by_index[idx]["task"] != task:
            raise DatasetError(
                f"{path} line {lineno}: task_index {idx} is listed again with another task; keep one line "
                "per task"
            )
        by_index[idx] = entry
    return [by_index[i] for i in sorted(by_index)]


# hand-written: LeRobot's convert_data globs data/*/*.parquet, ignoring data_path and episodes.jsonl
def _v21_data_files(root: Path, info: dict, legacy: list[dict], warnings: list[str]) -> dict[int, Path]:
    """The parquet file of each listed episode (data_path, else the standard v2.1 template)."""
    from pacer_curate.validate import check_template

    info_path = root / INFO_PATH
    chunks_size = int(info["chunks_size"])

    def fields(idx: int) -> dict:
        return {"episode_chunk": idx // chunks_size, "episode_index": idx}

    def locate(template: Any) -> dict[int, Path] | None:
        if not isinstance(template, str):
            return None
        try:
            paths = {e["episode_index"]: root / template.format(**fields(e["episode_index"])) for e in legacy}
        except (KeyError, IndexError, ValueError, TypeError, AttributeError):
            return None
        return paths if all(p.is_file() for p in paths.values()) else None

    given = info.get("data_path", V21_DATA_PATH)
    paths = locate(given)
    if paths is None and given != V21_DATA_PATH and (paths := locate(V21_DATA_PATH)) is not None:
        warnings.append(
            f"{info_path}: data_path {_short(given)} does not point at the episode files; used the standard "
            f"{V21_DATA_PATH}"
        )
    if paths is None:
        check_template(given, fields(legacy[0]["episode_index"]), info_path, "data_path", V21_DATA_PATH)
        for e in legacy:
            path = root / given.format(**fields(e["episode_index"]))
            if not path.is_file():
                raise DatasetError(
                    f"{path} is missing (episode {e['episode_index']} is listed in meta/episodes.jsonl); "
                    "restore the file or delete the episode's line"
                )
    assert paths is not None  # every listed episode's file was found above
    known = {p.resolve() for p in paths.values()}
    for path in sorted((root / "data").rglob("*.parquet")):
        if path.resolve() not in known:
            raise DatasetError(
                f"{path} is not listed in meta/episodes.jsonl (is a line missing?); add the episode's line "
                "or delete the file"
            )
    return paths


def _short(value: Any) -> str:
    from pacer_curate.validate import short

    return short(value, 80)


# hand-written: LeRobot's convert_* functions write a new root on disk; this maps IN to v3.0 in memory
def _read_v21(root: Path) -> SourceDataset:
    """v2.1: data/chunk-*/episode_*.parquet, meta/episodes.jsonl, tasks.jsonl, episodes_stats.jsonl.

    Episode lengths come from the episode files (a disagreeing ``length`` line is a warning).
    """
    from pacer_curate.validate import check_info, check_template

    info_path = root / INFO_PATH
    info = _load_json(info_path)
    warnings = check_info(info, info_path, V21)
    for name in ("episodes.jsonl", "tasks.jsonl"):
        if not (root / "meta" / name).is_file():
            raise DatasetError(f"{root} is a v2.1 dataset without meta/{name}; the dataset is incomplete")
    legacy, repeated = _v21_episodes(root / "meta" / "episodes.jsonl")
    warnings += repeated
    chunks_size = int(info["chunks_size"])
    data_paths = _v21_data_files(root, info, legacy, warnings)
    streamed_names = {k for k, ft in info["features"].items() if ft["dtype"] in STREAMED_DTYPES}  # checked
    tables, schemas, input_files, start, wrong_length = [], [], [], 0, []
    nbytes = 0  # of every column, streamed ones included: OUT's files are cut by size (_partition_by_episode)
    for ep in legacy:
        idx, path = ep["episode_index"], data_paths[ep["episode_index"]]
        rel = path.relative_to(root).as_posix()
        table = _read_parquet(path)  # one episode at a time, so only one episode's images are held
        schemas.append((rel, table.schema))
        nbytes += table.nbytes
        held = sorted(streamed_names & set(table.column_names))
        if held:
            table = table.drop_columns(held)
            table = table.append_column(SOURCE_ROW, pa.array(np.arange(start, start + table.num_rows)))
        if "episode_index" not in table.column_names:
            raise DatasetError(
                f"{path}: has no 'episode_index' column; LeRobot datasets need timestamp, frame_index, "
                "episode_index, index and task_index; re-export the dataset with LeRobot"
            )
        column = table.column("episode_index")
        if not pa.types.is_integer(column.type):
            raise DatasetError(
                f"{path}: column 'episode_index' holds {column.type} values; LeRobot stores episode_index as "
                "one int64 per frame; rewrite the column"
            )
        if table.num_rows:
            found = sorted(v for v in set(column.to_pylist()) if v is not None)
            if found != [idx]:
                raise DatasetError(
                    f"{path}: holds frames with episode_index {found[:5]} but meta/episodes.jsonl lists this "
                    f"file as episode {idx}; fix episode_index in the file"
                )
        if ep.get("length") != table.num_rows:
            wrong_length.append(idx)
        tables.append((rel, table))
        input_files.append(DataFile(rel, start, start + table.num_rows))
        start += table.num_rows
    _check_same_schema(root, schemas)
    column_order = schemas[0][1].names if schemas else []
    streamed = [n for n in column_order if n in streamed_names]
    if wrong_length:
        warnings.append(
            f"{root / 'meta' / 'episodes.jsonl'}: the length of episode(s) {wrong_length[:8]} disagrees with "
            "their episode files; used the files"
        )
    table = _concat([t for _, t in tables])
    lengths = [f.stop - f.start for f in input_files]

    stats_path = root / "meta" / "episodes_stats.jsonl"
    ep_stats: dict[int, dict] = {}
    listed = {ep["episode_index"] for ep in legacy}
    if stats_path.is_file():
        for lineno, entry in _load_jsonl_lines(stats_path):
            idx = entry.get("episode_index")
            if isinstance(idx, int) and not isinstance(idx, bool) and idx in listed:
                ep_stats[idx] = _stats_to_numpy(entry.get("stats"), f"{stats_path} line {lineno}")

    new_info = _v30_info(info)
    files = _partition_by_episode(table, int(new_info["data_files_size_in_mb"]), chunks_size, nbytes)
    file_of_row = np.zeros(table.num_rows, dtype=np.int64)
    for i, f in enumerate(files):
        file_of_row[f.start : f.stop] = i
    video_keys = [k for k, ft in info["features"].items() if ft["dtype"] == "video"]
    video_template = info.get("video_path") or V21_VIDEO_PATH
    rows, videos, start = [], [], 0
    for ep, length in zip(legacy, lengths, strict=True):
        idx = ep["episode_index"]
        f = files[file_of_row[start]] if length and start < len(file_of_row) else files[-1]
        chunk, file = _chunk_file(f.rel_path)
        tasks = ep.get("tasks")
        row = {
            "episode_index": idx,
            "tasks": [str(t) for t in tasks] if isinstance(tasks, list) else [],
            "length": length,
            "data/chunk_index": chunk,
            "data/file_index": file,
            "dataset_from_index": start,
            "dataset_to_index": start + length,
        }
        for key in video_keys:  # one v3.0 video file per v2.1 episode file: the mp4 stays byte-identical
            v_chunk, v_file = idx // chunks_size, idx % chunks_size
            fields = {"episode_chunk": idx // chunks_size, "video_key": key, "episode_index": idx}
            src = root / check_template(video_template, fields, info_path, "video_path", V21_VIDEO_PATH)
            videos.append(
                VideoFile(src, VIDEO_PATH.format(video_key=key, chunk_index=v_chunk, file_index=v_file))
            )
            row |= {
                f"videos/{key}/chunk_index": v_chunk,
                f"videos/{key}/file_index": v_file,
                f"videos/{key}/from_timestamp": 0.0,
                f"videos/{key}/to_timestamp": length / float(info["fps"]),
            }
        for key, feature_stats in ep_stats.get(idx, {}).items():
            for stat, value in feature_stats.items():
                row[f"stats/{key}/{stat}"] = np.asarray(value).tolist()
        row["meta/episodes/chunk_index"] = 0
        row["meta/episodes/file_index"] = 0
        rows.append(row)
        start += length
    episodes = pa.Table.from_pylist(rows)

    legacy_tasks = _v21_tasks(root / "meta" / "tasks.jsonl")
    import pandas as pd  # only here (v2.1 input): the tasks table's index is a pandas index

    tasks = pa.Table.from_pandas(
        pd.DataFrame(
            {"task_index": pd.array([t["task_index"] for t in legacy_tasks], dtype="int64")},
            index=pd.Index([t["task"] for t in legacy_tasks], name="task"),
        )
    )
    if ep_stats:
        try:
            stats = aggregate_stats([ep_stats[i] for i in sorted(ep_stats)])
        except (ValueError, TypeError, KeyError, IndexError) as err:
            raise DatasetError(
                f"{stats_path}: the per-episode statistics cannot be combined ({_one_line(err)}); repair the "
                "file or delete it (it is optional)"
            ) from None
    elif (root / "meta" / "stats.json").is_file():
        stats = _stats_to_numpy(_load_json(root / "meta" / "stats.json"), root / "meta" / "stats.json")
    else:
        stats = {}
    return SourceDataset(
        root,
        V21,
        new_info,
        table,
        files,
        episodes,
        tasks,
        stats,
        videos,
        input_files=input_files,
        warnings=warnings,
        streamed=streamed,
        column_order=list(column_order),
    )


# hand-written: convert_info writes a file and drops/reorders keys (DatasetInfo); same dict, pinned by a test
def _v30_info(info: dict) -> dict:
    """meta/info.json of a v2.1 dataset rewritten for v3.0 (as lerobot's convert_info does)."""
    info = copy.deepcopy(info)
    info["codebase_version"] = V30
    info.pop("total_chunks", None)
    info.pop("total_videos", None)
    info.setdefault("data_files_size_in_mb", 100)
    info.setdefault("video_files_size_in_mb", 200)
    info["data_path"] = DATA_PATH
    has_video = any(ft["dtype"] == "video" for ft in info["features"].values())
    info["video_path"] = VIDEO_PATH if has_video or info.get("video_path") else None
    info["fps"] = int(info["fps"])  # a whole number: validate.check_info refuses any other
    for ft in info["features"].values():
        if ft["dtype"] != "video":
            ft["fps"] = info["fps"]
    return info


# hand-written: LeRobot's convert_data sizes and writes files from v2.1 episode files, not an in-memory table
def _partition_by_episode(
    table: pa.Table, size_mb: int, chunks_size: int, nbytes: int | None = None
) -> list[DataFile]:
    """Split rows into data files of about ``size_mb`` each, never splitting an episode; ``nbytes``: the
    rows' size in memory with every column (default ``table.nbytes``, for a table that holds them all)."""
    n = table.num_rows
    episode = table.column("episode_index").to_numpy()
    starts = np.concatenate(([0], np.flatnonzero(np.diff(episode)) + 1)) if n else np.array([0])
    bytes_per_row = (table.nbytes if nbytes is None else nbytes) / max(n, 1)
    rows_per_file = max(1, int(size_mb * 1024**2 / max(bytes_per_row, 1)))
    files, chunk, file, begin = [], 0, 0, 0
    for s in list(starts[1:]) + [n]:
        if s - begin >= rows_per_file or s == n:
            files.append(DataFile(DATA_PATH.format(chunk_index=chunk, file_index=file), begin, int(s)))
            begin = int(s)
            file += 1
            if file >= chunks_size:
                chunk, file = chunk + 1, 0
    return files


# hand-written: LeRobot parses no file names (it keeps chunk/file indices in meta/episodes)
def _chunk_file(rel_path: str) -> tuple[int, int]:
    parts = Path(rel_path).parts
    return int(parts[-2].split("-")[1]), int(parts[-1].split("-")[1].split(".")[0])


# hand-written: cast_stats_to_numpy imports torch, splits names at '/' and accepts non-numbers silently
def _stats_to_numpy(stats: Any, where: Path | str = "stats") -> dict[str, dict[str, np.ndarray]]:
    """Statistics read from JSON as numpy arrays; a one-line error naming ``where`` for non-numbers."""
    if not isinstance(stats, dict):
        raise DatasetError(f"{where}: the statistics are not a JSON object; restore the file")
    out: dict[str, dict[str, np.ndarray]] = {}
    for key, feature_stats in stats.items():
        if not isinstance(feature_stats, dict):
            continue
        out[key] = {}
        for stat, value in feature_stats.items():
            try:
                arr = np.atleast_1d(np.asarray(value))
            except ValueError:
                arr = np.asarray(["ragged"])
            if arr.dtype.kind not in "iuf":
                raise DatasetError(
                    f"{where}: the '{stat}' statistic of '{key}' is {_short(value)}, not numbers; restore "
                    "the file (or delete it: statistics are optional)"
                )
            out[key][stat] = arr
    return out


# hand-written: LeRobot has no content hash of a dataset folder (the run record pins IN with it)
def fingerprint(root: Path, *, hash_videos: bool = False) -> str:
    """sha256 over every file's relative path, size and content (videos by path and size unless asked)."""
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root).as_posix()
        digest.update(f"{rel}\0{path.stat().st_size}\0".encode())
        if hash_videos or not rel.startswith("videos/"):
            with path.open("rb") as fh:
                for block in iter(lambda: fh.read(1 << 20), b""):
                    digest.update(block)
    return digest.hexdigest()


# ----------------------------------------------------------------------------------------------- writing


@dataclass
class NewFeature:
    """A per-frame column to add (or replace) in OUT: values (N, d) and its LeRobot feature spec."""

    values: np.ndarray
    feature: dict


QUANTILE_BINS = 5000
"""Histogram bins of LeRobot's ``RunningQuantileStats`` (its quantiles are histogram interpolations)."""
_STATS_BLOCK = 4_000_000
"""Bound on the (episodes x quantiles x frames x dims) comparisons of one block of equal-length episodes."""


# hand-written: compute_episode_stats takes ~5-15 ms an episode; same floats in blocks (it is the fallback)
def episode_stats(values: np.ndarray, feature: dict, bounds: list[tuple[int, int]]) -> list[dict]:
    """Per-episode LeRobot stats (``compute_episode_stats``) of one numeric column, the same floats.

    LeRobot builds a 5000-bin histogram per dimension and episode and interpolates q01..q99 in it: ~5-15 ms
    an episode, minutes for thousands. :func:`_episode_stat_blocks` computes the same numbers for blocks of
    equal-length episodes at once from the sorted frames: the histogram's cumulative count below an edge is
    the number of values below it, so only the few edges the quantiles need are formed (with
    ``np.linspace``'s arithmetic). One-frame episodes, and any block the fast path cannot place exactly,
    use LeRobot's own function.
    """
    values = np.asarray(values, dtype=np.float64)
    values = values.reshape(len(values), -1)
    start = np.array([a for a, _ in bounds], dtype=np.int64)
    length = np.array([b - a for a, b in bounds], dtype=np.int64)
    out: list[dict | None] = [{} if n <= 0 else None for n in length]
    for n in np.unique(length[length >= 2]):
        ids = np.flatnonzero(length == n)
        step = max(1, _STATS_BLOCK // int(n * values.shape[1] * 5))
        for c in range(0, ids.size, step):
            block = ids[c : c + step]
            stats = _episode_stat_blocks(values[start[block, None] + np.arange(n)])
            if stats is not None:  # else: LeRobot below
                for e, s in zip(block, stats, strict=True):
                    out[e] = s
    for e in np.flatnonzero([s is None for s in out]):  # one frame (or no exact placement): LeRobot
        from lerobot.datasets.compute_stats import compute_episode_stats

        out[e] = compute_episode_stats({"x": values[start[e] : start[e] + length[e]]}, {"x": feature})["x"]
    return [s if s is not None else {} for s in out]


def _episode_stat_blocks(batch: np.ndarray) -> list[dict] | None:
    """``RunningQuantileStats().update(x)`` then ``get_statistics()`` (LeRobot 0.6) for each episode x of an
    (episodes, frames >= 2, dims) block; None if a quantile's bin could not be placed exactly.
    """
    count = batch.shape[1]
    mean = np.mean(batch, axis=1)  # per episode: the same arithmetic as np.mean(x, axis=0)
    mean_sq = np.mean(batch**2, axis=1)
    lo, hi = np.min(batch, axis=1), np.max(batch, axis=1)
    mean += (np.mean(batch, axis=1) - mean) * (count / count)  # LeRobot's running update (turns -0.0 to 0)
    mean_sq += (np.mean(batch**2, axis=1) - mean_sq) * (count / count)
    std = np.sqrt(np.maximum(0, mean_sq - mean**2))
    start, stop = (lo - 1e-10)[:, None], (hi + 1e-10)[:, None]  # the histogram's range, padded by LeRobot
    step = (stop - start) / QUANTILE_BINS  # np.linspace: edge j = j * step + start, the last one = stop
    ordered = np.sort(batch, axis=1)

    def edge(j: np.ndarray) -> np.ndarray:
        return np.where(j >= QUANTILE_BINS, stop, j * step + start)

    def below(e: np.ndarray) -> np.ndarray:  # cumulative histogram counts: values < e, per quantile
        return np.sum(ordered[:, None, :, :] < e[:, :, None, :], axis=2).astype(np.float64)

    target = np.array([q * count for q in DEFAULT_QUANTILES])[None, :, None]
    reach = np.maximum(np.ceil(target[0, :, 0]).astype(np.int64), 1) - 1
    v = ordered[:, reach, :]  # (episodes, quantiles, dims): where the histogram's count reaches the target
    # j = the first edge above v; the quantile's bin is j - 1 (at most the last bin)
    with np.errstate(divide="ignore", invalid="ignore"):
        guess = np.floor((v - start) / step) + 1
    j = np.clip(np.where(np.isfinite(guess), guess, QUANTILE_BINS), 1, QUANTILE_BINS)
    for _ in range(16):
        down = (j > 1) & (edge(j - 1) > v)
        up = (j < QUANTILE_BINS) & (edge(j) <= v)
        if not (down.any() or up.any()):
            break
        j = np.where(down, j - 1, np.where(up, j + 1, j))
    else:
        return None
    idx = j - 1
    before = np.where(idx > 0, below(edge(idx)), 0.0)
    upto = np.where(idx < QUANTILE_BINS - 1, below(edge(idx + 1)), float(count))
    in_bin = upto - before
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = edge(idx) + (target - before) / in_bin * (edge(idx + 1) - edge(idx))
    quantile = np.where(idx == 0, start, np.where(in_bin == 0, edge(idx), inside))
    keys = [f"q{int(q * 100):02d}" for q in DEFAULT_QUANTILES]
    counts = np.array([count])
    return [
        {"min": lo[e], "max": hi[e], "mean": mean[e], "std": std[e], "count": counts.copy()}
        | dict(zip(keys, quantile[e], strict=True))
        for e in range(batch.shape[0])
    ]


# hand-written: lerobot.datasets.compute_stats imports torch; the same checks and floats (a test pins them)
def aggregate_stats(stats_list: list[dict[str, dict]]) -> dict[str, dict[str, np.ndarray]]:
    """LeRobot's ``aggregate_stats``: per feature, the count-weighted mean, the parallel-algorithm std, the
    min, max and total count, and each ``qNN`` quantile weighted by count.

    The same ValueError as LeRobot's for a statistic that is not a numpy array of the right shape; features
    in order of first appearance (LeRobot's follow a set's order).
    """
    for stats in stats_list:
        for feature_key, feature_stats in stats.items():
            for stat_key, stat_value in feature_stats.items():
                _check_stat_value(stat_value, stat_key, feature_key)
    data_keys = dict.fromkeys(key for stats in stats_list for key in stats)
    return {
        key: _aggregate_feature_stats([stats[key] for stats in stats_list if key in stats])
        for key in data_keys
    }


def _check_stat_value(value: Any, key: str, feature_key: str) -> None:
    """LeRobot's ``_validate_stat_value`` (same conditions, same messages)."""
    if not isinstance(value, np.ndarray):
        raise ValueError(
            f"Stats must be composed of numpy array, but key '{key}' of feature '{feature_key}' "
            f"is of type '{type(value)}' instead."
        )
    if value.ndim == 0:
        raise ValueError("Number of dimensions must be at least 1, and is 0 instead.")
    if key == "count" and value.shape != (1,):
        raise ValueError(f"Shape of 'count' must be (1), but is {value.shape} instead.")
    if "image" in feature_key and key != "count" and value.shape not in ((3, 1, 1), (1, 1, 1)):
        raise ValueError(
            f"Shape of quantile '{key}' must be (3,1,1) or (1,1,1) but is {value.shape} instead."
        )


def _aggregate_feature_stats(stats_ft_list: list[dict]) -> dict[str, np.ndarray]:
    """LeRobot's ``aggregate_feature_stats``: the same numpy operations in the same order."""
    means = np.stack([s["mean"] for s in stats_ft_list])
    variances = np.stack([s["std"] ** 2 for s in stats_ft_list])
    counts = np.stack([s["count"] for s in stats_ft_list])
    total_count = counts.sum(axis=0)
    while counts.ndim < means.ndim:
        counts = np.expand_dims(counts, axis=-1)
    total_mean = (means * counts).sum(axis=0) / total_count
    delta_means = means - total_mean
    total_variance = ((variances + delta_means**2) * counts).sum(axis=0) / total_count
    aggregated = {
        "min": np.min(np.stack([s["min"] for s in stats_ft_list]), axis=0),
        "max": np.max(np.stack([s["max"] for s in stats_ft_list]), axis=0),
        "mean": total_mean,
        "std": np.sqrt(total_variance),
        "count": total_count,
    }
    if stats_ft_list:
        for q_key in [k for k in stats_ft_list[0] if k.startswith("q") and k[1:].isdigit()]:
            if all(q_key in s for s in stats_ft_list):
                quantile_values = np.stack([s[q_key] for s in stats_ft_list])
                aggregated[q_key] = (quantile_values * counts).sum(axis=0) / total_count
    return aggregated


_HF_DTYPES = frozenset(
    ["bool", "string", "float16", "float32", "float64"]
    + [f"{sign}int{bits}" for sign in ("", "u") for bits in (8, 16, 32, 64)]
)
"""dtypes that ``datasets.Value`` keeps as they are (it renames "float" and "double", refuses others)."""


# hand-written: feature_utils imports torch and datasets; LeRobot's function for anything not covered
def hf_features(features: dict[str, dict]) -> dict[str, dict]:
    """``get_hf_features_from_features(features).to_dict()`` (LeRobot 0.6.1, datasets 4): the HF ``datasets``
    features that LeRobot stores as JSON in a data file's ``huggingface`` schema metadata.

    Written out for videos (none), images, scalars (shape ``(1,)``), vectors and 2-D..5-D arrays of the
    plain dtypes; any other feature (LeRobot's language columns, other dtypes or shapes) makes this call
    LeRobot's function (lazily: it imports torch).
    """
    out: dict[str, dict] = {}
    for key, ft in features.items():
        if key in LANGUAGE_COLUMNS:
            break
        dtype = ft["dtype"]
        if dtype == "video":
            continue
        if dtype == "image":
            out[key] = {"_type": "Image"}
            continue
        shape = ft["shape"]
        if not isinstance(dtype, str) or dtype not in _HF_DTYPES:
            break
        if not all(type(n) is int and n > 0 for n in shape):
            break
        if shape == (1,):  # as LeRobot compares it: a list [1] is a List of length 1
            out[key] = {"dtype": dtype, "_type": "Value"}
        elif len(shape) == 1:
            out[key] = {"feature": {"dtype": dtype, "_type": "Value"}, "length": shape[0], "_type": "List"}
        elif 2 <= len(shape) <= 5:
            out[key] = {"shape": tuple(shape), "dtype": dtype, "_type": f"Array{len(shape)}D"}
        else:
            break
    else:
        return out
    from lerobot.datasets.feature_utils import get_hf_features_from_features

    return get_hf_features_from_features(features).to_dict()


# hand-written: lerobot.datasets.io_utils imports torch; its writer copied (a test compares the bytes)
def write_table_one_row_group_per_episode(
    table: pa.Table, path: Path, complete: Callable[[pa.Table], pa.Table] | None = None
) -> None:
    """LeRobot's ``write_table_one_row_group_per_episode``: ``table`` (contiguous ``episode_index``) with
    one parquet row group per episode, snappy, dictionary encoding. ``complete`` (not in LeRobot) makes
    each episode's rows whole before they are written (the streamed columns: one episode in memory)."""
    episode_index = table.column("episode_index").to_numpy(zero_copy_only=False)
    starts = np.concatenate(([0], np.nonzero(np.diff(episode_index))[0] + 1))
    writer = None
    try:
        for start, stop in zip(starts, np.append(starts[1:], len(episode_index)), strict=True):
            part = table.slice(start, stop - start)  # one episode -> one row group
            part = complete(part) if complete else part
            if writer is None:
                writer = pq.ParquetWriter(str(path), part.schema, compression="snappy", use_dictionary=True)
            writer.write_table(part)
    finally:
        if writer is not None:
            writer.close()


# hand-written: lerobot.utils.io_utils imports torch; the same json.dump arguments (a test compares the bytes)
def write_json(data: Any, fpath: Path) -> None:
    """LeRobot's ``write_json``: parent folders created, 4-space indent, UTF-8 text (not ASCII escapes)."""
    fpath.parent.mkdir(exist_ok=True, parents=True)
    with open(fpath, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=4, ensure_ascii=False)


def write_curated(
    src: SourceDataset,
    tmp: Path,
    columns: dict[str, NewFeature],
    *,
    extra_files: dict[str, bytes] | None = None,
    link_videos: bool = True,
    progress: bool = False,
) -> dict:
    """Write ``src`` plus ``columns`` as a LeRobot v3.0 dataset into the (empty) directory ``tmp``.

    A column whose name exists in ``src`` replaces it in place (same arrow type); others are appended.
    Stats (global ``meta/stats.json`` and per-episode ``stats/*`` in ``meta/episodes``) are recomputed for
    every written column. Videos are hard-linked when possible (``link_videos``), else copied; missing ones
    are reported. Streamed columns (``src.streamed``, images) are read from IN's data files as each
    episode's row group is written.
    Returns ``{"videos": {"linked": n, "copied": n, "missing": [paths]}}``.
    """
    from concurrent.futures import ThreadPoolExecutor

    from tqdm import tqdm

    info = copy.deepcopy(src.info)
    fps = _feature_fps(info)
    for name, col in columns.items():
        info["features"][name] = copy.deepcopy(col.feature)
        if fps is not None and info["features"][name].get("dtype") != "video":
            info["features"][name].setdefault("fps", fps)
    table = src.table
    for name, col in columns.items():
        like = table.schema.field(name).type if name in table.column_names else None
        arr = numpy_to_column(col.values, col.feature, like)
        if name in table.column_names:
            table = table.set_column(table.column_names.index(name), name, arr)
        else:
            table = table.append_column(name, arr)

    hf = hf_features({k: {**ft, "shape": tuple(ft["shape"])} for k, ft in info["features"].items()})
    hf = {k: v for k, v in hf.items() if k in table.column_names or k in src.streamed}
    schema_meta = {b"huggingface": json.dumps({"info": {"features": hf}}).encode()}

    def with_streamed(part: pa.Table) -> pa.Table:  # IN's streamed columns of these rows, read now
        rows = part.column(SOURCE_ROW).to_numpy()
        whole = _in_order(part.drop_columns([SOURCE_ROW]), _streamed_columns(src, rows), src.column_order)
        return whole.replace_schema_metadata(schema_meta)

    def write_file(f: DataFile) -> None:
        part = table.slice(f.start, f.stop - f.start)
        path = tmp / f.rel_path
        path.parent.mkdir(parents=True, exist_ok=True)
        if src.streamed:  # an episode at a time
            write_table_one_row_group_per_episode(part, path, with_streamed)
        else:
            write_table_one_row_group_per_episode(part.replace_schema_metadata(schema_meta), path)

    # data files are independent and pyarrow writes without the GIL: a few at a time (same bytes); with
    # streamed columns the system allocator hands each episode's buffers back
    workers = max(1, min(4, os.cpu_count() or 1, len(src.data_files)))
    allocator = _system_pool() if src.streamed else nullcontext()
    with allocator, ThreadPoolExecutor(max_workers=workers) as pool:
        for _ in tqdm(
            pool.map(write_file, src.data_files),
            total=len(src.data_files),
            desc="write data",
            disable=not progress,
            leave=False,
        ):
            pass

    # per-episode and global stats of the written columns
    episodes = src.episodes
    bounds = list(
        zip(
            episodes.column("dataset_from_index").to_pylist(),
            episodes.column("dataset_to_index").to_pylist(),
            strict=True,
        )
    )
    stats = copy.deepcopy(src.stats)
    for name, col in columns.items():
        per_episode = episode_stats(col.values, col.feature, bounds)
        stats[name] = aggregate_stats([{name: s} for s in per_episode if s])[name]
        for stat in per_episode[0]:
            values = [np.asarray(s[stat]).tolist() if s else None for s in per_episode]
            colname = f"stats/{name}/{stat}"
            arr = pa.array(values)
            if colname in episodes.column_names:
                episodes = episodes.set_column(episodes.column_names.index(colname), colname, arr)
            else:
                episodes = episodes.append_column(colname, arr)
    stats = {k: v for k, v in stats.items() if k in info["features"]}

    write_json(info, tmp / INFO_PATH)  # not write_info: DatasetInfo drops IN's unknown keys and reorders them
    write_json(_serialize(stats), tmp / STATS_PATH)
    # hand-written: write_tasks re-encodes through pandas (IN's types can change: large_string -> string)
    pq.write_table(src.tasks, tmp / TASKS_PATH)
    # hand-written: write_episodes writes only meta/episodes/chunk-000/file-000; OUT keeps IN's episode files
    ep_chunk = episodes.column("meta/episodes/chunk_index").to_numpy()
    ep_file = episodes.column("meta/episodes/file_index").to_numpy()
    for chunk, file in sorted(set(zip(ep_chunk.tolist(), ep_file.tolist(), strict=True))):
        mask = pa.array((ep_chunk == chunk) & (ep_file == file))
        path = tmp / EPISODES_PATH.format(chunk_index=chunk, file_index=file)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(episodes.filter(mask), path)

    for rel, content in (extra_files or {}).items():
        path = tmp / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content)
    return {"videos": carry_videos(src.videos, tmp, link=link_videos, progress=progress)}


def _feature_fps(info: dict) -> Any:
    """The ``fps`` of OUT's new features: IN's ``fps`` when its non-video features carry one, else None.

    LeRobot's v2.1 -> v3.0 conversion (``convert_info``, and :func:`_v30_info` for v2.1 inputs) writes the
    dataset's ``fps`` into every non-video feature; ``LeRobotDataset.create`` writes none. OUT follows IN."""
    carried = any("fps" in ft for ft in info["features"].values() if ft.get("dtype") != "video")
    return info["fps"] if carried else None


# hand-written: LeRobot's _copy_videos is private, needs an opened LeRobotDataset and never hard-links
def carry_videos(videos: list[VideoFile], out: Path, *, link: bool = True, progress: bool = False) -> dict:
    """Hard-link (``link``, where the file system allows) or copy every existing video into ``out``.

    Byte-identical either way; a hard link shares the file with IN, so editing it in OUT edits IN."""
    from tqdm import tqdm

    report: dict = {"linked": 0, "copied": 0, "missing": []}
    for video in tqdm(videos, desc="carry videos", disable=not progress or not videos, leave=False):
        if not video.exists:
            report["missing"].append(video.dst)
            continue
        dst = out / video.dst
        dst.parent.mkdir(parents=True, exist_ok=True)
        try:
            if not link:
                raise OSError("copy requested")
            os.link(video.src, dst)
            report["linked"] += 1
        except OSError:
            shutil.copyfile(video.src, dst)
            report["copied"] += 1
    return report


# hand-written: LeRobot's serialize_dict splits feature names at '/' and keeps aggregate_stats' set order
def _serialize(stats: dict) -> dict:
    """Statistics as JSON-ready lists, keys sorted: identical runs write identical meta/stats.json bytes
    (LeRobot's ``aggregate_stats`` builds its dict from a set)."""
    return {
        k: {s: np.asarray(v).tolist() for s, v in sorted(stats[k].items())} for k in sorted(stats, key=str)
    }


# ---------------------------------------------------------------------------------------- output safety
# hand-written: LeRobot writes in place, not atomically; all below makes OUT appear whole, never over IN

TMP_SUFFIX = ".pacer-tmp"
BACKUP_TAG = ".pacer-old-"
PIDLESS_STALE_S = 15 * 60
"""Leftovers of versions that did not record their process id count as stale once this old."""
NAME_MAX = 255


def _tmp_pattern(name: str) -> re.Pattern:
    # .NAME.<pid>-<mkdtemp's 8 characters>.pacer-tmp (older versions: no "<pid>-")
    return re.compile(rf"\.{re.escape(name)}\.(?:(?P<pid>\d+)-)?[a-z0-9_]{{8}}{re.escape(TMP_SUFFIX)}")


def _backup_pattern(name: str) -> re.Pattern:
    # .NAME.pacer-old-<pid>-<8 hex> (older versions: no "<pid>-")
    return re.compile(rf"\.{re.escape(name)}{re.escape(BACKUP_TAG)}(?:(?P<pid>\d+)-)?[0-9a-f]{{8}}")


def _process_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this machine (a zombie counts as gone)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, OSError):
        return True  # exists but is not ours, or not checkable: assume in use
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in ("Z", "X")


def stale_leftovers(out: Path) -> list[Path]:
    """Temporary and backup folders that a killed run left beside ``out``.

    Only folders named like ours (``.NAME.<pid>-XXXXXXXX.pacer-tmp``, ``.NAME.pacer-old-<pid>-XXXXXXXX``)
    whose process is gone; those of older versions (no pid in the name) once older than 15 minutes.
    """
    out = Path(out).absolute()
    if not out.parent.is_dir():
        return []
    patterns = (_tmp_pattern(out.name), _backup_pattern(out.name))
    found = []
    try:
        entries = list(out.parent.iterdir())
    except OSError:
        return []
    for entry in entries:
        match = next((m for p in patterns if (m := p.fullmatch(entry.name))), None)
        if match is None or entry.is_symlink() or not entry.is_dir():
            continue
        pid = match.group("pid")
        if pid is not None:
            stale = not _process_alive(int(pid))
        else:
            try:
                stale = time.time() - entry.stat().st_mtime > PIDLESS_STALE_S
            except OSError:
                stale = False
        if stale:
            found.append(entry)
    return sorted(found)


def remove_stale_leftovers(out: Path) -> int:
    """Remove :func:`stale_leftovers` of ``out``; returns how many were removed."""
    removed = 0
    for path in stale_leftovers(out):
        shutil.rmtree(path, ignore_errors=True)
        removed += not path.exists()
    return removed


def _write_target(out: Path) -> Path:
    """Where OUT's folder really goes: a symlinked OUT is replaced at its target (the link stays)."""
    out = Path(out).absolute()
    return out.resolve() if out.is_symlink() else out


def check_output_location(src: Path, out: Path, *, overwrite: bool) -> int:
    """Refuse every OUT that cannot be written, before any computation; remove a killed run's leftovers.

    Refused (one-line DatasetError): OUT == IN, OUT inside IN, IN inside OUT, an existing OUT without
    ``overwrite``, an existing OUT that is not a directory, or a non-empty one that is not a LeRobot dataset
    (``overwrite`` never deletes an unrelated folder), a dangling symlink (OUT or a parent), a parent
    that is not a directory or not writable, a name too long for the temporary folder. Missing parents are
    fine (they are created). Returns the number of stale temporary/backup folders removed beside OUT.
    """
    src, out = Path(src), Path(out).absolute()
    if out.is_symlink() and not out.exists():
        raise DatasetError(
            f"output {out} is a dangling symlink (to {os.readlink(out)}); remove it or choose another OUT"
        )
    src_real, out_real = src.resolve(), out.resolve()
    if out_real == src_real:
        raise DatasetError(f"output {out} is the input; pass a different OUT (the input is never modified)")
    if src_real in out_real.parents:
        raise DatasetError(
            f"output {out} is inside the input {src_real}; write OUT outside the input dataset"
        )
    if out_real in src_real.parents:
        raise DatasetError(f"input {src} is inside the output {out}; writing OUT would destroy the input")
    if out.exists() and not overwrite:
        raise DatasetError(
            f"output {out} already exists; pass --overwrite to replace it or choose another OUT"
        )
    if out.exists() and not out.is_dir():
        raise DatasetError(f"output {out} exists and is not a directory; remove it or choose another OUT")
    if out.exists() and not (out / INFO_PATH).is_file() and any(out.iterdir()):
        raise DatasetError(
            f"output {out} is a folder with files but not a LeRobot dataset (no {INFO_PATH}); --overwrite "
            "replaces only a dataset or an empty folder: remove it yourself or choose another OUT"
        )
    target = _write_target(out)
    parent = target.parent
    while not parent.exists():
        if parent.is_symlink():
            raise DatasetError(
                f"output folder {parent} is a dangling symlink (to {os.readlink(parent)}); fix the link or "
                "choose another OUT"
            )
        parent = parent.parent
    if not parent.is_dir():
        raise DatasetError(f"cannot create output {out}: {parent} is not a directory; choose another OUT")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise DatasetError(
            f"cannot create output {out}: {parent} is not writable; choose another OUT or fix its permissions"
        )
    if len(f".{target.name}.{os.getpid()}-12345678{TMP_SUFFIX}") > NAME_MAX:
        raise DatasetError(f"output name {target.name[:40]}... is too long for this file system; shorten it")
    return remove_stale_leftovers(target)


@contextmanager
def atomic_directory(out: Path, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield an empty temporary directory beside ``out``; rename it to ``out`` on success.

    On any exception (KeyboardInterrupt included) the temporary directory is removed and ``out`` is left
    as it was. With ``overwrite``, an existing ``out`` is replaced only after the new one is complete; a
    symlinked ``out`` is replaced at its target (the link stays). The temporary and backup names carry
    this process's id, so that a later run can tell a killed run's leftovers (:func:`stale_leftovers`).
    """
    out = _write_target(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    pid = os.getpid()
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.{pid}-", suffix=TMP_SUFFIX, dir=out.parent))
    os.chmod(tmp, 0o755)
    try:
        yield tmp
        if out.exists():
            if not overwrite:
                raise DatasetError(
                    f"output {out} appeared while writing; pass --overwrite or choose another OUT"
                )
            backup = out.with_name(f".{out.name}{BACKUP_TAG}{pid}-{uuid.uuid4().hex[:8]}")
            out.rename(backup)
            tmp.rename(out)
            shutil.rmtree(backup, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
