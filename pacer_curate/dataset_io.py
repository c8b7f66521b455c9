"""Read the tabular part of a LeRobot dataset (v3.0 or v2.1) and write a curated LeRobot v3.0 dataset.

Reading never needs the videos or the Hub: ``meta/`` and ``data/`` parquet/json files are read directly with
pyarrow, and v2.1 layouts (one parquet per episode, ``meta/*.jsonl``) are mapped to the v3.0 layout in memory.
Writing goes to a temporary directory beside OUT that is renamed into place only when everything succeeded
(:func:`atomic_directory`), so an exception or Ctrl-C leaves no partial OUT. Statistics of new or changed
features are computed with LeRobot's own helpers (``lerobot.datasets.compute_stats``).
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from pacer_curate.schema import column_to_numpy

V21, V30 = "v2.1", "v3.0"
SUPPORTED_VERSIONS = (V21, V30)
FLOAT_DTYPES = ("float16", "float32", "float64")
DEFAULT_CHUNK_SIZE = 1000
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"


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
        """Features usable as state or action: float dtype, 1-D shape."""
        return [
            k
            for k, ft in self.features.items()
            if ft["dtype"] in FLOAT_DTYPES and len(ft.get("shape", ())) == 1
        ]

    def vector(self, key: str, role: str = "feature") -> np.ndarray:
        """Column ``key`` as a float64 (N, d) array; a one-line :class:`DatasetError` if it is unusable."""
        if key not in self.features or key not in self.table.column_names:
            present = ", ".join(self.float_vector_keys()) or "none"
            raise DatasetError(
                f"{role} key '{key}' not found in {self.root}; float vector features present: {present} "
                f"(pass --{role}-key NAME)"
            )
        if key not in self.float_vector_keys():
            present = ", ".join(self.float_vector_keys()) or "none"
            ft = self.features[key]
            raise DatasetError(
                f"{role} key '{key}' is {ft['dtype']} with shape {list(ft.get('shape', []))}, not a float "
                f"vector; float vector features present: {present}"
            )
        try:
            return column_to_numpy(self.table.column(key), f"{role} '{key}'")
        except ValueError as err:
            raise DatasetError(f"{self.root}: {err}") from None

    def column_numpy(self, key: str) -> np.ndarray:
        return self.table.column(key).to_numpy()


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


def _load_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise DatasetError(
            f"{path} is not valid JSON ({err.msg} at line {err.lineno}); repair the file"
        ) from err


def _load_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _concat(tables: list[pa.Table]) -> pa.Table:
    tables = [t.replace_schema_metadata(None) for t in tables]
    return pa.concat_tables(tables, promote_options="default") if len(tables) > 1 else tables[0]


def detect_version(root: Path) -> str:
    """The ``codebase_version`` of ``root``; one-line errors for a missing path or a non-LeRobot folder."""
    if not root.exists():
        raise DatasetError(f"input {root} does not exist; pass a LeRobot dataset directory or repo id")
    if not root.is_dir():
        raise DatasetError(f"input {root} is not a directory; pass a LeRobot dataset directory or repo id")
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise DatasetError(
            f"{root} is not a LeRobot dataset (no meta/info.json); pass the dataset's root folder"
        )
    version = str(_load_json(info_path).get("codebase_version", "unknown"))
    if version not in SUPPORTED_VERSIONS:
        raise DatasetError(
            f"{root} is a LeRobot {version} dataset; supported versions are {', '.join(SUPPORTED_VERSIONS)} "
            "(convert it with LeRobot's converters first)"
        )
    return version


def read_dataset(root: str | Path) -> SourceDataset:
    """Read the tabular part of the LeRobot dataset at ``root`` (v3.0 or v2.1), without touching it."""
    root = Path(root)
    version = detect_version(root)
    reader = _read_v30 if version == V30 else _read_v21
    try:
        return reader(root)
    except (DatasetError, KeyboardInterrupt):
        raise
    except (OSError, KeyError, pa.ArrowException) as err:
        raise DatasetError(
            f"{root} is not a readable LeRobot {version} dataset ({type(err).__name__}: {err})"
        ) from err


def _read_v30(root: Path) -> SourceDataset:
    info = _load_json(root / "meta" / "info.json")
    paths = sorted((root / "data").glob("*/*.parquet"))
    if not paths:
        raise DatasetError(
            f"{root} has no data/chunk-*/file-*.parquet files; the dataset is empty or incomplete"
        )
    tables, files, start = [], [], 0
    for path in paths:
        table = pq.read_table(path)
        tables.append(table)
        files.append(DataFile(str(path.relative_to(root)), start, start + table.num_rows))
        start += table.num_rows
    ep_paths = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
    if not ep_paths:
        raise DatasetError(f"{root} has no meta/episodes/*/*.parquet; the dataset was not finalized")
    episodes = _concat([pq.read_table(p) for p in ep_paths])
    episodes = episodes.sort_by("episode_index")
    tasks = pq.read_table(root / "meta" / "tasks.parquet")
    stats_path = root / "meta" / "stats.json"
    stats = _stats_to_numpy(_load_json(stats_path)) if stats_path.is_file() else {}
    videos = []
    video_keys = [k for k, ft in info["features"].items() if ft["dtype"] == "video"]
    for key in video_keys:
        chunk_col, file_col = f"videos/{key}/chunk_index", f"videos/{key}/file_index"
        if chunk_col not in episodes.column_names:
            continue
        pairs = sorted(
            set(
                zip(
                    episodes.column(chunk_col).to_pylist(), episodes.column(file_col).to_pylist(), strict=True
                )
            )
        )
        template = info.get("video_path") or VIDEO_PATH
        for chunk, file in pairs:
            rel = template.format(video_key=key, chunk_index=chunk, file_index=file)
            videos.append(VideoFile(root / rel, rel))
    return SourceDataset(root, V30, info, _concat(tables), files, episodes, tasks, stats, videos)


def _read_v21(root: Path) -> SourceDataset:
    """v2.1: data/chunk-*/episode_*.parquet, meta/episodes.jsonl, tasks.jsonl, episodes_stats.jsonl."""
    info = _load_json(root / "meta" / "info.json")
    for name in ("episodes.jsonl", "tasks.jsonl"):
        if not (root / "meta" / name).is_file():
            raise DatasetError(f"{root} is a v2.1 dataset without meta/{name}; the dataset is incomplete")
    legacy = sorted(_load_jsonl(root / "meta" / "episodes.jsonl"), key=lambda e: e["episode_index"])
    chunks_size = int(info.get("chunks_size", DEFAULT_CHUNK_SIZE))
    data_template = (
        info.get("data_path") or "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
    )
    tables = []
    for ep in legacy:
        idx = ep["episode_index"]
        path = root / data_template.format(episode_chunk=idx // chunks_size, episode_index=idx)
        if not path.is_file():
            raise DatasetError(
                f"{root}: episode {idx} is listed in meta/episodes.jsonl but {path} is missing"
            )
        tables.append(pq.read_table(path))
    table = _concat(tables)

    stats_path = root / "meta" / "episodes_stats.jsonl"
    ep_stats = {}
    if stats_path.is_file():
        ep_stats = {e["episode_index"]: _stats_to_numpy(e["stats"]) for e in _load_jsonl(stats_path)}

    new_info = _v30_info(info)
    files = _partition_by_episode(table, int(new_info["data_files_size_in_mb"]), chunks_size)
    file_of_row = np.zeros(table.num_rows, dtype=np.int64)
    for i, f in enumerate(files):
        file_of_row[f.start : f.stop] = i
    video_keys = [k for k, ft in info["features"].items() if ft["dtype"] == "video"]
    video_template = (
        info.get("video_path")
        or "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
    )
    rows, videos, start = [], [], 0
    for ep in legacy:
        idx, length = ep["episode_index"], int(ep["length"])
        f = files[file_of_row[start]] if length else files[-1]
        chunk, file = _chunk_file(f.rel_path)
        row = {
            "episode_index": idx,
            "tasks": list(ep.get("tasks", [])),
            "length": length,
            "data/chunk_index": chunk,
            "data/file_index": file,
            "dataset_from_index": start,
            "dataset_to_index": start + length,
        }
        for key in video_keys:  # one v3.0 video file per v2.1 episode file: the mp4 stays byte-identical
            v_chunk, v_file = idx // chunks_size, idx % chunks_size
            src = root / video_template.format(
                episode_chunk=idx // chunks_size, video_key=key, episode_index=idx
            )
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

    legacy_tasks = sorted(_load_jsonl(root / "meta" / "tasks.jsonl"), key=lambda t: t["task_index"])
    tasks = pa.Table.from_pandas(
        pd.DataFrame(
            {"task_index": [t["task_index"] for t in legacy_tasks]},
            index=pd.Index([t["task"] for t in legacy_tasks], name="task"),
        )
    )
    if ep_stats:
        from lerobot.datasets.compute_stats import aggregate_stats

        stats = aggregate_stats([ep_stats[i] for i in sorted(ep_stats)])
    elif (root / "meta" / "stats.json").is_file():
        stats = _stats_to_numpy(_load_json(root / "meta" / "stats.json"))
    else:
        stats = {}
    return SourceDataset(root, V21, new_info, table, files, episodes, tasks, stats, videos)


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
    info["fps"] = int(info["fps"])
    for ft in info["features"].values():
        if ft["dtype"] != "video":
            ft["fps"] = info["fps"]
    return info


def _partition_by_episode(table: pa.Table, size_mb: int, chunks_size: int) -> list[DataFile]:
    """Split rows into data files of about ``size_mb`` each, never splitting an episode."""
    n = table.num_rows
    episode = table.column("episode_index").to_numpy()
    starts = np.concatenate(([0], np.flatnonzero(np.diff(episode)) + 1)) if n else np.array([0])
    bytes_per_row = table.nbytes / max(n, 1)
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


def _chunk_file(rel_path: str) -> tuple[int, int]:
    parts = Path(rel_path).parts
    return int(parts[-2].split("-")[1]), int(parts[-1].split("-")[1].split(".")[0])


def _stats_to_numpy(stats: dict) -> dict[str, dict[str, np.ndarray]]:
    return {
        k: {s: np.atleast_1d(np.asarray(v)) for s, v in d.items()}
        for k, d in stats.items()
        if isinstance(d, dict)
    }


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


def episode_stats(values: np.ndarray, feature: dict, bounds: list[tuple[int, int]]) -> list[dict]:
    """Per-episode LeRobot stats (``compute_episode_stats``) of one numeric column."""
    from lerobot.datasets.compute_stats import compute_episode_stats

    values = np.asarray(values, dtype=np.float64)
    values = values.reshape(len(values), -1)
    return [
        compute_episode_stats({"x": values[a:b]}, {"x": feature})["x"] if b > a else {} for a, b in bounds
    ]


def write_curated(
    src: SourceDataset,
    tmp: Path,
    columns: dict[str, NewFeature],
    *,
    extra_files: dict[str, bytes] | None = None,
    progress: bool = False,
) -> dict:
    """Write ``src`` plus ``columns`` as a LeRobot v3.0 dataset into the (empty) directory ``tmp``.

    A column whose name exists in ``src`` replaces it in place (same arrow type); others are appended.
    Stats (global ``meta/stats.json`` and per-episode ``stats/*`` in ``meta/episodes``) are recomputed for
    every written column. Videos are hard-linked when possible, else copied; missing ones are reported.
    Returns ``{"videos": {"linked": n, "copied": n, "missing": [paths]}}``.
    """
    from datasets import Features
    from lerobot.datasets.compute_stats import aggregate_stats
    from lerobot.datasets.feature_utils import get_hf_features_from_features
    from lerobot.datasets.io_utils import write_table_one_row_group_per_episode
    from tqdm import tqdm

    info = copy.deepcopy(src.info)
    for name, col in columns.items():
        info["features"][name] = copy.deepcopy(col.feature)
    table = src.table
    for name, col in columns.items():
        like = table.schema.field(name).type if name in table.column_names else None
        arr = numpy_to_column(col.values, col.feature, like)
        if name in table.column_names:
            table = table.set_column(table.column_names.index(name), name, arr)
        else:
            table = table.append_column(name, arr)

    hf_features = get_hf_features_from_features(
        {k: {**ft, "shape": tuple(ft["shape"])} for k, ft in info["features"].items()}
    )
    hf_features = Features({k: v for k, v in hf_features.items() if k in table.column_names})
    schema_meta = {b"huggingface": json.dumps({"info": {"features": hf_features.to_dict()}}).encode()}
    for f in tqdm(src.data_files, desc="write data", disable=not progress, leave=False):
        part = table.slice(f.start, f.stop - f.start).replace_schema_metadata(schema_meta)
        path = tmp / f.rel_path
        path.parent.mkdir(parents=True, exist_ok=True)
        write_table_one_row_group_per_episode(part, path)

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

    (tmp / "meta").mkdir(parents=True, exist_ok=True)
    (tmp / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    (tmp / "meta" / "stats.json").write_text(json.dumps(_serialize(stats), indent=4))
    pq.write_table(src.tasks, tmp / "meta" / "tasks.parquet")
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
    return {"videos": carry_videos(src.videos, tmp, progress=progress)}


def carry_videos(videos: list[VideoFile], out: Path, *, progress: bool = False) -> dict:
    """Hard-link (or copy) every existing video into ``out``; byte-identical either way."""
    from tqdm import tqdm

    report: dict = {"linked": 0, "copied": 0, "missing": []}
    for video in tqdm(videos, desc="carry videos", disable=not progress or not videos, leave=False):
        if not video.exists:
            report["missing"].append(video.dst)
            continue
        dst = out / video.dst
        dst.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(video.src, dst)
            report["linked"] += 1
        except OSError:
            shutil.copyfile(video.src, dst)
            report["copied"] += 1
    return report


def _serialize(stats: dict) -> dict:
    return {k: {s: np.asarray(v).tolist() for s, v in d.items()} for k, d in stats.items()}


# ---------------------------------------------------------------------------------------- output safety


def check_output_location(src: Path, out: Path, *, overwrite: bool) -> None:
    """Refuse OUT == IN, OUT inside IN, IN inside OUT, and an existing OUT without ``overwrite``."""
    src, out = src.resolve(), out.resolve()
    if out == src:
        raise DatasetError(f"output {out} is the input; pass a different OUT (the input is never modified)")
    if src in out.parents:
        raise DatasetError(f"output {out} is inside the input {src}; write OUT outside the input dataset")
    if out in src.parents:
        raise DatasetError(f"input {src} is inside the output {out}; writing OUT would destroy the input")
    if out.exists() and not overwrite:
        raise DatasetError(
            f"output {out} already exists; pass --overwrite to replace it or choose another OUT"
        )
    if out.exists() and not out.is_dir():
        raise DatasetError(f"output {out} exists and is not a directory; remove it or choose another OUT")


@contextmanager
def atomic_directory(out: Path, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield an empty temporary directory beside ``out``; rename it to ``out`` on success.

    On any exception (KeyboardInterrupt included) the temporary directory is removed and ``out`` is left
    as it was. With ``overwrite``, an existing ``out`` is replaced only after the new one is complete.
    """
    out = Path(out).absolute()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".pacer-tmp", dir=out.parent))
    os.chmod(tmp, 0o755)
    try:
        yield tmp
        if out.exists():
            if not overwrite:
                raise DatasetError(
                    f"output {out} appeared while writing; pass --overwrite or choose another OUT"
                )
            backup = out.with_name(f".{out.name}.pacer-old-{uuid.uuid4().hex[:8]}")
            out.rename(backup)
            tmp.rename(out)
            shutil.rmtree(backup, ignore_errors=True)
        else:
            tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
