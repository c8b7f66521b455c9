"""Read a curated LeRobot v3.0 dataset (written by ``pacer-curate IN OUT``) into plain arrays.

The files are read by the project's one dataset reader, :func:`pacer_curate.dataset_io.read_dataset` (its
checks and repairs included; no Hub). Column names follow docs/CONTRACT.md (``pacer.phase``, ``pacer.weight``,
``pacer.action``). Videos are not decoded here: for each video feature, the file holding each episode and the
episode's start within it are looked up (meta/episodes' ``videos/<key>/*`` columns), for the camera view of
``pacer-curate inspect``.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from pacer_curate.curation import CurationReport
from pacer_curate.dataset_io import VIDEO_PATH, SourceDataset, read_dataset
from pacer_curate.schema import (
    ACTION,
    CORRUPTED,
    CURATION_PATH,
    PACER_COLUMNS,
    PHASE,
    RIBBON_PATH,
    STATE,
    WEIGHT,
    action_columns,
    column_to_numpy,
)


@dataclass(frozen=True)
class EpisodeVideo:
    """Where one episode's frames of one camera are: the .mp4 file and the episode's start inside it."""

    key: str  # the video feature, e.g. ``observation.images.front``
    path: Path  # OUT/videos/<key>/chunk-XXX/file-YYY.mp4
    from_timestamp: float  # seconds into the file of the episode's first frame


@dataclass
class CuratedDataset:
    """Per-frame arrays of a curated dataset, rows ordered by (episode_index, frame_index)."""

    root: Path
    fps: float
    episode: np.ndarray  # (N,) int64
    frame_index: np.ndarray  # (N,) int64
    timestamp: np.ndarray  # (N,) float64 seconds
    task_index: np.ndarray  # (N,) int64 (zeros when the column is absent)
    phase: np.ndarray  # (N,) float64 in [0, 1]
    weight: np.ndarray  # (N,) float64 trust w (Sec. 3.4)
    raw_action: np.ndarray  # (N, d_a) the demonstrated action a
    target: np.ndarray  # (N, d_a) the repaired label y* (Sec. 3.5)
    action_names: list[str]
    state: np.ndarray | None = None  # (N, d_x)
    state_names: list[str] = field(default_factory=list)
    corrupted: np.ndarray | None = None  # (N,) bool, synthetic/recipe ground truth only
    ribbon: pd.DataFrame | None = None  # meta/pacer/ribbon.parquet, one row per (group, bin)
    curation: dict = field(default_factory=dict)  # meta/pacer/curation.json
    videos: dict[str, dict[int, EpisodeVideo]] = field(default_factory=dict)  # camera -> episode -> video
    notes: list[str] = field(default_factory=list)  # one line each: repairs by the reader, missing videos

    @property
    def episodes(self) -> np.ndarray:
        """Sorted unique episode indices."""
        return np.unique(self.episode)

    def select(self, episodes: list[int] | None) -> CuratedDataset:
        """The same dataset restricted to ``episodes`` (all when None); unknown indices raise ValueError."""
        if not episodes:
            return self
        missing = sorted(set(episodes) - set(self.episodes.tolist()))
        if missing:
            raise ValueError(
                f"episode(s) {missing} not in {self.root}: choose among 0..{int(self.episodes.max())} "
                f"({len(self.episodes)} episodes)"
            )
        keep = np.isin(self.episode, episodes)
        rows = {name: getattr(self, name) for name in _ROW_FIELDS}
        rows = {name: (None if value is None else value[keep]) for name, value in rows.items()}
        chosen = set(episodes)
        return CuratedDataset(
            root=self.root,
            fps=self.fps,
            action_names=self.action_names,
            state_names=self.state_names,
            ribbon=self.ribbon,
            curation=self.curation,
            videos={
                key: {ep: video for ep, video in per_episode.items() if ep in chosen}
                for key, per_episode in self.videos.items()
            },
            notes=self.notes,
            **rows,
        )


_ROW_FIELDS = (
    "episode",
    "frame_index",
    "timestamp",
    "task_index",
    "phase",
    "weight",
    "raw_action",
    "target",
    "state",
    "corrupted",
)


def flatten_names(names: object, dim: int) -> list[str]:
    """Per-dimension names from a LeRobot ``names`` entry (flat list, nested list/dict or null).

    Falls back to ``"0", "1", ...`` when the names are missing or do not match ``dim``; names are made
    safe for Rerun entity paths (letters, digits, ``_``, ``-``, ``.``) and unique.
    """
    flat: list[str] = []

    def walk(node: object) -> None:
        if isinstance(node, dict):
            for value in node.values():
                walk(value)
        elif isinstance(node, list | tuple):
            for value in node:
                walk(value)
        elif node is not None:
            flat.append(str(node))

    walk(names)
    if len(flat) != dim:
        flat = [str(i) for i in range(dim)]
    safe = [re.sub(r"[^A-Za-z0-9_.\-]+", "_", name).strip("_") or str(i) for i, name in enumerate(flat)]
    seen: dict[str, int] = {}
    unique = []
    for name in safe:
        seen[name] = seen.get(name, 0) + 1
        unique.append(name if seen[name] == 1 else f"{name}_{seen[name] - 1}")
    return unique


def _matrix(table: pa.Table, name: str) -> np.ndarray:
    """A (N, d) float64 matrix from a scalar or list column."""
    return column_to_numpy(table.column(name), name)


def load_curated(root: Path | str) -> CuratedDataset:
    """Load the curated dataset at ``root``; a clear ValueError says what is missing and how to fix it."""
    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise ValueError(
            f"{root} is not a LeRobot dataset (no meta/info.json): "
            "pass the OUT directory of `pacer-curate IN OUT`"
        )
    _require_curated(root, set(_declared_features(info_path)))
    src = read_dataset(root)  # DatasetError (a ValueError) with a one-line message when it refuses
    table = src.table
    _require_curated(root, set(table.column_names))
    order = np.lexsort(
        (
            table.column("frame_index").to_numpy(zero_copy_only=False),
            table.column("episode_index").to_numpy(zero_copy_only=False),
        )
    )
    table = table.take(pa.array(order))
    have = set(table.column_names)
    features = src.features
    n = table.num_rows
    fps = float(src.info.get("fps") or 1.0)

    def ints(name: str, default: np.ndarray) -> np.ndarray:
        return _matrix(table, name)[:, 0].astype(np.int64) if name in have else default

    frame_index = ints("frame_index", np.zeros(n, np.int64))
    raw_name, target_name = action_columns(have)  # docs/CONTRACT.md
    raw_action = _matrix(table, raw_name)
    state = _matrix(table, STATE) if STATE in have else None
    ribbon_path = root / RIBBON_PATH
    curation_path = root / CURATION_PATH
    videos, video_notes = episode_videos(src)
    return CuratedDataset(
        root=root,
        fps=fps,
        episode=ints("episode_index", np.zeros(n, np.int64)),
        frame_index=frame_index,
        timestamp=_matrix(table, "timestamp")[:, 0] if "timestamp" in have else frame_index / fps,
        task_index=ints("task_index", np.zeros(n, np.int64)),
        phase=_matrix(table, PHASE)[:, 0],
        weight=_matrix(table, WEIGHT)[:, 0],
        raw_action=raw_action,
        target=_matrix(table, target_name),
        action_names=flatten_names(features.get(ACTION, {}).get("names"), raw_action.shape[1]),
        state=state,
        state_names=(
            flatten_names(features.get(STATE, {}).get("names"), state.shape[1]) if state is not None else []
        ),
        corrupted=(_matrix(table, CORRUPTED)[:, 0] > 0.5) if CORRUPTED in have else None,
        ribbon=pd.read_parquet(ribbon_path) if ribbon_path.is_file() else None,
        curation=CurationReport.read(root).record if curation_path.is_file() else {},
        videos=videos,
        notes=[*src.warnings, *video_notes],
    )


def _declared_features(info_path: Path) -> dict:
    """The ``features`` of meta/info.json, or {} when the file cannot say (the reader then explains why)."""
    try:
        info = json.loads(info_path.read_text())
    except (OSError, ValueError):
        return {}
    features = info.get("features") if isinstance(info, dict) else None
    return features if isinstance(features, dict) else {}


def _require_curated(root: Path, names: set[str]) -> None:
    """Refuse a dataset (by its declared features or its columns) that `pacer-curate IN OUT` did not write."""
    if not names:
        return
    for needed in (*PACER_COLUMNS, ACTION):
        if needed not in names:
            raise ValueError(
                f"{root} has no column {needed!r}: it is not a curated dataset, "
                "run `pacer-curate IN OUT` first"
            )


def episode_videos(src: SourceDataset) -> tuple[dict[str, dict[int, EpisodeVideo]], list[str]]:
    """Camera -> episode -> :class:`EpisodeVideo` for the video features whose files are present.

    The second value holds one line per camera left out (file missing, or meta/episodes without the
    ``videos/<key>/*`` columns), for the user.
    """
    keys = [k for k, ft in src.features.items() if isinstance(ft, dict) and ft.get("dtype") == "video"]
    episodes = src.episodes
    template = src.info.get("video_path") or VIDEO_PATH
    found: dict[str, dict[int, EpisodeVideo]] = {}
    notes: list[str] = []
    for key in keys:
        columns = [f"videos/{key}/{name}" for name in ("chunk_index", "file_index", "from_timestamp")]
        if not all(c in episodes.column_names for c in columns):
            notes.append(f"camera {key}: meta/episodes has no {columns[2]} column; camera not shown")
            continue
        chunk, file, start = (episodes.column(c).to_pylist() for c in columns)
        per_episode: dict[int, EpisodeVideo] = {}
        missing: list[str] = []
        for ep, c, f, t in zip(episodes.column("episode_index").to_pylist(), chunk, file, start, strict=True):
            if c is None or f is None:
                continue
            rel = template.format(video_key=key, chunk_index=int(c), file_index=int(f))
            path = src.root / rel
            if path.is_file():
                per_episode[int(ep)] = EpisodeVideo(key, path, float(t or 0.0))
            elif rel not in missing:
                missing.append(rel)
        if missing:
            more = f" and {len(missing) - 1} more file(s)" if len(missing) > 1 else ""
            partly = f" for {episodes.num_rows - len(per_episode)} episode(s)" if per_episode else ""
            notes.append(f"camera {key}: {missing[0]}{more} missing; camera not shown{partly}")
        if per_episode:
            found[key] = per_episode
    return found, notes
