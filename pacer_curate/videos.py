"""What OUT does with IN's videos (``--videos``), so that OUT always opens in stock LeRobot.

``LeRobotDataset(repo_id, root=OUT)`` refuses a dataset whose declared video files are missing (it then tries
the Hub). The curation never decodes a video, so IN's videos may well be absent; the choices are:

- ``keep``: every existing video is hard-linked into OUT (a link shares the file: editing it in OUT edits
  IN; use ``copy`` to get separate files);
- ``copy``: the same, with copies;
- ``drop``: a state-only OUT: camera features, ``videos/*`` episode columns and their stats removed;
- ``complete``: only the episodes whose video files all exist, re-indexed from 0;
- ``auto`` (default): ``keep`` when every video exists; otherwise ``complete`` when it keeps at least half of
  the episodes (and two), else ``drop``, said in one line.

Each function takes and returns a :class:`~pacer_curate.dataset_io.SourceDataset`; IN is never touched.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from pacer_curate.dataset_io import DataFile, DatasetError, SourceDataset, aggregate_stats

VideoMode = Literal["auto", "keep", "copy", "drop", "complete"]
VIDEO_MODES: tuple[str, ...] = VideoMode.__args__  # type: ignore[attr-defined]


@dataclass
class VideoPlan:
    """The chosen mode, whether files are hard-linked, and the line that says what happens."""

    mode: str
    link: bool
    message: str | None


def video_keys(src: SourceDataset) -> list[str]:
    return [k for k, ft in src.features.items() if ft.get("dtype") == "video"]


def complete_episodes(src: SourceDataset) -> np.ndarray:
    """Episode indices whose video files (every camera) all exist."""
    ok = np.ones(src.episodes.num_rows, dtype=bool)
    exists = {v.dst: v.exists for v in src.videos}  # IN's file of each OUT video path (v2.1 names differ)
    for key in video_keys(src):
        chunk = src.episodes.column(f"videos/{key}/chunk_index").to_numpy(zero_copy_only=False)
        file = src.episodes.column(f"videos/{key}/file_index").to_numpy(zero_copy_only=False)
        present = {
            (c, f)
            for c, f in {(int(c), int(f)) for c, f in zip(chunk, file, strict=True)}
            if exists.get(_video_path(src, key, c, f), False)
        }
        ok &= np.array([(int(c), int(f)) in present for c, f in zip(chunk, file, strict=True)], dtype=bool)
    return src.episodes.column("episode_index").to_numpy(zero_copy_only=False)[ok]


def _video_path(src: SourceDataset, key: str, chunk: int, file: int) -> str:
    """The video's path in OUT (v3.0 layout), relative: the ``dst`` of its :class:`VideoFile`."""
    template = (
        src.info.get("video_path") or "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    )
    return template.format(video_key=key, chunk_index=chunk, file_index=file)


def plan_videos(src: SourceDataset, mode: str) -> VideoPlan:
    """Resolve ``auto`` and say, in one line, what OUT will hold when some videos are missing."""
    if mode not in VIDEO_MODES:
        raise DatasetError(f"--videos {mode!r} is unknown: choose one of {', '.join(VIDEO_MODES)}")
    keys = video_keys(src)
    if not keys:
        return VideoPlan("keep", True, None)
    total = src.episodes.num_rows
    complete = complete_episodes(src).size
    if mode in ("keep", "copy"):
        message = None
        if complete < total:
            message = (
                f"warning: {total - complete} of {total} episodes have missing video files: OUT declares "
                "them and LeRobotDataset will not open it offline; use --videos complete or --videos drop"
            )
        return VideoPlan(mode, mode == "keep", message)
    if mode == "auto":
        if complete == total:
            return VideoPlan("keep", True, None)
        mode = "complete" if complete >= max(2, (total + 1) // 2) else "drop"
        why = f"{total - complete} of {total} episodes have missing video files"
        then = (
            f"OUT keeps the {complete} episodes whose videos exist (--videos complete); --videos drop keeps "
            "every episode without cameras"
            if mode == "complete"
            else f"OUT is state-only, cameras {', '.join(keys)} dropped (--videos drop); --videos complete "
            f"keeps the {complete} complete episodes"
        )
        return VideoPlan(mode, True, f"warning: videos: {why}: {then}")
    if mode == "complete" and complete < 2:
        raise DatasetError(
            f"--videos complete: only {complete} of {total} episodes have all their video files; PACER needs "
            ">= 2 demos: copy the videos into IN or use --videos drop"
        )
    message = (
        f"warning: videos: --videos complete keeps {complete} of {total} episodes"
        if mode == "complete"
        else None
    )
    return VideoPlan(mode, True, message)


def apply_plan(src: SourceDataset, plan: VideoPlan) -> SourceDataset:
    """The source OUT is written from: cameras dropped, or only complete episodes, or unchanged."""
    if plan.mode == "drop":
        return drop_cameras(src)
    if plan.mode == "complete":
        return select_episodes(src, complete_episodes(src))
    return src


def drop_cameras(src: SourceDataset) -> SourceDataset:
    """A state-only dataset: no video features, no ``videos/*`` episode columns, no camera stats."""
    keys = set(video_keys(src))
    info = copy.deepcopy(src.info)
    info["features"] = {k: ft for k, ft in info["features"].items() if k not in keys}
    info["video_path"] = None
    info.pop("total_videos", None)
    prefixes = tuple(f"videos/{k}/" for k in keys) + tuple(f"stats/{k}/" for k in keys)
    episodes = src.episodes.select([c for c in src.episodes.column_names if not c.startswith(prefixes)])
    stats = {k: v for k, v in src.stats.items() if k not in keys}
    return replace(src, info=info, episodes=episodes, stats=stats, videos=[])


def select_episodes(src: SourceDataset, keep: np.ndarray) -> SourceDataset:
    """Only the episodes ``keep``, re-indexed 0..E-1 (``index`` 0..N-1), with stats re-aggregated."""
    old_ids = src.episodes.column("episode_index").to_numpy(zero_copy_only=False)
    keep_rows = np.isin(old_ids, keep)
    new_id = {int(old): new for new, old in enumerate(old_ids[keep_rows])}
    frame_episode = src.table.column("episode_index").to_numpy(zero_copy_only=False)
    frame_keep = np.isin(frame_episode, keep)
    table = src.table.filter(pa.array(frame_keep))
    table = _set(table, "episode_index", [new_id[int(e)] for e in frame_episode[frame_keep]])
    table = _set(table, "index", np.arange(table.num_rows))

    episodes = src.episodes.filter(pa.array(keep_rows))
    lengths = episodes.column("length").to_numpy(zero_copy_only=False).astype(np.int64)
    ends = np.cumsum(lengths)
    episodes = _set(episodes, "episode_index", np.arange(episodes.num_rows))
    episodes = _set(episodes, "dataset_from_index", ends - lengths)
    episodes = _set(episodes, "dataset_to_index", ends)

    kept_before = np.r_[0, np.cumsum(frame_keep)]
    files = [
        DataFile(f.rel_path, int(kept_before[f.start]), int(kept_before[f.stop])) for f in src.data_files
    ]
    files = [f for f in files if f.stop > f.start]

    stats = {}
    for key, global_stats in src.stats.items():
        names = [f"stats/{key}/{s}" for s in global_stats]
        if all(n in episodes.column_names for n in names):
            per_episode = [
                {key: {s: np.asarray(episodes.column(f"stats/{key}/{s}")[i].as_py()) for s in global_stats}}
                for i in range(episodes.num_rows)
            ]
            stats[key] = aggregate_stats(per_episode)[key]
        else:
            stats[key] = global_stats
    info = copy.deepcopy(src.info)
    info["total_episodes"], info["total_frames"] = int(episodes.num_rows), int(table.num_rows)
    referenced = _referenced_videos(src, episodes)
    videos = [v for v in src.videos if v.dst in referenced]
    return replace(
        src, info=info, table=table, data_files=files, episodes=episodes, stats=stats, videos=videos
    )


def _referenced_videos(src: SourceDataset, episodes: pa.Table) -> set[str]:
    out = set()
    for key in video_keys(src):
        chunk = episodes.column(f"videos/{key}/chunk_index").to_pylist()
        file = episodes.column(f"videos/{key}/file_index").to_pylist()
        for c, f in set(zip(chunk, file, strict=True)):
            out.add(_video_path(src, key, c, f))
    return out


def _set(table: pa.Table, name: str, values) -> pa.Table:
    """Replace column ``name`` keeping its arrow type."""
    i = table.column_names.index(name)
    return table.set_column(i, name, pc.cast(pa.array(np.asarray(values)), table.schema.field(name).type))
