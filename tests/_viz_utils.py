"""A tiny curated LeRobot v3.0 dataset written from synthetic numbers, for the viz tests.

It is a valid LeRobot v3.0 layout, as `pacer-curate IN OUT` writes it (docs/CONTRACT.md): per-frame `pacer.*`
columns in data/chunk-000/file-*.parquet (whole episodes per file), meta/info.json, meta/episodes/,
meta/tasks.parquet, meta/stats.json, meta/pacer/ribbon.parquet and meta/pacer/curation.json; both
`pacer_curate.dataset_io.read_dataset` and LeRobot's `LeRobotDatasetMetadata` accept it (tested). The weights
are not computed by PACER: frames of an injected perturbation get a low trust, so a test knows exactly which
frames are down-weighted.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

TASK = "follow the circle"
FPS = 10
DATA_FILE = "data/chunk-000/file-{:03d}.parquet"
VIDEO_FILE = "videos/{key}/chunk-000/file-000.mp4"


@dataclass
class VizFixture:
    root: Path
    frames: pd.DataFrame  # one row per frame, with array columns as numpy vectors
    lengths: list[int]
    bins: int


def write_curated_fixture(
    root: Path,
    *,
    lengths: tuple[int, ...] = (40, 55, 48),
    spatial: bool = True,
    state_names: object = "default",
    bins: int = 12,
    seed: int = 0,
    curation: dict | None = None,
    camera: str | None = None,
    video_files: bool = True,
) -> VizFixture:
    """Write a curated dataset of a circle-following task (state: position, action: velocity).

    ``spatial=False`` gives a 5-D joint-like state with names that say nothing about position.
    ``state_names`` overrides the names written to info.json (a flat list, nested dict, or None).
    ``curation`` is merged into meta/pacer/curation.json (e.g. a ``phase_quality`` entry).
    ``camera`` declares a video feature of that name: all episodes one after the other in
    videos/<camera>/chunk-000/file-000.mp4 (h264, written with PyAV unless ``video_files=False``, which leaves
    the file missing), each episode's start in meta/episodes' ``videos/<camera>/from_timestamp``.
    """
    rng = np.random.default_rng(seed)
    rows = []
    index = 0
    for ep, length in enumerate(lengths):
        t = np.arange(length)
        phase = t / (length - 1)
        angle = 2 * np.pi * phase
        pos = np.c_[np.cos(angle), np.sin(angle)] * (1 + 0.02 * ep)
        vel = np.c_[-np.sin(angle), np.cos(angle)] + 0.05 * rng.normal(size=(length, 2))
        weight = np.clip(1.0 - 0.1 * rng.random(length), 0.02, 1.0)
        corrupted = np.zeros(length, bool)
        if ep % 2 == 0:  # a perturbation in every other episode, at a different phase each time
            start = length // 4 + 3 * ep
            corrupted[start : start + 6] = True
            vel[corrupted] += np.array([1.5, -1.0])
            weight[corrupted] = np.linspace(0.1, 0.45, int(corrupted.sum()))
        weight[length // 2] = 0.5  # exactly at the threshold: not down-weighted (w < threshold is strict)
        target = np.where(corrupted[:, None], vel - np.array([1.2, -0.8]), vel)
        state = pos if spatial else np.c_[pos, np.sin(3 * angle)[:, None] * np.ones((1, 3))]
        for k in range(length):
            rows.append(
                {
                    "observation.state": state[k].astype(np.float32),
                    "action": vel[k].astype(np.float32),
                    "timestamp": np.float32(k / FPS),
                    "frame_index": k,
                    "episode_index": ep,
                    "index": index,
                    "task_index": 0,
                    "pacer.phase": np.float32(phase[k]),
                    "pacer.weight": np.float32(weight[k]),
                    "pacer.action": target[k].astype(np.float32),
                    "ground_truth.corrupted": np.float32(corrupted[k]),
                }
            )
            index += 1
    frames = pd.DataFrame(rows)
    d_x = 2 if spatial else 5
    if isinstance(state_names, str) and state_names == "default":
        state_names = ["x", "y"] if spatial else [f"joint_{i}" for i in range(d_x)]
    record = {"config": {"bins": bins}, "fixture": True} | (curation or {})
    _write_layout(root, frames, d_x, state_names, bins, record, camera)
    if camera is not None and video_files:
        write_test_video(root / VIDEO_FILE.format(key=camera), len(frames), fps=FPS)
    return VizFixture(root=root, frames=frames, lengths=list(lengths), bins=bins)


def write_test_video(path: Path, n_frames: int, *, fps: int, size: int = 32) -> None:
    """An h264 .mp4 of ``n_frames`` frames (a grey level that changes every frame), written with PyAV."""
    import av

    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libx264", rate=fps)
        stream.width = stream.height = size
        stream.pix_fmt = "yuv420p"
        for k in range(n_frames):
            image = np.full((size, size, 3), (7 * k) % 256, dtype=np.uint8)
            for packet in stream.encode(av.VideoFrame.from_ndarray(image, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def _write_layout(
    root: Path,
    frames: pd.DataFrame,
    d_x: int,
    state_names: object,
    bins: int,
    record: dict,
    camera: str | None,
) -> None:
    def vec(dim: int, names: object) -> dict:
        return {"dtype": "float32", "shape": [dim], "names": names}

    def one(dtype: str = "float32") -> dict:
        return {"dtype": dtype, "shape": [1], "names": None}

    features = {
        "observation.state": vec(d_x, state_names),
        "action": vec(2, {"axes": ["vx", "vy"]}),
        "timestamp": one(),
        "frame_index": one("int64"),
        "episode_index": one("int64"),
        "index": one("int64"),
        "task_index": one("int64"),
        "pacer.phase": one(),
        "pacer.weight": one(),
        "pacer.action": vec(2, {"axes": ["vx", "vy"]}),
        "ground_truth.corrupted": one(),
    }
    if camera is not None:
        features[camera] = {
            "dtype": "video",
            "shape": [32, 32, 3],
            "names": ["height", "width", "channels"],
            "info": {"video.fps": FPS, "video.codec": "h264", "video.height": 32, "video.width": 32},
        }
    n_episodes = int(frames["episode_index"].nunique())
    info = {
        "codebase_version": "v3.0",
        "robot_type": None,
        "total_episodes": n_episodes,
        "total_frames": len(frames),
        "total_tasks": 1,
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": FPS,
        "splits": {"train": f"0:{n_episodes}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": features,
    }
    for folder in ("meta/pacer", "meta/episodes/chunk-000", "data/chunk-000"):
        (root / folder).mkdir(parents=True, exist_ok=True)
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    # Two data files holding whole episodes (LeRobot never splits an episode across files).
    episode = frames["episode_index"].to_numpy()
    first_file = episode < (n_episodes + 1) // 2
    file_of = np.where(first_file, 0, 1)
    for k in np.unique(file_of):
        table = pa.Table.from_pandas(frames[file_of == k], preserve_index=False).replace_schema_metadata(None)
        pq.write_table(table, root / DATA_FILE.format(int(k)))
    episodes = _episode_table(frames, file_of, camera)
    pq.write_table(episodes, root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    pd.DataFrame({"task_index": [0]}, index=pd.Index([TASK], name="task")).to_parquet(
        root / "meta" / "tasks.parquet"
    )
    numeric = {name: ft for name, ft in features.items() if ft["dtype"] != "video"}
    (root / "meta" / "stats.json").write_text(json.dumps(_stats(frames, numeric), indent=2))
    _ribbon(frames, bins).to_parquet(root / "meta" / "pacer" / "ribbon.parquet")
    (root / "meta" / "pacer" / "curation.json").write_text(json.dumps(record))


def drop_columns(root: Path, names: tuple[str, ...]) -> None:
    """Remove columns (and their declarations in meta/info.json and meta/stats.json) from a dataset, as if
    they had never been written: e.g. the ``pacer.*`` columns give the uncurated dataset."""
    for path in sorted(root.glob("data/chunk-*/file-*.parquet")):
        table = pq.read_table(path)
        pq.write_table(table.drop_columns([n for n in names if n in table.column_names]), path)
    for meta in ("info.json", "stats.json"):
        record = json.loads((root / "meta" / meta).read_text())
        target = record["features"] if meta == "info.json" else record
        for name in names:
            target.pop(name, None)
        (root / "meta" / meta).write_text(json.dumps(record, indent=2))


def _episode_table(frames: pd.DataFrame, file_of: np.ndarray, camera: str | None) -> pa.Table:
    """meta/episodes as LeRobot writes it (the columns it reads; per-episode stats are optional)."""
    episode = frames["episode_index"].to_numpy()
    ids, starts, lengths = np.unique(episode, return_index=True, return_counts=True)
    int64 = pa.int64()
    videos = {}
    if camera is not None:  # one file; episode k starts where episode k-1 ended
        videos = {
            f"videos/{camera}/chunk_index": pa.array(np.zeros(len(ids)), int64),
            f"videos/{camera}/file_index": pa.array(np.zeros(len(ids)), int64),
            f"videos/{camera}/from_timestamp": pa.array(starts / FPS, pa.float64()),
            f"videos/{camera}/to_timestamp": pa.array((starts + lengths) / FPS, pa.float64()),
        }
    return pa.table(
        {
            "episode_index": pa.array(ids, int64),
            "tasks": pa.array([[TASK]] * len(ids), pa.list_(pa.string())),
            "length": pa.array(lengths, int64),
            "data/chunk_index": pa.array(np.zeros(len(ids)), int64),
            "data/file_index": pa.array(file_of[starts], int64),
            "dataset_from_index": pa.array(starts, int64),
            "dataset_to_index": pa.array(starts + lengths, int64),
            "meta/episodes/chunk_index": pa.array(np.zeros(len(ids)), int64),
            "meta/episodes/file_index": pa.array(np.zeros(len(ids)), int64),
        }
        | videos
    )


def _stats(frames: pd.DataFrame, features: dict) -> dict:
    """meta/stats.json: min, max, mean, std and count of every feature over all frames."""
    out = {}
    for name in features:
        values = np.stack([np.atleast_1d(v) for v in frames[name].to_numpy()]).astype(np.float64)
        out[name] = {
            "min": values.min(axis=0).tolist(),
            "max": values.max(axis=0).tolist(),
            "mean": values.mean(axis=0).tolist(),
            "std": values.std(axis=0).tolist(),
            "count": [len(values)],
        }
    return out


def _ribbon(frames: pd.DataFrame, bins: int) -> pd.DataFrame:
    """Per-bin medians like `CurationResult.ribbon_table()`; the last bin is left empty (NaN)."""
    phase = frames["pacer.phase"].to_numpy()
    b = np.clip((phase * bins).astype(int), 0, bins - 1)
    b[b == bins - 1] = bins - 2  # leave one empty bin, as real ribbons can have
    action = np.stack(frames["action"].to_numpy())
    state = np.stack(frames["observation.state"].to_numpy())
    rows = []
    for k in range(bins):
        sel = b == k
        if not sel.any():
            nan_a, nan_s = [np.nan] * action.shape[1], [np.nan] * state.shape[1]
            rows.append(
                {
                    "group": -1,
                    "bin": k,
                    "phase_lo": k / bins,
                    "phase_hi": (k + 1) / bins,
                    "count": 0,
                    "n_demos": 0,
                }
                | {"alpha_a": nan_a, "beta_a": np.nan, "alpha_s": nan_s, "beta_s": np.nan}
                | {"t_a": nan_a, "t_s": nan_s, "mad": np.nan}
            )
            continue
        alpha_a = np.median(action[sel], axis=0)
        rows.append(
            {
                "group": -1,
                "bin": k,
                "phase_lo": k / bins,
                "phase_hi": (k + 1) / bins,
                "count": int(sel.sum()),
                "n_demos": int(frames["episode_index"][sel].nunique()),
                "alpha_a": alpha_a.tolist(),
                "beta_a": float(np.median(np.linalg.norm(action[sel], axis=1))),
                "alpha_s": np.median(state[sel], axis=0).tolist(),
                "beta_s": 0.6,
                "t_a": (alpha_a / np.linalg.norm(alpha_a)).tolist(),
                "t_s": [0.0] * state.shape[1],
                "mad": float(np.median(np.abs(action[sel] - alpha_a))) * 1.4826,
            }
        )
    return pd.DataFrame(rows)


@dataclass
class EntityData:
    """What an .rrd holds for one entity: temporal rows (time lines, first data column, every component
    column) and static rows."""

    rows: int
    times: dict[str, list]
    values: list
    static: dict[str, list]
    components: dict[str, list] = field(default_factory=dict)


def read_rrd(path: Path) -> tuple[dict[str, EntityData], int]:
    """Read an .rrd back with Rerun's own reader: ({entity path: data}, number of blueprints)."""
    from rerun.experimental import RrdReader

    reader = RrdReader(path)
    out: dict[str, EntityData] = {}
    for chunk in reader.store().stream():
        entity = chunk.entity_path.lstrip("/")
        data = out.setdefault(entity, EntityData(rows=0, times={}, values=[], static={}))
        table = chunk.to_record_batch().to_pydict()
        table.pop("rerun.controls.RowId", None)
        if chunk.is_static:
            data.static.update(table)
            continue
        data.rows += chunk.num_rows
        for name in chunk.timeline_names:
            data.times.setdefault(name, []).extend(table.pop(name))
        for values in table.values():
            data.values.extend(values)
            break
        for name, values in table.items():
            data.components.setdefault(name, []).extend(values)
    return out, len(reader.blueprints())


def unpack_rgba(packed: int) -> tuple[int, int, int]:
    """Rerun stores a colour as one u32 0xRRGGBBAA."""
    return (packed >> 24) & 0xFF, (packed >> 16) & 0xFF, (packed >> 8) & 0xFF
